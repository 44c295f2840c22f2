"""RACE's planning cost inside the simulated control loop, beside simulation, camera rendering
and policy inference.

Runs episodes of each method in one process (robosuite Lift, the robosuite Panda profile,
race at 100 Hz) and splits wall time into policy inference, the executor (planning: retiming and
Best-of-N in on_chunk, plan sampling in setpoint), simulation (env.step) and, for a camera
policy, rendering its observations' frames (MuJoCo offscreen), per method: totals, per control
step and per policy call.

    .venv/bin/python benchmarks/bench_sim_overhead.py --policy out/lift_image/policy --dataset out/lift_image/demos.hdf5

    .venv/bin/python benchmarks/bench_sim_overhead.py --policy runs/lift_state_policy_120 --episodes 5
    (without --policy, a tiny 5-step policy is trained on the shipped demos first: same planning
     work per chunk, other motions)
"""

import argparse
import tempfile

from _policy import policy_or_tiny


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", default=None)
    ap.add_argument("--dataset", default="sample_data/lift_ph.hdf5")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--methods", default="state-ff@1,race,race-async")
    ap.add_argument("--delay", type=float, default=0.1)
    ap.add_argument("--smoothing", type=float, default=0.0, help="race's chunk smoothing strength")
    ap.add_argument("--lookahead", type=int, default=0)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from racecli.learn.policy_adapter import PolicySampler
    from racecli.robots import Robot
    from racecli.sim.config import EvalConfig
    from racecli.sim.robosuite_env import env_kwargs
    from racecli.sim.rollout import SimWorld, run_episode

    with tempfile.TemporaryDirectory() as d:
        policy = policy_or_tiny(a.policy, a.dataset, d)
        world = SimWorld("Lift", env_kwargs("Lift"), Robot.load("robosuite_panda"), PolicySampler(policy))
        # warm-up (not timed): the first chunk validates the compiled RNEA against pinocchio and loads
        # the compiled functions from numba's cache (~1 s once per process)
        run_episode(world, "race", 0, 999, EvalConfig(policy=policy, horizon=1.0))
        print(f"Lift, {a.episodes} episodes per method, delay {a.delay:g} s for the async method, smoothing {a.smoothing:g}, "
              f"look-ahead {a.lookahead}; seconds of wall time")
        print(f"{'method':>11} | {'steps':>5} {'calls':>5} | {'sim':>6} {'plan':>6} {'render':>6} {'infer':>6} s | "
              f"{'plan/step':>9} {'render/call':>11} {'infer/call':>10}")
        for m in a.methods.split(","):
            tm: dict = {}
            cfg = EvalConfig(policy=policy, methods=(m,), delay=a.delay if m.endswith("async") else 0.0,
                             smoothing=a.smoothing, lookahead=a.lookahead)
            for e in range(a.episodes):
                run_episode(world, m, e, 1000 + e, cfg, timers=tm)
            steps, calls, render = tm["steps"], max(tm.get("calls", 1), 1), tm.get("rendering", 0.0)
            print(f"{m:>11} | {steps:>5} {calls:>5} | {tm['simulation']:>6.2f} {tm['planning']:>6.2f} {render:>6.2f} "
                  f"{tm['inference']:>6.2f} s | {1e6 * tm['planning'] / max(steps, 1):>7.0f}us "
                  f"{1e3 * render / calls:>9.1f}ms {1e3 * tm['inference'] / calls:>8.1f}ms")


if __name__ == "__main__":
    main()
