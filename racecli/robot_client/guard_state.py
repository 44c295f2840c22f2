"""The arm's state as the torque guard needs it: where the arm will be when its next goal arrives,
and how fast it moves then.

A position servo's torque jumps the instant its goal changes (``kp (goal - q) - kv qd``), so the
guard's error in ``q`` and ``qd`` at that instant is an error in torque (``kp`` and ``kv`` times
it). Two estimates keep that error small:

- **Velocity**: the running plan's reference velocity plus the filtered velocity of the tracking
  error (``ReferenceAidedVelocity``). A filter of the measured velocity alone lags an arm that
  follows its plan's deceleration by the filter's delay times the deceleration; the tracking
  error changes slowly while the arm follows the plan, so filtering it lags by little. Without
  a reference (the arm holds, or an executor without a time law), it is the filtered velocity.
- **Lead**: the arm is predicted as far along as the time from its reading to its goal's
  arrival takes it: the time already passed since the reading plus the median time the last
  ticks took from the guard to the goal sent (``SendLead``), not the longest recent lag.

And how long the goal will be held (``HoldTimes``): the longest recent time from one goal sent
to the next, kept apart for the ticks that plan a chunk after their goal is sent (their goal is
held while the chunk is planned) and the ticks that do not.
"""

from __future__ import annotations

from collections import deque

import numpy as np

FILTER = 0.3  # weight of the newest difference in the velocity filters (the measured velocity's and the tracking error's)
LEAD_WINDOW = 50  # ticks whose guard-to-send times give the median
HOLD_WINDOW = 50  # ticks (of each kind) whose longest send-to-send time is the next hold


class ReferenceAidedVelocity:
    """``update(t, q, filtered_qd, ref_q, ref_qd, plan)`` once a tick returns the velocity
    estimate: ``ref_qd`` + the filtered velocity of ``q - ref_q``, while the reference is that of
    one plan (``plan``, any value that changes when the plan does); ``filtered_qd`` (the plain
    filter's estimate) without a reference, and as the start when a plan begins."""

    def __init__(self) -> None:
        self._plan: object = None
        self._t = 0.0
        self._err: np.ndarray | None = None
        self._err_v: np.ndarray | None = None

    def update(self, t: float, q, filtered_qd, ref_q=None, ref_qd=None, plan: object = None) -> np.ndarray:
        q, filtered_qd = np.asarray(q, float), np.asarray(filtered_qd, float)
        if ref_q is None or ref_qd is None or plan is None:
            self._plan, self._err = None, None
            return filtered_qd
        ref_q, ref_qd = np.asarray(ref_q, float), np.asarray(ref_qd, float)
        err = q - ref_q
        if plan is not self._plan or self._err is None or self._err_v is None or not t > self._t:
            self._err_v = filtered_qd - ref_qd  # (a new plan: continuous with the plain estimate)
        else:
            raw = (err - self._err) / (t - self._t)
            self._err_v = (1.0 - FILTER) * self._err_v + FILTER * raw
        self._plan, self._t, self._err = plan, t, err
        return ref_qd + self._err_v


class SendLead:
    """How long after the arm was read its goal arrives: ``lead(elapsed)`` = the time ``elapsed``
    since the reading + the median of the last ticks' guard-to-send times (``sent(seconds)`` after
    each send; 0 before the first)."""

    def __init__(self) -> None:
        self._times: deque = deque(maxlen=LEAD_WINDOW)

    def sent(self, seconds: float) -> None:
        self._times.append(max(0.0, float(seconds)))

    def lead(self, elapsed: float) -> float:
        rest = float(np.median(self._times)) if self._times else 0.0
        return max(0.0, float(elapsed)) + rest


class HoldTimes:
    """How long a goal is held until the next one is sent: ``sent(t, planning)`` at each send
    (``planning``: the tick plans a chunk before the next one), ``hold(planning, period)`` the
    longest of the last ``HOLD_WINDOW`` holds of that kind, at least ``period``. A planning tick
    with no history yet is expected to hold for ``first_planning`` s (the first chunk's plan is
    the slowest: nothing is cached yet)."""

    def __init__(self, first_planning: float = 0.05) -> None:
        self._holds = {False: deque(maxlen=HOLD_WINDOW), True: deque(maxlen=HOLD_WINDOW)}
        self._first = float(first_planning)
        self._last: tuple[float, bool] | None = None

    def sent(self, t: float, planning: bool) -> None:
        if self._last is not None and t > self._last[0]:
            self._holds[self._last[1]].append(t - self._last[0])
        self._last = (float(t), bool(planning))

    def hold(self, planning: bool, period: float) -> float:
        past = self._holds[bool(planning)]
        if not past:
            return max(period, self._first) if planning else period
        return max(period, max(past))
