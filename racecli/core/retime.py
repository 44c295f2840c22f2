"""Per-chunk time-optimal retiming with TOPP-RA (paper §3.2).

``retime_chunk`` builds the chunk's path (cubic spline through the current state with the current
velocity as boundary condition), computes the controllable sets with the terminal set
``sdot_N^2 in [0, 1]`` (toppra's Seidel solver, velocity + acceleration + torque constraints scaled
by the robot's margin), and runs the forward pass itself from ``sdot_0 = 1`` (``0`` at rest).

Between gridpoints a TOPP-RA profile can exceed the limits it honours at the gridpoints. Every
plan is therefore checked densely (exact constant-``sddot`` evaluation, several samples per
segment, torques by RNEA); where a limit is exceeded by a factor ``r``, the limit the *solver* sees
is tightened by ``1/r`` and the problem re-solved. This keeps the start boundary condition (unlike
slowing the finished plan uniformly). A plan that cannot be certified, or whose start state is not
controllable, falls back to the chunk's nominal timing when that is within the limits, and else
(only the start is infeasible) to the certified plan entered at the top of K0, a lower start
velocity; the result always says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from racecli.core.path import ChunkPath, chunk_path

STATUS_OK = "ok"
STATUS_FALLBACK = "fallback"

AT_REST_VELOCITY = 1e-6  # rad/s: below this (inf-norm) the start is treated as at rest (sdot_0 = 0)
HOLD_MOTION = 1e-4  # rad: waypoints all within this of q0 (and at rest-ish) -> hold
HOLD_VELOCITY = 1e-3  # rad/s
CERTIFY_TOLERANCE = 1e-4  # dense ratio accepted up to 1 + this
CERTIFY_ITERATIONS = 8
SAMPLES_PER_SEGMENT = 8  # dense check while re-solving
FINAL_SAMPLES_PER_SEGMENT = 16  # the check a plan must pass before it is returned as "ok"
_TINY = 1e-8  # toppra.constants.TINY
_MAX_TRIES = 10  # toppra.constants.MAX_TRIES



@dataclass(frozen=True)
class Timing:
    """A piecewise constant-``sddot`` time law ``s(t)`` on gridpoints ``s`` with path velocities ``sd``."""

    s: np.ndarray  # (N+1,)
    sd: np.ndarray  # (N+1,)
    t: np.ndarray = field(init=False)
    u: np.ndarray = field(init=False)

    def __post_init__(self):
        ds = np.diff(self.s)
        denom = self.sd[:-1] + self.sd[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            dts = np.where(denom > 0, 2.0 * ds / denom, np.inf)
            u = np.where(ds > 0, (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds), 0.0)
        object.__setattr__(self, "t", np.concatenate([[0.0], np.cumsum(dts)]))
        object.__setattr__(self, "u", u)

    @classmethod
    def _solved(cls, s, sd, t, u) -> Timing:
        """From arrays the compiled solver already computed (the same formulas as __post_init__)."""
        obj = object.__new__(cls)
        for name, value in (("s", s), ("sd", sd), ("t", t), ("u", u)):
            object.__setattr__(obj, name, value)
        return obj

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, sdot, sddot) at times ``t`` (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        tau = t - self.t[i]
        u = self.u[i]
        s = self.s[i] + self.sd[i] * tau + 0.5 * u * tau * tau
        sd = self.sd[i] + u * tau
        return np.minimum(s, self.s[-1]), np.maximum(sd, 0.0), u

    def time_at(self, s) -> float:
        """The time at which the law reaches path position ``s`` (clipped to [s_0, s_N]): the
        inverse of ``evaluate`` within the segment holding ``s``."""
        s = float(np.clip(s, self.s[0], self.s[-1]))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.u) - 1))
        ds, v, u = s - self.s[i], self.sd[i], self.u[i]
        if ds <= 0.0:
            return float(self.t[i])
        if abs(u) < 1e-12:
            tau = ds / v if v > 0 else np.inf
        else:  # s_i + v tau + u tau^2 / 2 = s, the root on the segment (stable form)
            tau = 2.0 * ds / (v + np.sqrt(max(v * v + 2.0 * u * ds, 0.0)))
        return float(min(self.t[i] + tau, self.t[i + 1]))


@dataclass(frozen=True)
class LimitRatios:
    velocity: float
    acceleration: float
    torque: float

    @property
    def max(self) -> float:
        return max(self.velocity, self.acceleration, self.torque)

    def as_array(self) -> np.ndarray:
        return np.array([self.velocity, self.acceleration, self.torque])


@dataclass(frozen=True)
class RetimeResult:
    """A plan for one chunk. ``sample(t)`` gives joint position, velocity, acceleration at time t
    (seconds since the plan's start; clipped to [0, duration])."""

    status: str  # "ok" | "fallback"
    reason: str
    duration: float
    nominal_duration: float
    k0: tuple[float, float]  # initial controllable set (squared path velocity); NaN when unknown
    path: ChunkPath
    timing: Timing
    ratios: LimitRatios  # dense check of this plan against the margin-scaled limits
    solver_scale: tuple[float, float, float]  # tightening of (vel, acc, torque) limits the solver saw
    gridpoints: int  # points of the time law (for the nominal timing: the chunk's knots)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def speedup(self) -> float:
        return self.nominal_duration / self.duration if self.duration > 0 else float("inf")

    @property
    def times(self) -> np.ndarray:
        """Times of the plan's gridpoints (for a fallback: the chunk's knots)."""
        return self.timing.t

    @property
    def k0_size(self) -> float:
        lo, hi = self.k0
        return float(hi - lo) if np.isfinite(lo) and np.isfinite(hi) else 0.0

    def sample(self, t):
        s, sd, u = self.timing.evaluate(t)
        p1 = self.path(s, 1)
        q = self.path(s, 0)
        sd_ = np.asarray(sd)[..., None]
        qd = p1 * sd_
        qdd = self.path(s, 2) * sd_**2 + p1 * np.asarray(u)[..., None]
        return q, qd, qdd

    def summary(self) -> dict:
        return {
            "status": self.status,
            "duration": self.duration,
            "nominal_duration": self.nominal_duration,
            "speedup": self.speedup,
            "k0": [float(self.k0[0]), float(self.k0[1])],
            "reason": self.reason,
        }


# ---------------------------------------------------------------------------- toppra problem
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
                if i > 0 and tries < _MAX_TRIES:
                    xs[i] = max(xs[i] - _TINY, 0.999 * xs[i])
                    tries += 1
                    continue
                xs[i + 1 :] = np.nan
                break
            tries = 0
            x_next = xs[i] + 2.0 * deltas[i] * res[0]
            x_next = max(x_next - _TINY, 0.9999 * x_next)
            xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
            i += 1
    finally:
        sw.close_solver()
    return xs


# ---------------------------------------------------------------------------- checking
BACKENDS = ("fast", "toppra")


def _fast_chain(robot, backend: str):
    """The compiled chain for backend 'fast' (None: use the toppra/pinocchio path)."""
    if backend == "toppra":
        return None
    if backend != "fast":
        from racecli.errors import UnknownNameError

        raise UnknownNameError("backend", backend, BACKENDS)
    from racecli.core.fast.backend import chain_for

    return chain_for(robot)


def dense_ratios(robot, path: ChunkPath, timing: Timing, samples_per_segment: int = SAMPLES_PER_SEGMENT,
                 backend: str = "fast") -> LimitRatios:
    """Max |qd|/v, |qdd|/a, |tau|/tau over samples inside every segment (margin-scaled limits)."""
    chain = _fast_chain(robot, backend)
    if chain is not None:
        from racecli.core.fast.backend import fast_dense_ratios

        rv, ra, rt = fast_dense_ratios(robot, chain, path, timing.s, timing.sd, samples_per_segment)
        return LimitRatios(float(rv), float(ra), float(rt))
    import pinocchio as pin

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


class ProfileError(Exception):
    """Internal: no profile for this problem (turned into a fallback by retime_chunk)."""

    def __init__(self, message: str, k0=(np.nan, np.nan)):
        super().__init__(message)
        self.k0 = (float(k0[0]), float(k0[1]))


def time_optimal_profile(robot, path: ChunkPath, grid: np.ndarray, x0: float, terminal=(0.0, 1.0), scale=(1.0, 1.0, 1.0),
                         backend: str = "fast"):
    """TOPP-RA on ``grid`` (uniform) from ``sdot_0^2 = x0`` into the terminal set ``sdot_N^2 in terminal``.

    Returns (K, Timing); raises ProfileError when the path or the start state is not controllable."""
    chain = _fast_chain(robot, backend)
    if chain is not None:
        from racecli.core.fast.backend import fast_profile

        status, K, xs, law = fast_profile(robot, chain, path, len(grid), scale, x0, terminal)  # one compiled call
        if status == 0:
            timing = Timing._solved(np.asarray(grid, dtype=float), *law)
            if not np.isfinite(timing.duration):
                raise ProfileError("plan stalls (zero path velocity inside the path)", K[0])
            return K, timing
    else:
        try:
            inst = _instance(robot, path, grid, tuple(scale))
            K = controllable_sets(inst, float(terminal[0]), float(terminal[1]))
        except Exception as exc:  # toppra internal failure: a fallback, not a crash
            raise ProfileError(f"toppra failed: {type(exc).__name__}: {exc}") from exc
        xs = None
    if np.isnan(K).any():
        bad = int(np.flatnonzero(np.isnan(K).any(axis=1)).max())
        raise ProfileError(f"path not controllable: empty controllable set at gridpoint {bad}/{len(grid) - 1}")
    if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
        raise ProfileError(f"start state not controllable: sdot0^2={x0:g} not in K0=[{K[0, 0]:.4g}, {K[0, 1]:.4g}]", K[0])
    if xs is None:
        xs = forward_pass(inst, K, x0)
    if np.isnan(xs).any():
        raise ProfileError("forward pass failed (numerical)", K[0])
    timing = Timing(s=np.asarray(grid, dtype=float), sd=np.sqrt(np.maximum(xs, 0.0)))
    if not np.isfinite(timing.duration):
        raise ProfileError("plan stalls (zero path velocity inside the path)", K[0])
    return K, timing


def nominal_plan(robot, waypoints, q0, qd0, dt: float, reason: str = "nominal timing", backend: str = "fast") -> RetimeResult:
    """The chunk at the policy's own rate (sdot = 1): what a fallback executes."""
    path = chunk_path(waypoints, q0, qd0, dt, nq=robot.nq)
    timing = _nominal_timing(path)
    return RetimeResult(
        status=STATUS_FALLBACK, reason=reason, duration=timing.duration, nominal_duration=path.s_end,
        k0=(np.nan, np.nan), path=path, timing=timing, ratios=dense_ratios(robot, path, timing, backend=backend),
        solver_scale=(1.0, 1.0, 1.0), gridpoints=len(path.knots),
    )


def _nominal_timing(path: ChunkPath) -> Timing:
    return Timing(s=path.knots.copy(), sd=np.ones_like(path.knots))


def start_x0(qd0) -> float:
    """sdot_0^2 of a chunk's path at the start: 1 (the clamped spline starts at the current
    velocity), or 0 when the arm is at rest."""
    return 0.0 if float(np.max(np.abs(qd0))) <= AT_REST_VELOCITY else 1.0


def start_tangent(qd0, start_speed: float | None) -> tuple[np.ndarray, float]:
    """(path tangent q'(0), sdot_0^2) for a chunk whose robot velocity at the start is ``qd0``.

    ``start_speed`` None: the paper's rule, tangent = qd0 and sdot_0 = 1 (0 at rest). A positive
    ``start_speed`` sigma (the path speed a running plan has at the take-over) gives tangent
    qd0 / sigma and sdot_0 = sigma: the same robot velocity, but a path whose start is in the
    policy's own time scale, not stretched by the plan's speed-up."""
    qd0 = np.asarray(qd0, dtype=float)
    if start_speed is None:
        return qd0, start_x0(qd0)
    try:
        sigma = float(start_speed)
    except (TypeError, ValueError):
        sigma = float("nan")
    if not np.isfinite(sigma) or sigma <= 0:
        from racecli.errors import InputError

        raise InputError(f"start_speed must be a positive path speed (sdot_0); found {start_speed!r}")
    return qd0 / sigma, sigma * sigma


def default_gridpoints(n_waypoints: int) -> int:
    return max(3 * n_waypoints + 1, 41)


MAX_GRIDPOINTS = 401
REFINE_ABOVE = 1.02  # an overshoot larger than this is a discretisation effect: refine the grid first


# ---------------------------------------------------------------------------- main entry
def retime_chunk(robot, waypoints, q0, qd0, dt: float, gridpoints: int | None = None, backend: str = "fast",
                 start_speed: float | None = None, fallback: bool = True) -> RetimeResult:
    """Time-optimal plan for one chunk; never returns None and never raises for an infeasible chunk
    (that is a ``fallback`` result with a reason). Bad input raises a RaceError.

    ``backend``: ``fast`` (compiled; the default, used when the robot is a serial revolute chain
    whose compiled RNEA matches pinocchio) or ``toppra`` (the reference: toppra's Seidel solver).

    ``start_speed`` (see ``start_tangent``): start at this path speed instead of sdot_0 = 1. When
    that plan falls back, the chunk is planned again with the paper's rule (a fallback then never
    starts faster than the robot's velocity ``qd0``).

    ``fallback=False``: an infeasible chunk is answered without searching for a safe fallback plan
    (no slowed entry; status ``fallback`` with the nominal timing and the reason): for a caller
    that will not run it (a look-ahead executor declining the chunk). Never execute such a
    result."""
    _fast_chain(robot, backend)  # validates the name
    if start_speed is not None:
        tangent, x0 = start_tangent(qd0, start_speed)
        paper_rule = abs(x0 - 1.0) < 1e-12  # sigma = 1 is the paper's start
        # (otherwise no slowed entry here: a fallback from the path speed is replaced by the paper's rule below)
        res = _retime(robot, waypoints, q0, tangent, dt, gridpoints, backend, x0, slow_entry=paper_rule and fallback)
        if res.ok or paper_rule:
            return res
        again = _retime(robot, waypoints, q0, qd0, dt, gridpoints, backend, None, slow_entry=fallback)
        return replace(again, reason=f"from path speed {float(start_speed):.3g}: {res.reason}; " + (again.reason or "planned at sdot_0 = 1"))
    return _retime(robot, waypoints, q0, qd0, dt, gridpoints, backend, None, slow_entry=fallback)


def _retime(robot, waypoints, q0, qd0, dt, gridpoints, backend, x0: float | None, slow_entry: bool = True) -> RetimeResult:
    path = chunk_path(waypoints, q0, qd0, dt, nq=robot.nq)
    L = path.n_waypoints
    nominal = path.s_end
    G = default_gridpoints(L) if gridpoints is None else int(gridpoints)
    if G < 2:
        from racecli.errors import InputError

        raise InputError(f"gridpoints must be >= 2; found {G}")
    nominal_timing = _nominal_timing(path)

    def result(status, reason, timing, k0=(np.nan, np.nan), ratios=None, scale=(1.0, 1.0, 1.0)):
        if ratios is None:
            ratios = dense_ratios(robot, path, timing, backend=backend)
        return RetimeResult(
            status=status,
            reason=reason,
            duration=timing.duration,
            nominal_duration=nominal,
            k0=(float(k0[0]), float(k0[1])),
            path=path,
            timing=timing,
            ratios=ratios,
            solver_scale=tuple(float(x) for x in scale),
            gridpoints=len(timing.s),
        )

    speed0 = float(np.max(np.abs(path.qd0)))
    motion = float(np.max(np.abs(path.waypoints - path.q0[None, :])))
    if motion < HOLD_MOTION and speed0 < HOLD_VELOCITY:
        return result(STATUS_OK, f"hold: near-zero motion ({motion:.2e} rad), held for the nominal time", nominal_timing)

    x0 = start_x0(path.qd0) if x0 is None else float(x0)
    grid = np.linspace(0.0, nominal, G)
    scale: np.ndarray = np.ones(3)
    k0 = (np.nan, np.nan)
    reason = ""
    refine = False
    for it in range(CERTIFY_ITERATIONS):
        if refine or it == CERTIFY_ITERATIONS // 2:  # the overshoot is a discretisation effect: refine
            grid = np.linspace(0.0, nominal, 2 * len(grid) - 1)
            refine = False
        try:
            K, timing = time_optimal_profile(robot, path, grid, x0, (0.0, 1.0), tuple(scale), backend)
        except ProfileError as exc:
            k0 = exc.k0
            reason = str(exc)
            if np.any(scale < 1) and "start state" in reason:
                reason += " (limits tightened to certify between gridpoints)"
            break
        k0 = (K[0, 0], K[0, 1])
        ratios = dense_ratios(robot, path, timing, backend=backend)
        if ratios.max <= 1.0 + CERTIFY_TOLERANCE:  # passed the coarse check: confirm densely
            ratios = dense_ratios(robot, path, timing, FINAL_SAMPLES_PER_SEGMENT, backend=backend)
        over = ratios.as_array()
        if np.all(over <= 1.0 + CERTIFY_TOLERANCE):
            # (the nominal timing runs at sdot = 1: only where that keeps the start velocity)
            if timing.duration > nominal and (abs(x0 - 1.0) < 1e-12 or speed0 <= AT_REST_VELOCITY):
                nominal_ratios = dense_ratios(robot, path, nominal_timing, FINAL_SAMPLES_PER_SEGMENT, backend=backend)
                if nominal_ratios.max <= 1.0 + CERTIFY_TOLERANCE:
                    return result(
                        STATUS_OK,
                        "nominal timing is within limits and faster than the certified plan",
                        nominal_timing,
                        k0,
                        nominal_ratios,
                        scale,
                    )
            return result(STATUS_OK, "", timing, k0, ratios, scale)
        if over.max() > REFINE_ABOVE and 2 * len(grid) - 1 <= MAX_GRIDPOINTS:
            refine = True  # a finer grid first; tighten only what remains
            continue
        # tighten what the solver sees for each exceeded limit and re-solve
        scale = np.where(over > 1.0 + CERTIFY_TOLERANCE, scale / over ** (1 + it / 2) * (1.0 - 2e-3), scale)
    else:
        reason = f"could not certify the limits between gridpoints after {CERTIFY_ITERATIONS} re-solves"
    fallback = result(STATUS_FALLBACK, reason, nominal_timing, k0, None, scale)
    if not slow_entry:
        return fallback
    return _slowed_entry(robot, waypoints, q0, qd0, dt, gridpoints, backend, fallback, x0)


def _slowed_entry(robot, waypoints, q0, qd0, dt, gridpoints, backend, fallback: RetimeResult, x0: float) -> RetimeResult:
    """A fallback whose nominal timing exceeds the limits is no safe fallback. When only the start
    state is the problem (the path is controllable, but sdot_0^2 = x0 is above K0), the chunk is
    entered at the top of K0 instead: a plan certified along the whole path whose one departure
    from the boundary condition is a lower start velocity (the tracking controller decelerates).
    It stays a ``fallback`` (the next chunk is asked for after the next waypoint)."""
    lo, hi = fallback.k0
    if (fallback.ratios.max <= 1.0 + CERTIFY_TOLERANCE or not (np.isfinite(hi) and np.isfinite(lo))
            or hi <= max(lo, 0.0) or hi >= x0):
        return fallback
    entry = hi * (1.0 - 1e-6)
    for _ in range(4):  # certifying between gridpoints may tighten the limits, and so shrink K0: follow it
        slowed = _retime(robot, waypoints, q0, qd0, dt, gridpoints, backend, entry, slow_entry=False)
        if slowed.ok:
            break
        top = slowed.k0[1]
        if not (np.isfinite(top) and 0.0 < top < entry):
            return fallback
        entry = top * 0.98
    else:
        return fallback
    ratio = float(np.sqrt(entry / x0)) if x0 > 0 else 0.0
    return replace(slowed, status=STATUS_FALLBACK,
                   reason=f"{fallback.reason}; the nominal timing exceeds the limits "
                          f"({fallback.ratios.max:.2f}x): entered at {ratio:.2f} of the start velocity instead")
