"""The paper's metrics (App. E.5) as pure functions on arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.errors import InputError, ShapeError, check_finite


def _pair(a, b, what: str):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 2:
        raise ShapeError(f"{what}: executed and desired must both have shape (T, n); found {a.shape} and {b.shape}")
    check_finite(f"{what} executed", a)
    check_finite(f"{what} desired", b)
    return a, b


def joint_error(q_exec, q_des) -> float:
    """Time-averaged L2 distance (rad) between executed and desired joint positions, (T, n) rad each."""
    a, b = _pair(q_exec, q_des, "joint_error")
    if a.shape[0] == 0:
        raise InputError("joint_error needs at least one sample")
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def chunk_error(q_exec, q_des, chunk_index) -> np.ndarray:
    """Mean L2 error (rad) per index within a chunk: entry k averages the samples (rows of the
    (T, n) arrays) whose ``chunk_index`` (T,) is k."""
    a, b = _pair(q_exec, q_des, "chunk_error")
    idx = np.asarray(chunk_index, dtype=int)
    if idx.shape != (a.shape[0],) or (idx < 0).any():
        raise ShapeError(f"chunk_index must be ({a.shape[0]},) non-negative integers; found shape {idx.shape}")
    err = np.linalg.norm(a - b, axis=1)
    n = int(idx.max()) + 1 if idx.size else 0
    sums = np.bincount(idx, weights=err, minlength=n)
    counts = np.bincount(idx, minlength=n)
    with np.errstate(invalid="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def smoothness(waypoints, q0, qd0, dt: float, end_index: int | None = None) -> float:
    """Paper eq. 2, reported x 100 as in the paper's tables: 100 s_end / integral_0^s_end ||q''(s)||^2 ds
    on the chunk's spline (through the current state ``q0`` (n,) rad with the current velocity
    ``qd0`` (n,) rad/s as boundary condition; ``waypoints`` (L, n) rad, ``dt`` s apart). Higher is
    smoother; a straight, unaccelerated path is +inf. ``end_index``: the waypoint (0-based) taken
    as s_end; default the last. Best-of-N's ``smoothness`` objective ranks by exactly this."""
    from racecli.core.path import validate_chunk

    w, q0, qd0, dt = validate_chunk(waypoints, q0, qd0, dt)
    L = w.shape[0]
    e = L - 1 if end_index is None else int(end_index)
    if not (0 <= e < L):
        raise InputError(f"end_index must be in [0, {L - 1}] for a chunk of {L} waypoints; found {end_index}")
    # (the curvature integral as the cached quadratic form of [q0; w; qd0]: no spline is built)
    return _stacked_smoothness(np.vstack([q0[None, :], w, qd0[None, :]]), dt, e)


def path_smoothness(path) -> float:
    """``smoothness`` of a chunk's path (a ``ChunkPath``, checked when it was made): the same
    number as ``smoothness(path.waypoints, path.q0, path.qd0, path.dt)``."""
    return _stacked_smoothness(path.stacked, path.dt, path.waypoints.shape[0] - 1)


def _stacked_smoothness(Y, dt: float, end_index: int) -> float:
    from racecli.core.search import stacked_smoothness

    return float(stacked_smoothness(Y[None], dt, end_index)[0])


def controllability(k0) -> float:
    """Size of the initial controllable set K0 = [lo, hi] (0 when empty/unknown)."""
    lo, hi = (float(v) for v in k0)
    return hi - lo if np.isfinite(lo) and np.isfinite(hi) and hi >= lo else 0.0


def consistency(new_chunk, prev_chunk, start: int, n: int | None = None) -> float:
    """-||a_{0:N} - a^prev_{s:s+N}|| at the hand-off (Frobenius); N defaults to the overlap length."""
    a = np.asarray(new_chunk, dtype=float)
    p = np.asarray(prev_chunk, dtype=float)
    if a.ndim != 2 or p.ndim != 2 or a.shape[1] != p.shape[1]:
        raise ShapeError(f"consistency: chunks must be (L, n) with equal n; found {a.shape} and {p.shape}")
    if start < 0 or start > p.shape[0]:
        raise InputError(f"consistency: start must be in [0, {p.shape[0]}]; found {start}")
    overlap = min(a.shape[0], p.shape[0] - start)
    N = overlap if n is None else int(n)
    if N < 0 or N > overlap:
        raise InputError(f"consistency: N must be in [0, {overlap}]; found {n}")
    return -float(np.linalg.norm(a[:N] - p[start : start + N]))


@dataclass(frozen=True)
class Rate:
    value: float
    stderr: float
    n: int


def success_rate(successes) -> Rate:
    """The fraction of successful episodes (``successes``: one bool per episode) with its standard error."""
    s = np.asarray(successes, dtype=bool).ravel()
    if s.size == 0:
        raise InputError("success_rate needs at least one episode")
    p = float(s.mean())
    return Rate(p, float(np.sqrt(p * (1 - p) / s.size)), int(s.size))


def speedup_over_demo(demo_durations, episode_durations, successes) -> float:
    """SOD = mean demo duration / mean successful-episode duration (> 1 is faster than the demos).

    The paper's prose states the ratio inverted; its numbers (SOD > 1 for faster) follow this form.
    NaN when no episode succeeded."""
    d = np.asarray(demo_durations, dtype=float).ravel()
    e = np.asarray(episode_durations, dtype=float).ravel()
    s = np.asarray(successes, dtype=bool).ravel()
    if d.size == 0 or (d <= 0).any():
        raise InputError("speedup_over_demo needs positive demo durations")
    if e.shape != s.shape:
        raise ShapeError(f"episode durations {e.shape} and successes {s.shape} must match")
    if not s.any():
        return float("nan")
    return float(d.mean() / e[s].mean())


def wilson_interval(successes, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for ``z`` = 1.96): unlike the normal
    interval it stays inside [0, 1] and is not empty at 0 or n successes."""
    s = np.asarray(successes, dtype=bool).ravel()
    n = s.size
    if n == 0:
        raise InputError("wilson_interval needs at least one episode")
    p = float(s.mean())
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, float(c - h)), min(1.0, float(c + h))


def sod_bootstrap_interval(demo_duration: float, episode_durations, successes, reps: int = 2000,
                           level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """A percentile bootstrap interval of SOD: episodes resampled with replacement ``reps`` times
    (a fixed ``seed``: the same rows give the same interval); resamples without a success are
    left out. NaNs when no episode succeeded."""
    e = np.asarray(episode_durations, dtype=float).ravel()
    s = np.asarray(successes, dtype=bool).ravel()
    if e.shape != s.shape:
        raise ShapeError(f"episode durations {e.shape} and successes {s.shape} must match")
    if demo_duration <= 0:
        raise InputError(f"sod_bootstrap_interval needs a positive demo duration; found {demo_duration}")
    if not s.any():
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, e.size, size=(reps, e.size))
    ok = s[idx]
    n_ok = ok.sum(axis=1)
    keep = n_ok > 0
    mean = (np.where(ok, e[idx], 0.0).sum(axis=1)[keep] / n_ok[keep])
    sod = demo_duration / mean
    a = (1.0 - level) / 2.0
    return float(np.quantile(sod, a)), float(np.quantile(sod, 1.0 - a))
