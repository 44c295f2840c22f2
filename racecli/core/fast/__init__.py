"""The `fast` retiming backend: compiled (numba) RNEA, spline maps and TOPP-RA passes.

Compiled functions are cached on disk (``NUMBA_CACHE_DIR``, default ~/.cache/race/numba), so only
the first process after an install or a change pays the compilation."""

import os

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "race", "numba"))
