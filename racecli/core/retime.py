"""Per-chunk time-optimal retiming with TOPP-RA (paper §3.2).

``retime_chunk`` builds the chunk's path (cubic spline through the current state with the current
velocity as boundary condition), computes the controllable sets with the terminal set
``sdot_N^2 in [0, 1]`` (toppra's Seidel solver, velocity + acceleration + torque constraints scaled
by the robot's margin), and runs the forward pass itself from ``sdot_0 = 1`` (``0`` at rest).

Between gridpoints a TOPP-RA profile can exceed the limits it honours at the gridpoints. Every
plan is therefore certified along its whole time law (``core.certification``): velocity and
acceleration maxima found exactly per stage, torques at fixed points per stage; each point over a
limit becomes constraint rows of its stage (a stage over a limit by more than 0.5 % is split in
two instead) and the chunk is solved again. Nothing else is tightened and the start boundary
condition is kept. A plan that cannot be certified, or whose start state is not controllable,
falls back to the chunk's nominal timing when that is within the limits, and else
(only the start is infeasible) to the certified plan entered at the top of K0, a lower start
velocity; the result always says why.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from racecli.core import certification as C
from racecli.core.certification import Certification
from racecli.core.path import ChunkPath, chunk_path, uniform_grid
from racecli.core.plans import STATUS_FALLBACK, STATUS_OK, LimitRatios, ProfileError, RetimeResult, Timing
from racecli.core.solvers import (
    DEFAULT_SETTINGS,
    RetimeSettings,
    _instance,
    controllable_sets,
    default_gridpoints,
    forward_pass,
    solver_for,
)

__all__ = [  # (the plan types, the settings and the toppra helpers are re-exported for existing imports)
    "AT_REST_VELOCITY", "STATUS_FALLBACK", "STATUS_OK", "LimitRatios", "ProfileError", "RetimeResult", "RetimeSettings",
    "Timing", "_instance", "controllable_sets", "default_gridpoints", "dense_ratios", "forward_pass", "nominal_plan",
    "retime_chunk", "start_tangent", "start_x0", "time_optimal_profile",
]

AT_REST_VELOCITY = 1e-6  # rad/s: below this (inf-norm) the start is treated as at rest (sdot_0 = 0)
HOLD_MOTION = 1e-4  # rad: waypoints all within this of q0 (and at rest-ish) -> hold
HOLD_VELOCITY = 1e-3  # rad/s
CERTIFY_TOLERANCE = C.METHOD.tolerance  # a ratio accepted up to 1 + this
SAMPLES_PER_SEGMENT = C.METHOD.torque_points  # dense_ratios' torque points per segment (velocity and acceleration: exact)


# ---------------------------------------------------------------------------- checking
def dense_ratios(robot, path: ChunkPath, timing: Timing, samples_per_segment: int = SAMPLES_PER_SEGMENT,
                 solver: str = "fast") -> LimitRatios:
    """Largest |qd|/v and |qdd|/a along every segment (exact) and |tau|/tau at
    ``samples_per_segment`` + 1 points per segment (margin-scaled limits)."""
    return solver_for(robot, solver).dense_ratios(path, timing, samples_per_segment)


def time_optimal_profile(robot, path: ChunkPath, grid: np.ndarray, x0: float, terminal=(0.0, 1.0), scale=(1.0, 1.0, 1.0),
                         solver: str = "fast"):
    """TOPP-RA on ``grid`` (uniform) from ``sdot_0^2 = x0`` into the terminal set ``sdot_N^2 in terminal``.

    Returns (K, Timing); raises ProfileError when the path or the start state is not controllable."""
    return solver_for(robot, solver).profile(path, grid, x0, terminal, scale)


def nominal_plan(robot, waypoints, q0, qd0, dt: float, reason: str = "nominal timing", solver: str = "fast",
                 kind: str = "other") -> RetimeResult:
    """The chunk at the policy's own rate (sdot = 1): what a fallback executes (``kind``: one
    of FALLBACK_KINDS, why)."""
    path = chunk_path(waypoints, q0, qd0, dt, nq=robot.nq)
    timing = _nominal_timing(path)
    return RetimeResult(
        status=STATUS_FALLBACK, reason=reason, duration=timing.duration, nominal_duration=path.s_end,
        k0=(np.nan, np.nan), path=path, timing=timing, ratios=dense_ratios(robot, path, timing, solver=solver),
        rows_added=0, gridpoints=len(path.knots), fallback_kind=_checked_kind(kind),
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




# ---------------------------------------------------------------------------- main entry
def retime_chunk(robot, waypoints, q0, qd0, dt: float, settings: RetimeSettings = DEFAULT_SETTINGS, *,
                 start_speed: float | None = None, fallback: bool = True) -> RetimeResult:
    """Time-optimal plan for one chunk; never returns None and never raises for an infeasible chunk
    (that is a ``fallback`` result with a reason). Bad input raises a RaceError.

    ``waypoints`` (L, n) rad: the chunk's desired joint states, ``dt`` s apart, after the current
    state ``q0`` (n,) rad with velocity ``qd0`` (n,) rad/s. ``settings``: the solver and the grid
    (``RetimeSettings``: ``fast``, the compiled default, or ``toppra``, the reference).

    ``start_speed`` (see ``start_tangent``): start at this path speed instead of sdot_0 = 1. When
    that plan falls back, the chunk is planned again with the paper's rule (a fallback then never
    starts faster than the robot's velocity ``qd0``).

    ``fallback=False``: an infeasible chunk is answered without searching for a safe fallback plan
    (no slowed entry; status ``fallback`` with the nominal timing and the reason): for a caller
    that will not run it (a look-ahead executor declining the chunk). Never execute such a
    result."""
    if not isinstance(settings, RetimeSettings):
        from racecli.errors import InputError

        raise InputError(f"settings must be a RetimeSettings; found {type(settings).__name__}")
    if start_speed is not None:
        tangent, x0 = start_tangent(qd0, start_speed)
        paper_rule = abs(x0 - 1.0) < 1e-12  # sigma = 1 is the paper's start
        # (otherwise no slowed entry here: a fallback from the path speed is replaced by the paper's rule below)
        res = _retime(robot, waypoints, q0, tangent, dt, settings, x0, slow_entry=paper_rule and fallback)
        if res.ok or paper_rule:
            return res
        again = _retime(robot, waypoints, q0, qd0, dt, settings, None, slow_entry=fallback)
        return replace(again, reason=f"from path speed {float(start_speed):.3g}: {res.reason}; " + (again.reason or "planned at sdot_0 = 1"))
    return _retime(robot, waypoints, q0, qd0, dt, settings, None, slow_entry=fallback)


def _retime(robot, waypoints, q0, qd0, dt, settings: RetimeSettings, x0: float | None, slow_entry: bool = True) -> RetimeResult:
    path = chunk_path(waypoints, q0, qd0, dt, nq=robot.nq)
    nominal = path.s_end
    G = settings.grid_size(path.n_waypoints)
    solver = settings.solver

    def result(status, reason, timing, k0=(np.nan, np.nan), ratios=None, rows=0, kind=""):
        if ratios is None:
            ratios = dense_ratios(robot, path, timing, solver=solver)
        return RetimeResult(
            status=status,
            reason=reason,
            duration=timing.duration,
            nominal_duration=nominal,
            k0=(float(k0[0]), float(k0[1])),
            path=path,
            timing=timing,
            ratios=ratios,
            rows_added=int(rows),
            gridpoints=len(timing.s),
            fallback_kind=kind,
        )

    speed0 = float(np.max(np.abs(path.qd0)))
    motion = float(np.max(np.abs(path.waypoints - path.q0[None, :])))
    if motion < HOLD_MOTION and speed0 < HOLD_VELOCITY:
        return result(STATUS_OK, f"hold: near-zero motion ({motion:.2e} rad), held for the nominal time", _nominal_timing(path))

    x0 = start_x0(path.qd0) if x0 is None else float(x0)
    cert = solver_for(robot, solver).certify(path, uniform_grid(nominal, G), x0, settings.terminal,
                                             slow_entry=slow_entry)
    timing, refused = cert.timing, cert.refusal
    if cert.certified and refused is not None and refused.entry is not None and timing is not None:
        # the start state was not controllable and the nominal timing exceeds the limits: the
        # chunk is entered at the top of K0 instead, a plan certified along the whole path whose
        # one departure from the boundary condition is a lower start velocity (the tracking
        # controller decelerates). It stays a fallback (the next chunk is asked for after the
        # next waypoint).
        ratio = float(np.sqrt(refused.entry / x0)) if x0 > 0 else 0.0
        return result(STATUS_FALLBACK, f"{_why(cert, x0)}; the nominal timing exceeds the limits "
                      f"({_nominal_max(cert):.2f}x): entered at {ratio:.2f} of the start velocity instead",
                      timing, cert.k0, cert.ratios, cert.rows, kind=SLOWED_ENTRY)
    if cert.certified and timing is not None:
        # (the nominal timing runs at sdot = 1: only where that keeps the start velocity, and
        # never for a plan that must end at rest)
        if (not settings.end_at_rest and timing.duration > nominal and (abs(x0 - 1.0) < 1e-12 or speed0 <= AT_REST_VELOCITY)
                and _nominal_max(cert) <= 1.0 + CERTIFY_TOLERANCE):
            return result(STATUS_OK, "nominal timing is within limits and faster than the certified plan",
                          _nominal_timing(path), cert.k0, cert.nominal, cert.rows)
        return result(STATUS_OK, "", timing, cert.k0, cert.ratios, cert.rows)
    return result(STATUS_FALLBACK, _why(cert, x0), _nominal_timing(path), cert.k0 if refused is None else refused.k0,
                  cert.nominal, cert.rows if refused is None else refused.rows, kind=_kind(cert))


def _nominal_max(cert: Certification) -> float:
    """The nominal timing's worst ratio (NaN where the certification did not check it:
    ``certification.needs_nominal``)."""
    return float("nan") if cert.nominal is None else cert.nominal.max


SLOWED_ENTRY = "slowed entry"
FALLBACK_KINDS = (SLOWED_ENTRY, "start not controllable", "path not controllable", "not certified", "other")


def _kind(cert: Certification) -> str:
    """The kind of the fallback a certification without a plan gives (``RetimeResult.fallback_kind``):
    a start that is not controllable (nominal timing), an empty controllable set along the path,
    limits still exceeded between gridpoints after the last solve, or another failure."""
    if cert.refusal is not None or cert.status == C.START_NOT_CONTROLLABLE:
        return "start not controllable"
    if cert.status == C.NOT_CONTROLLABLE:
        return "path not controllable"
    if cert.status == C.NOT_CERTIFIED:
        return "not certified"
    return "other"


def _checked_kind(kind: str) -> str:
    if kind not in FALLBACK_KINDS:
        from racecli.errors import UnknownNameError

        raise UnknownNameError("fallback kind", kind, FALLBACK_KINDS)
    return kind


def _why(cert: Certification, x0: float) -> str:
    """The reason a chunk has no certified plan from ``x0``, in words (a refused start, when the
    loop went on from a lower one: the refusal)."""
    if cert.refusal is not None:
        reason = C.describe(C.START_NOT_CONTROLLABLE, x0, cert.refusal.k0, -1, cert.points)
        return reason + (" (rows added to certify between gridpoints)" if cert.refusal.rows else "")
    if cert.status == C.SOLVER_FAILED:
        return cert.detail
    if cert.status == C.NOT_CERTIFIED:
        return f"could not certify the limits between gridpoints after {cert.solves} solves"
    reason = C.describe(cert.status, x0, cert.k0, cert.empty_stage, cert.points)
    if cert.status == C.START_NOT_CONTROLLABLE and cert.rows:
        reason += " (rows added to certify between gridpoints)"
    return reason
