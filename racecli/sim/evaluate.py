"""`evaluate`: episodes of every method from the same seeded initial states, in worker processes;
results.json (schema_version 1), episodes.csv and one MCAP log per episode."""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, InputError


def demo_duration_of(dataset: str | Path, fps: float = 20.0) -> float:
    from racecli.datasets.robomimic import demo_names, open_robomimic

    f = open_robomimic(dataset)
    try:
        lens = [int(f["data"][n].attrs.get("num_samples", len(f["data"][n]["actions"]))) for n in demo_names(f)]
    finally:
        f.close()
    if not lens:
        raise FileFormatError(f"{dataset}: no demonstrations to measure")
    return float(np.mean(lens)) / fps


_WORKER = {}


def _init_worker(task, policy, command_policy, robot_name):
    import torch

    torch.set_num_threads(1)
    from racecli.learn.policy_adapter import PolicySampler
    from racecli.robots import Robot
    from racecli.sim.robosuite_env import env_kwargs

    _WORKER["kw"] = env_kwargs(task)
    _WORKER["state"] = PolicySampler(policy) if policy else None
    _WORKER["command"] = PolicySampler(command_policy) if command_policy else None
    _WORKER["robot"] = Robot.load(robot_name)
    _WORKER["envs"] = {}
    _WORKER["task"] = task


def _run_one(job):
    from racecli.io.race_log import RaceLogWriter
    from racecli.sim.rollout import run_episode

    spec, episode, seed, delay, n_candidates, horizon_s, use_tts, use_topp, log_path = job
    sampler = _WORKER["command"] if spec.startswith("action-ff") else _WORKER["state"]
    log = RaceLogWriter(log_path, _WORKER["robot"].name, _WORKER["robot"].joint_names, overwrite=True,
                        handle_sigint=False) if log_path else None
    try:
        r = run_episode(_WORKER["task"], _WORKER["kw"], spec, sampler, _WORKER["robot"], episode, seed, delay,
                        n_candidates, horizon_s, use_tts=use_tts, use_topp=use_topp, log=log, env_cache=_WORKER["envs"])
    finally:
        if log is not None:
            log.close()
    return asdict(r)


def aggregate(rows: list[dict], demo_duration: float) -> dict:
    from racecli.core import speedup_over_demo, success_rate

    succ = [r["success"] for r in rows]
    sr = success_rate(succ)
    durs = [r["duration"] for r in rows]
    je_n = sum(r["joint_error_n"] for r in rows)
    idx = sorted({int(k) for r in rows for k in r["chunk_error_n"]})
    ce = []
    for k in idx:
        s = sum(r["chunk_error_sum"].get(k, r["chunk_error_sum"].get(str(k), 0.0)) for r in rows)
        n = sum(r["chunk_error_n"].get(k, r["chunk_error_n"].get(str(k), 0)) for r in rows)
        ce.append(s / n if n else None)
    mean = lambda key: float(np.mean([v for r in rows for v in r[key]])) if any(r[key] for r in rows) else None  # noqa: E731
    plans = sum(r["plans"] for r in rows)
    return {
        "episodes": len(rows), "sr": sr.value, "sr_se": sr.stderr,
        "sod": speedup_over_demo([demo_duration], durs, succ) if any(succ) else None,
        "mean_success_duration": float(np.mean([d for d, s in zip(durs, succ) if s])) if any(succ) else None,
        "joint_error": sum(r["joint_error_sum"] for r in rows) / je_n if je_n else None,
        "chunk_error": ce, "smoothness": mean("smoothness"), "controllability": mean("controllability"),
        "consistency": mean("consistency"), "fallback_rate": sum(r["fallbacks"] for r in rows) / plans if plans else None,
        "inference_calls": float(np.mean([r["inference_calls"] for r in rows])),
    }


