"""`eval_log`: the metrics core on a run log, in one streaming pass (running sums, flat memory)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from racecli.core import consistency, controllability, smoothness, speedup_over_demo, success_rate
from racecli.io.log_reader import ChunkEvent, EpisodeEvent, JointStateEvent, LogReader, PlanEvent
from racecli.logs.config import EvalLogConfig


@dataclass(frozen=True)
class LogMetrics:
    samples: int
    chunks: int
    plans: int
    joint_error: float | None
    joint_error_source: str
    chunk_error: list
    smoothness: float | None
    controllability: float | None
    consistency: float | None
    fallback_rate: float | None
    episodes: int
    success_rate: float | None
    success_stderr: float | None
    mean_episode_duration: float | None
    sod: float | None

    def as_dict(self) -> dict:
        return asdict(self)


def _plan_q(plan: PlanEvent, t: float) -> np.ndarray:
    t = min(max(t, plan.t[0]), plan.t[-1])
    return np.array([np.interp(t, plan.t, plan.q[:, j]) for j in range(plan.q.shape[1])])


def eval_log(path: str | Path, cfg: EvalLogConfig) -> LogMetrics:
    """The paper's metrics on the run log at ``path``, read as ``cfg`` says (SOD needs
    ``cfg.demo_duration``)."""
    joint_names = cfg.robot_at(1.0).joint_names
    demo_duration = cfg.demo_duration
    reader = LogReader(path, joint_names, cfg.recover, cfg.joint_state_topic, cfg.chunk_topic)
    n_js = n_chunks = n_plans = n_fallback = 0
    err_sum, err_n, err_src = 0.0, 0, "q_des"
    idx_sum: dict[int, float] = {}
    idx_n: dict[int, int] = {}
    smooth_vals: list[float] = []
    k0_vals: list[float] = []
    cons_vals: list[float] = []
    chunk_len: dict[int, int] = {}
    plan: PlanEvent | None = None
    prev_chunk: ChunkEvent | None = None
    last_js: JointStateEvent | None = None
    ep_start: dict[int, float] = {}
    ep_dur: list[float] = []
    ep_success: list[bool] = []
    n_events = 0
    for _, ev in reader.events():
        if ev is None:
            continue
        n_events += 1
        if isinstance(ev, JointStateEvent):
            n_js += 1
            last_js = ev
            desired = ev.q_des
            if desired is None and plan is not None and plan.t[0] <= ev.t <= plan.t[-1] + 1e-9:
                desired, err_src = _plan_q(plan, ev.t), "plan"
            if desired is not None:
                e = float(np.linalg.norm(ev.q - desired))
                err_sum += e
                err_n += 1
                if plan is not None and plan.duration > 0 and plan.chunk_id in chunk_len:
                    L = chunk_len[plan.chunk_id]
                    k = int(min(L - 1, max(0, np.floor((ev.t - plan.t_start) / plan.duration * L))))
                    idx_sum[k] = idx_sum.get(k, 0.0) + e
                    idx_n[k] = idx_n.get(k, 0) + 1
        elif isinstance(ev, ChunkEvent):
            n_chunks += 1
            chunk_len[ev.id] = ev.waypoints.shape[0]
            q0, qd0 = ev.q_obs, ev.qd_obs
            if not np.all(np.isfinite(q0)) and last_js is not None:
                q0, qd0 = last_js.q, last_js.qd
            if np.all(np.isfinite(q0)):
                smooth_vals.append(smoothness(ev.waypoints, q0, qd0, ev.dt))
            if prev_chunk is not None:
                s = int(np.clip(np.floor((ev.t_obs - prev_chunk.t_ready) / prev_chunk.dt + 1e-9), 0, prev_chunk.waypoints.shape[0]))
                overlap = min(ev.waypoints.shape[0], prev_chunk.waypoints.shape[0] - s)
                N = int(np.clip(round((ev.t_ready - ev.t_obs) / ev.dt), 1, max(overlap, 1)))
                if overlap > 0:
                    cons_vals.append(consistency(ev.waypoints, prev_chunk.waypoints, s, min(N, overlap)))
            prev_chunk = ev
        elif isinstance(ev, PlanEvent):
            n_plans += 1
            plan = ev
            n_fallback += ev.status != "ok"
            k0_vals.append(controllability(ev.k0))
        elif isinstance(ev, EpisodeEvent):
            if ev.event == "start":
                ep_start[ev.episode] = ev.t
            elif ev.episode in ep_start:
                ep_dur.append(ev.t - ep_start.pop(ev.episode))
                ep_success.append(bool(ev.success))
    reader.check_topics(n_events)
    sr = success_rate(ep_success) if ep_success else None
    sod = None
    if demo_duration is not None and ep_success and any(ep_success):
        sod = speedup_over_demo([demo_duration], ep_dur, ep_success)
    n_idx = max(idx_n) + 1 if idx_n else 0
    return LogMetrics(
        samples=n_js,
        chunks=n_chunks,
        plans=n_plans,
        joint_error=err_sum / err_n if err_n else None,
        joint_error_source=err_src if err_n else "none",
        chunk_error=[idx_sum[k] / idx_n[k] if k in idx_n else None for k in range(n_idx)],
        smoothness=float(np.mean(smooth_vals)) if smooth_vals else None,
        controllability=float(np.mean(k0_vals)) if k0_vals else None,
        consistency=float(np.mean(cons_vals)) if cons_vals else None,
        fallback_rate=n_fallback / n_plans if n_plans else None,
        episodes=len(ep_dur),
        success_rate=sr.value if sr else None,
        success_stderr=sr.stderr if sr else None,
        mean_episode_duration=float(np.mean(ep_dur)) if ep_dur else None,
        sod=sod,
    )
