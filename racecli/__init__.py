"""race: reachability-aware accelerated chunk execution for imitation-learning robot policies.

The public API, imported on first use so that ``import racecli`` (and ``race --help``) stays fast.
Importing race changes nothing in the process (environment, logging, signal handlers); the
``race`` command sets what it needs when it starts (``racecli.cli.configure_process``).

- robots: ``Robot``, ``JointLimits``
- retiming: ``retime_chunk`` -> ``RetimeResult`` (``Timing``, ``LimitRatios``), ``verify_trajectory``
  -> ``VerifyReport``, ``best_of_n`` -> ``SearchResult``, ``smoothness_score`` (paper eq. 2)
- the runtime of a control loop: ``make_executor``, ``Chunk``, ``Setpoint``, ``METHODS``,
  ``EXECUTED`` / ``DEFERRED``, and the run log ``RaceLogWriter``
- metrics: ``joint_error``, ``chunk_error``, ``smoothness`` (eq. 2 x 100, the paper's table
  scale), ``controllability``, ``consistency``, ``speedup_over_demo``, ``success_rate``
- errors: ``RaceError`` (every error race raises on purpose)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"
SCHEMA_VERSION = 1

_LAZY = {
    "RaceError": "racecli.errors",
    "Robot": "racecli.robots.model",
    "JointLimits": "racecli.robots.model",
    "retime_chunk": "racecli.core.retime",
    "RetimeResult": "racecli.core.plans",
    "Timing": "racecli.core.plans",
    "LimitRatios": "racecli.core.plans",
    "verify_trajectory": "racecli.core.verify",
    "VerifyReport": "racecli.core.verify",
    "best_of_n": "racecli.core.search",
    "SearchResult": "racecli.core.search",
    "smoothness_score": "racecli.core.search",
    "joint_error": "racecli.core.metrics",
    "chunk_error": "racecli.core.metrics",
    "smoothness": "racecli.core.metrics",
    "controllability": "racecli.core.metrics",
    "consistency": "racecli.core.metrics",
    "speedup_over_demo": "racecli.core.metrics",
    "success_rate": "racecli.core.metrics",
    "make_executor": "racecli.runtime.executors",
    "Chunk": "racecli.runtime.executors",
    "Setpoint": "racecli.runtime.executors",
    "METHODS": "racecli.runtime.executors",
    "EXECUTED": "racecli.runtime.executors",
    "DEFERRED": "racecli.runtime.executors",
    "RaceLogWriter": "racecli.io.race_log",
}

__all__ = [
    "SCHEMA_VERSION", "__version__",
    "RaceError",
    "Robot",
    "JointLimits",
    "retime_chunk",
    "RetimeResult",
    "Timing",
    "LimitRatios",
    "verify_trajectory",
    "VerifyReport",
    "best_of_n",
    "SearchResult",
    "smoothness_score",
    "joint_error",
    "chunk_error",
    "smoothness",
    "controllability",
    "consistency",
    "speedup_over_demo",
    "success_rate",
    "make_executor",
    "Chunk",
    "Setpoint",
    "METHODS",
    "EXECUTED",
    "DEFERRED",
    "RaceLogWriter",
]

if TYPE_CHECKING:  # the names as a type checker (and an IDE) sees them
    from racecli.core.metrics import (
        chunk_error,
        consistency,
        controllability,
        joint_error,
        smoothness,
        speedup_over_demo,
        success_rate,
    )
    from racecli.core.plans import LimitRatios, RetimeResult, Timing
    from racecli.core.retime import retime_chunk
    from racecli.core.search import SearchResult, best_of_n, smoothness_score
    from racecli.core.verify import VerifyReport, verify_trajectory
    from racecli.errors import RaceError
    from racecli.io.race_log import RaceLogWriter
    from racecli.robots.model import JointLimits, Robot
    from racecli.runtime.executors import DEFERRED, EXECUTED, METHODS, Chunk, Setpoint, make_executor


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'racecli' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
