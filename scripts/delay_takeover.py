"""What an inference delay does to race at each take-over: simulated episodes (the same harness
and seeded initial states as `race eval sim`, one process) with the executor watched at every
chunk it is handed. Writes one JSON and prints a table per method.

    .venv/bin/python scripts/delay_takeover.py --policy sample_data/lift_policy --task Lift \\
        --points race:0:20,race-async:0.1:20,race:0.1:10 --smoothing 3 --lookahead 7 \\
        --out runs/takeover.json

Per take-over (a chunk the executor ran):
- *stale*: leading waypoints of the chunk the arm had already passed when it arrived (the
  executor drops them; ``Race.plan_offset``), and how many of the chunk's own waypoints were left;
- *start speed*: the path speed sdot_0 the plan starts at (1 = the state's velocity along the
  chunk as the paper starts; race-async carries the running plan's speed over);
- *K0 top*: the top of the plan's initial controllable set (sdot_0^2 the chunk could start with);
- *fallback* and its reason; *deferred*: take-overs the look-ahead declined (the running plan
  went on);
Per episode: *waiting*, the share of the episode the arm spent past the end of its plan (holding
its last waypoint, waiting for a chunk), and *speed-up*, nominal over planned duration of the
executed plans.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
from collections import Counter
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _reason(text: str) -> str:
    """A fallback's reason without its numbers, to count alike ones together."""
    text = re.sub(r"^from path speed [^:]*: ", "", text)
    return text.split(";")[0].split(":")[0].split(" (")[0].strip()


class Watch:
    """Wraps an executor: records each take-over and, at each control tick, whether the arm is past
    its plan's end."""

    def __init__(self, ex, record):
        self._ex, self._rec = ex, record

    def __getattr__(self, name):
        return getattr(self._ex, name)

    def on_chunk(self, chunk, q, qd, accept=None):
        from racecli.runtime.executors import DEFERRED

        ex = self._ex
        sigma = ex._start_speed(ex._reference(chunk.t_ready, q, qd)[2]) if ex.plan is not None else None
        out = ex.on_chunk(chunk, q, qd, accept)
        if out == DEFERRED:
            self._rec["deferred"] += 1
        elif getattr(ex, "retimes", False) and ex.plan is not None:
            p = ex.plan
            L = len(ex.chunk.waypoints)
            self._rec["takeovers"].append({
                "t": float(ex.t_start), "stale": int(ex.plan_offset), "left": int(L - ex.plan_offset),
                "start_speed": None if sigma is None else float(sigma), "ok": bool(p.ok),
                "reason": _reason(p.reason) if not p.ok else "",
                "k0_top": float(p.k0[1]) if np.isfinite(p.k0[1]) else None,
                "speedup": float(p.nominal_duration / p.duration) if p.duration > 0 else None})
        return out

    def setpoint(self, t, q, qd):
        ex = self._ex
        self._rec["ticks"] += 1
        if ex.plan is not None and t - ex.t_start > ex.plan.duration + 1e-9:
            self._rec["waiting_ticks"] += 1
        return ex.setpoint(t, q, qd)


def run(args) -> dict:
    import racecli.runtime.executors as E
    from racecli.sim import evaluate
    from racecli.sim.config import EvalConfig
    from racecli.sim.rollout import CONTROL_HZ, run_episode

    made = E.make_executor
    out = {"schema_version": 1, "args": vars(args) | {"policy": str(args.policy), "out": str(args.out)}, "points": []}
    for method, delay, n in args.points:
        cfg = EvalConfig(policy=args.policy, task=args.task, methods=(method,), episodes=n, delay=delay,
                         seed=args.seed, lookahead=args.lookahead, smoothing=args.smoothing, horizon=args.horizon,
                         logs=False)
        evaluate._init_worker(cfg)
        world = evaluate._WORKER["world"]
        episodes = []
        t0 = time.perf_counter()
        for e in range(n):
            rec = {"takeovers": [], "deferred": 0, "ticks": 0, "waiting_ticks": 0}

            def watched(*a, _rec=rec, **k):
                return Watch(made(*a, **k), _rec)

            E.make_executor = watched
            try:
                r = run_episode(world, method, e, cfg.seed * 100_003 + e, cfg)
            finally:
                E.make_executor = made
            rec.update({"episode": e, "success": bool(r.success), "duration": float(r.duration),
                        "inference_calls": int(r.inference_calls)})
            episodes.append(rec)
            print(f"{method} delay {delay}: episode {e} {'ok' if r.success else 'fail'} {r.duration:.2f} s "
                  f"({len(rec['takeovers'])} take-overs, {rec['deferred']} deferred)", flush=True)
        out["points"].append({"method": method, "delay": delay, "control_hz": CONTROL_HZ, "episodes": episodes,
                              "wall_s": time.perf_counter() - t0, "summary": summarize(episodes)})
    return out


