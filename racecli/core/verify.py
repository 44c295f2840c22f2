"""An independent check of a plan: sample it in time and compare with the robot's limits.

It shares nothing with the retimer but ``result.sample``: velocities and accelerations are checked
as sampled, torques are recomputed with pinocchio's RNEA, and the sampled derivatives are checked
against finite differences of the sampled positions (so a plan whose ``sample`` lies would show).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VerifyReport:
    n_samples: int
    velocity_ratio: float
    acceleration_ratio: float
    torque_ratio: float
    worst: str  # e.g. "torque panda_joint2 at t=0.1234 s"
    start_position_error: float
    start_velocity_error: float
    derivative_error: float  # max |qd - dq/dt| (finite differences), rad/s
    position_violation: float  # max rad beyond [lower, upper] (0 when inside)

    @property
    def max_ratio(self) -> float:
        return max(self.velocity_ratio, self.acceleration_ratio, self.torque_ratio)

    def passes(self, tolerance: float = 1e-3) -> bool:
        return self.max_ratio <= 1.0 + tolerance


def verify_trajectory(robot, result, hz: float = 1000.0) -> VerifyReport:
    """The independent check of a plan (a ``RetimeResult``): sampled at ``hz`` (Hz) over its whole
    duration, its velocities (rad/s), accelerations (rad/s^2) and torques (N m, pinocchio's RNEA)
    against the robot's margin-scaled limits; the largest ratio of each, and where."""
    import pinocchio as pin

    T = float(result.duration)
    n = max(2, int(np.floor(T * hz)) + 1)
    t = np.linspace(0.0, T, n) if T > 0 else np.zeros(2)
    q, qd, qdd = result.sample(t)
    tau = np.empty_like(q)
    model = robot.model
    data = model.createData()
    for k in range(len(t)):
        tau[k] = pin.rnea(model, data, q[k], qd[k], qdd[k])
    rv = np.abs(qd) / robot.velocity_limit
    ra = np.abs(qdd) / robot.acceleration_limit
    rt = np.abs(tau) / robot.effort_limit
    names = ("velocity", "acceleration", "torque")
    stacks = (rv, ra, rt)
    which = int(np.argmax([s.max() for s in stacks]))
    k, j = (int(i) for i in np.unravel_index(int(np.argmax(stacks[which])), stacks[which].shape))
    worst = f"{names[which]} {robot.joint_names[j]} at t={t[k]:.4f} s"
    if T > 0 and n >= 3:
        fd = np.gradient(q, t, axis=0)
        # central differences are O(h^2): compare on interior points only
        derr = float(np.max(np.abs(fd[1:-1] - qd[1:-1])))
    else:
        derr = 0.0
    pos = np.maximum(q - robot.upper_limit, robot.lower_limit - q)
    return VerifyReport(
        n_samples=len(t),
        velocity_ratio=float(rv.max()),
        acceleration_ratio=float(ra.max()),
        torque_ratio=float(rt.max()),
        worst=worst,
        start_position_error=float(np.max(np.abs(q[0] - result.path.q0))),
        start_velocity_error=float(np.max(np.abs(qd[0] - result.path.qd0))),
        derivative_error=derr,
        position_violation=float(max(0.0, pos.max())),
    )
