"""Episode throughput of `race eval sim` by backend and worker count (same episodes, same seeds):
local 1 worker (this process), local 2 workers (spawn pool), Ray 2 workers (a local Ray,
ray.init(num_cpus=2)). Wall time includes starting workers and loading the policy in each, as a
user's run does; the results must be identical across rows (checked).

    .venv/bin/python benchmarks/bench_parallel.py --policy runs/lift_state_policy_120 --episodes 12
    (without --policy, a tiny 5-step policy is trained on the shipped Lift demos first)
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from _policy import policy_or_tiny


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", default=None)
    ap.add_argument("--dataset", default="sample_data/lift_ph.hdf5")
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--methods", default="race")
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--no-ray", action="store_true")
    a = ap.parse_args()
    from racecli.sim.config import EvalConfig
    from racecli.sim.evaluate import evaluate

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        policy = policy_or_tiny(a.policy, a.dataset, d)
        rows = [("local", 1), ("local", 2)] + ([] if a.no_ray else [("ray", 2)])
        ref = None
        print(f"{a.episodes} episodes of {a.methods} (horizon {a.horizon:g} s)")
        print(f"{'backend':>8} {'workers':>7} | {'wall s':>7} {'episodes/s':>10} {'vs 1 worker':>11}")
        base = None
        for backend, workers in rows:
            t = time.perf_counter()
            cfg = EvalConfig(policy=policy, dataset=a.dataset, task="Lift", methods=tuple(a.methods.split(",")),
                             episodes=a.episodes, workers=workers, horizon=a.horizon, logs=False, backend=backend)
            doc = evaluate(cfg, d / f"{backend}{workers}")
            wall = time.perf_counter() - t
            if ref is None:
                ref = doc["points"]
            assert json.dumps(doc["points"]) == json.dumps(ref), "results differ between backends"
            eps = len(a.methods.split(",")) * a.episodes / wall
            base = base or eps
            print(f"{backend:>8} {workers:>7} | {wall:>7.1f} {eps:>10.3f} {eps / base:>10.2f}x")


if __name__ == "__main__":
    main()
