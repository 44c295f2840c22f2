"""What `race eval sim`'s harness makes of a perfect state policy: each demonstration's own
relabelled targets (desired next states, `race relabel`) run through state-ff@1 from that
demonstration's initial state (its `seed` attribute), chunk after chunk as a policy with the
given horizons would hand them over.

    .venv/bin/python scripts/demo_replay.py STATES.hdf5 --task Can [--demos 10] [--json OUT]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np


class DemoTargets:
    """Stands in for a state policy (``PolicySampler``): the i-th chunk asked for is the
    demonstration's targets from step i * n_action_steps on (the same layout: n_obs - 1 past
    steps first), the last target repeated past its end."""

    stochastic = False
    cameras = None

    def __init__(self, actions: np.ndarray, n_obs: int = 2, horizon: int = 16, n_action_steps: int = 8):
        self.actions, self.n_obs, self.horizon, self.n_action_steps = actions, n_obs, horizon, n_action_steps
        self.calls = 0

    def reset(self):
        self.calls = 0

    def set_history(self, observations):
        pass

    def sample_chunks(self, obs=None, n=1, known=None, known_at=0):
        first = self.calls * self.n_action_steps - (self.n_obs - 1)
        self.calls += 1
        idx = np.clip(np.arange(first, first + self.horizon), 0, len(self.actions) - 1)
        return np.asarray(self.actions[idx], dtype=float)[None]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path, help="relabelled robomimic HDF5 (race relabel) with a seed per demo")
    ap.add_argument("--task", required=True)
    ap.add_argument("--demos", type=int, default=10)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)

    import h5py

    from racecli.robots import DEFAULT_MARGIN, Robot
    from racecli.sim.config import EvalConfig
    from racecli.sim.robosuite_env import env_kwargs
    from racecli.sim.rollout import SimWorld, run_episode

    # (the policy run_episode asks for chunks is the world's sampler; the config's is not loaded here)
    cfg = EvalConfig(task=args.task, methods=("state-ff@1",), episodes=args.demos, horizon=args.horizon, logs=False,
                     policy=args.dataset)
    robot = Robot.load("robosuite_panda", margin=DEFAULT_MARGIN)
    rows = []
    with h5py.File(args.dataset, "r") as f:
        names = sorted(f["data"], key=lambda k: int(k.split("_")[-1]))[: args.demos]
        for e, name in enumerate(names):
            demo = f["data"][name]
            seed, actions = int(demo.attrs["seed"]), demo["actions"][()]
            world = SimWorld(args.task, env_kwargs(args.task), robot, DemoTargets(actions))
            r = run_episode(world, "state-ff@1", e, seed, cfg)
            err = r.joint_error_sum / max(r.joint_error_n, 1)
            rows.append({"demo": name, "seed": seed, "success": bool(r.success), "duration": float(r.duration),
                         "demo_steps": int(len(actions)), "joint_error": float(err)})
            print(f"{name} (seed {seed}): {'ok' if r.success else 'fail'} {r.duration:.2f} s, "
                  f"{len(actions)} steps in the demonstration, joint error {err:.4f} rad", flush=True)
    ok = sum(r["success"] for r in rows)
    print(f"{ok} of {len(rows)} succeeded; mean joint error {np.mean([r['joint_error'] for r in rows]):.4f} rad")
    if args.json:
        args.json.write_text(json.dumps({"schema_version": 1, "args": vars(args) | {"dataset": str(args.dataset),
                                         "json": str(args.json)}, "episodes": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
