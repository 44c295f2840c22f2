"""Chunk executors: RACE and the paper's baselines as small strategy objects (App. E.2).

An executor knows nothing of a simulator. The control loop gives it chunks with their timestamps
(``t_obs`` when the observation was taken, ``t_ready`` when the chunk arrived) and the measured
joint state, and asks for the setpoint at any control time:

    ex = make_executor("race", robot=robot, dt=0.05)
    ex.on_chunk(PolicyChunk(waypoints, gripper, t_obs, t_ready), q, qd)
    sp = ex.setpoint(t, q, qd)          # sp.q (joint target), sp.qd (feed-forward), sp.gripper
    if ex.wants_inference(t): ...       # when the next chunk should be requested

Decisions (documented in docs/runtime.md):
- RACE retimes each chunk from the *reference* state (the running plan's setpoint position and
  velocity at take-over), not the measured one: a tracking controller lags its targets, and the
  lag's measured velocity made most start states uncontrollable when it was tried. The measured state is
  used only when no plan is running (first chunk) .
- Fallback chunks run at the nominal rate; the executor replans after the next waypoint.
- Stale leading waypoints (their time passed during inference) are discarded by time, at the
  execution rate (App. E.2).
- The gripper command is held per waypoint at the execution rate (sped up like the arm, §3.1).
- Look-ahead (``Race(lookahead=M)``, off by default): the plan is retimed over the chunk *and* the
  next M predicted states of the policy's horizon, and the chunk hands over when the plan reaches
  its last executed waypoint. The paper's terminal set (``sdot_N <= 1``) then applies at the end of
  the horizon, not at every hand-over, so the arm need not slow to the nominal pace between chunks.
  The next chunk starts at the running plan's path speed (``retime_chunk(start_speed=...)``).
- Smoothing (``Race(smoothing=strength)``, off by default): each chunk (its unexecuted waypoints
  and look-ahead, every candidate) is denoised by ``core.smoothing`` from the reference state and
  start tangent before it is ranked and retimed; the plan follows the smoothed states, and
  ``smoothing_shift`` records how far each executed chunk moved from the sampled one.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from racecli.core.solvers import DEFAULT_SETTINGS, RetimeSettings
from racecli.errors import InputError, UnknownNameError

PLAN_HISTORY = 256  # plans an executor keeps (about a minute of chunks at 4 per second)


@dataclass(frozen=True)
class PolicyChunk:
    """One chunk as the policy gave it: the waypoints to execute (and, for Best-of-N, every sampled
    candidate), observed at ``t_obs`` and ready at ``t_ready`` (s); what an executor's ``on_chunk``
    takes. (``core.path.ChunkPath`` is the spline one of its waypoint sets is planned on.)"""

    waypoints: np.ndarray  # (L, n) desired joint states, or (L, a) action commands for action-ff
    gripper: np.ndarray | None  # (L,) gripper command per waypoint
    t_obs: float
    t_ready: float
    candidates: np.ndarray | None = None  # (N, L, n) for Best-of-N
    gripper_candidates: np.ndarray | None = None  # (N, L)
    lookahead: np.ndarray | None = None  # (M, n) the policy's predicted states after the chunk (not executed)
    lookahead_candidates: np.ndarray | None = None  # (N, M, n)


@dataclass(frozen=True)
class Setpoint:
    q: np.ndarray  # joint position target (or the raw action command for action-ff)
    qd: np.ndarray | None  # reference velocity and acceleration (feed-forward), when the executor has them
    qdd: np.ndarray | None
    gripper: float
    index: int  # waypoint index within the chunk (for chunk-level error)
    chunk_id: int


EXECUTED, DEFERRED, REFUSED = "executed", "deferred", "refused"  # what on_chunk did with a chunk


@dataclass(frozen=True)
class Takeover:
    """A retiming executor's decision on a chunk (``Race.decide``), carried out by ``Race.apply``:
    its status, the take-over time ``t``, the plan that was running when it was decided, the chunk
    as planned (stale waypoints shifted, smoothed, the Best-of-N choice), its plan, the executed
    part's first index ``offset``, the candidate ``selected``, the smoothing ``shift`` (rad), and
    ``handover``: the new plan's hand-over time after ``t`` (EXECUTED) or the running plan's next
    one (DEFERRED)."""

    status: str
    t: float
    running: object
    chunk: PolicyChunk
    plan: object
    offset: int
    selected: int | None
    shift: float | None
    handover: float | None


class Executor:
    """Base: a queue of timestamped waypoints executed at ``rate`` x the policy's nominal rate.

    What an executor can do is declared, so that a control loop needs no method names:
    ``uses_states`` (waypoints are joint states, not action commands), ``asynchronous`` (the next
    chunk is inferred while this one runs), ``inpaints`` (the next chunk is sampled conditioned on
    ``unexecuted(t_obs)``), ``retimes`` (each chunk is planned time-optimally: ``last_plan``),
    ``wants_candidates`` (Best-of-N over several samples), ``lookahead`` (predicted states after the
    chunk it plans through), ``control_hz`` (the rate its setpoints should be read at) and ``pace``
    (the current speed-up over the policy's rate)."""

    uses_states = True
    asynchronous = False
    inpaints = False
    retimes = False
    wants_candidates = False
    lookahead = 0
    continuous_reference = False  # the setpoint is itself a continuous reference in time (joint error is measured to it)

    def __init__(self, dt: float, rate: float = 1.0):
        if rate <= 0:
            raise InputError(f"rate must be positive; found {rate}")
        self.dt = float(dt)
        self.rate = float(rate)
        self.chunk: PolicyChunk | None = None
        self.chunk_id = -1
        self.t_start = 0.0
        self.offset = 0  # discarded leading waypoints
        # (chunk_id, t_start, RetimeResult): the recent plans only (an executor may run for hours;
        # what reads them looks back over one inference delay at most)
        self.plans: deque = deque(maxlen=PLAN_HISTORY)
        self.last_setpoint: Setpoint | None = None

    def step_dt(self) -> float:
        return self.dt / self.rate

    @property
    def control_hz(self) -> float:
        """Setpoints change once per waypoint: read them at the execution rate."""
        return round(self.rate / self.dt, 9)

    @property
    def pace(self) -> float:
        return self.rate

    @property
    def last_plan(self):
        """The RetimeResult of the running chunk (executors that retime), else None."""
        return self.plans[-1][2] if self.plans else None

    @property
    def last_smoothing_shift(self) -> float | None:
        """How far the last chunk was moved by denoising (rad), for executors that denoise."""
        return None

    def on_chunk(self, chunk: PolicyChunk, q, qd) -> str:
        """Take a chunk that is ready; returns EXECUTED, or DEFERRED when it was declined."""
        self.chunk_id += 1
        L = len(chunk.waypoints)
        n = int(np.floor((chunk.t_ready - chunk.t_obs) / self.step_dt() + 1e-9)) if self.asynchronous else 0
        self.offset = min(n, L - 1)
        self.chunk = chunk
        self.t_start = chunk.t_ready
        return EXECUTED

    def remaining(self, t: float) -> float:
        if self.chunk is None:
            return 0.0
        L = len(self.chunk.waypoints) - self.offset
        return max(0.0, self.t_start + L * self.step_dt() - t)

    def wants_inference(self, t: float, pending: bool) -> bool:
        """Synchronous: when the chunk is done. Asynchronous: as soon as no inference is pending."""
        if pending:
            return False
        return True if self.asynchronous else self.remaining(t) <= 1e-9

    def unexecuted(self, t: float) -> np.ndarray | None:
        """The current chunk's waypoints from the one running at time t on (what an inpainting
        policy conditions its next chunk on); None before the first chunk or after the last."""
        c = self.chunk
        if c is None:
            return None
        k = self.offset + int(np.floor((t - self.t_start) / self.step_dt() + 1e-9))
        k = max(k, self.offset)
        return None if k >= len(c.waypoints) else np.asarray(c.waypoints[k:], dtype=float)

    def setpoint(self, t: float, q, qd) -> Setpoint:
        c = self.chunk
        if c is None:
            raise InputError("setpoint() before the first chunk")
        L = len(c.waypoints)
        k = self.offset + int(np.floor((t - self.t_start) / self.step_dt() + 1e-9))
        k = min(max(k, self.offset), L - 1)
        g = float(c.gripper[k]) if c.gripper is not None else 0.0
        sp = Setpoint(np.asarray(c.waypoints[k], dtype=float), None, None, g, k, self.chunk_id)
        self.last_setpoint = sp
        return sp


class ActionFF(Executor):
    """Action commands at k x the rate (the controller is the teleoperation one)."""

    uses_states = False


class StateFF(Executor):
    """Desired states as absolute joint targets at k x the rate."""


class StateFFAsync(StateFF):
    """state-ff with asynchronous inference: the next chunk is inferred while this one runs and
    takes over when it is ready, its stale waypoints skipped (action-ff-async's schedule, with
    desired states)."""

    asynchronous = True


class ActionFFAsync(ActionFF):
    asynchronous = True


class ActionFFInpaint(ActionFFAsync):
    """The async baseline whose next chunk is sampled conditioned on the still-unexecuted part of
    the running one (diffusion inpainting, as RTC does; App. E.2): the control loop passes
    ``unexecuted(t_obs)`` to the sampler; execution is action-ff-async's."""

    inpaints = True


class Race(Executor):
    """Desired states, each chunk retimed (TOPP-RA) from the reference state at take-over; the plan
    is sampled at the control rate. Optional Best-of-N over the chunk's candidates."""

    retimes = True
    continuous_reference = True
    control_hz = 100.0  # the plan is a continuous trajectory: sampled at this rate
    def __init__(self, dt: float, robot, asynchronous: bool = False, best_of: str | None = "smoothness",
                 use_topp: bool = True, settings: RetimeSettings = DEFAULT_SETTINGS, lookahead: int = 0, smoothing: float = 0.0):
        from racecli.core.smoothing import check_strength

        super().__init__(dt, 1.0)
        if isinstance(lookahead, bool) or not isinstance(lookahead, (int, np.integer)) or lookahead < 0:
            raise InputError(f"lookahead must be a whole number of waypoints >= 0; found {lookahead!r}")
        self.lookahead = int(lookahead)
        self.smoothing = check_strength(smoothing)
        self.smoothing_shift: list[float] = []  # per chunk: the largest |smoothed - sampled| of its executed waypoints (rad)
        self.t_handover = 0.0  # seconds after t_start at which the chunk hands over (its last executed waypoint)
        self.deferred = 0  # take-overs declined: the new chunk was not controllable, the running plan went on
        self.robot = robot
        self.asynchronous = asynchronous
        self.best_of = best_of
        self.use_topp = use_topp
        self.settings = settings  # the solver and grid every chunk is retimed with
        self.plan = None
        self.plan_offset = 0
        self.replan_at: float | None = None
        self.selected: int | None = None
        # asynchronous only: None asks for the next chunk as soon as the last one arrived (the
        # paper's simulated scheduling); a number of seconds asks for it once the running chunk
        # has that long to go before it hands over (its real-world scheduling: the expected
        # latency plus a few spare waypoints), so that a fast server does not make every chunk
        # take over a few milliseconds into the last one
        self.request_lead: float | None = None

    @property
    def wants_candidates(self) -> bool:
        return self.best_of is not None

    @property
    def pace(self) -> float:
        return self.plan.speedup if self.plan is not None and self.plan.ok else 1.0

    @property
    def last_smoothing_shift(self) -> float | None:
        return self.smoothing_shift[-1] if self.smoothing_shift else None

    def _reference(self, t, q, qd):
        """(q, qd, path speed or None) of the reference at time t."""
        if self.plan is not None:
            tau = np.array([t - self.t_start])
            qr, qdr, _ = self.plan.sample(tau)
            if t - self.t_start <= self.plan.duration + 1e-9:
                return qr[0], qdr[0], float(self.plan.timing.evaluate(tau)[1][0])
            return qr[0], np.zeros_like(qr[0]), None
        return np.asarray(q, float), np.asarray(qd, float), None

    def _progress(self, t0: float, t1: float) -> float:
        """Path progress (in the policy's nominal seconds) of the reference between times t0 and
        t1, summed over the plans that ran then (the reference holds still before the first)."""
        total, stop = 0.0, np.inf
        for _, start, plan in reversed(self.plans):
            a, b = max(t0, start), min(t1, stop)
            if b > a:
                s = plan.timing.evaluate(np.array([a - start, b - start]))[0]
                total += float(s[1] - s[0])
            if start <= t0:
                break
            stop = start
        return total

    def _start_speed(self, sd_ref):
        """With look-ahead, the next plan starts at the running plan's path speed."""
        return sd_ref if (self.lookahead and sd_ref is not None and sd_ref > 1e-6) else None

    def _retime(self, waypoints, q_ref, qd_ref, start_speed=None, fallback: bool = True):
        from racecli.core import retime_chunk
        from racecli.core.retime import nominal_plan

        if not self.use_topp:
            return nominal_plan(self.robot, waypoints, q_ref, qd_ref, self.dt, "w/o TOPP: nominal rate")
        return retime_chunk(self.robot, waypoints, q_ref, qd_ref, self.dt, self.settings, start_speed=start_speed,
                            fallback=fallback)

    def _with_lookahead(self, chunk: PolicyChunk, offset: int):
        """(waypoints to retime, candidates to rank): the chunk from ``offset`` on, followed by up
        to ``lookahead`` predicted states."""
        M = self.lookahead
        wps, cands = np.asarray(chunk.waypoints[offset:], float), chunk.candidates
        if cands is not None:
            cands = np.asarray(cands, float)[:, offset:]
        if M and chunk.lookahead is not None and len(chunk.lookahead):
            wps = np.vstack([wps, np.asarray(chunk.lookahead, float)[:M]])
            if cands is not None and chunk.lookahead_candidates is not None:
                cands = np.concatenate([cands, np.asarray(chunk.lookahead_candidates, float)[:, :M]], axis=1)
        return wps, cands

    @staticmethod
    def _shifted(chunk: PolicyChunk, fraction: float) -> PolicyChunk:
        """The chunk (and its look-ahead, candidates alike) advanced by ``fraction`` of a step
        (``core.path.shift_waypoints``); it keeps its length when a look-ahead follows it, else
        loses its last waypoint. The gripper command is the nearest waypoint's."""
        from racecli.core.path import shift_waypoints

        L = len(chunk.waypoints)

        def shift(wps, ahead):
            seq = np.asarray(wps, float) if ahead is None else np.concatenate([wps, ahead], axis=-2)
            r = shift_waypoints(seq, fraction)
            n = min(L, r.shape[-2])
            return r[..., :n, :], (r[..., n:, :] if ahead is not None else None)

        cands, cands_ahead, grips = chunk.candidates, chunk.lookahead_candidates, chunk.gripper_candidates
        use_ahead = chunk.lookahead is not None and (cands is None or cands_ahead is not None)  # same length for all
        wps, ahead = shift(chunk.waypoints, chunk.lookahead if use_ahead else None)
        near = np.minimum(np.round(np.arange(len(wps)) + fraction).astype(int), L - 1)
        grip = np.asarray(chunk.gripper)[near] if chunk.gripper is not None else None
        if cands is not None:
            cands, cands_ahead = shift(np.asarray(cands, float), np.asarray(cands_ahead, float) if use_ahead else None)
            grips = np.asarray(grips)[:, near] if grips is not None else None
        if not use_ahead:  # (candidates without their look-ahead: a look-ahead a fraction out of step is dropped)
            ahead, cands_ahead = None, None
        return PolicyChunk(wps, grip, chunk.t_obs, chunk.t_ready, cands, grips, ahead, cands_ahead)

    def _smoothed(self, chunk: PolicyChunk, offset: int, q_ref, tangent) -> PolicyChunk:
        """The chunk with its waypoints from ``offset`` on and its look-ahead smoothed as one
        sequence (``core.smoothing``), the candidates alike; the stale waypoints are kept."""
        from racecli.core.smoothing import smooth_waypoints

        def smooth(wps, ahead):
            wps = np.asarray(wps, float)
            seq, m = wps[..., offset:, :], 0
            if self.lookahead and ahead is not None:
                ahead = np.asarray(ahead, float)[..., : self.lookahead, :]
                m = ahead.shape[-2]
                seq = np.concatenate([seq, ahead], axis=-2)
            out = smooth_waypoints(seq, q_ref, tangent, self.dt, self.smoothing)
            n = out.shape[-2] - m
            return np.concatenate([wps[..., :offset, :], out[..., :n, :]], axis=-2), (out[..., n:, :] if m else ahead)

        wps, ahead = smooth(chunk.waypoints, chunk.lookahead)
        cands, cands_ahead = chunk.candidates, chunk.lookahead_candidates
        if cands is not None:
            cands, cands_ahead = smooth(cands, cands_ahead)
        return PolicyChunk(wps, chunk.gripper, chunk.t_obs, chunk.t_ready, cands, chunk.gripper_candidates, ahead, cands_ahead)

    def on_chunk(self, chunk: PolicyChunk, q, qd, accept=None) -> str:
        """Take a chunk: EXECUTED, DEFERRED (look-ahead declined it), or REFUSED when
        ``accept(plan)`` (a caller's check of the new plan) returns False; a deferred or refused
        chunk leaves the running plan as it was. ``apply(decide(...))``."""
        return self.apply(self.decide(chunk, q, qd, accept))

    def decide(self, chunk: PolicyChunk, q, qd, accept=None) -> Takeover:
        """What ``on_chunk`` would do with the chunk, without doing it: the plan from the reference
        state at the take-over time (``chunk.t_ready`` for an asynchronous executor: a control
        loop that plans ahead passes the future time at which the plan is to take over, as long as
        the running plan stays as it is until then). Changes nothing in the executor."""
        from racecli.core import best_of_n
        from racecli.core.retime import start_tangent

        t = chunk.t_ready
        if self.plan is not None and not self.asynchronous:
            # synchronous hand-over: the next plan starts where this one hands over, not at the
            # control tick after it; the reference keeps its velocity instead of restarting from rest
            t_end = self.t_start + self.t_handover
            if t_end <= t + 1e-9 and t - t_end < self.dt:
                t = t_end
        q_ref, qd_ref, sd_ref = self._reference(t, q, qd)
        sigma = self._start_speed(sd_ref)
        selected = None
        L = len(chunk.waypoints)
        # stale waypoints: those the reference passed during inference, counted by the running plans'
        # progress along their paths (nominal seconds) between t_obs and t_ready; the chunk is
        # shifted by the fraction of a step the reference is past the last of them
        steps = self._progress(chunk.t_obs, chunk.t_ready) / self.dt if self.asynchronous else 0.0
        n = int(np.floor(steps + 1e-9))
        if steps - n > 1e-6 and n <= L - 2:
            chunk = self._shifted(chunk, steps - n)
            L = len(chunk.waypoints)
        offset = min(n, L - 1)
        sampled = chunk  # as the policy sampled it
        if self.smoothing:
            chunk = self._smoothed(chunk, offset, q_ref, start_tangent(qd_ref, sigma)[0])
        if self.best_of and chunk.candidates is not None and len(chunk.candidates) > 1:
            if self.best_of != "smoothness" or self.lookahead:  # judge what will be retimed
                cands = self._with_lookahead(chunk, offset)[1]
            else:
                cands = np.asarray(chunk.candidates)
            sr = best_of_n(self.robot, cands, q_ref, qd_ref, self.dt, self.best_of, self.settings,
                           start_speed=sigma)
            selected = i = sr.index
            wps = chunk.candidates[i]
            grip = chunk.gripper_candidates[i] if chunk.gripper_candidates is not None else chunk.gripper
            la = chunk.lookahead_candidates[i] if chunk.lookahead_candidates is not None else chunk.lookahead
            chunk = PolicyChunk(wps, grip, chunk.t_obs, chunk.t_ready, chunk.candidates, chunk.gripper_candidates, la,
                                chunk.lookahead_candidates)
        wait = self._deferral(t)
        # (a chunk that would be declined needs no fallback plan: none is searched for)
        plan = self._retime(self._with_lookahead(chunk, offset)[0], q_ref, qd_ref, sigma, fallback=wait is None)
        if not plan.ok and wait is not None:
            return Takeover(DEFERRED, t, self.plan, chunk, plan, offset, selected, None, wait)
        if accept is not None and not accept(plan):
            return Takeover(REFUSED, t, self.plan, chunk, plan, offset, selected, None, None)
        shift = None
        if self.smoothing:
            w = sampled.candidates[selected] if selected is not None else sampled.waypoints
            shift = float(np.max(np.abs(np.asarray(chunk.waypoints)[offset:] - np.asarray(w)[offset:])))
        return Takeover(EXECUTED, t, self.plan, chunk, plan, offset, selected, shift,
                        plan.timing.time_at((L - offset) * self.dt))

    def apply(self, d: Takeover) -> str:
        """Carry out a decision of ``decide``; its status. The running plan must be the one it was
        decided on (a control loop applies it at or before its take-over time)."""
        if d.running is not self.plan:
            raise InputError("a take-over decided on another running plan cannot be applied")
        self.selected = d.selected
        if d.status == DEFERRED:
            self.t_handover = d.handover
            self.deferred += 1
            return DEFERRED
        if d.status != EXECUTED:
            return d.status
        self.chunk_id += 1
        if d.shift is not None:
            self.smoothing_shift.append(d.shift)
        self.chunk = d.chunk
        self.plan_offset = d.offset
        self.plan = d.plan
        self.t_start = d.t
        self.t_handover = d.handover
        self.plans.append((self.chunk_id, d.t, self.plan))
        self.replan_at = d.t + self.dt if not self.plan.ok else None
        return EXECUTED

    def _deferral(self, t: float) -> float | None:
        """With look-ahead, a new chunk that is not controllable from the running plan's state is
        declined while the running (certified) plan still has its look-ahead to go: it goes on, and
        the next chunk is asked for at its next waypoint. Its tail ends at sdot <= 1, so a take-over
        is tried again at a lower speed each time. Returns the hand-over time (after t_start) of
        that next waypoint, or None when a chunk arriving at t cannot be declined."""
        old = self.plan
        if not (self.lookahead and old is not None and old.ok):
            return None
        tau = t - self.t_start
        if tau >= old.duration - 1e-9:
            return None
        s_now = float(old.timing.evaluate(np.array([tau]))[0][0])
        s_next = (np.floor(s_now / self.dt + 1e-9) + 1.0) * self.dt
        if s_next >= old.path.s_end - 1e-9:
            return None
        return old.timing.time_at(s_next)

    def remaining(self, t: float) -> float:
        """Time until the chunk hands over (its last executed waypoint; the plan's end without look-ahead)."""
        if self.plan is None:
            return 0.0
        return max(0.0, self.t_start + self.t_handover - t)

    def wants_inference(self, t: float, pending: bool) -> bool:
        if pending:
            return False
        if self.asynchronous:
            if self.request_lead is None or self.plan is None or not self.plan.ok:
                return True  # (a fallback is replaced as soon as possible)
            return self.remaining(t) <= self.request_lead + 1e-9
        # fallback: replan after the next waypoint (paper §3.2)
        if self.replan_at is not None and t >= self.replan_at - 1e-9:
            return True
        return self.remaining(t) <= 1e-9

    def setpoint(self, t: float, q, qd) -> Setpoint:
        if self.plan is None:
            raise InputError("setpoint() before the first chunk")
        tau = t - self.t_start
        qs, qds, qdds = self.plan.sample(np.array([tau]))
        moving = tau < self.plan.duration
        # index of the waypoint being approached, at the plan's progress
        s, _, _ = self.plan.timing.evaluate(np.array([tau]))
        # (in the look-ahead part: the chunk's last waypoint)
        k = min(self.plan_offset + int(np.floor(float(s[0]) / self.dt + 1e-9)), len(self.chunk.waypoints) - 1)
        g = float(self.chunk.gripper[min(k, len(self.chunk.waypoints) - 1)]) if self.chunk.gripper is not None else 0.0
        zero = np.zeros_like(qs[0])
        sp = Setpoint(qs[0], qds[0] if moving else zero, qdds[0] if moving else zero, g, k, self.chunk_id)
        self.last_setpoint = sp
        return sp


@dataclass(frozen=True)
class Method:
    """A method a control loop (or `race eval sim`) can name: its executor and whether a rate
    (``name@k``) may be given."""

    name: str
    make: object  # make(dt, rate, robot, best_of, use_topp, lookahead, smoothing, settings) -> Executor
    rated: bool  # name@k sets the speed-up; False: the method sets its own rate
    description: str


def _race(asynchronous: bool):
    def make(dt, rate, robot, best_of, use_topp, lookahead, smoothing, settings):
        if robot is None:
            raise InputError(f"{'race-async' if asynchronous else 'race'} needs a robot profile for retiming")
        return Race(dt, robot, asynchronous=asynchronous, best_of=best_of, use_topp=use_topp, lookahead=lookahead,
                    smoothing=smoothing, settings=settings)

    return make


def _sail(dt, rate, *_):
    from racecli.runtime.sail import Sail

    return Sail(dt, rate)


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("action-ff", lambda dt, k, *_: ActionFF(dt, k), True, "action commands at k x the rate"),
    Method("state-ff", lambda dt, k, *_: StateFF(dt, k), True, "desired states at k x the rate"),
    Method("state-ff-async", lambda dt, k, *_: StateFFAsync(dt, k), True, "state-ff with asynchronous inference"),
    Method("action-ff-async", lambda dt, k, *_: ActionFFAsync(dt, k), True, "action-ff with asynchronous inference"),
    Method("action-ff-inpaint", lambda dt, k, *_: ActionFFInpaint(dt, k), True,
           "action-ff-async, the next chunk inpainted on the running one"),
    Method("sail", _sail, True, "SAIL-style: up to k x, slowed where the chunk is complex, guided async (runtime/sail.py)"),
    Method("race", _race(False), False, "RACE: each chunk retimed, Best-of-N"),
    Method("race-async", _race(True), False, "RACE with asynchronous inference"),
)}
EXECUTORS = tuple(METHODS)


