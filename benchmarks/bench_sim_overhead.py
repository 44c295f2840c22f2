"""RACE's planning cost inside the simulated control loop, as a share of simulation time.

Runs episodes of each method in one process (robosuite Lift, the robosuite Panda profile,
race at 100 Hz) and splits wall time into policy inference, the executor (planning: retiming and
Best-of-N in on_chunk, plan sampling in setpoint) and simulation (env.step), per method.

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
        print(f"{'method':>11} | {'steps':>6} {'sim s':>7} {'planning s':>10} {'inference s':>11} | {'planning/sim':>12} {'per step us':>11}")
        for m in a.methods.split(","):
            tm: dict = {}
            cfg = EvalConfig(policy=policy, methods=(m,), delay=a.delay if m.endswith("async") else 0.0,
                             smoothing=a.smoothing, lookahead=a.lookahead)
            for e in range(a.episodes):
                run_episode(world, m, e, 1000 + e, cfg, timers=tm)
            steps = tm["steps"]
            print(f"{m:>11} | {steps:>6} {tm['simulation']:>7.2f} {tm['planning']:>10.2f} {tm['inference']:>11.2f} | "
                  f"{tm['planning'] / tm['simulation']:>11.1%} {1e6 * tm['planning'] / max(steps, 1):>11.0f}")


if __name__ == "__main__":
    main()
