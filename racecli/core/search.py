"""Best-of-N test-time search over candidate chunks (paper §3.3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.core.solvers import DEFAULT_SETTINGS, RetimeSettings
from racecli.errors import InputError, ShapeError, UnknownNameError

OBJECTIVES = ("smoothness", "controllability", "duration")
SMOOTHNESS_SCALE = 100.0  # eq. 2 is reported x 100, as in the paper's tables


@dataclass(frozen=True)
class SearchResult:
    index: int
    scores: np.ndarray  # higher is better for every objective
    objective: str


def stacked_chunks(candidates, q0, qd0, dt: float, nq: int | None) -> np.ndarray:
    """Y (N, L+2, n) = [q0; w; qd0] per candidate, after checking shapes and values."""
    from racecli.core.path import validate_chunk
    from racecli.errors import check_finite

    c = np.asarray(candidates, dtype=float)
    if c.ndim != 3 or c.shape[0] < 1:
        raise ShapeError(f"candidates must have shape (N >= 1, L, n); found shape {c.shape}")
    q0, qd0 = validate_chunk(c[0], q0, qd0, dt, nq)[1:3]
    check_finite("candidates", c)
    N, L, n = c.shape
    Y = np.empty((N, L + 2, n))
    Y[:, 0] = q0
    Y[:, 1:-1] = c
    Y[:, -1] = qd0
    return Y


def smoothness_scores(candidates, q0, qd0, dt: float, end_index: int | None = None, nq: int | None = None) -> np.ndarray:
    """``smoothness`` (eq. 2 x 100) of N candidates (N, L, n) at once: the curvature integral is a
    fixed quadratic form of [q0; w; qd0] for a given (L, dt, end_index), applied to all candidates
    and joints together."""

    Y = stacked_chunks(candidates, q0, qd0, dt, nq)
    L = Y.shape[1] - 2
    e = L - 1 if end_index is None else int(end_index)
    if not (0 <= e < L):
        raise InputError(f"end_index must be in [0, {L - 1}] for a chunk of {L} waypoints; found {end_index}")
    return stacked_smoothness(Y, float(dt), e)


def stacked_smoothness(Y: np.ndarray, dt: float, end_index: int) -> np.ndarray:
    """``smoothness_scores`` of checked stacked chunks Y (N, L+2, n) (``stacked_chunks``)."""
    from racecli.core.fast.spline_maps import curvature_form

    Q = curvature_form(Y.shape[1] - 2, dt, end_index)
    s_end = (end_index + 1) * dt
    if Y.shape[0] == 1:  # (one chunk: the same quadratic form, without einsum's and errstate's overhead)
        one = float(np.vdot(Y[0], Q @ Y[0]))
        return np.array([SMOOTHNESS_SCALE * s_end / one if one > 0 else np.inf])
    integral = np.einsum("akj,kl,alj->a", Y, Q, Y)
    with np.errstate(divide="ignore"):
        return np.where(integral > 0, SMOOTHNESS_SCALE * s_end / np.maximum(integral, 1e-300), np.inf)


def best_of_n(robot, candidates, q0, qd0, dt: float, objective: str = "smoothness",
              settings: RetimeSettings = DEFAULT_SETTINGS, *, start_speed: float | None = None) -> SearchResult:
    """Pick the candidate chunk with the best objective (ties: the lowest index).

    ``candidates`` (N, L, n) rad: N sampled chunks from the same state ``q0`` (n,) rad, ``qd0`` (n,)
    rad/s, waypoints ``dt`` s apart.

    - ``smoothness``: paper eq. 2 (cheap, no retiming);
    - ``controllability``: size of the initial controllable set K0, candidates whose start state is
      not controllable ranked last;
    - ``duration``: shortest certified duration (the plan retime_chunk returns on that grid),
      candidates without a certified plan ranked last.

    The two retiming objectives score every candidate on the ``settings``' grid (K0 of its TOPP-RA
    profile; the duration of its plan certified between gridpoints), the same quantities whatever
    the solver, so the solver never changes the choice: the fast solver solves and certifies all N
    in one compiled call (``duration``: ``settings.threads`` calls at once, on as many threads), the toppra
    solver one toppra problem (or certification) each. Durations are those of plans into the
    settings' terminal set (``end_at_rest``), as ``retime_chunk`` plans them.
    When no candidate is feasible, the smoothest one is chosen.

    ``start_speed``: the path speed at the start (``retime_chunk``'s); the candidates' paths then
    start with tangent qd0 / start_speed, and smoothness is scored on those paths."""
    if objective not in OBJECTIVES:
        raise UnknownNameError("objective", objective, OBJECTIVES)
    c = np.asarray(candidates, dtype=float)
    if c.ndim != 3 or c.shape[0] < 1:
        raise ShapeError(f"candidates must have shape (N >= 1, L, {robot.nq}); found shape {c.shape}")
    from racecli.core.retime import start_tangent

    tangent, x0 = start_tangent(qd0, start_speed)  # the candidates' paths start with this q'(0)
    if objective == "smoothness":
        scores = smoothness_scores(c, q0, tangent, dt, nq=robot.nq)
        return SearchResult(int(np.argmax(scores)), scores, objective)
    from racecli.core.solvers import solver_for

    stacked_chunks(c, q0, tangent, dt, robot.nq)  # the candidates' shapes and values
    scores = solver_for(robot, settings.solver).scores(c, q0, tangent, dt, objective, settings, x0)
    if np.all(scores == -np.inf):
        index = int(np.argmax(smoothness_scores(c, q0, tangent, dt, nq=robot.nq)))
    else:
        index = int(np.argmax(scores))
    return SearchResult(index, scores, objective)
