"""A synthetic run log: a closed-loop reaching "policy" executed with RACE's runtime pieces.

No robot or simulator is needed: the policy follows a minimum-jerk reference by phase (estimated
from the measured joint state), emits 16-waypoint chunks (``n_candidates`` noisy samples, the
smoothest selected with Best-of-N), inference takes ``delay`` seconds while the previous plan keeps
running, each chunk is retimed from the measured state when it takes over, and a second-order
tracking controller follows the plan at ``hz``. Everything is written with ``RaceLogWriter``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from racecli.core import best_of_n, retime_chunk
from racecli.core.handoff import discard_count
from racecli.io.race_log import ChunkEvent, RaceLogWriter


def _min_jerk(a, b, T, t):
    x = np.clip(t / T, 0.0, 1.0)[..., None]
    return a + (b - a) * (10 * x**3 - 15 * x**4 + 6 * x**5)


@dataclass(frozen=True)
class SyntheticRun:
    """The synthetic run's settings: ``episodes`` reaches of ``demo_duration`` s (the demo's pace),
    chunks of ``chunk_len`` waypoints ``dt`` s apart, inference ``delay`` s, control at ``hz``,
    ``n_candidates`` samples per chunk with random-walk ``noise`` (rad), all from ``seed``."""

    episodes: int = 2
    chunk_len: int = 16
    dt: float = 0.05
    delay: float = 0.1
    hz: float = 100.0
    n_candidates: int = 4
    noise: float = 0.001
    demo_duration: float = 3.0
    seed: int = 0


def synthesize_run(path: str | Path, robot, home, run: SyntheticRun = SyntheticRun(), overwrite: bool = False) -> Path:
    """Write the synthetic run log of ``robot`` reaching from ``home`` (n,) rad to ``path``."""
    episodes, chunk_len, dt, delay, hz = run.episodes, run.chunk_len, run.dt, run.delay, run.hz
    n_candidates, noise, demo_duration, seed = run.n_candidates, run.noise, run.demo_duration, run.seed
    rng = np.random.default_rng(seed)
    home = np.asarray(home, dtype=float)
    n = robot.nq
    h = 1.0 / hz
    kp, kd = 400.0, 40.0
    t = 0.0
    chunk_id = 0
    meta = {"synthetic": asdict(run)}
    with RaceLogWriter(path, robot.name, robot.joint_names, overwrite=overwrite, extra_metadata=meta, keep_on_error=False) as log:
        for ep in range(episodes):
            goal = np.clip(home + rng.uniform(-0.35, 0.35, n), robot.lower_limit + 0.1, robot.upper_limit - 0.1)
            phases = np.arange(0.0, demo_duration + 1e-9, 0.01)
            ref = _min_jerk(home, goal, demo_duration, phases)
            q, qd = home.copy(), np.zeros(n)
            log.episode(ep, "start", t)
            t_ep = t
            plan, plan_t0 = None, t
            t_next_ready, t_obs = t + delay, t
            obs_q, obs_qd = q.copy(), qd.copy()
            while True:
                if t >= t_next_ready - 1e-12:
                    # the chunk inferred from the observation at t_obs becomes ready now
                    p_obs = phases[int(np.argmin(np.linalg.norm(ref - obs_q, axis=1)))]
                    base = _min_jerk(home, goal, demo_duration, p_obs + dt * np.arange(1, chunk_len + 1))
                    cands = base[None] + rng.normal(0, noise, (n_candidates, chunk_len, n)).cumsum(axis=1) / np.sqrt(chunk_len)
                    sel = best_of_n(robot, cands, q, qd, dt).index if n_candidates > 1 else 0
                    w = cands[sel]
                    # discard waypoints the arm has already passed (it runs faster than the nominal rate)
                    k = discard_count(w, q, t_obs, t, dt, "nearest")
                    log.chunk(ChunkEvent(chunk_id, t_obs, t, dt, obs_q, obs_qd, w, n_candidates=n_candidates, selected=sel,
                                         candidates=cands if n_candidates > 1 else None, discarded=k))
                    w_exec = w[k:]
                    plan, plan_t0 = retime_chunk(robot, w_exec, q, qd, dt), t
                    log.plan(chunk_id, t, plan)
                    chunk_id += 1
                    t_obs, obs_q, obs_qd = t, q.copy(), qd.copy()
                    t_next_ready = t + delay
                if plan is not None:
                    q_des, qd_des, qdd_des = (a[0] for a in plan.sample(np.array([t - plan_t0])))
                else:
                    q_des, qd_des, qdd_des = q.copy(), np.zeros(n), np.zeros(n)
                log.joint_state(t, q, qd, q_des=q_des)
                qdd = qdd_des + kp * (q_des - q) + kd * (qd_des - qd)
                qd = qd + h * qdd
                q = q + h * qd
                t = round(t + h, 9)
                done = np.linalg.norm(q - goal) < 5e-3 and np.linalg.norm(qd) < 0.05
                if done or t - t_ep > 3 * demo_duration:
                    break
            log.joint_state(t, q, qd, q_des=q_des)
            log.episode(ep, "end", t, success=bool(done))
            t = round(t + 0.5, 9)
    return Path(path)
