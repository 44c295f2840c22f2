"""Retiming speed: race's retime_chunk (TOPP-RA + certification between gridpoints) against a plain
toppra ``compute_trajectory`` on the same problem, in the same run. Prints medians and the ratio.

    .venv/bin/python benchmarks/bench_retime.py [--reps 200]
"""

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import smooth_chunk  # noqa: E402

from racecli.core import best_of_n, retime_chunk  # noqa: E402
from racecli.core import retime as R  # noqa: E402
from racecli.core.path import chunk_path  # noqa: E402
from racecli.robots import Robot  # noqa: E402


def median_us(fn, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e6 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=200)
    a = ap.parse_args()
    robot = Robot.load("panda")
    rng = np.random.default_rng(0)
    chunks = [smooth_chunk(rng, "panda", L=16) for _ in range(a.reps)]
    it = iter(range(10**9))

    def race_one():
        w, q0, qd0, dt = chunks[next(it) % len(chunks)]
        retime_chunk(robot, w, q0, qd0, dt, gridpoints=50)

    def toppra_one():
        w, q0, qd0, dt = chunks[next(it) % len(chunks)]
        path = chunk_path(w, q0, qd0, dt, robot.nq)
        R._instance(robot, path, np.linspace(0, path.s_end, 50)).compute_trajectory(1.0, 0.0)

    race_one(), toppra_one()  # warm up imports
    t_race = median_us(race_one, a.reps)
    t_toppra = median_us(toppra_one, a.reps)
    cands = np.stack([chunks[0][0] + 0.01 * rng.normal(size=chunks[0][0].shape) for _ in range(16)])
    w, q0, qd0, dt = chunks[0]
    t_bon = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt), max(20, a.reps // 10))
    print("panda, 16 waypoints, 50 gridpoints, velocity + acceleration + torque")
    print(f"toppra compute_trajectory (point terminal velocity): {t_toppra:9.0f} us (median of {a.reps})")
    print(f"race retime_chunk (interval terminal set, certified): {t_race:9.0f} us  ratio race/toppra = {t_race / t_toppra:.2f}")
    print(f"race best_of_n(16 candidates, smoothness):            {t_bon:9.0f} us")


if __name__ == "__main__":
    main()