def evaluate(task: str, methods: list[str], episodes: int, out_dir, policy=None, command_policy=None, delay: float = 0.0,
             seed: int = 0, workers: int = 1, n_candidates: int = 8, horizon_s: float = 10.0, dataset=None,
             use_tts: bool = True, use_topp: bool = True, robot_name: str = "robosuite_panda", logs: bool = True,
             overwrite: bool = False, progress=None) -> dict:
    from racecli import SCHEMA_VERSION, __version__
    from racecli.errors import OutputExistsError
    from racecli.runtime.executors import parse_method

    out_dir = Path(out_dir)
    parsed = [parse_method(m) for m in methods]
    if any(n.startswith("action-ff") for n, _ in parsed) and not command_policy:
        raise InputError("action-ff methods need --command-policy (a policy trained with --target command)")
    if any(not n.startswith("action-ff") for n, _ in parsed) and not policy:
        raise InputError("state-ff and race methods need --policy (a policy trained with --target state)")
    if episodes < 1:
        raise InputError(f"--episodes must be >= 1; found {episodes}")
    if dataset is None:
        cfg = Path(policy or command_policy) / "race_config.json"
        if cfg.is_file():
            dataset = json.loads(cfg.read_text()).get("dataset")
    if dataset is not None and Path(dataset).is_dir():  # a LeRobot dataset converted from robomimic: use the source
        info = json.loads((Path(dataset) / "meta" / "info.json").read_text()) if (Path(dataset) / "meta" / "info.json").is_file() else {}
        dataset = info.get("race", {}).get("source", dataset)
    if dataset is None or not str(dataset).endswith((".hdf5", ".h5")):
        raise InputError("give --dataset DEMOS.hdf5 to measure the demonstrations' mean duration (for SOD)")
    demo_duration = demo_duration_of(dataset)
    if (out_dir / "results.json").exists() and not overwrite:
        raise OutputExistsError(out_dir / "results.json")
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    jobs = []
    for m in methods:
        for e in range(episodes):
            log = str(out_dir / "logs" / f"{m.replace('@', '_')}_ep{e:03d}.mcap") if logs else None
            jobs.append((m, e, seed * 100_003 + e, delay, n_candidates, horizon_s, use_tts, use_topp, log))
    t0 = time.perf_counter()
    rows = []
    if workers <= 1:
        _init_worker(task, policy, command_policy, robot_name)
        for k, j in enumerate(jobs):
            rows.append(_run_one(j))
            if progress:
                progress(k + 1, len(jobs), rows[-1])
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(task, policy, command_policy, robot_name)) as pool:
            for k, r in enumerate(pool.imap(_run_one, jobs)):
                rows.append(r)
                if progress:
                    progress(k + 1, len(jobs), r)
    points = []
    for m, (name, rate) in zip(methods, parsed):
        mrows = [r for r in rows if r["method"] == m]
        points.append({"method": name, "rate": rate, "delay": delay, **aggregate(mrows, demo_duration)})
    doc = {
        "schema_version": SCHEMA_VERSION, "kind": "race.eval.sim", "race_version": __version__, "task": task,
        "demo_duration": demo_duration, "points": points,
        "inputs": {"policy": str(policy) if policy else None, "command_policy": str(command_policy) if command_policy else None,
                   "dataset": str(dataset)},
        "config": {"methods": methods, "episodes": episodes, "delay": delay, "seed": seed, "n_candidates": n_candidates,
                   "horizon_s": horizon_s, "use_tts": use_tts, "use_topp": use_topp, "robot": robot_name},
    }
    from racecli.io.atomic import write_text_atomic

    write_text_atomic(out_dir / "results.json", json.dumps(doc, indent=1, default=float), overwrite=True)
    tmp = out_dir / ".episodes.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "episode", "seed", "success", "duration", "joint_error", "plans", "fallbacks", "inference_calls"])
        for r in rows:
            je = r["joint_error_sum"] / r["joint_error_n"] if r["joint_error_n"] else ""
            w.writerow([r["method"], r["episode"], r["seed"], int(r["success"]), f"{r['duration']:.3f}", je, r["plans"], r["fallbacks"], r["inference_calls"]])
    os.replace(tmp, out_dir / "episodes.csv")
    doc["seconds"] = time.perf_counter() - t0
    return doc