MAX_RATE = 16.0


def parse_method(spec: str) -> tuple[str, float]:
    """'state-ff@2' -> ('state-ff', 2.0); 'race' -> ('race', 1.0)."""
    name, _, rate = spec.partition("@")
    name = name.strip()
    if name not in EXECUTORS:
        raise UnknownNameError("method", name, EXECUTORS)
    try:
        k = float(rate.rstrip("x")) if rate else 1.0
    except ValueError:
        raise InputError(f"method {spec!r}: the rate after @ must be a number (e.g. state-ff@2)") from None
    if not METHODS[name].rated and rate:
        raise InputError(f"method {spec!r}: {name} sets its own rate; write {name!r}")
    if not 0 < k <= MAX_RATE:
        raise InputError(f"method {spec!r}: the rate after @ must be a speed-up in (0, {MAX_RATE:g}]; found {k:g}")
    return name, k


def make_executor(spec: str, dt: float, robot=None, best_of: str | None = "smoothness", use_topp: bool = True,
                  lookahead: int = 0, smoothing: float = 0.0, settings: RetimeSettings = DEFAULT_SETTINGS) -> Executor:
    """The executor of method ``spec`` (``name`` or ``name@k``, see ``METHODS``). ``robot``: the
    planner's robot (RACE); ``best_of``: the Best-of-N objective (None: no search);
    ``lookahead``: predicted states after the chunk that RACE retimes with it; ``smoothing``:
    strength of the denoising applied to each chunk before it is ranked and retimed (see
    ``Race``); ``settings``: how each chunk is retimed (solver, grid, ``end_at_rest``). Methods
    that do not retime ignore the last five."""
    name, k = parse_method(spec)
    return METHODS[name].make(dt, k, robot, best_of, use_topp, lookahead, smoothing, settings)
