"""`ClientRun`: the control loop of `race robot-client`.

Two threads. The control thread reads the robot, feeds race's executor and sends its setpoints at
``control_hz``; the inference thread sends the observation the executor asked for to the policy
server and hands the chunk back with its timestamps (``t_obs`` when the observation was read,
``t_ready`` when the chunk arrived). All times come from one monotonic clock.

``race-async`` plans in the inference thread: each chunk is planned (``Race.decide``) for a
take-over a little after its plan will be ready (the longest of the last plans' times plus
3 ms), from where the running plan will be then; the control thread applies it
(``Race.apply``) at its first tick at or after that time, so no tick waits on planning. A plan
that comes too late (a tick already took a setpoint past its take-over time from the running
plan) is dropped and counted (``missed``). The other executors take their chunks in the control
thread, where a tick that takes a chunk sends its goal first.

Safety, in this order:
- every chunk is checked before it runs. For ``race`` and ``race-async`` that is the plan: it
  must be certified (``ok``) or the certified fallback, and the independent verifier
  (``core.verify``) must find it within the profile's margin-scaled limits; for ``state-ff@k`` and
  ``action-ff@k``, the waypoints must lie in the joint limits and be reachable at the executed
  rate within the velocity limits. A chunk that fails is refused (``Race.decide(accept=)``
  takes nothing of it): the running plan goes on, or the arm holds where it is, and the next
  chunk is asked for. ``refused`` counts them, with their reasons;
- a lost server (no answer within ``server_timeout``) stops inference: the running plan finishes
  and the arm holds its last setpoint; the run ends with ``ServerLostError``;
- with ``servo_kp`` (the robot's position servo stiffness), each goal carries the feed-forward
  that makes the servo track the plan instead of sagging and lagging behind it (``_goal``), and,
  with ``torque_guard``, is held close enough to the arm (as the servo model predicts it at the
  goal's arrival, ``guard_state.ServoObserver``) that the servo's torque stays within the
  profile's effort limit until the next goal (``_guard``): the plan bounds the torque of an arm
  that tracks it, the guard that of an arm that lags;
- a stalled loop (a tick more than ``STALL_STEP`` periods after the last) does not make the
  reference jump: the run clock, on which plans and take-overs are timed, moves on by
  ``STALL_STEP`` periods at most from one tick to the next (``_pause``; ``stalls`` and
  ``paused_s`` count it). The servos held their last goal through the stall; the plan goes on
  from where it was;
- Ctrl-C (KeyboardInterrupt) and the end of ``duration`` hold the current setpoint's position;
  the log is closed in every case.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from contextlib import ExitStack
from dataclasses import dataclass, field

import numpy as np

from racecli.robot_client.guard_state import FILTER, CallTimes, HoldTimes, SendLead, ServoObserver
from racecli.robot_client.realtime import REALTIME_YIELD, realtime
from racecli.robot_client.server import ServerLostError
from racecli.runtime import EXECUTED, REFUSED, PolicyChunk, make_executor

VERIFY_HZ = 500.0
VERIFY_TOL = 1.0 + 1e-3  # the verifier samples; a plan may touch its limits
LATENCY_WINDOW = 10  # chunks whose largest latency sets race-async's request lead (spare_waypoints)
FIRST_LATENCY = 0.1  # s: the latency assumed before the first chunk arrived
JOINT_INSET = 0.005  # rad: where waypoints just past a joint limit are moved to, inside it
CLAMP_MAX = 0.05  # rad: waypoints farther past a joint limit are not moved (the chunk is refused)
FEEDFORWARD_MAX = 0.2  # rad: the most the feed-forward moves a goal from its setpoint (a wrong stiffness stays bounded)
FIRST_PLAN_S = 0.02  # s: a plan's time assumed before the first one was made
PLAN_SPARE = 0.003  # s: added to the longest recent plan time for the take-over's lead
PLAN_LEAD_MAX = 0.06  # s: the most a take-over is planned ahead
STALL_STEP = 2.0  # control periods: the most the run clock advances from one tick to the next (a stalled loop's reference does not jump)
GUARD_FRESH = 0.5  # control periods: a torque guard that took longer (a stall before the send) is run again; a read or send that took this much longer than usual was held up
GUARD_TRIES = 3
GUARD_FRACTION = 0.85  # of the unscaled limits: the torque guard's bound (the rest absorbs the servo model's errors and the torque's rise between the guard's samples)


class _MeasuredArm:
    """The arm as the control loop reads it: its position and the time it was read, and its
    velocity estimated over the time that actually passed between reads (a late tick is no
    faster motion). A read held up by a stall (``guard_state.CallTimes``: more than ``slack`` s
    longer than usual) is ``fresh = False``: when in the call the position was sampled is not
    known, so it does not update the velocity."""

    def __init__(self, robot, cal, clock, q0, slack: float):
        self.robot, self.cal, self.clock, self.calls = robot, cal, clock, CallTimes(slack)
        self.q, self.qd = np.asarray(q0, float).copy(), np.zeros_like(np.asarray(q0, float))
        self.t: float | None = None
        self.fresh = True

    def read(self):
        """Read the robot; returns (observation, gripper)."""
        start = self.clock()
        obs = self.robot.get_observation()
        t = self.clock()
        q, g = self.cal.to_profile(obs)
        self.fresh = not self.calls.held_up(t - start)
        if not self.fresh:  # (the next fresh read starts the velocity's differences again)
            self.q, self.t = q, None
            return obs, g
        if self.t is not None and t > self.t:
            self.qd = (1.0 - FILTER) * self.qd + FILTER * (q - self.q) / (t - self.t)
        self.q, self.t = q, t
        return obs, g


@dataclass
class ClientReport:
    seconds: float = 0.0
    chunks: int = 0
    executed: int = 0
    refused: int = 0
    clamped: int = 0  # chunks with waypoints moved into the joint limits (at most CLAMP_MAX)
    guarded: int = 0  # ticks whose goal the torque guard moved
    stale_reads: int = 0  # robot reads held up by a stall (not used for the arm's velocity)
    stale_guards: int = 0  # torque guards run again because the process stalled before the goal was sent
    refusals: list[str] = field(default_factory=list)
    fallbacks: int = 0
    missed: int = 0  # chunks planned ahead whose plan was ready only after their take-over time (dropped)
    plan_ms: list[float] = field(default_factory=list)
    inference_ms: list[float] = field(default_factory=list)
    ticks: int = 0
    late_ticks: int = 0
    stalls: int = 0  # ticks that came more than STALL_STEP periods after the last one (the run clock paused)
    paused_s: float = 0.0  # s the run clock stood still at stalls
    max_ratio: float = 0.0  # the largest verified limit ratio of any executed plan
    seams: list[float] = field(default_factory=list)  # when each executed chunk took over (s since the start)
    stopped_by: str = "duration"

    def as_dict(self) -> dict:
        pm, im = np.asarray(self.plan_ms or [np.nan]), np.asarray(self.inference_ms or [np.nan])
        return {"seconds": self.seconds, "chunks": self.chunks, "executed": self.executed, "refused": self.refused,
                "clamped": self.clamped, "guarded": self.guarded, "stale_guards": self.stale_guards, "stale_reads": self.stale_reads, "refusals": self.refusals[:20], "fallbacks": self.fallbacks, "missed": self.missed, "ticks": self.ticks,
                "late_ticks": self.late_ticks, "stalls": self.stalls, "paused_s": self.paused_s, "max_verified_ratio": self.max_ratio, "stopped_by": self.stopped_by,
                "plan_ms_mean": float(np.nanmean(pm)), "plan_ms_p95": float(np.nanpercentile(pm, 95)),
                "inference_ms_mean": float(np.nanmean(im))}


class ClientRun:
    """One run: ``robot`` a connected lerobot Robot, ``link`` a started ``PolicyServerLink``,
    ``profile`` race's planner Robot, ``calibration`` its ``Calibration``, ``log`` a
    ``RaceLogWriter`` or None. ``stop()`` (any thread) or ``until()`` returning True ends it."""

    def __init__(self, cfg, robot, link, profile, calibration, log=None, until=None, clock=time.perf_counter):
        self.cfg, self.robot, self.link, self.profile, self.cal, self.log = cfg, robot, link, profile, calibration, log
        self.until = until
        self.clock = clock
        self.dt = 1.0 / cfg.fps
        self.ex = self._new_executor()
        self.action_names = list(robot.action_features)
        self.report = ClientReport()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._request = None  # (t_obs, raw observation, q, qd) the inference thread works on
        self._ready: PolicyChunk | None = None
        self._ready_meta = None
        self._decision = None  # (Takeover, refusal reason or None) planned ahead in the inference thread (race-async)
        self._plan_s: deque = deque(maxlen=LATENCY_WINDOW)  # how long the last plans took (s), for the next take-over's lead
        self._state = None  # (q, qd) of the control thread's last reading
        self._lost: Exception | None = None
        self._step = 0
        self._latency: deque = deque(maxlen=LATENCY_WINDOW)  # observation-to-chunk latencies of the last chunks (s)
        self._t0 = 0.0

    def _new_executor(self):
        c = self.cfg
        from racecli.core.solvers import RetimeSettings

        return make_executor(c.method, dt=self.dt, robot=self.profile, best_of="smoothness" if c.n_samples > 1 else None,
                             lookahead=c.lookahead, smoothing=c.smoothing, settings=RetimeSettings(end_at_rest=c.end_at_rest))

    def _run_time(self, now: float | None = None) -> float:
        """The run clock (s since the start) at ``now`` on the monotonic clock (default: now): the
        monotonic clock, less the time it stood still at stalls (``_pause``, ``report.paused_s``).
        Plans, take-overs, chunks' times and the log run on it."""
        return (self.clock() if now is None else now) - self._t0 - self.report.paused_s

    def _pause(self, gap: float, period: float) -> None:
        """A tick ``gap`` s after the last one moves the run clock on by the gap, at most
        ``STALL_STEP`` periods: after a stall (the process or the machine held the loop up, the
        servos holding their last goal meanwhile) the reference goes on from where it was,
        instead of jumping ahead by the stall and making the servos chase it past the limits."""
        most = STALL_STEP * period
        if gap > most:
            self.report.stalls += 1
            self.report.paused_s += gap - most

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    # ------------------------------------------------------------------ inference thread
    def _infer_loop(self) -> None:
        n = self.cfg.n_samples if self.ex.retimes else 1
        while not self._stop.is_set():
            self._wake.wait(0.05)
            self._wake.clear()
            with self._lock:
                req, self._request = self._request, None
            if req is None:
                continue
            t_obs, raw, q, qd = req
            t0 = self.clock()
            try:
                acts = self.link.infer(raw, self._step, n, timeout=self.cfg.server_timeout)
            except ServerLostError as exc:
                self._lost = exc
                return
            self._step += acts.shape[1]
            t_ready = self._run_time()
            self.report.inference_ms.append((self.clock() - t0) * 1e3)
            chunk = self._chunk(acts, t_obs, t_ready)
            decision = self._plan_ahead(chunk, q, qd) if self._plans_ahead else None
            with self._lock:
                self._ready, self._ready_meta, self._decision = chunk, (q, qd, acts), decision
                # (observation to take-over: for a chunk planned ahead, to its take-over time)
                self._latency.append((decision[0].t if decision is not None else t_ready) - t_obs)

    @property
    def _plans_ahead(self) -> bool:
        """race-async plans each chunk in the inference thread, for a take-over a little ahead, so
        that no control tick waits on planning (a late tick leaves a stale goal on the servos)."""
        return self.ex.retimes and self.ex.asynchronous

    def _plan_ahead(self, chunk: PolicyChunk, q_obs, qd_obs):
        """(Takeover, refusal reason or None): the chunk planned to take over at a time just after
        its plan will be ready (the longest of the last plans' times plus ``PLAN_SPARE``), from
        where the running plan will be then; the control thread applies it at its first tick at or
        after that time (``_apply_ahead``), or drops it if a tick passed that time first."""
        from dataclasses import replace

        t0 = self.clock()
        lead = min(PLAN_LEAD_MAX, max(self._plan_s, default=FIRST_PLAN_S) + PLAN_SPARE)
        t_switch = self._run_time() + lead
        why = None

        def accept(plan) -> bool:
            nonlocal why
            why = self._check_plan(plan)
            return why is None

        with self._lock:
            state = self._state
        q, qd = state if state is not None else (q_obs, qd_obs)
        d = self.ex.decide(replace(chunk, t_ready=t_switch), q, qd, accept=accept)
        took = self.clock() - t0
        self._plan_s.append(took)
        self.report.plan_ms.append(took * 1e3)
        return d, why

    def _chunk(self, acts: np.ndarray, t_obs: float, t_ready: float) -> PolicyChunk:
        """Actions (N, L, a) in the robot's units -> the executor's chunk in the profile's joints."""
        N, L, _ = acts.shape
        q = np.empty((N, L, len(self.cal.joints)))
        g = np.zeros((N, L))
        for i in range(N):
            for k in range(L):
                q[i, k], gk = self.cal.to_profile(dict(zip(self.action_names, acts[i, k])))
                g[i, k] = 0.0 if gk is None else gk
        q = self._into_joint_limits(q)
        M = self.cfg.lookahead if self.ex.retimes else 0
        E = max(1, L - M) if M else L
        ahead = q[:, E:] if M and E < L else None
        return PolicyChunk(q[0, :E], g[0, :E], t_obs, t_ready,
                           candidates=q[:, :E] if N > 1 else None, gripper_candidates=g[:, :E] if N > 1 else None,
                           lookahead=ahead[0] if ahead is not None else None,
                           lookahead_candidates=ahead if (ahead is not None and N > 1) else None)

    def _into_joint_limits(self, q: np.ndarray) -> np.ndarray:
        """Waypoints (N, L, n) up to ``CLAMP_MAX`` rad past a joint limit are moved to
        ``JOINT_INSET`` inside it (a policy trained on a servo that overshoots its limits by a few
        mrad predicts such states; the servo clamps its goal there anyway); farther out they are
        left as they are, and the chunk's check refuses them. ``clamped`` counts the chunks."""
        lim = self.profile.limits
        lo, hi = lim.lower + JOINT_INSET, lim.upper - JOINT_INSET
        over = np.maximum(lo - q, q - hi).max()
        if over <= 0.0 or over > CLAMP_MAX:
            return q
        self.report.clamped += 1
        return np.clip(q, lo, hi)

    # ------------------------------------------------------------------ checks
    def _check_plan(self, plan) -> str | None:
        from racecli.core.verify import verify_trajectory

        rep = verify_trajectory(self.profile, plan, VERIFY_HZ)
        self.report.max_ratio = max(self.report.max_ratio, rep.max_ratio)
        if rep.position_violation > 1e-6:
            return f"plan leaves the joint limits by {rep.position_violation:.3f} rad"
        if rep.max_ratio > VERIFY_TOL:
            return f"plan exceeds the limits: {rep.worst} at {rep.max_ratio:.3f} x the limit"
        return None

    def _check_waypoints(self, chunk: PolicyChunk, q_now) -> str | None:
        lim = self.profile.limits
        w = np.asarray(chunk.waypoints, float)
        out = np.flatnonzero(np.any((w < lim.lower - 1e-9) | (w > lim.upper + 1e-9), axis=0))
        if len(out):
            return f"waypoint outside the joint limits of {self.profile.joint_names[out[0]]}"
        step = self.ex.step_dt()
        v = np.abs(np.diff(np.vstack([q_now, w]), axis=0)) / step
        ratio = v / self.profile.velocity_limit
        if ratio.max() > 1.0:
            j = int(np.unravel_index(np.argmax(ratio), ratio.shape)[1])
            return f"needs {v.max():.2f} rad/s at {self.profile.joint_names[j]} at the executed rate, {ratio.max():.2f} x its limit"
        return None

    # ------------------------------------------------------------------ control thread
    def run(self) -> ClientReport:
        hz = self.cfg.control_hz
        period = 1.0 / hz
        obs = self.robot.get_observation()  # (a first observation may take long: cameras start)
        q, g = self.cal.to_profile(obs)
        self._warm_up(q)
        self._t0 = self.clock()
        worker = threading.Thread(target=self._infer_loop, name="race-inference", daemon=True)
        worker.start()  # (before the loop's thread turns real-time: a new thread inherits its scheduling)
        scheduling = ExitStack()
        hold_q, hold_g = q.copy(), (g if g is not None else 0.0)
        arm = _MeasuredArm(self.robot, self.cal, self.clock, q, GUARD_FRESH * period)
        lead, holds, sends = SendLead(), HoldTimes(stall=STALL_STEP * period), CallTimes(GUARD_FRESH * period)  # (the guard's view of the arm: guard_state)
        observer = self._observer()
        pending = False
        running = False  # a checked chunk is being executed
        sampled_at = -np.inf  # the last tick a setpoint was taken from the running plan
        next_tick = last_tick = self._t0
        try:
            scheduling.enter_context(realtime(self.cfg.realtime_priority))
            while True:
                now = self.clock()
                self._pause(now - last_tick, period)
                last_tick = now
                t = self._run_time(now)
                if self._stop.is_set():
                    self.report.stopped_by = "stop"
                    break
                if t >= self.cfg.duration:
                    break
                if self.until is not None and self.until():
                    self.report.stopped_by = "until"
                    break
                obs, g = arm.read()
                q, qd, t_obs = arm.q, arm.qd, arm.t
                with self._lock:
                    self._state = (q.copy(), qd.copy())
                if self._lost is not None:
                    if not running or self.ex.remaining(t) <= 0:
                        raise ServerLostError(f"{self._lost}; the arm holds its last setpoint") from None
                elif not pending and (self._wants_inference(t) if running else True):
                    with self._lock:
                        self._request = (t, obs, q.copy(), qd.copy())
                    pending = True
                    self._wake.set()
                ahead = None
                with self._lock:
                    if not self._plans_ahead:
                        chunk, meta, self._ready = self._ready, self._ready_meta, None
                    else:
                        chunk = None  # (planned in the inference thread: applied once its take-over time is due)
                        if self._ready is not None and self._decision[0].t <= t + 1e-9:
                            ahead = (self._ready, self._ready_meta, self._decision)
                            self._ready, self._decision = None, None
                if ahead is not None:
                    pending = False
                    running = self._apply_ahead(*ahead, sampled_at) or running
                if running:
                    sp = self.ex.setpoint(t, q, qd)
                    sampled_at = t
                    target, grip = sp.q, sp.gripper
                    hold_q, hold_g = target, grip
                    goal = self._goal(target, sp.qd)
                else:
                    target, grip = hold_q, hold_g
                    goal = self._goal(target)
                # (a goal acts from when it arrives, the arm having moved on meanwhile, until the next
                # one: on a tick that plans a chunk, after the goal is sent, for as long as planning
                # ticks' goals were held lately; else for the longest recent send-to-send time)
                planning = chunk is not None
                if observer is not None and arm.fresh:  # (a stale reading: the model runs on from the last fresh one; the first reads are fresh)
                    observer.read(t_obs, q)
                if not arm.fresh:
                    self.report.stale_reads += 1
                goal, guard_start = self._guarded(goal, observer, lead, holds.hold(planning, period), period)
                before = self.clock()
                self.robot.send_action(self.cal.to_robot(goal, grip))
                sent = self.clock()
                # (the goal reaches the servos during the call; in one held up by a stall, at its start)
                arrival = before if sends.held_up(sent - before) else 0.5 * (before + sent)
                lead.sent(arrival - guard_start)
                holds.sent(sent, planning)
                if observer is not None:
                    observer.goal_sent(arrival, goal)
                if self.log is not None:
                    self.log.joint_state(t, q, qd, q_des=target, gripper=grip)
                if planning:  # (after this tick's goal is sent: it arrives on time)
                    pending = False
                    running = self._take(chunk, meta, t, q, qd, running) or running
                self.report.ticks += 1
                next_tick += period
                delay = next_tick - self.clock()
                if delay > 0:
                    time.sleep(delay)
                else:
                    self.report.late_ticks += 1
                    if self.cfg.realtime_priority:  # (a real-time loop that cannot keep its rate must not hold its core)
                        time.sleep(REALTIME_YIELD)
                    next_tick = self.clock()
        finally:
            scheduling.close()
            self._stop.set()
            self._wake.set()
            self._hold(hold_q, hold_g)
            self.report.seconds = self.clock() - self._t0
        return self.report

    def _wants_inference(self, t: float) -> bool:
        """The executor's rule; with ``spare_waypoints`` (race-async), its request lead is the
        largest of the last ``LATENCY_WINDOW`` observation-to-chunk latencies plus that many
        waypoints at the running plan's pace (the paper's real-world scheduling, App. E)."""
        spare = self.cfg.spare_waypoints
        if spare is not None and self.ex.retimes and self.ex.asynchronous:
            with self._lock:
                lat = max(self._latency, default=FIRST_LATENCY)
            self.ex.request_lead = lat + spare * self.dt / max(self.ex.pace, 1e-6)
        return self.ex.wants_inference(t, False)

    def _warm_up(self, q) -> None:
        """Plan a made-up chunk at ``q`` with a throwaway executor of the same settings, so the
        compiled solver is ready (the first call compiles or loads it: seconds on a cold cache)
        before the clock starts and the arm waits on it."""
        if not self.ex.retimes:
            return
        ex = self._new_executor()
        lim = self.profile.limits
        q = np.clip(q, lim.lower + 0.05, lim.upper - 0.05)
        L = 8
        w = q + 0.02 * np.sin(np.linspace(0.3, 2.0, L))[:, None]
        n = max(1, self.cfg.n_samples)
        cands = np.stack([w + 0.001 * i for i in range(n)]) if n > 1 else None
        ahead = w[-self.cfg.lookahead:] if self.cfg.lookahead else None
        ex.on_chunk(PolicyChunk(w, np.zeros(L), 0.0, 0.0, candidates=cands,
                                gripper_candidates=np.zeros((n, L)) if n > 1 else None, lookahead=ahead,
                                lookahead_candidates=np.stack([ahead] * n) if (ahead is not None and n > 1) else None),
                    q, np.zeros_like(q))

    def _take(self, chunk: PolicyChunk, meta, t: float, q, qd, running: bool) -> bool:
        """Offer a chunk to the executor after its check; True when it runs."""
        self._received(chunk, meta)
        if not self.ex.retimes:
            why = self._check_waypoints(chunk, q if not running else self.ex.setpoint(t, q, qd).q)
            if why is not None:
                return self._refuse(why)
            self.ex.on_chunk(chunk, q, qd)
            self.report.executed += 1
            self.report.seams.append(self.ex.t_start)
            return True
        why = None

        def accept(plan) -> bool:
            nonlocal why
            why = self._check_plan(plan)
            return why is None

        t0 = self.clock()
        status = self.ex.on_chunk(chunk, q, qd, accept=accept)
        self.report.plan_ms.append((self.clock() - t0) * 1e3)
        if status == REFUSED:  # (the running plan, if any, goes on)
            self._refuse(why)
            return running
        if status != EXECUTED:
            return running
        return self._ran_plan()

    def _received(self, chunk: PolicyChunk, meta) -> None:
        """Count (and log) a chunk the control thread takes up."""
        from racecli.io.log_schema import ChunkEvent

        self.report.chunks += 1
        q_obs, qd_obs, acts = meta
        if self.log is not None:
            self.log.chunk(ChunkEvent(self.report.chunks - 1, chunk.t_obs, chunk.t_ready, self.dt, q_obs, qd_obs,
                                      chunk.waypoints, chunk.candidates, chunk.gripper, None, None, acts.shape[0]))

    def _ran_plan(self) -> bool:
        """Count (and log) the plan the executor just started; True."""
        plan = self.ex.last_plan
        if not plan.ok:
            self.report.fallbacks += 1
        self.report.executed += 1
        self.report.seams.append(self.ex.t_start)
        if self.log is not None:
            self.log.plan(self.ex.chunk_id, self.ex.t_start, plan)
        return True

    def _apply_ahead(self, chunk: PolicyChunk, meta, decided, sampled_at: float) -> bool:
        """Carry out a chunk planned ahead (``_plan_ahead``) at the first tick at or after its
        take-over time; True when it runs. A plan ready only after a tick already took a setpoint
        past that time from the running plan is dropped (``missed``): applied late, the arm's
        reference would jump."""
        d, why = decided
        self._received(chunk, meta)
        if d.running is not None and sampled_at > d.t + 1e-9:
            self.report.missed += 1
            return False
        status = self.ex.apply(d)
        if status == REFUSED:  # (the running plan, if any, goes on)
            return self._refuse(why)
        if status != EXECUTED:
            return False
        return self._ran_plan()

    def _refuse(self, why: str) -> bool:
        self.report.refused += 1
        self.report.refusals.append(why)
        return False

    def _goal(self, q, qd=None) -> np.ndarray:
        """The servo goal that makes a position servo of stiffness ``servo_kp`` and damping
        ``servo_kv`` hold ``q`` at velocity ``qd``: q + (kv qd + tau(q, qd, 0)) / kp, with tau
        the profile's inverse dynamics at zero acceleration (gravity and Coriolis). The plan's
        acceleration is left out: it jumps where a time-optimal plan switches, and the goal
        would jump with it. The offset is at most ``FEEDFORWARD_MAX`` rad per joint, the goal
        within the joint limits. Without ``servo_kp``: ``q`` itself."""
        kp = self.cfg.servo_kp
        if not kp:
            return q
        qd = np.zeros_like(q) if qd is None else qd
        tau = self.profile.inverse_dynamics(q, qd, np.zeros_like(q))
        offset = np.clip((self.cfg.servo_kv * qd + tau) / kp, -FEEDFORWARD_MAX, FEEDFORWARD_MAX)
        lim = self.profile.limits
        return np.clip(q + offset, lim.lower, lim.upper)

    def _observer(self) -> ServoObserver | None:
        """The torque guard's view of the arm (``guard_state.ServoObserver``): with ``servo_kp``
        and ``torque_guard`` on, else None."""
        if not self.cfg.servo_kp or not self.cfg.torque_guard:
            return None
        from racecli.robot_client.torque_guard import Servo

        return ServoObserver(self.profile, Servo(self.cfg.servo_kp, self.cfg.servo_kv))

    def _guarded(self, goal, observer, lead, hold: float, period: float):
        """(goal, when the guard ran): ``goal`` held by the torque guard for the arm's state as the
        observer predicts it at the goal's arrival (``lead``). A guard that took longer than
        ``GUARD_FRESH`` periods (the process stalled between the guard and the send) is run
        again for the arm as it is now, up to ``GUARD_TRIES`` times: a goal made for an arm
        moving at speed, sent after a stall in which the arm slowed on its held goal, would push
        the servo past its torque limit. ``stale_guards`` counts the runs made again."""
        if observer is None:
            return goal, self.clock()
        for _ in range(GUARD_TRIES):
            start = self.clock()
            q_at, qd_at = observer.predict(start + lead.lead(0.0))
            out = self._guard(goal, q_at, qd_at, hold)
            if self.clock() - start <= GUARD_FRESH * period:
                break
            self.report.stale_guards += 1
        return out, start

    def _guard(self, goal, q, qd, hold: float) -> np.ndarray:
        """The goal moved towards the one that balances gravity now, by as little as it takes and
        by the same fraction on every joint, so that servos of stiffness ``servo_kp`` and damping
        ``servo_kv`` push with at most ``GUARD_FRACTION`` of the profile's effort limits (and the
        joints move within that fraction of their velocity limits) from ``q``, ``qd`` (the
        arm's state predicted at the goal's arrival) until ``hold`` seconds on (the goal is held that long: the loop
        passes the longest recent send-to-send time of ticks of its kind, ``guard_state.HoldTimes``). The arm's response to the
        held goal is predicted with all joints coupled through the mass matrix
        (``torque_guard.guarded_goal``). Without ``servo_kp`` or with ``torque_guard`` off:
        ``goal`` itself."""
        kp, kv = self.cfg.servo_kp, self.cfg.servo_kv
        if not kp or not self.cfg.torque_guard:
            return goal
        from racecli.robot_client.torque_guard import ArmState, Servo, guarded_goal

        p = self.profile
        tau = GUARD_FRACTION * np.asarray(p.limits.effort, float)
        out, kept = guarded_goal(goal, ArmState(np.asarray(q, float), np.asarray(qd, float), p), Servo(kp, kv), tau, hold,
                                 velocity_limit=GUARD_FRACTION * np.asarray(p.limits.velocity, float))
        if kept < 1.0:
            self.report.guarded += 1
        lim = p.limits
        return np.clip(out, lim.lower, lim.upper)

    def _hold(self, q, g) -> None:
        """Hold position: the setpoint the arm was last sent, once more."""
        try:
            self.robot.send_action(self.cal.to_robot(self._goal(q), g))
        except Exception:  # the robot may be gone already; nothing more can be done for it here
            pass
