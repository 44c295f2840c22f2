"""Denoising a sampled chunk before it is retimed (an addition to the paper; off by default).

A diffusion policy's samples carry a few mrad of independent noise per waypoint. The interpolating
cubic spline of §3.2 turns that noise into curvature (``q''`` grows like noise / dt^2), and the
time-optimal plan then has to slow down for it: on held-out states of the Stack policy, the median
retimed speed-up of the chosen candidate was 1.4x raw and 2.2x after smoothing with strength 1,
for a median shift of the waypoints of 5 mrad.

``smooth_waypoints`` is a Whittaker smoother (discrete penalised least squares): the waypoints
``w_1..w_L`` are replaced by ``x`` minimising

    sum_k ||x_k - w_k||^2 + strength * sum_k ||x_{k-1} - 2 x_k + x_{k+1}||^2

over the sequence ``[q0 - tangent * dt, q0, x_1 .. x_L]``: the current state ``q0`` and the
point one waypoint before it along the start tangent are fixed, so the smoothed path leaves the
robot's state in the direction it is moving (the same boundary condition the spline has), and a
straight, evenly paced chunk is left unchanged. ``strength`` is dimensionless (per waypoint
step); a wiggle of period ``P`` waypoints is halved when ``(2 - 2 cos(2 pi / P))^2 = 1 /
strength``: ``P`` ~ 6 waypoints at strength 1, ~ 8 at strength 3.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from racecli.errors import InputError, ShapeError, check_finite


def check_strength(strength, name: str = "smoothing strength") -> float:
    """``strength`` as a float; InputError naming ``name`` (e.g. the CLI option) unless it is a number >= 0."""
    try:
        value = float(strength)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number >= 0; found {strength!r}") from None
    if not np.isfinite(value) or value < 0:
        raise InputError(f"{name} must be a number >= 0; found {strength!r}")
    return value


@lru_cache(maxsize=64)
def _system(L: int, strength: float) -> tuple[np.ndarray, np.ndarray]:
    """(inverse of the normal matrix for x_1..x_L, coupling to the two fixed points)."""
    D = np.diff(np.eye(L + 2), 2, axis=0)
    P = strength * (D.T @ D)
    A = np.eye(L) + P[2:, 2:]
    inv = np.linalg.inv(A)
    inv.setflags(write=False)
    couple = P[2:, :2].copy()
    couple.setflags(write=False)
    return inv, couple


def smooth_waypoints(waypoints, q0, tangent, dt: float, strength: float) -> np.ndarray:
    """Smoothed copy of ``waypoints`` (L, n) or of candidates (N, L, n); ``strength = 0`` returns
    them unchanged. ``tangent`` is the path's start derivative ``q'(0)`` (the robot's velocity
    divided by the path speed at the start)."""
    strength = check_strength(strength)
    w = np.asarray(waypoints, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    tangent = np.asarray(tangent, dtype=float)
    if w.ndim not in (2, 3) or w.shape[-1] != q0.shape[-1] or w.shape[-2] < 1:
        raise ShapeError(f"waypoints must have shape (L >= 1, {q0.shape[-1]}) or (N, L, {q0.shape[-1]}); found shape {w.shape}")
    if q0.ndim != 1 or tangent.shape != q0.shape:
        raise ShapeError(f"q0 and tangent must be joint vectors of the same length; found {q0.shape} and {tangent.shape}")
    check_finite("waypoints", w)
    check_finite("tangent", tangent)
    if strength == 0.0:
        return w.copy()
    L = w.shape[-2]
    inv, couple = _system(L, strength)
    fixed = np.stack([q0 - tangent * float(dt), q0])  # (2, n)
    rhs = w - couple @ fixed  # broadcasts over candidates
    return np.einsum("ij,...jk->...ik", inv, rhs)
