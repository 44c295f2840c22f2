"""Safety stress run: N random chunks through ``retime_chunk`` (default settings); every certified
plan (status ok, and the slowed-entry fallbacks) checked by the independent 1 kHz verifier
(``core.verify``: pinocchio's RNEA on the sampled plan). Reports the worst ratio to the
margin-scaled limits, and the statuses.

Chunks: panda and ur5 in turn, margins 0.5 / 0.9 / 1.0, the kinds of tests/conftest.policy_chunk
(smooth, raw random-walk accelerations, 3 mrad per-waypoint noise, misaligned start velocity), L
uniform in 8..32, dt 0.05 / 0.1 / 1/30 s; chunk i is drawn from np.random.default_rng(i).

    .venv/bin/python benchmarks/stress_certify.py [--n 10000] [--json OUT]
"""

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import CHUNK_KINDS, policy_chunk  # noqa: E402

from racecli.core import retime_chunk, verify_trajectory  # noqa: E402
from racecli.robots import Robot  # noqa: E402

MARGINS = (0.5, 0.9, 1.0)
DTS = (0.05, 0.1, 1 / 30)


def chunk(i: int):
    """(robot name, margin, kind, chunk) of chunk i."""
    rng = np.random.default_rng(i)
    name = ("panda", "ur5")[i % 2]
    margin = MARGINS[int(rng.integers(len(MARGINS)))]
    kind = CHUNK_KINDS[int(rng.integers(len(CHUNK_KINDS)))]
    L = int(rng.integers(8, 33))
    dt = DTS[int(rng.integers(len(DTS)))]
    return name, margin, kind, policy_chunk(rng, name, kind, L=L, dt=dt)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--json", help="Write per-chunk statuses and the summary here.")
    a = ap.parse_args()
    robots = {(n, m): Robot.load(n, margin=m) for n in ("panda", "ur5") for m in MARGINS}
    statuses, worst, where = [], 0.0, None
    counts = {"ok": 0, "slowed entry": 0, "fallback": 0}
    t_retime = 0.0
    t0 = time.perf_counter()
    for i in range(a.n):
        name, margin, kind, c = chunk(i)
        robot = robots[(name, margin)]
        t = time.perf_counter()
        res = retime_chunk(robot, *c)
        t_retime += time.perf_counter() - t
        slowed = res.status == "fallback" and "entered at" in res.reason
        counts["ok" if res.ok else "slowed entry" if slowed else "fallback"] += 1
        statuses.append(res.status)
        if res.ok or slowed:
            rep = verify_trajectory(robot, res, hz=1000)
            if rep.max_ratio > worst:
                worst, where = rep.max_ratio, f"chunk {i} ({name}, margin {margin}, {kind}): {rep.worst}"
    summary = {"chunks": a.n, **counts, "worst_ratio": worst, "worst": where,
               "retime_seconds": t_retime, "total_seconds": time.perf_counter() - t0}
    print(f"{a.n} chunks: {counts['ok']} ok, {counts['slowed entry']} slowed entries, {counts['fallback']} other "
          f"fallbacks; worst ratio to the margin-scaled limits (1 kHz verifier) {worst:.6f} at {where}")
    print(f"retime_chunk total {t_retime:.1f} s ({1e6 * t_retime / a.n:.0f} us per chunk)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"summary": summary, "statuses": statuses}, fh)


if __name__ == "__main__":
    main()
