"""How far a position servo's goal may be from the arm so that, held for a while, no servo's
torque passes its limit: the arm's closed loop about held goals, all joints together.

Each servo pushes with ``tau = kp (g - q) - kv qd``. About the measured state (``q0``, ``qd0``),
with the mass matrix ``M`` and the external torque ``tau_ext`` (gravity and Coriolis) held
constant over the hold, the arm follows ``M qdd = tau - tau_ext``: with ``z = (q - q0, qd)`` and
the goal offset ``w = g - q0``, ``z' = A z + B w + c``, a linear system whose solution over time
``t`` is ``z(t) = Phi(t) z0 + Gamma(t) (B w + c)`` (one matrix exponential of the augmented
system per sample time, here from one eigendecomposition). The torque at ``t`` is then linear in ``w``: ``tau(t) = P(t) w + r(t)``.
The coupling through ``M`` matters: a joint pushed hard accelerates its neighbours the other
way, and their servos' torques rise before the next tick.

``guarded_goal`` moves the wanted goal towards a base goal (the one that balances ``tau_ext`` now)
as far as it must, the same fraction for every joint (the goal keeps its direction), so that
``|tau| <= limit`` (and the joint velocities within theirs: a goal held back and then released
makes the servo catch up faster than the plan) at the start and at ``samples`` times over the
hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

SCREEN = 0.6  # of the limit: below it now and at the hold's end to first order, a goal is kept as it is


@dataclass(frozen=True)
class Servo:
    """A position servo's loop: ``tau = kp (goal - q) - kv qd`` (N m / rad, N m s / rad)."""

    kp: float
    kv: float


@dataclass(frozen=True)
class ArmState:
    """The measured state of ``robot`` (anything with ``mass_matrix(q)`` and
    ``inverse_dynamics(q, qd, qdd)``, such as a ``Robot`` profile) and, there, its mass matrix and
    the torque it needs at zero acceleration (gravity and Coriolis), computed when first asked
    for: a goal far from every limit needs neither."""

    q: np.ndarray
    qd: np.ndarray
    robot: Any

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        return np.asarray(self.robot.mass_matrix(self.q), dtype=float)

    @cached_property
    def external_torque(self) -> np.ndarray:
        return np.asarray(self.robot.inverse_dynamics(self.q, self.qd, np.zeros_like(self.q)), dtype=float)


def _modes(arm: ArmState, servo: Servo):
    """The held-goal system's eigen-decomposition and inputs: (lam, V, Vi, z0, c, B, n)."""
    kp, kv = servo.kp, servo.kv
    M = np.asarray(arm.mass_matrix, dtype=float)
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -kp * Mi
    A[n:, n:] = -kv * Mi
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    z0 = np.concatenate([np.zeros(n), np.asarray(arm.qd, dtype=float)])
    c = np.concatenate([np.zeros(n), -Mi @ np.asarray(arm.external_torque, dtype=float)])
    B = np.zeros((2 * n, n))
    B[n:] = kp * Mi
    return lam, V, Vi, z0, c, B, n


