"""The geometric path of one action chunk (paper §3.2).

A cubic spline through ``[q0, w_1 .. w_L]`` at knots ``s_k = k * dt``: the path parameter is the
chunk's nominal time, so ``sdot = 1`` replays the chunk at the policy's own rate. The start
derivative is the robot's current velocity (``q'(0) = qd0``) and the end is natural (``q''(s_L) = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from racecli.errors import InputError, ShapeError, check_finite


@dataclass(frozen=True)
class ChunkPath:
    q0: np.ndarray
    qd0: np.ndarray
    waypoints: np.ndarray  # (L, n)
    dt: float
    knots: np.ndarray  # (L+1,)

    @cached_property
    def spline(self):  # scipy.interpolate.CubicSpline (imported on first use: 0.3 s)
        from scipy.interpolate import CubicSpline

        pts = np.vstack([self.q0[None, :], self.waypoints])
        return CubicSpline(self.knots, pts, axis=0, bc_type=((1, self.qd0), (2, np.zeros_like(self.q0))))

    @cached_property
    def stacked(self) -> np.ndarray:
        """[q0; w_1 .. w_L; qd0] (L+2, n): what the path's spline is a linear map of (its
        coefficients, its curvature integral)."""
        return np.vstack([self.q0[None, :], self.waypoints, self.qd0[None, :]])

    @property
    def n_waypoints(self) -> int:
        return int(self.waypoints.shape[0])

    @property
    def dof(self) -> int:
        return int(self.q0.shape[0])

    @property
    def s_end(self) -> float:
        return float(self.knots[-1])

    def __call__(self, s, order: int = 0) -> np.ndarray:
        return self.spline(s, order)


def validate_chunk(waypoints, q0, qd0, dt, nq: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Check shapes and values of a chunk; return float arrays. Raises ShapeError / NonFiniteError / InputError."""
    q0 = np.asarray(q0, dtype=float)
    qd0 = np.asarray(qd0, dtype=float)
    w = np.asarray(waypoints, dtype=float)
    n = nq if nq is not None else q0.shape[0] if q0.ndim == 1 else -1
    if q0.shape != (n,):
        raise ShapeError(f"q0 must have {n} joint values; found shape {q0.shape}")
    if qd0.shape != (n,):
        raise ShapeError(f"qd0 must have {n} joint values; found shape {qd0.shape}")
    if w.ndim != 2 or w.shape[1] != n or w.shape[0] < 1:
        raise ShapeError(f"waypoints must have shape (L >= 1, {n}); found shape {w.shape}")
    check_finite("q0", q0)
    check_finite("qd0", qd0)
    check_finite("waypoints", w)
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"dt must be a number of seconds; found {dt!r}") from None
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"dt must be a positive number of seconds; found {dt}")
    return w, q0, qd0, dt


def chunk_path(waypoints, q0, qd0, dt: float, nq: int | None = None) -> ChunkPath:
    w, q0, qd0, dt = validate_chunk(waypoints, q0, qd0, dt, nq)
    knots = dt * np.arange(w.shape[0] + 1, dtype=float)
    return ChunkPath(q0=q0, qd0=qd0, waypoints=w, dt=dt, knots=knots)


@lru_cache(maxsize=256)
def uniform_grid(s_end: float, G: int) -> np.ndarray:
    """``np.linspace(0, s_end, G)``, read-only, made once per (s_end, G)."""
    grid = np.linspace(0.0, s_end, G)
    grid.flags.writeable = False
    return grid


def curvature_integral(path: ChunkPath, s_end: float | None = None) -> float:
    """Exact ``integral_0^s_end ||q''(s)||^2 ds`` (q'' is piecewise linear on a cubic spline)."""
    s_end = path.s_end if s_end is None else float(s_end)
    k = path.knots
    edges = np.unique(np.clip(np.append(k[k < s_end], s_end), 0.0, s_end))
    a = path(edges[:-1], 2)
    b = path(edges[1:], 2)
    h = np.diff(edges)[:, None]
    return float(np.sum(h * (a * a + a * b + b * b) / 3.0))


def shift_waypoints(waypoints, fraction: float) -> np.ndarray:
    """The sequence advanced by ``fraction`` (in [0, 1)) of a step: ``r_k = w(k + fraction)`` for
    ``k = 0 .. L-2``, ``w(.)`` the natural cubic spline through ``w_0 .. w_{L-1}`` at integer
    positions; one waypoint shorter (``w_0 .. w_{L-2}`` for ``fraction = 0``). Works on (L, n) and
    on (N, L, n) candidates.

    With asynchronous inference the reference is rarely on a waypoint when a chunk arrives: it is
    a fraction of a step past the last stale one. Dropping whole waypoints leaves a first segment
    shorter than the others; a spline on evenly spaced knots then changes pace at the start, which
    is curvature the time-optimal plan must slow down for. Shifting the chunk by the fraction keeps
    every segment one nominal step long."""
    w = np.asarray(waypoints, dtype=float)
    f = float(fraction)
    if not (0.0 <= f < 1.0):
        raise InputError(f"fraction must be in [0, 1); found {fraction!r}")
    if w.ndim not in (2, 3) or w.shape[-2] < 2:
        raise ShapeError(f"waypoints must have shape (L >= 2, n) or (N, L >= 2, n); found shape {w.shape}")
    if f == 0.0:
        return w[..., :-1, :].copy()
    L = w.shape[-2]
    from scipy.interpolate import CubicSpline

    sp = CubicSpline(np.arange(L, dtype=float), w, axis=-2, bc_type="natural")
    return sp(np.arange(L - 1, dtype=float) + f)
