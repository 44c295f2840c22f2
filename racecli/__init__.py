"""race: reachability-aware accelerated chunk execution for imitation-learning robot policies.

The public API, below. ``import racecli`` takes about 0.1 s: the heavy packages (scipy,
pinocchio, toppra, numba, mcap, torch) are imported inside the functions that use them. Importing
race changes nothing in the process (environment, logging, signal handlers); the ``race``
command sets what it needs when it starts (``racecli.cli.configure_process``).

- robots: ``Robot``, ``JointLimits``
- retiming: ``retime_chunk`` (``RetimeSettings``: solver and grid) -> ``RetimeResult`` (``Timing``,
  ``LimitRatios``), ``verify_trajectory`` -> ``VerifyReport``, ``best_of_n`` -> ``SearchResult``
- the runtime of a control loop: ``make_executor``, ``PolicyChunk``, ``Setpoint``, ``METHODS``,
  ``EXECUTED`` / ``DEFERRED``, and the run log ``RaceLogWriter``
- metrics: ``joint_error``, ``chunk_error``, ``smoothness`` (eq. 2 x 100, the paper's table
  scale), ``controllability``, ``consistency``, ``speedup_over_demo``, ``success_rate``
- errors: ``RaceError`` (every error race raises on purpose)
"""

from racecli._version import SCHEMA_VERSION, __version__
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
from racecli.core.search import SearchResult, best_of_n
from racecli.core.solvers import RetimeSettings
from racecli.core.verify import VerifyReport, verify_trajectory
from racecli.errors import RaceError
from racecli.io.race_log import RaceLogWriter
from racecli.robots.model import JointLimits, Robot
from racecli.runtime.executors import DEFERRED, EXECUTED, METHODS, PolicyChunk, Setpoint, make_executor

__all__ = [
    "SCHEMA_VERSION", "__version__",
    "RaceError",
    "Robot", "JointLimits",
    "retime_chunk", "RetimeSettings", "RetimeResult", "Timing", "LimitRatios",
    "verify_trajectory", "VerifyReport",
    "best_of_n", "SearchResult",
    "joint_error", "chunk_error", "smoothness", "controllability", "consistency", "speedup_over_demo", "success_rate",
    "make_executor", "PolicyChunk", "Setpoint", "METHODS", "EXECUTED", "DEFERRED",
    "RaceLogWriter",
]
