"""The `fast` retiming backend: compiled (numba) RNEA, spline maps and TOPP-RA passes.

Compiled functions are cached on disk (numba's cache: ``NUMBA_CACHE_DIR`` where it is set, else
next to the sources or numba's user-wide folder), so only the first process after an install or a
change pays the compilation. The `race` command sets ``NUMBA_CACHE_DIR`` to ~/.cache/race/numba
unless it is set (``racecli.cli.configure_process``); importing the library sets nothing."""
