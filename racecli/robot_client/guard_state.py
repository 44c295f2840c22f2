"""The arm's state as the torque guard needs it: where the arm will be when its next goal arrives,
how fast it moves then, and how long that goal will be held.

A position servo's torque jumps the instant its goal changes (``kp (goal - q) - kv qd``), so the
guard's error in ``q`` and ``qd`` at that instant is an error in torque (``kp`` and ``kv`` times
it):

- **State**: the servo model run from the goals sent (``ServoObserver``), corrected by each
  position reading. A servo with velocity damping moves its joint's velocity within a few
  milliseconds of each goal; a filter of position differences at the control rate learns of it
  a tick or more later, when the next goal's torque has already been decided on the stale
  velocity.
- **Lead**: the goal arrives the median time the last ticks took from the guard to the goal's
  arrival after the guard runs (``SendLead``), not the longest recent lag.
- **Calls held up** (``CallTimes``): a read or a send that took much longer than usual (the
  process stalled in it) has no known time: its reading is left out, its goal is taken to have
  arrived at the call's start.
- **Hold** (``HoldTimes``): the longest recent time from one goal sent to the next, kept apart
  for the ticks that plan a chunk after their goal is sent (their goal is held while the chunk
  is planned) and the ticks that do not.
"""

from __future__ import annotations

from collections import deque

import numpy as np

FILTER = 0.3  # weight of the newest difference in the filter of the measured velocity
LEAD_WINDOW = 50  # ticks whose guard-to-arrival times give the median
CALLS_KNOWN = 5  # calls to the robot taken as usual before any counts as held up
HOLD_WINDOW = 50  # ticks (of each kind) whose longest send-to-send time is the next hold


class SendLead:
    """How long after the guard its goal reaches the robot: ``lead(elapsed)`` = ``elapsed`` + the
    median of the last ticks' guard-to-arrival times (``sent(seconds)`` after each send; 0
    before the first)."""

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
    the slowest: nothing is cached yet). A tick that does not plan and whose goal was held longer
    than ``stall`` s was held up by a stall of the loop: that is no hold the next goals can be
    made for (a stall comes at any time, for any length), and counting it would hold every goal
    of the next ``HOLD_WINDOW`` ticks back from the plan, then release them all at once."""

    def __init__(self, first_planning: float = 0.05, stall: float = float("inf")) -> None:
        self._holds = {False: deque(maxlen=HOLD_WINDOW), True: deque(maxlen=HOLD_WINDOW)}
        self._first = float(first_planning)
        self._stall = float(stall)
        self._last: tuple[float, bool] | None = None

    def sent(self, t: float, planning: bool) -> None:
        if self._last is not None and t > self._last[0]:
            hold, kind = t - self._last[0], self._last[1]
            if kind or hold <= self._stall:
                self._holds[kind].append(hold)
        self._last = (float(t), bool(planning))

    def hold(self, planning: bool, period: float) -> float:
        past = self._holds[bool(planning)]
        if not past:
            return max(period, self._first) if planning else period
        return max(period, max(past))


class CallTimes:
    """How long a call to the robot usually takes (the median of the last ``LEAD_WINDOW``):
    ``held_up(seconds)`` is True for a call that took more than that plus ``slack`` s (the
    process stalled during it, so when in the call the robot was read or written is not
    known). A call that was held up is not added to the usual times; the first
    ``CALLS_KNOWN`` calls are taken as usual."""

    def __init__(self, slack: float) -> None:
        self.slack = float(slack)
        self._times: deque = deque(maxlen=LEAD_WINDOW)

    def held_up(self, seconds: float) -> bool:
        if len(self._times) < CALLS_KNOWN:  # (the first calls set what is usual)
            self._times.append(max(0.0, float(seconds)))
            return False
        late = seconds > float(np.median(self._times)) + self.slack
        if not late:
            self._times.append(max(0.0, float(seconds)))
        return late


OBSERVER_CORRECTION = 0.3  # of a reading's position surprise, per tick, taken into the velocity estimate


class ServoObserver:
    """The arm's state as its position servos make it move: the goals sent (``goal_sent(t,
    goal)``, at their arrival) drive the servo model (``torque_guard.HeldGoalModel``, made once
    per reading at its state) from the last estimate to each reading (``read(t, q)``), whose
    position replaces the model's and whose surprise (measured minus modelled position) corrects
    the velocity by ``OBSERVER_CORRECTION`` of it per tick. ``predict(t)`` runs the model on from
    the last reading to ``t``.

    A position servo with velocity damping settles its velocity within a few milliseconds of
    each new goal (``M / kv``), much faster than a filter of finite differences at the control
    rate follows it: from the goals the model knows where the velocity went before the reading
    shows it."""

    def __init__(self, robot, servo) -> None:
        self.robot, self.servo = robot, servo
        self._t: float | None = None
        self._q: np.ndarray | None = None
        self._qd: np.ndarray | None = None
        self._model = None  # HeldGoalModel at the last reading's state
        self._goals: deque = deque(maxlen=64)  # (arrival time, goal), in order

    def goal_sent(self, t: float, goal) -> None:
        self._goals.append((float(t), np.asarray(goal, float).copy()))

    def _goal_at(self, t: float, fallback) -> np.ndarray:
        g = fallback
        for ta, goal in self._goals:
            if ta <= t:
                g = goal
            else:
                break
        return g

    def _run(self, t0: float, q, qd, t1: float) -> tuple[np.ndarray, np.ndarray]:
        cuts = [ta for ta, _ in self._goals if t0 < ta < t1]
        t = t0
        for stop in [*cuts, t1]:
            if stop - t > 1e-9:  # (before any goal: the servo holds where the arm is)
                q, qd = self._model.run(q, qd, self._goal_at(t, q), stop - t)
                t = stop
        return q, qd

    def _remodel(self) -> None:
        from racecli.robot_client.torque_guard import ArmState, HeldGoalModel

        self._model = HeldGoalModel(ArmState(self._q, self._qd, self.robot), self.servo)

    def read(self, t: float, q) -> np.ndarray:
        """The velocity estimate at a reading ``q`` taken at ``t``."""
        q = np.asarray(q, float)
        if self._t is None or self._q is None or self._qd is None or not t > self._t:
            if self._qd is None:
                self._qd = np.zeros_like(q)
            self._t, self._q = float(t), q.copy()
            self._remodel()
            return self._qd.copy()
        q_model, qd_model = self._run(self._t, self._q, self._qd, float(t))
        self._qd = qd_model + OBSERVER_CORRECTION * (q - q_model) / (t - self._t)
        self._t, self._q = float(t), q.copy()
        self._remodel()
        while len(self._goals) > 1 and self._goals[1][0] <= t:  # (only the goal held now is needed)
            self._goals.popleft()
        return self._qd.copy()

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd) at ``t`` (after the last reading), the goals sent so far acting on the arm."""
        if self._t is None or self._q is None or self._qd is None:
            raise ValueError("predict() before the first read()")
        return self._run(self._t, self._q, self._qd, max(float(t), self._t))
