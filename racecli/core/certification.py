"""What certifying a plan between gridpoints means, and what it answers (see fast.certify for the
method: an exact check, then the violated points added as constraint rows and the chunk solved
again).

A plan is certified when, along every stage of its constant-``sddot`` time law, the joint
velocities and accelerations (their exact maxima) and the torques (at ``torque_points`` + 1
points per stage; at the two ends only on a stage where both ends are below ``screen`` of every
torque limit) are within the margin-scaled limits up to ``tolerance`` (``CertifyMethod``'s
fields; ``METHOD`` is the one race uses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.core.plans import LimitRatios, Timing

# the answers (fast.certify uses the same numbers)
CERTIFIED = 0
NOT_CONTROLLABLE = 1  # an empty controllable set along the path
START_NOT_CONTROLLABLE = 2  # the start's sdot_0^2 is outside K0
FORWARD_FAILED = 3
NOT_CERTIFIED = 4  # still over the limits after max_solves solves
STALLS = 5  # zero path velocity inside the path
SOLVER_FAILED = 6  # the toppra solver raised


@dataclass(frozen=True)
class Certification:
    """The outcome for one chunk on one grid.

    ``timing``: the last plan solved (certified when ``status == CERTIFIED``), on the grid the
    loop ended with (the one asked for, with the stages split where a limit was exceeded by more
    than ``refine_above``); None when no profile was solved. ``ratios``: its check;
    ``nominal``: the check of the chunk at its own rate (sdot = 1) on the same points; None
    where the plan is certified and shorter than the nominal timing (nothing asks for it then:
    ``needs_nominal``).
    ``solves``: profiles solved; ``rows``: cuts added; ``empty_stage`` a gridpoint of ``points``."""

    status: int
    k0: tuple[float, float]
    timing: Timing | None
    ratios: LimitRatios
    nominal: LimitRatios | None
    solves: int
    rows: int
    points: int  # gridpoints of the last solve (the refined grid)
    empty_stage: int = -1  # NOT_CONTROLLABLE: the highest gridpoint whose set is empty
    detail: str = ""  # SOLVER_FAILED: what the solver said
    refusal: Refusal | None = None  # (certify with slow_entry) the start was refused, and what followed

    @property
    def certified(self) -> bool:
        return self.status == CERTIFIED


@dataclass(frozen=True)
class Refusal:
    """The start state refused (START_NOT_CONTROLLABLE) in a loop allowed to enter slower: K0 and
    the rows at that solve, and the last lower start sdot_0^2 the loop went on with (None: none was
    tried, as the nominal timing is within the limits or K0 is empty below the start; the rule is
    fast.certify.enter_slower)."""

    k0: tuple[float, float]
    rows: int
    entry: float | None


@dataclass(frozen=True)
class CertifyMethod:
    """The constants of the method, as one value (what both solvers' loops are run with)."""

    tolerance: float = 1e-4  # a ratio up to 1 + this is within the limit
    max_solves: int = 12  # the first solve and up to 11 re-solves (on a refined grid, or with added rows)
    torque_points: int = 4  # torque checked at s_i + (s_i+1 - s_i) m / 4, m = 0..4, on every stage
    cut_above: float = 1.0 + 1e-7  # points over the limit by more than this become rows (not only those above tolerance)
    slack: float = 2.5e-5  # a row's limit is the limit times (1 - slack): the re-solved maximum moves a little
    screen: float = 0.8  # torques inside a stage are checked once an end of the stage exceeds this fraction of a limit
    refine_above: float = 1.005  # a stage over a limit by more than this is split in two (a discretisation effect)
    refine_factor: int = 8  # the grid grows to at most refine_factor (G - 1) + 1 points
    room: int = 64  # rows a stage can take beyond its own 4 n

    def max_points(self, G: int) -> int:
        return self.refine_factor * (G - 1) + 1


METHOD = CertifyMethod()


def needs_nominal(status: int, timing, grid) -> bool:
    """Whether a certification's outcome asks for the nominal timing's check: not for a plan
    certified and shorter than the nominal timing (``grid[-1]``, the chunk's nominal duration),
    where the nominal timing is neither the plan nor its fallback (both solvers' loops use this
    rule; ``fast.certify.certify`` in compiled form)."""
    return not (status == CERTIFIED and timing is not None and timing.duration < float(grid[-1]))


def fine_points(s: np.ndarray, per_stage: int = METHOD.torque_points) -> np.ndarray:
    """``s_i + (s_i+1 - s_i) m / per_stage`` for every stage and m < per_stage, then ``s_N``."""
    s = np.asarray(s, dtype=float)
    frac = np.arange(per_stage) / per_stage
    return np.append((s[:-1, None] + np.diff(s)[:, None] * frac[None, :]).ravel(), s[-1])


def describe(status: int, x0: float, k0: tuple[float, float], empty: int, G: int) -> str:
    """The words for a status of a profile or a certification that has no plan (the reasons a
    fallback gives): NOT_CONTROLLABLE (``empty``: the gridpoint, of G), START_NOT_CONTROLLABLE
    (``x0`` outside ``k0``), FORWARD_FAILED, STALLS; NOT_CERTIFIED is said by the caller, who
    knows how many solves were made."""
    if status == NOT_CONTROLLABLE:
        return f"path not controllable: empty controllable set at gridpoint {empty}/{G - 1}"
    if status == START_NOT_CONTROLLABLE:
        return f"start state not controllable: sdot0^2={x0:g} not in K0=[{k0[0]:.4g}, {k0[1]:.4g}]"
    if status == FORWARD_FAILED:
        return "forward pass failed (numerical)"
    if status == STALLS:
        return "plan stalls (zero path velocity inside the path)"
    raise ValueError(f"no words for status {status}")


def empty_stage(K: np.ndarray) -> int:
    rows = np.flatnonzero(np.isnan(K).any(axis=1))
    return int(rows.max()) if rows.size else -1
