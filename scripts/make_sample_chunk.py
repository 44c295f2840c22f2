"""Write sample_data/chunk_panda.json: a 16-waypoint Panda chunk at 20 Hz (a smooth reach, the arm
already moving), like one a Diffusion Policy would emit with desired joint states as actions."""

import json
import sys
from pathlib import Path

import numpy as np

dt, L = 0.05, 16
q_start = np.array([0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8])
q_goal = np.array([0.45, -0.25, -0.2, -1.85, 0.1, 1.75, 0.55])
T = 1.6  # the demonstration's reach takes 1.6 s; the chunk is its middle 0.8 s
t0 = 0.4


def reach(t):
    x = np.clip(t / T, 0, 1)
    return q_start + (q_goal - q_start) * (10 * x**3 - 15 * x**4 + 6 * x**5)


def reach_vel(t):
    x = np.clip(t / T, 0, 1)
    return (q_goal - q_start) * (30 * x**2 - 60 * x**3 + 30 * x**4) / T


doc = {
    "q0": reach(t0).round(6).tolist(),
    "qd0": reach_vel(t0).round(6).tolist(),
    "dt": dt,
    "waypoints": [reach(t0 + k * dt).round(6).tolist() for k in range(1, L + 1)],
}
out = Path(sys.argv[1] if len(sys.argv) > 1 else "sample_data/chunk_panda.json")
out.write_text(json.dumps(doc, indent=1) + "\n")
print(f"wrote {out}")
