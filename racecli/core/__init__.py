"""The numeric core: numpy arrays in, frozen dataclasses out; no file access, no torch."""

from racecli.core.metrics import (
    chunk_error,
    consistency,
    controllability,
    joint_error,
    smoothness,
    sod_bootstrap_interval,
    speedup_over_demo,
    success_rate,
    wilson_interval,
)
from racecli.core.path import ChunkPath, chunk_path
from racecli.core.retime import STATUS_FALLBACK, STATUS_OK, RetimeResult, retime_chunk
from racecli.core.search import OBJECTIVES, SearchResult, best_of_n
from racecli.core.solvers import RetimeSettings
from racecli.core.verify import VerifyReport, verify_trajectory

__all__ = [
    "ChunkPath", "OBJECTIVES", "RetimeResult", "STATUS_FALLBACK", "STATUS_OK", "SearchResult",
    "VerifyReport", "best_of_n", "chunk_error", "chunk_path", "consistency", "controllability",
    "joint_error", "retime_chunk", "RetimeSettings", "smoothness", "sod_bootstrap_interval",
    "speedup_over_demo", "success_rate", "verify_trajectory", "wilson_interval",
]