def summarize(episodes: list) -> dict:
    tk = [t for e in episodes for t in e["takeovers"]]
    ok = [e for e in episodes if e["success"]]
    reasons = Counter(t["reason"] for t in tk if not t["ok"])
    med = lambda xs: float(np.median(xs)) if len(xs) else None  # noqa: E731
    return {
        "episodes": len(episodes), "sr": len(ok) / len(episodes),
        "mean_success_duration": float(np.mean([e["duration"] for e in ok])) if ok else None,
        "takeovers_per_episode": len(tk) / len(episodes),
        "deferred_per_episode": sum(e["deferred"] for e in episodes) / len(episodes),
        "stale_mean": float(np.mean([t["stale"] for t in tk])) if tk else None,
        "left_mean": float(np.mean([t["left"] for t in tk])) if tk else None,
        "start_speed_median": med([t["start_speed"] for t in tk if t["start_speed"] is not None]),
        "k0_top_median": med([t["k0_top"] for t in tk if t["k0_top"] is not None]),
        "fallback_rate": sum(not t["ok"] for t in tk) / len(tk) if tk else None,
        "fallback_reasons": dict(reasons.most_common()),
        "plan_speedup_median": med([t["speedup"] for t in tk if t["speedup"] is not None]),
        "waiting_share": sum(e["waiting_ticks"] for e in episodes) / max(1, sum(e["ticks"] for e in episodes)),
    }


def table(out: dict) -> str:
    rows = [("method", "delay", "SR", "s to success", "take-overs", "deferred", "stale", "left", "sdot0", "K0 top",
             "fallback", "plan x", "waiting")]
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    for p in out["points"]:
        s = p["summary"]
        rows.append((p["method"], f"{p['delay']:g}", f(s["sr"]), f(s["mean_success_duration"], 3),
                     f(s["takeovers_per_episode"], 1), f(s["deferred_per_episode"], 1), f(s["stale_mean"]),
                     f(s["left_mean"]), f(s["start_speed_median"]), f(s["k0_top_median"]), f(s["fallback_rate"]),
                     f(s["plan_speedup_median"]), f(s["waiting_share"])))
    lines = ["| " + " | ".join(r) + " |" for r in rows]
    lines.insert(1, "|" + "---|" * len(rows[0]))
    for p in out["points"]:
        if p["summary"]["fallback_reasons"]:
            lines.append(f"\n{p['method']} delay {p['delay']:g} fallback reasons: " +
                         "; ".join(f"{k} ({v})" for k, v in p["summary"]["fallback_reasons"].items()))
    return "\n".join(lines)


def _points(text: str) -> list:
    out = []
    for item in text.split(","):
        method, delay, episodes = item.split(":")
        out.append((method, float(delay), int(episodes)))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", type=Path, required=True)
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--points", type=_points, default=_points("race:0:20,race-async:0.1:20"),
                    help="METHOD:DELAY:EPISODES,... (episodes 0.. of each, seeded as race eval sim seeds them)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--smoothing", type=float, default=3.0)
    ap.add_argument("--lookahead", type=int, default=7)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    out = run(a)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    print(table(out))


if __name__ == "__main__":
    main()
