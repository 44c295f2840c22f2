"""Retiming speed, both solvers in the same run (medians over --reps), Panda, velocity +
acceleration + torque constraints.

- "profile": one TOPP-RA solve (controllable sets with the [0, 1] terminal set + forward pass)
  with the toppra solver (toppra's Seidel solver) and the fast solver (compiled).
- "retime_chunk": the full call, including the dense certification between gridpoints.
- "best-of-N": ranking N candidates by the size of K0 (controllability) or by the time-optimal
  duration (K0 + forward pass): looping toppra vs `best_of_n` with the fast solver (one compiled call
  for all candidates); and the smoothness proxy (eq. 2) and the chunk denoising (core.smoothing,
  all N candidates at once) for comparison.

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

from racecli.core import RetimeSettings, best_of_n, retime_chunk  # noqa: E402
from racecli.core import retime as R  # noqa: E402
from racecli.core.path import chunk_path  # noqa: E402
from racecli.core.smoothing import smooth_waypoints  # noqa: E402
from racecli.robots import Robot  # noqa: E402


def median_us(fn, reps):
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e6 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--table", action="store_true", help="Only the L x G x N table (duration ranking).")
    a = ap.parse_args()
    if a.table:
        return lxgxn_table(a.reps)
    robot = Robot.load("panda")
    rng = np.random.default_rng(0)
    rows = []
    print("panda, velocity + acceleration + torque; medians in microseconds")
    print(f"{'L':>3} {'G':>4} | {'toppra profile':>14} {'fast profile':>12} {'x':>6} | {'retime toppra':>13} {'retime fast':>11} {'x':>6}")
    for L, G in ((8, 20), (16, 50), (16, 100), (32, 50), (32, 100)):
        w, q0, qd0, dt = smooth_chunk(rng, "panda", L=L)
        path = chunk_path(w, q0, qd0, dt, robot.nq)
        grid = np.linspace(0, path.s_end, G)
        reps = a.reps if G <= 50 else max(50, a.reps // 2)
        t_tp = median_us(lambda: R.time_optimal_profile(robot, path, grid, 1.0, solver="toppra"), reps)
        t_fp = median_us(lambda: R.time_optimal_profile(robot, path, grid, 1.0, solver="fast"), reps)
        t_tr = median_us(lambda: retime_chunk(robot, w, q0, qd0, dt, RetimeSettings("toppra", G)), max(20, reps // 4))
        t_fr = median_us(lambda: retime_chunk(robot, w, q0, qd0, dt, RetimeSettings("fast", G)), reps)
        print(f"{L:>3} {G:>4} | {t_tp:>14.0f} {t_fp:>12.0f} {t_tp / t_fp:>5.0f}x | {t_tr:>13.0f} {t_fr:>11.0f} {t_tr / t_fr:>5.0f}x")
        rows.append((L, G, t_tp, t_fp, t_tr, t_fr))
    print()
    print("Best-of-N (L=16, G=50): looping toppra (K0; K0 + forward pass) vs best_of_n with the fast solver")
    print(f"{'N':>3} | {'toppra K0':>10} {'fast K0':>8} {'x':>5} | {'toppra dur':>10} {'fast dur':>8} {'x':>5} | {'smooth':>6} | "
          f"{'denoise':>7}")
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=16)
    table = []
    for N in (4, 8, 16, 32):
        cands = np.stack([w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) / 4 for _ in range(N)])
        grid = np.linspace(0, 16 * dt, 50)

        def toppra_k0():
            for c in cands:
                p = chunk_path(c, q0, qd0, dt, robot.nq)
                R.controllable_sets(R._instance(robot, p, grid), 0.0, 1.0)

        def toppra_duration():
            for c in cands:
                p = chunk_path(c, q0, qd0, dt, robot.nq)
                try:
                    R.time_optimal_profile(robot, p, grid, 1.0, solver="toppra")
                except R.ProfileError:
                    pass

        reps_t = max(10, a.reps // 10)
        t_tk = median_us(toppra_k0, reps_t)
        t_fk = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "controllability", RetimeSettings(gridpoints=50)), a.reps)
        t_td = median_us(toppra_duration, reps_t)
        t_fd = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(gridpoints=50)), a.reps)
        t_s = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt), a.reps)
        t_dn = median_us(lambda: smooth_waypoints(cands, q0, qd0, dt, 1.0), a.reps)  # core.smoothing, all N at once
        print(f"{N:>3} | {t_tk:>10.0f} {t_fk:>8.0f} {t_tk / t_fk:>4.0f}x | {t_td:>10.0f} {t_fd:>8.0f} {t_td / t_fd:>4.0f}x | {t_s:>6.0f} | "
              f"{t_dn:>7.0f}")
        table.append((N, t_tk, t_fk, t_td, t_fd, t_s))


def lxgxn_table(reps):
    """Time-optimal duration of N candidates (N = 1: one chunk): looping toppra's profile vs
    best_of_n(objective="duration") with the fast solver, for every chunk length and grid."""
    robot = Robot.load("panda")
    rng = np.random.default_rng(1)
    print("duration of N candidates: toppra loop vs fast best_of_n (N=1: time_optimal_profile); medians in us")
    print(f"{'L':>3} {'G':>4} {'N':>3} | {'toppra':>9} {'fast':>8} {'x':>5}")
    for L in (8, 16, 32):
        w, q0, qd0, dt = smooth_chunk(rng, "panda", L=L)
        for G in (20, 50, 100):
            grid = np.linspace(0, L * dt, G)
            for N in (1, 4, 16):
                cands = np.stack([w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) / 4 for _ in range(N)])
                paths = [chunk_path(c, q0, qd0, dt, robot.nq) for c in cands]

                def toppra_loop():
                    for p in paths:
                        try:
                            R.time_optimal_profile(robot, p, grid, 1.0, solver="toppra")
                        except R.ProfileError:
                            pass

                if N == 1:
                    def fast():
                        try:
                            R.time_optimal_profile(robot, paths[0], grid, 1.0)
                        except R.ProfileError:
                            pass
                else:
                    def fast():
                        best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(gridpoints=G))
                t_t = median_us(toppra_loop, max(10, reps // (5 * N)))
                t_f = median_us(fast, reps)
                print(f"{L:>3} {G:>4} {N:>3} | {t_t:>9.0f} {t_f:>8.0f} {t_t / t_f:>4.0f}x")


if __name__ == "__main__":
    main()
