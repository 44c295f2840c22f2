"""The TOPP-RA solvers behind retiming: one interface, two implementations.

* ``ToppraSolver``: toppra's Seidel solver with pinocchio's RNEA (the reference);
* ``FastSolver``: race's compiled kernels (numba RNEA validated against pinocchio, the spline as a
  cached linear map, exact controllable-set projections), for serial revolute chains.

Each gives a time-optimal ``profile`` (controllable sets and the forward pass), a plan
``certify``-ed between gridpoints (``core.certification``: an exact check, the violated points
added as constraint rows, solved again), the ``dense_ratios`` check of any time law, and batched
Best-of-N ``scores``; ``core.retime`` and ``core.search`` use them through ``solver_for``. Both
solvers check plans with the same compiled ``fast.certify.check_plan`` (the torque coefficients
from their own RNEA), so they certify the same plans.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from racecli.core import certification as C
from racecli.core.certification import Certification
from racecli.core.path import ChunkPath
from racecli.core.plans import LimitRatios, ProfileError, Timing

SOLVERS = ("fast", "toppra")
MIN_DEFAULT_GRIDPOINTS = 41
GRID_PER_WAYPOINT = 3


def default_gridpoints(n_waypoints: int) -> int:
    """The grid a chunk of ``n_waypoints`` is solved on by default: 3 per waypoint + 1, at least 41
    (certification then splits the stages where the path bends too much for them)."""
    return max(GRID_PER_WAYPOINT * n_waypoints + 1, MIN_DEFAULT_GRIDPOINTS)


@dataclass(frozen=True)
class RetimeSettings:
    """How a chunk is retimed: which solver, on how many gridpoints.

    ``solver``: ``fast`` (compiled; the robot must be a serial revolute chain, else the toppra
    solver gives the same plans) or ``toppra`` (the reference: toppra's Seidel solver).
    ``gridpoints``: points of the TOPP-RA grid, >= 2; None: ``default_gridpoints(L)``.
    ``end_at_rest``: the plan ends at rest at its last waypoint (terminal set sdot^2 = 0, instead
    of anything up to the nominal speed, [0, 1]): a plan that nothing takes over stops there within
    the limits, instead of holding its end point from full speed. With a look-ahead, the stop
    falls in the predicted part, after the hand-over.
    ``threads``: Best-of-N's ``duration`` objective certifies the candidates on this many threads
    at once (the compiled solver releases the GIL; 1: all in the calling thread; the cheap
    ``controllability`` objective and the toppra solver use one). The scores are the same
    whatever the count."""

    solver: str = "fast"
    gridpoints: int | None = None
    end_at_rest: bool = False
    threads: int = 1

    def __post_init__(self):
        if self.solver not in SOLVERS:
            from racecli.errors import UnknownNameError

            raise UnknownNameError("solver", self.solver, SOLVERS)
        g = self.gridpoints
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 2):
            from racecli.errors import InputError

            raise InputError(f"gridpoints must be an integer >= 2 (or None for the default); found {g!r}")
        if not isinstance(self.end_at_rest, (bool, np.bool_)):
            from racecli.errors import InputError

            raise InputError(f"end_at_rest must be true or false; found {self.end_at_rest!r}")
        t = self.threads
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 1:
            from racecli.errors import InputError

            raise InputError(f"threads must be an integer >= 1; found {t!r}")

    @property
    def terminal(self) -> tuple[float, float]:
        """The terminal set of sdot^2 at the last waypoint."""
        return (0.0, 0.0) if self.end_at_rest else (0.0, 1.0)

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

    def certify(self, path: ChunkPath, grid: np.ndarray, x0: float, terminal=(0.0, 1.0),
                slow_entry: bool = False) -> Certification:
        """The time-optimal plan on ``grid`` from ``sdot_0^2 = x0``, certified between gridpoints
        (``core.certification``), or why not. ``slow_entry``: where x0 is not controllable and
        the nominal timing exceeds the limits, go on from a lower start (``enter_slower``;
        ``Certification.refusal`` says what happened)."""
        ...

    def dense_ratios(self, path: ChunkPath, timing: Timing, samples_per_segment: int) -> LimitRatios:
        """Largest |qd|/v, |qdd|/a (exact, along every segment) and |tau|/tau (at
        ``samples_per_segment`` + 1 points per segment) of a time law (margin-scaled limits)."""
        ...

    def scores(self, candidates: np.ndarray, q0, tangent, dt: float, objective: str, settings: RetimeSettings,
               x0: float) -> np.ndarray:
        """Best-of-N scores (higher is better; -inf: infeasible) of N candidates (N, L, n) on the
        grid and into the terminal set of ``settings`` (``duration``: on up to ``settings.threads`` threads):
        ``controllability`` = the size of K0, ``duration`` = minus the certified plan's duration."""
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


def _stage_rows(rows: np.ndarray, G: int):
    """A toppra constraint holding rows (stage, a, b, lo, hi): lo <= a u + b x <= hi at that stage."""
    from toppra.constraint import DiscretizationType, LinearConstraint

    stages = rows[:, 0].astype(int)
    m = max(1, int(np.bincount(stages, minlength=G).max())) if len(rows) else 1
    a, b = np.zeros((G, m)), np.zeros((G, m))
    hi, lo = np.ones((G, m)), -np.ones((G, m))  # padding rows: -1 <= 0 <= 1
    fill = np.zeros(G, dtype=int)
    for (i, ra, rb, rlo, rhi) in zip(stages, *rows[:, 1:].T):
        k = fill[i]
        a[i, k], b[i, k], lo[i, k], hi[i, k] = ra, rb, rlo, rhi
        fill[i] += 1
    F = np.zeros((G, 2 * m, m))
    F[:, :m, :] = np.eye(m)
    F[:, m:, :] = -np.eye(m)

    class StageRows(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.identical = False
            self.discretization_type = DiscretizationType.Collocation

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            return a, b, np.zeros((G, m)), F, np.hstack([hi, -lo]), None, None

    return StageRows()


def _instance(robot, path: ChunkPath, grid: np.ndarray, scale=(1.0, 1.0, 1.0), rows: np.ndarray | None = None):
    ta = _toppra()
    geom = ta.SplineInterpolator(path.knots, np.vstack([path.q0, path.waypoints]), bc_type=((1, path.qd0), (2, np.zeros(path.dof))))
    constraints = _constraints(robot, scale)
    if rows is not None and len(rows):
        constraints.append(_stage_rows(rows, len(grid)))
    return ta.algorithm.TOPPRA(constraints, geom, gridpoints=grid, solver_wrapper="seidel")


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
    G, k0 = len(grid), (float(K[0, 0]), float(K[0, 1]))
    if np.isnan(K).any():
        raise ProfileError(C.describe(C.NOT_CONTROLLABLE, x0, k0, C.empty_stage(K), G))
    if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
        raise ProfileError(C.describe(C.START_NOT_CONTROLLABLE, x0, k0, -1, G), K[0])
    xs = xs_of()
    if np.isnan(xs).any():
        raise ProfileError(C.describe(C.FORWARD_FAILED, x0, k0, -1, G), K[0])
    timing = Timing(s=np.asarray(grid, dtype=float), sd=np.sqrt(np.maximum(xs, 0.0)))
    if not np.isfinite(timing.duration):
        raise ProfileError(C.describe(C.STALLS, x0, k0, -1, G), K[0])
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

    def coefficients(self, path: ChunkPath, s: np.ndarray) -> np.ndarray:
        """(A, B, C) (3, n, K) at path positions s (K,) by pinocchio's RNEA: M q', M q'' + q'^T C q', g."""
        import pinocchio as pin

        model, data = self.robot.model, self.robot.data
        q, d1, d2 = path(s, 0), path(s, 1), path(s, 2)
        zero = np.zeros(self.robot.nq)
        out = np.empty((3, self.robot.nq, len(s)))
        for k in range(len(s)):
            g = pin.rnea(model, data, q[k], zero, zero)
            out[0, :, k] = pin.rnea(model, data, q[k], zero, d1[k]) - g
            out[1, :, k] = pin.rnea(model, data, q[k], d1[k], d2[k]) - g
            out[2, :, k] = g
        return out

    def dense_ratios(self, path, timing, samples_per_segment):
        return _check(self.robot, path, timing, samples_per_segment, self.coefficients(path, fine_points(timing.s, samples_per_segment)))

    def certify(self, path, grid, x0, terminal=(0.0, 1.0), slow_entry=False):
        """The reference loop (fast.certify.certify is the same loop compiled; here every torque
        coefficient is computed up front, and the same screening decides which are checked)."""
        from racecli.core.fast.certify import CUT_FIELDS, ROW_FIELDS, _refined, enter_slower, rows_of

        robot, method = self.robot, C.METHOD
        D = method.torque_points
        grid = np.asarray(grid, dtype=float)
        max_points = method.max_points(len(grid))
        T = self.coefficients(path, fine_points(grid, D))
        have = np.zeros(len(grid) - 1, dtype=bool)
        cuts = np.empty((0, CUT_FIELDS))
        status, k0, timing, ratios, solves = C.NOT_CERTIFIED, (np.nan, np.nan), None, _INF_RATIOS, 0
        empty, detail = -1, ""
        nominal, refusal, entries, limit = None, None, 0, method.max_solves
        while solves < limit:
            solves += 1
            rows = np.empty((len(cuts), ROW_FIELDS))
            rows_of(cuts, len(cuts), grid, rows)
            try:
                inst = _instance(robot, path, grid, rows=rows)
                K = controllable_sets(inst, float(terminal[0]), float(terminal[1]))
            except Exception as exc:  # toppra internal failure: a fallback, not a crash
                status, detail = C.SOLVER_FAILED, f"toppra failed: {type(exc).__name__}: {exc}"
                break
            k0 = (float(K[0, 0]), float(K[0, 1]))
            if np.isnan(K).any():
                status, empty = C.NOT_CONTROLLABLE, C.empty_stage(K)
                break
            if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
                status = C.START_NOT_CONTROLLABLE
                if not slow_entry:
                    break
                if entries == 0:
                    nominal = self._nominal(path, grid, D, T, have)
                    refusal = C.Refusal(k0, len(cuts), None)
                x_in = float(enter_slower(x0, k0[0], k0[1], nominal.max, method.tolerance, entries))
                if np.isnan(x_in):
                    break
                if entries == 0:
                    limit = solves - 1 + method.max_solves
                entries, x0, status = entries + 1, x_in, C.NOT_CERTIFIED
                refusal = replace(refusal, entry=x0)
            xs = forward_pass(inst, K, x0)
            if np.isnan(xs).any():
                status = C.FORWARD_FAILED
                break
            timing = Timing(grid, np.sqrt(np.maximum(xs, 0.0)))
            if not np.isfinite(timing.duration):
                status = C.STALLS
                break
            ratios, new, worst = _check_cuts(robot, path, timing, D, T, _screened(robot, timing, D, T, have))
            if ratios.max <= 1.0 + method.tolerance:
                status = C.CERTIFIED
                break
            cuts = np.vstack([cuts, new])
            if solves == method.max_solves:
                break
            above = method.refine_above if solves != method.max_solves // 2 else 1.0 + method.tolerance
            split = int(np.sum(worst > above))
            if split and len(grid) + split <= max_points:
                grid = _refined(grid, worst, above)
                T = self.coefficients(path, fine_points(grid, D))
                have = np.zeros(len(grid) - 1, dtype=bool)
        if nominal is None and C.needs_nominal(status, timing, grid):
            nominal = self._nominal(path, grid, D, T, have)
        return Certification(status, k0, timing, ratios, nominal, solves, len(cuts), len(grid), empty, detail, refusal)

    def _nominal(self, path, grid, D, T, have) -> LimitRatios:
        """The check of the chunk at its own rate (sdot = 1) on the grid's points."""
        nominal_timing = Timing(grid, np.ones_like(grid))
        return _check_cuts(self.robot, path, nominal_timing, D, T, _screened(self.robot, nominal_timing, D, T, have),
                           np.inf)[0]

    def scores(self, candidates, q0, tangent, dt, objective, settings, x0):
        from racecli.core.path import chunk_path

        L = candidates.shape[1]
        grid = np.linspace(0.0, L * float(dt), settings.grid_size(L))
        terminal = settings.terminal
        out = np.full(candidates.shape[0], -np.inf)
        for k, w in enumerate(candidates):
            path = chunk_path(w, q0, tangent, dt, nq=self.robot.nq)
            if objective == "controllability":
                try:
                    K, _ = self.profile(path, grid, x0, terminal)
                except ProfileError:
                    continue
                out[k] = K[0, 1] - K[0, 0]
            else:
                cert = self.certify(path, grid, x0, terminal)
                if cert.certified:
                    out[k] = -cert.timing.duration  # type: ignore[union-attr]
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
                raise ProfileError(C.describe(C.STALLS, x0, (K[0, 0], K[0, 1]), -1, len(grid)), K[0])
            return K, timing
        return _checked_profile(K, grid, x0, lambda: xs)

    def dense_ratios(self, path, timing, samples_per_segment):
        from racecli.core.fast.backend import fast_torque_coefficients

        T = fast_torque_coefficients(self.chain, path, fine_points(timing.s, samples_per_segment))
        return _check(self.robot, path, timing, samples_per_segment, T)

    def certify(self, path, grid, x0, terminal=(0.0, 1.0), slow_entry=False):
        from racecli.core.fast.backend import fast_certify

        status, solves, cuts, grid, K, law, ratios, nominal, entry = fast_certify(
            self.robot, self.chain, path, len(grid), x0, terminal, C.METHOD, slow_entry)
        status = int(status)
        solved = status in (C.CERTIFIED, C.NOT_CERTIFIED, C.STALLS)
        timing = Timing._solved(grid, *law) if solved else None
        refusal = None
        if not np.isnan(entry[2]):
            refusal = C.Refusal((float(entry[1]), float(entry[2])), int(entry[3]),
                                None if np.isnan(entry[0]) else float(entry[0]))
        return Certification(status, (float(K[0, 0]), float(K[0, 1])), timing,
                             LimitRatios(*(float(r) for r in ratios)) if solved else _INF_RATIOS,
                             None if np.isnan(nominal[0]) else LimitRatios(*(float(r) for r in nominal)), int(solves),
                             int(cuts), len(grid),
                             C.empty_stage(K) if status == C.NOT_CONTROLLABLE else -1, refusal=refusal)

    def scores(self, candidates, q0, tangent, dt, objective, settings, x0):
        from racecli.core.fast.backend import fast_batch, fast_certify_batch
        from racecli.core.search import stacked_chunks

        Y = stacked_chunks(candidates, q0, tangent, dt, self.robot.nq)
        if objective == "controllability":
            k0, status, _ = fast_batch(self.robot, self.chain, Y, float(dt), settings.grid_size(Y.shape[1] - 2), x0,
                                       with_forward=False, terminal=settings.terminal)
            return np.where(status == 0, k0[:, 1] - k0[:, 0], -np.inf)
        status, duration, _ = fast_certify_batch(self.robot, self.chain, Y, float(dt), x0, C.METHOD, settings)
        return np.where((status == C.CERTIFIED) & np.isfinite(duration), -duration, -np.inf)


# ------------------------------------------------------------------------------ the shared check
_INF_RATIOS = LimitRatios(np.inf, np.inf, np.inf)
fine_points = C.fine_points


def _screened(robot, timing: Timing, per_stage: int, T: np.ndarray, have: np.ndarray) -> np.ndarray:
    """``have`` with the stages fast.certify.screen adds for this time law (updated in place)."""
    from racecli.core.fast.certify import screen

    screen(np.ascontiguousarray(T[0]), np.ascontiguousarray(T[1]), np.ascontiguousarray(T[2]), int(per_stage),
           np.asarray(timing.s, float), np.asarray(timing.sd, float), np.asarray(timing.u, float), robot.effort_limit,
           C.METHOD.screen, have, np.empty(len(have) + 1, dtype=np.int64))
    return have


def _check_cuts(robot, path: ChunkPath, timing: Timing, per_stage: int, T: np.ndarray, have: np.ndarray,
                cut_above: float = C.METHOD.cut_above) -> tuple[LimitRatios, np.ndarray, np.ndarray]:
    """fast.certify.check_plan on a time law, with torque coefficients T (3, n, (N) per_stage + 1)
    at ``fine_points(timing.s, per_stage)`` (inside the stages marked in ``have``): the ratios,
    the cuts at the points over the limits and the worst ratio of every stage."""
    from racecli.core.fast.certify import CUT_FIELDS, check_plan

    cuts = np.empty((3 * robot.nq * (len(timing.s) - 1), CUT_FIELDS))
    worst = np.empty(len(timing.s) - 1)
    rv, ra, rt, nr = check_plan(np.ascontiguousarray(path.spline.c), float(path.dt), np.asarray(timing.s, float),
                                np.asarray(timing.sd, float), np.asarray(timing.u, float), int(per_stage),
                                np.ascontiguousarray(T[0]), np.ascontiguousarray(T[1]), np.ascontiguousarray(T[2]),
                                have, robot.velocity_limit, robot.acceleration_limit, robot.effort_limit,
                                float(cut_above), C.METHOD.slack, cuts, cuts.shape[0], worst,
                                np.zeros(len(worst), dtype=bool), np.empty((len(worst), 3)))
    return LimitRatios(float(rv), float(ra), float(rt)), cuts[:nr], worst


def _check(robot, path: ChunkPath, timing: Timing, per_stage: int, T: np.ndarray) -> LimitRatios:
    """Every point of every stage checked (no screening)."""
    return _check_cuts(robot, path, timing, per_stage, T, np.ones(len(timing.s) - 1, dtype=bool), np.inf)[0]
