"""Retiming speed, both solvers in the same run, Panda, velocity + acceleration + torque.

- "mix" (the default): chunks shaped like raw policy samples (tests/conftest.policy_chunk: smooth,
  raw random-walk accelerations, the same with 3 mrad of per-waypoint noise, misaligned start
  velocities; L = 8, 16, 32; G = 50). Per chunk: one plain toppra solve (toppra's Seidel solver
  and spline, controllable sets + forward pass, no check between gridpoints), the certified
  ``retime_chunk`` with the toppra solver, and with the fast (default) solver; medians over
  --reps per chunk, then the median and p90 over the chunks.
- "best-of-N" (``--best-of``: alone): ranking N candidates by certified duration (the plan
  retime_chunk would return): looping the toppra solver's certification vs ``best_of_n`` with the
  fast solver (one compiled call for all N; and two at once on 2 threads).
- ``--log``: ``race retime-log``'s chunks/s on the sample log (sample_data/run_panda.mcap), and
  on that log written 100 times over (its chunk shapes, without the fixed costs), in process, one
  worker.
- ``--table``: the L x G x N table of uncertified profiles (see lxgxn_table).

    .venv/bin/python benchmarks/bench_retime.py [--reps 30] [--chunks 10] [--json OUT]
"""

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import CHUNK_KINDS, policy_chunk, smooth_chunk  # noqa: E402

from racecli.core import RetimeSettings, best_of_n, retime_chunk  # noqa: E402
from racecli.core import retime as R  # noqa: E402
from racecli.core.path import chunk_path  # noqa: E402
from racecli.robots import Robot  # noqa: E402

G_MIX = 50


def median_us(fn, reps):
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e6 * float(np.median(ts))


def reference_solve_us(robot) -> float:
    """One plain toppra solve (as in the mix), median over 12 fixed chunks (one per kind and L, each
    the median of 3): the unit the goals are counted in, measured next to each figure that is
    compared with it (this machine's speed drifts by up to a half within minutes)."""
    out = []
    for kind in CHUNK_KINDS:
        for L in (8, 16, 32):
            w, q0, qd0, dt = policy_chunk(np.random.default_rng(1000 * L), "panda", kind, L=L)
            out.append(median_us(toppra_solver(robot, w, q0, qd0, dt), 3))
    return float(np.median(out))


def toppra_solver(robot, w, q0, qd0, dt):
    """A call making one plain toppra solve of the chunk on G_MIX gridpoints (no check between them)."""
    path = chunk_path(w, q0, qd0, dt, robot.nq)
    grid = np.linspace(0, path.s_end, G_MIX)

    def toppra_solve():
        try:
            R.time_optimal_profile(robot, path, grid, 1.0, solver="toppra")
        except R.ProfileError:
            pass

    return toppra_solve


