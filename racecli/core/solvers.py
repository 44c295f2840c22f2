"""The TOPP-RA solvers behind retiming: one interface, two implementations.

* ``ToppraSolver``: toppra's Seidel solver with pinocchio's RNEA (the reference);
* ``FastSolver``: race's compiled kernels (numba RNEA validated against pinocchio, the spline as a
  cached linear map, exact controllable-set projections), for serial revolute chains.

Each gives a time-optimal ``profile`` (controllable sets and the forward pass), a ``dense_ratios``
check of a time law between gridpoints, and batched Best-of-N ``scores``; the certification loop
(``core.retime``) and the search (``core.search``) use them through ``solver_for``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from racecli.core.path import ChunkPath
from racecli.core.plans import LimitRatios, ProfileError, Timing

SOLVERS = ("fast", "toppra")
MIN_DEFAULT_GRIDPOINTS = 41


def default_gridpoints(n_waypoints: int) -> int:
    """The grid a chunk of ``n_waypoints`` is solved on by default: 3 per waypoint + 1, at least 41."""
    return max(3 * n_waypoints + 1, MIN_DEFAULT_GRIDPOINTS)


@dataclass(frozen=True)
class RetimeSettings:
    """How a chunk is retimed: which solver, on how many gridpoints.

    ``solver``: ``fast`` (compiled; the robot must be a serial revolute chain, else the toppra
    solver gives the same plans) or ``toppra`` (the reference: toppra's Seidel solver).
    ``gridpoints``: points of the TOPP-RA grid, >= 2; None: ``default_gridpoints(L)``."""

    solver: str = "fast"
    gridpoints: int | None = None

    def __post_init__(self):
        if self.solver not in SOLVERS:
            from racecli.errors import UnknownNameError

            raise UnknownNameError("solver", self.solver, SOLVERS)
        g = self.gridpoints
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 2):
            from racecli.errors import InputError

            raise InputError(f"gridpoints must be an integer >= 2 (or None for the default); found {g!r}")

    def grid_size(self, n_waypoints: int) -> int:
        return default_gridpoints(n_waypoints) if self.gridpoints is None else int(self.gridpoints)


DEFAULT_SETTINGS = RetimeSettings()


class Solver(Protocol):
    name: str

    def profile(self, path: ChunkPath, grid: np.ndarray, x0: float, terminal=(0.0, 1.0),
                scale=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, Timing]:
        """Controllable sets K (N+1, 2) and the time law from ``sdot_0^2 = x0``; ProfileError when
        the path or the start state is not controllable."""
        ...

    def dense_ratios(self, path: ChunkPath, timing: Timing, samples_per_segment: int) -> LimitRatios:
        """Max |qd|/v, |qdd|/a, |tau|/tau over samples inside every segment (margin-scaled limits)."""
        ...

    def scores(self, candidates: np.ndarray, q0, tangent, dt: float, objective: str, gridpoints: int,
               x0: float) -> np.ndarray:
        """Best-of-N scores (higher is better; -inf: infeasible) of N candidates (N, L, n):
        ``controllability`` = the size of K0, ``duration`` = minus the profile's duration."""
        ...


def solver_for(robot, name: str = "fast") -> Solver:
    """The solver ``name`` for ``robot``; "fast" on a robot that is not a serial revolute chain is
    the toppra solver (same plans)."""
    if name not in SOLVERS:
        from racecli.errors import UnknownNameError

        raise UnknownNameError("solver", name, SOLVERS)
    if name == "fast":
        from racecli.core.fast.backend import chain_for

        chain = chain_for(robot)
        if chain is not None:
            return FastSolver(robot, chain)
    return ToppraSolver(robot)


# ----------------------------------------------------------------------------- toppra (reference)
def _toppra():
    import toppra

    return toppra


def _constraints(robot, scale=(1.0, 1.0, 1.0)):
    ta = _toppra()
    import pinocchio as pin
    from toppra.constraint import DiscretizationType

    v = robot.velocity_limit * scale[0]
    a = robot.acceleration_limit * scale[1]
    tau = robot.effort_limit * scale[2]
    model, data = robot.model, robot.data

    def inv_dyn(q, qd, qdd):
        return pin.rnea(model, data, q, qd, qdd)

    return [
        ta.constraint.JointVelocityConstraint(np.stack([-v, v], axis=1)),
        ta.constraint.JointAccelerationConstraint(
            np.stack([-a, a], axis=1), discretization_scheme=DiscretizationType.Interpolation
        ),
        ta.constraint.JointTorqueConstraint(
            inv_dyn, np.stack([-tau, tau], axis=1), np.zeros(robot.nq), discretization_scheme=DiscretizationType.Interpolation
        ),
    ]


def _instance(robot, path: ChunkPath, grid: np.ndarray, scale=(1.0, 1.0, 1.0)):
    ta = _toppra()
    geom = ta.SplineInterpolator(path.knots, np.vstack([path.q0, path.waypoints]), bc_type=((1, path.qd0), (2, np.zeros(path.dof))))
    return ta.algorithm.TOPPRA(_constraints(robot, scale), geom, gridpoints=grid, solver_wrapper="seidel")


def controllable_sets(instance, x_end_min: float, x_end_max: float) -> np.ndarray:
    """Backward pass: K[i] = [lo, hi] of controllable squared path velocities; NaN rows when empty."""
    return instance.compute_controllable_sets(np.sqrt(x_end_min), np.sqrt(x_end_max))


def forward_pass(instance, K: np.ndarray, x0: float) -> np.ndarray:
    """Greedy forward pass (toppra's own, terminal set taken from K): squared velocities xs (N+1,),
    NaN-filled where it fails. Mirrors toppra's numerical safeguards so that a point terminal set
    reproduces ``compute_parameterization`` exactly, except that x0 is never reduced (it is the
    robot's current velocity: the boundary condition)."""
    from toppra.constants import MAX_TRIES, TINY

    sw = instance.solver_wrapper
    N = sw.get_no_stages()
    deltas = sw.get_deltas()
    nV = sw.get_no_vars()
    xs = np.full(N + 1, np.nan)
    xs[0] = x0
    g = np.zeros(nV)
    g[1] = -1.0
    sw.setup_solver()
    try:
        i, tries = 0, 0
        while i < N:
            g[0] = -2.0 * deltas[i]
            res = sw.solve_stagewise_optim(i, None, g, xs[i], xs[i], K[i + 1, 0], K[i + 1, 1])
            if np.isnan(res[0]):
                if i > 0 and tries < MAX_TRIES:
                    xs[i] = max(xs[i] - TINY, 0.999 * xs[i])
                    tries += 1
                    continue
                xs[i + 1 :] = np.nan
                break
            tries = 0
            x_next = xs[i] + 2.0 * deltas[i] * res[0]
            x_next = max(x_next - TINY, 0.9999 * x_next)
            xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
            i += 1
    finally:
        sw.close_solver()
    return xs


def _checked_profile(K: np.ndarray, grid, x0: float, xs_of) -> tuple[np.ndarray, Timing]:
    """The checks both solvers apply to controllable sets and a forward pass (``xs_of()``)."""
    if np.isnan(K).any():
        bad = int(np.flatnonzero(np.isnan(K).any(axis=1)).max())
        raise ProfileError(f"path not controllable: empty controllable set at gridpoint {bad}/{len(grid) - 1}")
    if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
        raise ProfileError(f"start state not controllable: sdot0^2={x0:g} not in K0=[{K[0, 0]:.4g}, {K[0, 1]:.4g}]", K[0])
    xs = xs_of()
    if np.isnan(xs).any():
        raise ProfileError("forward pass failed (numerical)", K[0])
    timing = Timing(s=np.asarray(grid, dtype=float), sd=np.sqrt(np.maximum(xs, 0.0)))
    if not np.isfinite(timing.duration):
        raise ProfileError("plan stalls (zero path velocity inside the path)", K[0])
    return K, timing


class ToppraSolver:
    name = "toppra"

    def __init__(self, robot):
        self.robot = robot

    def profile(self, path, grid, x0, terminal=(0.0, 1.0), scale=(1.0, 1.0, 1.0)):
        try:
            inst = _instance(self.robot, path, grid, tuple(scale))
            K = controllable_sets(inst, float(terminal[0]), float(terminal[1]))
        except Exception as exc:  # toppra internal failure: a fallback, not a crash
            raise ProfileError(f"toppra failed: {type(exc).__name__}: {exc}") from exc
        return _checked_profile(K, grid, x0, lambda: forward_pass(inst, K, x0))

    def dense_ratios(self, path, timing, samples_per_segment):
        import pinocchio as pin

        robot = self.robot
        t = timing.t
        frac = np.linspace(0.0, 1.0, samples_per_segment + 1)
        ts = (t[:-1, None] + np.diff(t)[:, None] * frac[None, :]).ravel()
        s, sd, u = timing.evaluate(ts)
        p1 = path(s, 1)
        q = path(s, 0)
        qd = p1 * sd[:, None]
        qdd = path(s, 2) * (sd**2)[:, None] + p1 * u[:, None]
        model, data = robot.model, robot.data
        tau = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(len(ts))])
        return LimitRatios(
            velocity=float(np.max(np.abs(qd) / robot.velocity_limit)),
            acceleration=float(np.max(np.abs(qdd) / robot.acceleration_limit)),
            torque=float(np.max(np.abs(tau) / robot.effort_limit)),
        )

    def scores(self, candidates, q0, tangent, dt, objective, gridpoints, x0):
        from racecli.core.path import chunk_path

        L = candidates.shape[1]
        grid = np.linspace(0.0, L * float(dt), gridpoints)
        out = np.full(candidates.shape[0], -np.inf)
        for k, w in enumerate(candidates):
            try:
                K, timing = self.profile(chunk_path(w, q0, tangent, dt, nq=self.robot.nq), grid, x0)
            except ProfileError:
                continue
            out[k] = K[0, 1] - K[0, 0] if objective == "controllability" else -timing.duration
        return out


