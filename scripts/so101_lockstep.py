"""How good is an SO-101 policy on its own? Lock-step episodes on the simulated SO-101: the
simulation advances one frame (1/fps) per action, the policy runs in process and its chunk is
executed as lerobot's synchronous `lerobot-record --policy` would (n_action_steps actions, then
the next chunk), so neither inference time nor a client's scheduling plays any part.

    .venv/bin/python scripts/so101_lockstep.py --policy DIR --seeds 100-109 [--camera-height 48]

Prints one line per episode and the success rate; ``--json`` for a summary document.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def seeds_of(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def episode(sampler, seed: int, limit_s: float, camera_height: int) -> dict:
    from racecli.datasets.images import to_policy_image
    from racecli.sim.so101_record import FPS, make_sim_robot

    robot = make_sim_robot(seed, realtime=False, camera_height=camera_height)
    robot.connect()
    try:
        robot.reset(seed)
        names = list(robot.action_features)
        sampler.reset()
        queue: list[np.ndarray] = []
        for _ in range(int(round(limit_s * FPS))):
            if robot.sim.task.success:
                break
            obs = robot.get_observation()
            if not queue:
                po = {"observation.state": np.array([obs[n] for n in names], np.float32)}
                if camera_height:
                    po["observation.images.front"] = to_policy_image(obs["front"])
                chunk = sampler.sample_chunks(po, 1)[0]
                queue = list(chunk[: sampler.n_action_steps])
            a = queue.pop(0)
            robot.send_action(dict(zip(names, map(float, a))))
        st = robot.sim.task.success_time
        return {"seed": seed, "success": st is not None, "time": st}
    finally:
        robot.disconnect()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", required=True)
    ap.add_argument("--seeds", default="100-109")
    ap.add_argument("--limit", type=float, default=30.0)
    ap.add_argument("--camera-height", type=int, default=48)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from racecli.learn.policy_adapter import PolicySampler

    sampler = PolicySampler(a.policy, seed=0)
    rows = []
    for seed in seeds_of(a.seeds):
        t0 = time.time()
        r = episode(sampler, seed, a.limit, a.camera_height)
        rows.append(r)
        if not a.json:
            print(f"seed {seed:4d} success {r['success']!s:5s} t {r['time']} wall {time.time() - t0:.1f}", flush=True)
    k = sum(r["success"] for r in rows)
    times = [r["time"] for r in rows if r["success"]]
    doc = {"policy": a.policy, "episodes": len(rows), "successes": k, "sr": k / len(rows),
           "time_to_success_mean": float(np.mean(times)) if times else None, "rows": rows}
    print(json.dumps(doc) if a.json else f"success {k}/{len(rows)}; mean time to success "
          f"{doc['time_to_success_mean']}")


if __name__ == "__main__":
    main()
