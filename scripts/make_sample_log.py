"""Write sample_data/run_panda.mcap: a synthetic 2-episode Panda run in the race log format."""

import sys

import numpy as np

from racecli.logs.synthetic import SyntheticRun, synthesize_run
from racecli.robots import Robot

out = sys.argv[1] if len(sys.argv) > 1 else "sample_data/run_panda.mcap"
robot = Robot.load("panda")
home = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7])
synthesize_run(out, robot, home, SyntheticRun(episodes=2, seed=0), overwrite=True)
print(f"wrote {out}")
