"""A SAIL-style executor (Arachchige et al., 2025, arXiv 2506.11948), the paper's Table 1
comparison, built from SAIL's description. Its four parts, and how each is done here:

- **High-fidelity tracking of reached states**: the policy's desired states (race's state
  targets, the analogue of SAIL's reached poses) are tracked as a continuous reference, the
  line between consecutive waypoints at their scheduled times, with the line's velocity as
  feed-forward (SAIL's high-gain controller with velocity feed-forward). The gains are the
  harness's own (the same joint controller every state method runs on), so only the reference
  differs from state-ff's held waypoints.
- **Adaptive speed modulation**: each waypoint runs at the speed-up ``rate`` (``sail@k``)
  unless the chunk is *complex* there, where it runs at ``slow`` (1x by default): within
  ``gripper_window`` waypoints of a change of the gripper command (grasps and releases), and
  at a turn of the joint-space path sharper than ``turn_angle``. SAIL learns this label from
  the demonstrations' motion complexity and predicts it with the policy; here it is computed
  from each sampled chunk at run time, so no policy is retrained (the rule is the same for
  every task; SAIL tunes its speed per task).
- **Action scheduling**: every waypoint has a timestamp, the observation's time plus the
  durations of the waypoints before it; those whose time passed while the chunk was inferred
  are dropped, the rest run at their timestamps. The next chunk is asked for once the running
  one has less left than the last observed inference latency plus one waypoint.
- **Error-adaptive guidance**: the next chunk is sampled conditioned on the running chunk's
  unexecuted waypoints (diffusion inpainting, as action-ff-inpaint) only while the arm tracks
  its reference within ``error_threshold``; further off, it is sampled unconditioned, so the
  policy can correct.

Torque limits are those the simulation enforces for every method (robosuite clips each joint's
torque to its actuator's range); nothing is retimed or certified (that is RACE).
"""

from __future__ import annotations

import numpy as np

from racecli.errors import InputError
from racecli.runtime.executors import EXECUTED, Executor, PolicyChunk, Setpoint

SLOW = 1.0  # the speed-up where a chunk is complex
GRIPPER_WINDOW = 4  # waypoints either side of a gripper change that run slow
TURN_ANGLE = np.pi / 3  # rad: a sharper turn between consecutive joint-space steps runs slow
ERROR_THRESHOLD = 0.05  # rad (joint-space norm): guidance on while the arm tracks within this
MIN_STEP = 1e-4  # rad: shorter steps have no direction (no turn is measured at them)


def speed_profile(waypoints, gripper, q0, rate: float, slow: float = SLOW, gripper_window: int = GRIPPER_WINDOW,
                  turn_angle: float = TURN_ANGLE, gripper0: float | None = None) -> np.ndarray:
    """Adaptive speed modulation: the speed-up of each of the chunk's ``L`` waypoints, ``rate``
    except where the chunk is complex (``slow`` there). ``q0``: the state the chunk starts from;
    ``gripper0``: the gripper command before the chunk (a change at its first waypoint counts)."""
    w = np.asarray(waypoints, dtype=float)
    L = len(w)
    c = np.full(L, float(rate))
    if gripper is not None:
        g = np.sign(np.asarray(gripper, dtype=float))
        before = np.concatenate([[np.sign(gripper0) if gripper0 is not None else g[0]], g[:-1]])
        for i in np.flatnonzero(g != before):
            c[max(0, i - gripper_window): i + gripper_window + 1] = slow
    d = np.diff(np.vstack([np.asarray(q0, dtype=float)[None, :], w]), axis=0)  # the step into each waypoint
    norm = np.linalg.norm(d, axis=1)
    for i in range(1, L):
        if norm[i - 1] > MIN_STEP and norm[i] > MIN_STEP:
            cos = float(d[i - 1] @ d[i]) / (norm[i - 1] * norm[i])
            if cos < np.cos(turn_angle):
                c[i - 1: i + 1] = slow
    return c


