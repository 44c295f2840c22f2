"""One simulated episode: a policy, an executor (racecli.runtime), robosuite, simulation time.

Inference delay is simulated in simulation time: a chunk inferred from the observation at t_obs
becomes available at t_obs + delay, whatever this machine's speed.

The same for every method, so that none is favoured:
- **time** is the simulator's (robosuite runs ``int(control_timestep / 0.002)`` physics steps per
  control step: at 40 Hz 24 ms, not 25 ms); episode durations and the horizon are in it;
- every method that sends joint states (state-ff, race) runs, and has its success checked, at
  ``CONTROL_HZ``; a baseline holds each waypoint for its duration at its speed-up. action-ff sends
  robosuite's OSC deltas, which act per control step, so it runs at k x 20 Hz (its k x is then
  the simulator's: 2.08x at 40 Hz, 4.17x at 80 Hz);
- the **gripper** moves at the demonstrations' rate times the method's speed-up (k for the
  baselines, the running plan's for race), whatever the control rate (robosuite moves its command
  a fixed step per control step; §3.1 speeds the gripper up for every method alike);
- **joint error** is against the reference at that time: race's plan, or for a baseline the line
  from the waypoint it left to the one it is approaching, at the time it is due there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from racecli.datasets.images import feature_of, to_policy_image
from racecli.sim.robosuite_env import make_env, reset_env

POLICY_DT = 0.05  # s between a policy's actions (robomimic's 20 Hz)
KP = 1000.0  # joint position gains (fixed impedance, critically damped)
CONTROL_HZ = 100.0  # the control and success-check rate of every method that sends joint states
GRIPPER_RATE = 4.0  # per s: robosuite's Panda gripper command moves 0.2 per control step at the demos' 20 Hz


@dataclass
class SimWorld:
    """What a worker holds across episodes: the task's environment settings, the planner's robot,
    the policies (state and command targets) and the environments made so far (by control rate)."""

    task: str
    env_kwargs: dict
    robot: object
    sampler: object | None = None  # state-target policy (PolicySampler)
    command_sampler: object | None = None  # command-target policy, for action-ff methods
    envs: dict = field(default_factory=dict)
    cameras: dict = field(default_factory=dict)  # id(sampler) -> its SceneCameras (None: a state-only policy)

    def cameras_for(self, sampler):
        """The renderer of the cameras ``sampler``'s policy sees, or None."""
        key = id(sampler)
        if key not in self.cameras:
            spec = getattr(sampler, "cameras", None)
            if spec is not None and spec.names:
                from racecli.sim.cameras import SceneCameras

                self.cameras[key] = SceneCameras(spec)
            else:
                self.cameras[key] = None
        return self.cameras[key]


@dataclass
class EpisodeResult:
    method: str
    episode: int
    seed: int
    success: bool
    duration: float
    joint_error_sum: float = 0.0
    joint_error_n: int = 0
    chunk_error_sum: dict = field(default_factory=dict)
    chunk_error_n: dict = field(default_factory=dict)
    smoothness: list = field(default_factory=list)
    controllability: list = field(default_factory=list)
    consistency: list = field(default_factory=list)
    plans: int = 0
    fallbacks: int = 0
    deferred: int = 0  # look-ahead take-overs declined (the running plan went on)
    smoothing_shift: list = field(default_factory=list)  # per race chunk: max |smoothed - sampled| (rad)
    fallback_kinds: dict = field(default_factory=dict)  # core.retime.FALLBACK_KINDS -> count
    stale: list = field(default_factory=list)  # per asynchronous take-over: waypoints passed during inference
    inference_calls: int = 0


def joint_position_kwargs(base: dict, control_hz: float) -> dict:
    import copy

    kw = copy.deepcopy(base)
    right = kw["controller_configs"]["body_parts"]["right"]
    right.update({"type": "JOINT_POSITION", "input_type": "absolute", "kp": KP, "damping_ratio": 1.0,
                  "impedance_mode": "fixed", "interpolation": None, "input_max": 1, "input_min": -1,
                  "output_max": 0.05, "output_min": -0.05, "kp_limits": [0, 100000], "damping_ratio_limits": [0, 10],
                  "qpos_limits": None, "ramp_ratio": 0.2})
    kw["control_freq"] = control_hz
    return kw


