"""race: reachability-aware accelerated chunk execution for imitation-learning robot policies.

The public API is imported lazily so that ``import racecli`` (and ``race --help``) stays fast.
"""

import os as _os

# Latency-critical numeric paths run single-threaded (2 shared cores); users may override.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
_os.environ.setdefault("HF_HUB_OFFLINE", "1")

__version__ = "0.1.0"
SCHEMA_VERSION = 1

_LAZY = {
    "RaceError": "racecli.errors",
    "Robot": "racecli.robots",
    "JointLimits": "racecli.robots",
    "retime_chunk": "racecli.core",
    "RetimeResult": "racecli.core",
    "verify_trajectory": "racecli.core",
    "VerifyReport": "racecli.core",
    "best_of_n": "racecli.core",
    "smoothness_score": "racecli.core",
    "joint_error": "racecli.core",
    "chunk_error": "racecli.core",
    "smoothness": "racecli.core",
    "controllability": "racecli.core",
    "consistency": "racecli.core",
    "speedup_over_demo": "racecli.core",
    "success_rate": "racecli.core",
}

__all__ = ["SCHEMA_VERSION", "__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'racecli' has no attribute {name!r}")