def torque_response(arm: ArmState, servo: Servo, times) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(P, r, Pv, rv), shapes (K, n, n) and (K, n): ``tau(t_k) = P[k] w + r[k]`` and the joint
    velocities ``qd(t_k) = Pv[k] w + rv[k]`` for a goal offset ``w`` held from the measured state
    (velocity ``qd0``). ``A`` is diagonalised once (its eigenvalues
    solve ``det(M s^2 + kv s + kp) = 0``, never zero): ``exp(A t) = V exp(L t) V^-1`` and
    ``Gamma(t) = A^-1 (exp(A t) - 1)``."""
    kp, kv = servo.kp, servo.kv
    lam, V, Vi, z0, c, B, n = _modes(arm, servo)
    H = np.hstack([kp * np.eye(n), kv * np.eye(n)])  # tau = kp w - H z
    HV, Viz0, Vic, ViB = H @ V, Vi @ z0, Vi @ c, Vi @ B
    P, r, Pv, rv = [], [], [], []
    for t in times:
        e = np.exp(lam * float(t))
        g = (e - 1.0) / lam  # Gamma's eigenvalues
        P.append(kp * np.eye(n) - np.real(HV @ (g[:, None] * ViB)))
        r.append(-np.real(HV @ (e * Viz0 + g * Vic)))
        Pv.append(np.real(V[n:] @ (g[:, None] * ViB)))
        rv.append(np.real(V[n:] @ (e * Viz0 + g * Vic)))
    return np.asarray(P), np.asarray(r), np.asarray(Pv), np.asarray(rv)


class HeldGoalModel:
    """The arm's closed loop about held goals (the same linear model as ``torque_response``),
    made once at the state ``arm`` (its mass matrix and external torque) and run from any nearby
    state: ``run(q, qd, goal, t)`` is (q, qd) ``t`` seconds later, the servos holding ``goal``
    all that time."""

    def __init__(self, arm: ArmState, servo: Servo):
        lam, V, Vi, _, c, B, n = _modes(arm, servo)
        self._lam, self._V, self._Vi, self._ViB, self._Vic, self._n = lam, V, Vi, Vi @ B, Vi @ c, n
        self._q0 = np.asarray(arm.q, dtype=float)

    def run(self, q, qd, goal, t: float) -> tuple[np.ndarray, np.ndarray]:
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        if t <= 0.0:
            return q.copy(), qd.copy()
        n, q0 = self._n, self._q0
        e = np.exp(self._lam * float(t))
        g = (e - 1.0) / self._lam
        z0 = np.concatenate([q - q0, qd])
        z = np.real(self._V @ (e * (self._Vi @ z0) + g * (self._ViB @ (np.asarray(goal, dtype=float) - q0) + self._Vic)))
        return q0 + z[:n], z[n:]


def guarded_goal(goal, arm: ArmState, servo: Servo, limit, hold: float, velocity_limit=None, samples: int = 8):
    """(goal, fraction): the goal moved towards the base goal ``q0 + (tau_ext + kv qd0) / kp``
    by the least common fraction that keeps every servo's torque within ``limit`` (and, given
    ``velocity_limit``, every joint's velocity within it) now and at ``samples`` times over the
    ``hold``; ``fraction`` is how much of the wanted move from the base goal was kept (1:
    unchanged). Where even the base goal passes a limit (the arm's own motion is too fast for
    it), the fraction with the smallest excess is taken."""
    q0, qd0 = np.asarray(arm.q, dtype=float), np.asarray(arm.qd, dtype=float)
    kp, kv = servo.kp, servo.kv
    n = len(q0)
    limit = np.broadcast_to(np.asarray(limit, dtype=float), q0.shape)
    vlim = None if velocity_limit is None else np.broadcast_to(np.asarray(velocity_limit, dtype=float), q0.shape)
    goal = np.asarray(goal, dtype=float)
    # far from every limit now and (to first order) at the end of the hold: nothing to predict
    now = kp * (goal - q0) - kv * qd0
    if (np.all(np.abs(now) <= SCREEN * limit) and np.all(np.abs(now - kp * qd0 * hold) <= SCREEN * limit)
            and (vlim is None or np.all(np.abs(qd0) <= SCREEN * vlim))):
        return goal, 1.0
    tau_ext = arm.external_torque
    times = hold * np.arange(1, samples + 1) / samples
    P, r, Pv, rv = torque_response(arm, servo, times)
    rows = [kp * np.eye(n)[None], P]  # t = 0: tau0 = kp w - kv qd0
    offs = [(-kv * qd0)[None], r]
    lims = [np.broadcast_to(limit, (1 + samples, n))]
    if vlim is not None:
        rows.append(Pv)
        offs.append(rv)
        lims.append(np.broadcast_to(vlim, (samples, n)))
    R, o, lim = np.concatenate(rows), np.concatenate(offs), np.concatenate(lims)
    w_base = (tau_ext + kv * qd0) / kp
    d = goal - q0 - w_base
    a = np.einsum("kij,j->ki", R, w_base) + o  # the constrained quantities at the base goal
    b = np.einsum("kij,j->ki", R, d)  # ... their change per unit of the fraction
    if np.all(np.abs(a + b) <= lim):
        return goal, 1.0
    if np.all(np.abs(a) <= lim):
        # largest alpha in [0, 1] with -lim <= a + alpha b <= lim everywhere
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(b > 0, (lim - a) / b, np.inf)
            down = np.where(b < 0, (-lim - a) / b, np.inf)
        alpha = float(np.clip(min(up.min(), down.min()), 0.0, 1.0))
    else:
        # the least worst, relative to each limit: sampled over the fraction
        alphas = np.linspace(0.0, 1.0, 21)
        excess = [np.max((np.abs(a + al * b) - lim) / lim) for al in alphas]
        alpha = float(alphas[int(np.argmin(excess))])
    return q0 + w_base + alpha * d, alpha