def osc_kwargs(base: dict, control_hz: float) -> dict:
    import copy

    kw = copy.deepcopy(base)
    kw["control_freq"] = control_hz
    return kw


def policy_obs(o) -> dict:
    return {"observation.state": np.concatenate([o["robot0_joint_pos"], o["robot0_gripper_qpos"]]),
            "observation.environment_state": np.asarray(o["object-state"])}


def _sim_state(env, cams) -> np.ndarray | None:
    return np.array(env.sim.get_state().flatten()) if cams is not None else None


def _with_images(env, cams, entry) -> dict:
    """The observation of a history entry, with the camera frames of its state for a camera policy."""
    _, obs, state = entry
    if cams is None:
        return obs
    return {**obs, **{feature_of(c): to_policy_image(im) for c, im in cams.frames_of(env, state).items()}}


def run_episode(world: SimWorld, spec: str, episode: int, seed: int, cfg, log=None, timers: dict | None = None,
                recorder=None) -> EpisodeResult:
    """One episode of method ``spec`` from the initial state ``seed``, with the settings of ``cfg``
    (an :class:`~racecli.sim.config.EvalConfig`: delay, Best-of-N, horizon, look-ahead, smoothing,
    ablations). ``log``: a RaceLogWriter; ``timers`` (optional): seconds spent in policy inference,
    in the executor (planning: on_chunk and setpoint) and in simulation (env.step) are added to it,
    and the control steps to ``steps``; ``recorder`` (an ``io.video.FrameRecorder``): frames of the
    episode, rendered offscreen."""
    import time

    task, env_kwargs_base, robot, env_cache = world.task, world.env_kwargs, world.robot, world.envs
    delay, n_candidates, horizon_s, dt = cfg.delay, cfg.n_candidates, cfg.horizon, POLICY_DT
    use_tts, use_topp, tts_objective = cfg.tts, cfg.topp, cfg.tts_objective
    lookahead, smoothing = cfg.lookahead, cfg.smoothing

    clock = time.perf_counter
    tm = timers if timers is not None else {}
    for k in ("inference", "planning", "simulation"):
        tm.setdefault(k, 0.0)
    from racecli.core import consistency as consistency_metric
    from racecli.core import smoothness as smoothness_metric
    from racecli.io.log_schema import ChunkEvent
    from racecli.runtime.executors import DEFERRED, PolicyChunk, make_executor

    ex = make_executor(spec, dt, robot=robot, best_of=tts_objective if use_tts else None, use_topp=use_topp,
                       lookahead=lookahead, smoothing=smoothing)
    states = ex.uses_states
    sampler = world.sampler if states else world.command_sampler
    hz = CONTROL_HZ if states else ex.control_hz
    key = (states, hz)
    if key not in env_cache:
        kw = joint_position_kwargs(env_kwargs_base, hz) if states else osc_kwargs(env_kwargs_base, hz)
        env_cache[key] = make_env(task, kw)
    env = env_cache[key]
    obs = reset_env(env, seed)
    t_sim0 = float(env.sim.data.time)
    pace = _pace_gripper(env, ex)
    sampler.reset()
    if getattr(sampler, "reseed", None):
        sampler.reseed(seed)
    h = 1.0 / hz
    t = 0.0
    res = EpisodeResult(spec, episode, seed, False, horizon_s)
    cams = world.cameras_for(sampler)
    # (t, observation, simulator state): a camera policy's frames are rendered from the recorded
    # state when an observation is used (the simulation itself is never touched)
    history = [(0.0, policy_obs(obs), _sim_state(env, cams))]
    pending: PolicyChunk | None = None
    prev_chunk: PolicyChunk | None = None
    kd = 2.0 * np.sqrt(KP)
    T_a = None
    if log is not None:
        log.episode(episode, "start", 0.0)
    if recorder is not None:
        recorder.capture(env, 0.0)
    t_sim = 0.0
    ref = _Reference()
    while t_sim < horizon_s - 1e-9:
        q = np.array(obs["robot0_joint_pos"])
        qd = np.array(obs["robot0_joint_vel"])
        if ex.wants_inference(t, pending is not None):
            t_prev = t - dt / max(ex.pace, 1e-6)
            prev = min(history, key=lambda p: abs(p[0] - t_prev))
            c0 = clock()
            # only the observations the policy keeps (its last n_obs_steps) are rendered
            seen = [_with_images(env, cams, p) for p in [prev, history[-1]][-max(1, sampler.n_obs):]]
            tm["rendering"] = tm.get("rendering", 0.0) + clock() - c0
            sampler.set_history(seen)
            n = n_candidates if (ex.wants_candidates and sampler.stochastic) else 1
            c0 = clock()
            known = ex.unexecuted(t) if ex.inpaints else None
            # (n, horizon, dim); inpainting: the running chunk's rest fixed from the current step on
            raw = sampler.sample_chunks(None, n, known=known, known_at=sampler.n_obs - 1)
            tm["inference"] += clock() - c0
            tm["calls"] = tm.get("calls", 0) + 1
            res.inference_calls += 1
            start = sampler.n_obs - 1
            T_a = sampler.n_action_steps
            acts = raw[:, start : start + T_a]
            nq = robot.nq
            wps = acts[0, :, :nq] if states else acts[0]
            grip = acts[0, :, -1]
            cands = acts[:, :, :nq] if n > 1 else None
            ahead = raw[:, start + T_a : start + T_a + ex.lookahead, :nq] if (states and ex.lookahead) else None
            pending = PolicyChunk(wps, grip, t, t + delay, cands, acts[:, :, -1] if n > 1 else None,
                            ahead[0] if ahead is not None else None, ahead if (ahead is not None and n > 1) else None)
            if log is not None:
                log.chunk(ChunkEvent(res.inference_calls - 1, t, t + delay, ex.step_dt(), q, qd,
                                     wps if states else np.zeros((T_a, nq)), gripper=grip, n_candidates=n))
        if pending is not None and t >= pending.t_ready - 1e-9:
            c0 = clock()
            outcome = ex.on_chunk(pending, q, qd)
            tm["planning"] += clock() - c0
            if outcome == DEFERRED:  # look-ahead: the running plan goes on
                res.deferred += 1
            else:
                chunk = ex.chunk
                plan = ex.last_plan
                if states:
                    q_ref = plan.path.q0 if plan is not None else q
                    qd_ref = plan.path.qd0 if plan is not None else qd
                    res.smoothness.append(smoothness_metric(chunk.waypoints, q_ref, qd_ref, dt))
                if ex.retimes:
                    res.plans += 1
                    res.fallbacks += not plan.ok
                    if not plan.ok:
                        res.fallback_kinds[plan.fallback_kind] = res.fallback_kinds.get(plan.fallback_kind, 0) + 1
                    if ex.asynchronous:
                        res.stale.append(ex.plan_offset)
                    res.controllability.append(plan.k0_size)
                    if ex.last_smoothing_shift is not None:
                        res.smoothing_shift.append(ex.last_smoothing_shift)
                    if log is not None:
                        log.plan(ex.chunk_id, t, plan, hz=50)
                if prev_chunk is not None and ex.asynchronous and states:
                    s_idx = int(np.floor((pending.t_obs - prev_chunk.t_ready) / dt + 1e-9))
                    s_idx = min(max(s_idx, 0), len(prev_chunk.waypoints))
                    overlap = min(len(chunk.waypoints), len(prev_chunk.waypoints) - s_idx)
                    N = max(1, min(overlap, int(round(delay / dt)) or 1))
                    if overlap > 0:
                        res.consistency.append(consistency_metric(chunk.waypoints, prev_chunk.waypoints, s_idx, N))
                prev_chunk = chunk
            pending = None
        if ex.chunk is None:
            action = np.concatenate([q, [-1.0]]) if states else np.zeros(env.action_dim)
            sp = None
        else:
            c0 = clock()
            sp = ex.setpoint(t, q, qd)
            tm["planning"] += clock() - c0
            if states:
                target = sp.q
                if sp.qd is not None:  # velocity and acceleration feed-forward through the position target
                    target = sp.q + (kd * sp.qd + (sp.qdd if sp.qdd is not None else 0.0)) / KP
                action = np.concatenate([target, [1.0 if sp.gripper > 0 else -1.0]])
            else:
                action = np.asarray(sp.q, dtype=float).copy()
        if sp is not None and states:
            e = float(np.linalg.norm(q - (sp.q if ex.continuous_reference else ref.at(ex, t, q))))
            res.joint_error_sum += e
            res.joint_error_n += 1
            res.chunk_error_sum[sp.index] = res.chunk_error_sum.get(sp.index, 0.0) + e
            res.chunk_error_n[sp.index] = res.chunk_error_n.get(sp.index, 0) + 1
        if log is not None:
            log.joint_state(t, q, qd, q_des=sp.q if (sp is not None and states) else None, gripper=float(obs["robot0_gripper_qpos"][0]))
        c0 = clock()
        pace()
        obs, _, _, _ = env.step(action)
        tm["simulation"] += clock() - c0
        tm["steps"] = tm.get("steps", 0) + 1
        t = round(t + h, 9)
        t_sim = round(float(env.sim.data.time) - t_sim0, 9)
        if recorder is not None:
            recorder.capture(env, t)
        history.append((t, policy_obs(obs), _sim_state(env, cams)))
        if len(history) > 200:
            history = history[-200:]
        if env._check_success():
            res.success = True
            res.duration = t_sim
            if recorder is not None:
                recorder.capture(env, t, last=True)  # the moment of success is on the video
            break
    if log is not None:
        log.episode(episode, "end", t, success=res.success)
    return res