def mix(robot, reps: int, n_chunks: int) -> dict:
    """The chunk mix: per (kind, L), n_chunks chunks, each timed three ways in the same run."""
    print(f"panda, velocity + acceleration + torque, G = {G_MIX}; microseconds (median of {reps} per chunk)")
    print(f"{'kind':>10} {'L':>3} | {'toppra solve':>12} | {'toppra cert':>11} | {'fast cert':>9} {'p90':>6} | "
          f"{'solve/fast':>10} | {'ok':>5}")
    rows, per_chunk = [], []
    for kind in CHUNK_KINDS:
        for L in (8, 16, 32):
            solve, tcert, fcert, ok = [], [], [], 0
            for k in range(n_chunks):
                w, q0, qd0, dt = policy_chunk(np.random.default_rng(1000 * L + k), "panda", kind, L=L)
                solve.append(median_us(toppra_solver(robot, w, q0, qd0, dt), max(5, reps // 3)))
                tcert.append(median_us(lambda: retime_chunk(robot, w, q0, qd0, dt, RetimeSettings("toppra", G_MIX)),
                                       max(3, reps // 10)))
                fcert.append(median_us(lambda: retime_chunk(robot, w, q0, qd0, dt, RetimeSettings("fast", G_MIX)), reps))
                ok += retime_chunk(robot, w, q0, qd0, dt, RetimeSettings("fast", G_MIX)).ok
                per_chunk.append({"kind": kind, "L": L, "seed": 1000 * L + k, "toppra_solve_us": solve[-1],
                                  "toppra_certified_us": tcert[-1], "fast_certified_us": fcert[-1]})
            r = {"kind": kind, "L": L, "toppra_solve_us": float(np.median(solve)),
                 "toppra_certified_us": float(np.median(tcert)), "fast_certified_us": float(np.median(fcert)),
                 "fast_certified_p90_us": float(np.percentile(fcert, 90)), "ok": ok, "chunks": n_chunks}
            rows.append(r)
            print(f"{kind:>10} {L:>3} | {r['toppra_solve_us']:>12.0f} | {r['toppra_certified_us']:>11.0f} | "
                  f"{r['fast_certified_us']:>9.0f} {r['fast_certified_p90_us']:>6.0f} | "
                  f"{r['toppra_solve_us'] / r['fast_certified_us']:>9.1f}x | {ok:>2}/{n_chunks}")
    solve = np.array([c["toppra_solve_us"] for c in per_chunk])
    fast = np.array([c["fast_certified_us"] for c in per_chunk])
    tcert = np.array([c["toppra_certified_us"] for c in per_chunk])
    total = {"toppra_solve_median_us": float(np.median(solve)), "toppra_certified_median_us": float(np.median(tcert)),
             "fast_certified_median_us": float(np.median(fast)), "fast_certified_p90_us": float(np.percentile(fast, 90)),
             "chunks": len(per_chunk)}
    total["median_fraction_of_toppra_solve"] = total["fast_certified_median_us"] / total["toppra_solve_median_us"]
    total["p90_fraction_of_toppra_solve"] = total["fast_certified_p90_us"] / total["toppra_solve_median_us"]
    print(f"{'all':>10} {'':>3} | {total['toppra_solve_median_us']:>12.0f} | {total['toppra_certified_median_us']:>11.0f} | "
          f"{total['fast_certified_median_us']:>9.0f} {total['fast_certified_p90_us']:>6.0f} | "
          f"{1 / total['median_fraction_of_toppra_solve']:>9.1f}x |")
    print(f"fast certified median = 1/{1 / total['median_fraction_of_toppra_solve']:.1f} of one toppra solve "
          f"(goal <= 1/8); p90 = 1/{1 / total['p90_fraction_of_toppra_solve']:.1f} (goal <= 1/3)")
    return {"rows": rows, "all": total, "chunks": per_chunk}


def best_of(robot, reps: int) -> list:
    print()
    print(f"Best-of-N by certified duration (L=16, G={G_MIX}): looping the toppra solver vs best_of_n, fast solver "
          "(1 thread, and 2 threads: RetimeSettings.threads); 'solves': the time in toppra solves, measured in turn")
    print(f"{'N':>3} | {'toppra loop':>11} {'fast':>8} {'x':>5} {'2 threads':>9} | {'solves':>7} {'2 threads':>9} | same choice")
    rng = np.random.default_rng(5)
    out = []
    for N in (4, 8, 16, 32):
        w, q0, qd0, dt = policy_chunk(rng, "panda", "raw", L=16)
        cands = np.stack([w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) / 4 for _ in range(N)])
        s = RetimeSettings(gridpoints=G_MIX)
        s2 = RetimeSettings(gridpoints=G_MIX, threads=2)
        t_t = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings("toppra", G_MIX)),
                        max(2, reps // 15))
        t_f = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", s), reps)
        t_2 = median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", s2), reps)
        picks = {best_of_n(robot, cands, q0, qd0, dt, "duration", x).index
                 for x in (RetimeSettings("toppra", G_MIX), s, s2)}
        same = len(picks) == 1
        units = []  # (1 thread, 2 threads) in toppra solves measured just before, 5 rounds
        for _ in range(5):
            ref = reference_solve_us(robot)
            units.append((median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", s), 5) / ref,
                          median_us(lambda: best_of_n(robot, cands, q0, qd0, dt, "duration", s2), 5) / ref))
        u1, u2 = (float(np.median([u[i] for u in units])) for i in (0, 1))
        print(f"{N:>3} | {t_t:>11.0f} {t_f:>8.0f} {t_t / t_f:>4.0f}x {t_2:>9.0f} | {u1:>7.2f} {u2:>9.2f} | {same}")
        out.append({"N": N, "toppra_loop_us": t_t, "fast_us": t_f, "fast_2_threads_us": t_2, "same_choice": bool(same),
                    "fast_in_toppra_solves": u1, "fast_2_threads_in_toppra_solves": u2})
    return out


def repeated_log(src, dst, repeats: int) -> int:
    """Write ``src`` (a race log) ``repeats`` times over into ``dst``, each copy shifted in time
    past the previous one (times, chunk ids and episode numbers shifted): a long log of the
    source's chunk shapes. Returns its chunk count."""
    from racecli.io.log_reader import LogReader
    from racecli.io.race_log import RaceLogWriter

    reader = LogReader(src, Robot.load("panda").joint_names)
    msgs = [(raw.topic, raw.log_time, json.loads(raw.data)) for raw, _ in reader.events()]
    span = max(t for _, t, _ in msgs) / 1e9 + 1.0
    n_chunks = sum(topic == "/race/chunk" for topic, _, _ in msgs)
    n_episodes = 1 + max(m["episode"] for topic, _, m in msgs if topic == "/race/episode")
    shift = {"t": 1, "t_obs": 1, "t_ready": 1, "t_start": 1}
    with RaceLogWriter(dst, "panda", reader.joint_names, overwrite=True, handle_sigint=False) as log:
        for r in range(repeats):
            off = r * span
            for topic, t, m in msgs:
                m = dict(m)
                for k in shift:
                    if isinstance(m.get(k), list):
                        m[k] = [x + off for x in m[k]]
                    elif isinstance(m.get(k), (int, float)) and not isinstance(m.get(k), bool):
                        m[k] = m[k] + off
                for k, n in (("id", n_chunks), ("chunk_id", n_chunks), ("episode", n_episodes)):
                    if k in m:
                        m[k] += r * n
                log.write(topic, t / 1e9 + off, m)
    return n_chunks * repeats


def log_throughput(repeats: int = 100) -> dict:
    """race retime-log in process, one worker (the reader, the retimer, the summaries): over the
    sample log (31 chunks: fixed costs such as loading the robot weigh in), and over the sample log
    written ``repeats`` times over (the steady rate on the sample log's chunk shapes)."""
    import tempfile
    from pathlib import Path

    from racecli.logs.config import RetimeLogConfig
    from racecli.logs.retime_log import retime_log

    log = Path(__file__).resolve().parent.parent / "sample_data" / "run_panda.mcap"
    cfg = RetimeLogConfig(robot="panda")
    retime_log(log, cfg)  # warm

    def best_s(path, n):
        best = np.inf
        for _ in range(n):
            t = time.perf_counter()
            rep = retime_log(path, cfg)
            best = min(best, time.perf_counter() - t)
        return best, rep

    best, rep = best_s(log, 5)
    chunks = rep.settings[0].chunks
    print()
    print(f"race retime-log, sample log ({chunks} chunks, {rep.messages} messages): {best * 1e3:.1f} ms, "
          f"{chunks / best:.0f} chunks/s (best of 5, one worker)")
    robot = Robot.load("panda")
    rounds = []  # (chunks/s, toppra solve us measured just before)
    with tempfile.TemporaryDirectory() as d:
        long = Path(d) / "long.mcap"
        repeated_log(log, long, repeats)
        for _ in range(5):
            ref = reference_solve_us(robot)
            long_best, long_rep = best_s(long, 1)
            rounds.append((long_rep.settings[0].chunks / long_best, ref))
    long_chunks = long_rep.settings[0].chunks
    cps = [c for c, _ in rounds]
    per_solve = [c * ref * 1e-6 for c, ref in rounds]
    print(f"race retime-log, sample log x {repeats} ({long_chunks} chunks, {long_rep.messages} messages), 5 rounds, "
          f"one worker: {np.median(cps):.0f} chunks/s (rounds {min(cps):.0f}-{max(cps):.0f}); "
          f"{np.median(per_solve):.2f} chunks per toppra solve time ({min(per_solve):.2f}-{max(per_solve):.2f}; "
          "goal 3,000 chunks/s at 2.2-2.7 ms a solve: 6.6-8.1)")
    return {"chunks": chunks, "messages": rep.messages, "seconds": best, "chunks_per_s": chunks / best,
            "repeated": {"repeats": repeats, "chunks": long_chunks, "messages": long_rep.messages,
                         "chunks_per_s": float(np.median(cps)), "chunks_per_toppra_solve": float(np.median(per_solve)),
                         "rounds": [{"chunks_per_s": c, "toppra_solve_us": r} for c, r in rounds]}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--chunks", type=int, default=10, help="Chunks per (kind, L) in the mix.")
    ap.add_argument("--table", action="store_true", help="Only the L x G x N table (uncertified profiles).")
    ap.add_argument("--log", action="store_true", help="Only race retime-log's chunks/s on the sample log.")
    ap.add_argument("--best-of", action="store_true", help="Only the Best-of-N table.")
    ap.add_argument("--json", help="Also write the figures to this JSON file.")
    a = ap.parse_args()
    if a.table:
        return lxgxn_table(a.reps)
    robot = Robot.load("panda")
    if a.log:
        figures = {"retime_log": log_throughput()}
    elif a.best_of:
        figures = {"best_of_n": best_of(robot, a.reps)}
    else:
        figures = {"mix": mix(robot, a.reps, a.chunks), "best_of_n": best_of(robot, a.reps),
                   "retime_log": log_throughput()}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"date": time.strftime("%Y-%m-%d"), "reps": a.reps, **figures}, fh, indent=1)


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