# ------------------------------------------------------------------------------- compiled (fast)
class FastSolver:
    name = "fast"

    def __init__(self, robot, chain):
        self.robot, self.chain = robot, chain

    def profile(self, path, grid, x0, terminal=(0.0, 1.0), scale=(1.0, 1.0, 1.0)):
        from racecli.core.fast.backend import fast_profile

        status, K, xs, law = fast_profile(self.robot, self.chain, path, len(grid), scale, x0, terminal)  # one compiled call
        if status == 0:
            timing = Timing._solved(np.asarray(grid, dtype=float), *law)
            if not np.isfinite(timing.duration):
                raise ProfileError("plan stalls (zero path velocity inside the path)", K[0])
            return K, timing
        return _checked_profile(K, grid, x0, lambda: xs)

    def dense_ratios(self, path, timing, samples_per_segment):
        from racecli.core.fast.backend import fast_dense_ratios

        rv, ra, rt = fast_dense_ratios(self.robot, self.chain, path, timing.s, timing.sd, samples_per_segment)
        return LimitRatios(float(rv), float(ra), float(rt))

    def scores(self, candidates, q0, tangent, dt, objective, gridpoints, x0):
        from racecli.core.fast.backend import fast_batch
        from racecli.core.search import stacked_chunks

        Y = stacked_chunks(candidates, q0, tangent, dt, self.robot.nq)
        k0, status, duration = fast_batch(self.robot, self.chain, Y, float(dt), int(gridpoints), x0,
                                          with_forward=objective == "duration")
        if objective == "controllability":
            return np.where(status == 0, k0[:, 1] - k0[:, 0], -np.inf)
        return np.where((status == 0) & np.isfinite(duration), -duration, -np.inf)