def _pace_gripper(env, ex):
    """Make the gripper move at ``GRIPPER_RATE`` times the executor's speed-up (its ``pace``) per
    second of simulation, whatever the control rate; returns the function that updates it before
    each control step. (robosuite's Panda gripper moves its command 0.2 per control step.)"""
    gripper = env.robots[0].gripper["right"]
    step_s = int(env.control_timestep / env.model_timestep) * env.model_timestep
    size = [GRIPPER_RATE * step_s]

    def format_action(action):
        gripper.current_action = np.clip(gripper.current_action + np.array([-1.0, 1.0]) * size[0] * np.sign(action),
                                         -1.0, 1.0)
        return gripper.current_action

    if hasattr(gripper, "current_action"):
        gripper.format_action = format_action

    def update():
        size[0] = GRIPPER_RATE * max(ex.pace, 0.0) * step_s

    return update


class _Reference:
    """A baseline's time-aligned reference: at time t, the point on the line from the waypoint it
    left to the one it approaches, at the fraction of that waypoint's duration gone by (the
    first waypoint of a chunk starts from where the previous reference was when it took over)."""

    def __init__(self):
        self.chunk_id, self.start, self.last = None, None, None

    def at(self, ex, t: float, q) -> np.ndarray:
        w = np.asarray(ex.chunk.waypoints, float)
        if ex.chunk_id != self.chunk_id:
            self.chunk_id = ex.chunk_id
            self.start = self.last if self.last is not None else np.asarray(q, float)
        x = ex.offset + (t - ex.t_start) / ex.step_dt()  # waypoints gone by (setpoint approaches w[floor(x)])
        if x >= len(w):
            out = w[-1]
        else:
            k = min(max(int(np.floor(x + 1e-9)), ex.offset), len(w) - 1)
            prev = w[k - 1] if k > ex.offset else self.start
            out = prev + (w[k] - prev) * min(max(x - k, 0.0), 1.0)
        self.last = out
        return out
