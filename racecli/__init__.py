"""race: reachability-aware accelerated chunk execution for imitation-learning robot policies.

The public API is imported lazily so that ``import racecli`` (and ``race --help``) stays fast.
Importing race changes nothing in the process (environment, logging, signal handlers); the
``race`` command sets what it needs when it starts (``racecli.cli.configure_process``).
"""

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
