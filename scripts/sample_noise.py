"""Where a diffusion policy's sample noise comes from: its chunks, sampled on observations of its
own demonstrations, against the demonstrations' state targets, for several checkpoints (training
length, weight EMA) and numbers of denoising steps. Writes one JSON and prints a table.

    .venv/bin/python scripts/sample_noise.py --dataset STATES.hdf5 --policy DIR [--policy DIR ...] \\
        --denoising-steps 10,25,100 --observations 64 --samples 8 --out runs/noise.json

Per chunk (its executed waypoints, the policy's n_action_steps, joints only, rad):
- *roughness*: RMS over the chunk of the second difference |w[k+1] - 2 w[k] + w[k-1]| (the
  per-waypoint jitter that a retimer sees as curvature); the demonstrations' own targets at the
  same times give the floor;
- *spread*: RMS over waypoints of the standard deviation across the samples of one observation;
- *error*: mean distance of a waypoint from the demonstration's target at the same step.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def observations(path: Path, count: int, seed: int):
    """``count`` (history, targets, demo, step) drawn from the demonstrations (history: the two
    observations up to that step; targets: the state targets from it on)."""
    import h5py

    rng = np.random.default_rng(seed)
    out = []
    with h5py.File(path) as f:
        demos = sorted(f["data"].keys(), key=lambda k: int(k.split("_")[1]))
        for _ in range(count):
            d = demos[int(rng.integers(len(demos)))]
            g = f["data"][d]
            T = g["actions"].shape[0]
            i = int(rng.integers(1, max(2, T - 8)))

            def obs(j, g=g):
                return {"observation.state": np.concatenate([g["obs/robot0_joint_pos"][j], g["obs/robot0_gripper_qpos"][j]]),
                        "observation.environment_state": np.asarray(g["obs/object"][j])}

            out.append(([obs(i - 1), obs(i)], np.asarray(g["actions"][i:], dtype=float), d, i))
    return out


def roughness(w: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.diff(w, 2, axis=0) ** 2, axis=-1)))) if len(w) >= 3 else float("nan")


def measure(policy: Path, obs, steps: int, samples: int, seed: int, nq: int) -> dict:
    from racecli.learn.policy_adapter import PolicySampler

    s = PolicySampler(policy, seed=seed)
    s.policy.diffusion.num_inference_steps = steps
    T_a, start = s.n_action_steps, s.n_obs - 1
    rough, spread, err, demo_rough = [], [], [], []
    t0 = time.perf_counter()
    for hist, targets, _, _ in obs:
        s.set_history(hist)
        ch = s.sample_chunks(None, samples)[:, start:start + T_a, :nq]
        k = min(T_a, len(targets))
        rough += [roughness(c) for c in ch]
        spread.append(float(np.sqrt(np.mean(np.sum(ch.var(axis=0), axis=-1)))))
        err.append(float(np.mean(np.linalg.norm(ch[:, :k] - targets[None, :k, :nq], axis=-1))))
        demo_rough.append(roughness(targets[:k, :nq]))
    ms = (time.perf_counter() - t0) / len(obs) * 1e3
    return {"policy": str(policy), "denoising_steps": steps, "roughness": float(np.nanmean(rough)),
            "demo_roughness": float(np.nanmean(demo_rough)), "spread": float(np.mean(spread)),
            "error": float(np.mean(err)), "ms_per_call": ms}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, type=Path, help="relabeled robomimic HDF5 (the policy's training data)")
    ap.add_argument("--policy", action="append", required=True, type=Path)
    ap.add_argument("--denoising-steps", default="10")
    ap.add_argument("--observations", type=int, default=64)
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nq", type=int, default=7)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    torch.set_num_threads(1)
    obs = observations(a.dataset, a.observations, a.seed)
    rows = []
    print(f"{'policy':44s} {'K':>4s} {'rough':>8s} {'demo':>8s} {'spread':>8s} {'error':>8s} {'ms':>6s}")
    for p in a.policy:
        for k in [int(x) for x in a.denoising_steps.split(",")]:
            r = measure(p, obs, k, a.samples, a.seed, a.nq)
            rows.append(r)
            name = str(p)[-44:]
            print(f"{name:44s} {k:4d} {r['roughness']:8.5f} {r['demo_roughness']:8.5f} {r['spread']:8.5f} "
                  f"{r['error']:8.5f} {r['ms_per_call']:6.1f}", flush=True)
    import racecli

    doc = {"schema_version": 1, "race_version": racecli.__version__, "date": time.strftime("%Y-%m-%d"),
           "inputs": {"dataset": str(a.dataset), "policies": [str(p) for p in a.policy]},
           "config": {"observations": a.observations, "samples": a.samples, "seed": a.seed,
                      "denoising_steps": a.denoising_steps},
           "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_name(f".{a.out.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
