"""Memory stays flat on a large log: generate a log of --gb gigabytes (1 kHz joint states with
q_des, a chunk with 8 candidates every 0.1 s, no logged plans: each chunk takes over at its
t_ready), then run retime-log over it and report peak RSS and chunks/s.
Peak RSS of the generating process and of the retiming process are measured separately.

    .venv/bin/python benchmarks/bench_log_memory.py --gb 1.0 [--log /tmp/big.mcap]
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def generate(path: Path, gb: float) -> dict:
    import numpy as np

    from racecli.io.race_log import ChunkEvent, RaceLogWriter
    from racecli.robots import Robot

    robot = Robot.load("panda")
    home = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7])
    rng = np.random.default_rng(0)
    target = gb * 1e9
    t, cid, n = 0.0, 0, 0
    amp = rng.uniform(0.2, 0.4, 7)
    dt = 0.05
    with RaceLogWriter(path, "panda", robot.joint_names, overwrite=True, handle_sigint=False) as log:
        log.episode(0, "start", 0.0)
        while True:
            for _ in range(100):
                q = home + amp * np.sin(0.5 * t)
                qd = 0.5 * amp * np.cos(0.5 * t)
                log.joint_state(t, q, qd, q_des=q + 1e-4, gripper=0.0)
                t = round(t + 0.001, 6)
                n += 1
            tt = t + dt * np.arange(1, 17)[:, None]
            w = home + amp * np.sin(0.5 * tt)
            log.chunk(ChunkEvent(cid, t - 0.1, t, dt, q, qd, w, candidates=w[None] + rng.normal(0, 1e-3, (8, 16, 7)), n_candidates=8))
            cid += 1
            # (the writer's temporary is the only file in the folder until the log is closed)
            if cid % 200 == 0 and sum(f.stat().st_size for f in path.parent.iterdir()) > target:
                break
        log.episode(0, "end", t, success=True)
    return {"joint_states": n, "chunks": cid, "bytes": path.stat().st_size}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gb", type=float, default=1.0)
    ap.add_argument("--log", type=Path, help="Keep the generated log here, or reuse it if it exists (then --gb is ignored).")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        log = a.log or Path(d) / "big.mcap"
        if log.exists():
            from racecli.io.log_reader import LogReader
            from racecli.robots import Robot

            n = sum(raw.topic == "/race/chunk" for raw in LogReader(log, Robot.load("panda").joint_names)._records())
            g = {"chunks": n, "bytes": log.stat().st_size}
            print(f"reusing {log}: {g['bytes'] / 1e9:.2f} GB, {n} chunks")
        else:
            if a.log:
                log.parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            g = generate(log, a.gb)
            gen_s = time.perf_counter() - t0
            gen_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"generated {g['bytes'] / 1e9:.2f} GB: {g['joint_states']} joint states, {g['chunks']} chunks in {gen_s:.0f} s (peak RSS {gen_rss:.0f} MB)")
        race = str(Path(sys.executable).with_name("race"))
        cmd = [race, "retime-log", str(log), "--robot", "panda", "--json"]
        t0 = time.perf_counter()
        out = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
        el = time.perf_counter() - t0
        if out.returncode != 0:
            print(out.stderr[-2000:])
            sys.exit(1)
        rss = [l for l in out.stderr.splitlines() if "Maximum resident set size" in l]
        rss_mb = int(rss[0].split(":")[1]) / 1024 if rss else float("nan")
        print(f"retime-log: {g['chunks']} chunks in {el:.0f} s = {g['chunks'] / el:.0f} chunks/s, peak RSS {rss_mb:.0f} MB")


if __name__ == "__main__":
    main()