class Sail(Executor):
    """SAIL-style execution at up to ``rate`` x the policy's rate (``sail@k``); see the module."""

    asynchronous = True
    inpaints = True
    continuous_reference = True
    control_hz = 100.0  # the reference is continuous: read it at the loop's rate

    def __init__(self, dt: float, rate: float = 2.0, slow: float = SLOW, gripper_window: int = GRIPPER_WINDOW,
                 turn_angle: float = TURN_ANGLE, error_threshold: float = ERROR_THRESHOLD):
        super().__init__(dt, rate)
        if not 0 < slow <= rate:
            raise InputError(f"sail: the slow speed-up must be in (0, rate={rate:g}]; found {slow:g}")
        self.slow = float(slow)
        self.gripper_window = int(gripper_window)
        self.turn_angle = float(turn_angle)
        self.error_threshold = float(error_threshold)
        self.times: np.ndarray | None = None  # when each point of the reference is reached (start, then waypoints)
        self.points: np.ndarray | None = None  # (1 + kept, n): the start and the kept waypoints
        self.speeds: np.ndarray | None = None  # the speed-up of each waypoint of the chunk
        self.tracking_error = 0.0  # |q - reference| at the last setpoint
        self.guided = 0  # chunks asked for with guidance (conditioned on the running one)
        self.unguided = 0
        self.latency = 0.0  # the last chunk's observation-to-ready time
        self._pace = float(rate)

    @property
    def pace(self) -> float:
        """The speed-up of the waypoint being approached."""
        return self._pace

    def on_chunk(self, chunk: PolicyChunk, q, qd) -> str:
        w = np.asarray(chunk.waypoints, dtype=float)
        L = len(w)
        if self.last_setpoint is not None and self.points is not None:
            start, grip0 = self.last_setpoint.q, self.last_setpoint.gripper
        else:
            start, grip0 = np.asarray(q, dtype=float), None
        self.chunk_id += 1
        self.speeds = speed_profile(w, chunk.gripper, start, self.rate, self.slow, self.gripper_window, self.turn_angle,
                                    grip0)
        due = chunk.t_obs + np.cumsum(self.dt / self.speeds)  # each waypoint's timestamp
        stale = int(np.count_nonzero(due <= chunk.t_ready + 1e-9))
        self.offset = min(stale, L - 1)
        self.times = np.concatenate([[chunk.t_ready], np.maximum(due[self.offset:], chunk.t_ready + 1e-6)])
        self.points = np.vstack([np.asarray(start, dtype=float)[None, :], w[self.offset:]])
        self.chunk = chunk
        self.t_start = chunk.t_ready
        self.latency = max(0.0, chunk.t_ready - chunk.t_obs)
        return EXECUTED

    def remaining(self, t: float) -> float:
        return 0.0 if self.times is None else max(0.0, float(self.times[-1]) - t)

    def wants_inference(self, t: float, pending: bool) -> bool:
        """Latency-aware: once the running chunk has less left than the last latency plus one
        waypoint at its pace (at once before the first chunk)."""
        if pending:
            return False
        if self.chunk is None:
            return True
        lead = self.latency + self.dt / max(self._pace, 1e-6)
        return self.remaining(t) <= lead + 1e-9

    def _approached(self, t: float) -> int:
        """Index into ``points`` of the point the reference is heading for at t (len: past the end)."""
        return int(np.searchsorted(self.times, t, side="right"))

    def unexecuted(self, t: float) -> np.ndarray | None:
        """Error-adaptive guidance: the running chunk's actions (its states, then the gripper
        command, as the policy gave them) from the waypoint being approached on, while the arm
        tracks its reference within ``error_threshold``; else None (the next chunk is sampled
        unconditioned)."""
        c = self.chunk
        if c is None:
            return None
        j = self._approached(t)
        if j >= len(self.points):
            return None
        if self.tracking_error > self.error_threshold:
            self.unguided += 1
            return None
        self.guided += 1
        k = self.offset + max(j, 1) - 1
        w = np.asarray(c.waypoints[k:], dtype=float)
        return w if c.gripper is None else np.column_stack([w, np.asarray(c.gripper[k:], dtype=float)])

    def setpoint(self, t: float, q, qd) -> Setpoint:
        c = self.chunk
        if c is None:
            raise InputError("setpoint() before the first chunk")
        if self.last_setpoint is not None:
            self.tracking_error = float(np.linalg.norm(np.asarray(q, dtype=float) - self.last_setpoint.q))
        j = self._approached(t)
        P, T = self.points, self.times
        if j >= len(P):
            ref, vel, j = P[-1].copy(), np.zeros(P.shape[1]), len(P) - 1
        else:
            j = max(j, 1)
            span = float(T[j] - T[j - 1])
            frac = min(max((t - T[j - 1]) / span, 0.0), 1.0)
            ref = P[j - 1] + (P[j] - P[j - 1]) * frac
            vel = (P[j] - P[j - 1]) / span
        k = self.offset + j - 1  # the chunk's waypoint being approached
        self._pace = float(self.speeds[k])
        g = float(c.gripper[k]) if c.gripper is not None else 0.0
        sp = Setpoint(ref, vel, None, g, k, self.chunk_id)
        self.last_setpoint = sp
        return sp
