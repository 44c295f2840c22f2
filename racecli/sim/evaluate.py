"""`evaluate`: episodes of every method from the same seeded initial states, in worker processes;
results.json (schema_version 1), episodes.csv and one MCAP log per episode."""

from __future__ import annotations

import csv
import json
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


def _init_worker(task, policy, command_policy, robot_name, margin=None, limits=None):
    import torch

    torch.set_num_threads(1)
    from racecli.learn.policy_adapter import PolicySampler
    from racecli.robots import Robot
    from racecli.sim.robosuite_env import env_kwargs

    _WORKER["kw"] = env_kwargs(task)
    _WORKER["state"] = PolicySampler(policy) if policy else None
    _WORKER["command"] = PolicySampler(command_policy) if command_policy else None
    from racecli.robots import DEFAULT_MARGIN

    _WORKER["robot"] = Robot.load(robot_name, margin=DEFAULT_MARGIN if margin is None else margin, limits_toml=limits)
    _WORKER["envs"] = {}
    _WORKER["task"] = task


def _run_one(job):
    """One episode in a worker (after _init_worker); returns the EpisodeResult as a dict."""
    from racecli.io.race_log import RaceLogWriter
    from racecli.sim.rollout import run_episode

    spec, episode, seed, delay, n_candidates, horizon_s, use_tts, use_topp, tts_objective, log_path, lookahead, smoothing = job
    sampler = _WORKER["command"] if spec.startswith("action-ff") else _WORKER["state"]
    log = RaceLogWriter(log_path, _WORKER["robot"].name, _WORKER["robot"].joint_names, overwrite=True,
                        handle_sigint=False) if log_path else None
    try:
        r = run_episode(_WORKER["task"], _WORKER["kw"], spec, sampler, _WORKER["robot"], episode, seed, delay,
                        n_candidates, horizon_s, use_tts=use_tts, use_topp=use_topp, log=log, env_cache=_WORKER["envs"],
                        tts_objective=tts_objective, lookahead=lookahead, smoothing=smoothing)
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
    # (rows resumed from a run directory older than a metric lack its key)
    mean = lambda key: float(np.mean([v for r in rows for v in r.get(key, ())])) if any(r.get(key) for r in rows) else None  # noqa: E731
    plans = sum(r["plans"] for r in rows)
    deferred = sum(r.get("deferred", 0) for r in rows)
    return {
        "episodes": len(rows), "sr": sr.value, "sr_se": sr.stderr,
        "sod": speedup_over_demo([demo_duration], durs, succ) if any(succ) else None,
        "mean_success_duration": float(np.mean([d for d, s in zip(durs, succ) if s])) if any(succ) else None,
        "joint_error": sum(r["joint_error_sum"] for r in rows) / je_n if je_n else None,
        "chunk_error": ce, "smoothness": mean("smoothness"), "controllability": mean("controllability"),
        "consistency": mean("consistency"), "fallback_rate": sum(r["fallbacks"] for r in rows) / plans if plans else None,
        "deferred_rate": deferred / (plans + deferred) if plans else None,
        "smoothing_shift": mean("smoothing_shift"),
        "inference_calls": float(np.mean([r["inference_calls"] for r in rows])),
    }


RESULT_AFFECTING = ("task", "methods", "episodes", "delay", "seed", "n_candidates", "horizon_s", "use_tts", "use_topp",
                    "tts_objective", "lookahead", "smoothing", "robot", "margin", "limits", "policy", "command_policy", "dataset", "logs")


_ADDED_LATER = {"smoothing": 0.0}  # settings newer than some run directories: their value before they existed


def _episode_stem(method: str, episode: int) -> str:
    return f"{method.replace('@', '_')}_ep{episode:03d}"


def _episode_file(out_dir: Path, method: str, episode: int) -> Path:
    return out_dir / "episodes" / f"{_episode_stem(method, episode)}.json"


def _prepare_run_dir(out_dir: Path, run_config: dict, resume: bool, overwrite: bool) -> None:
    """Create RUN_DIR; with resume, check it was made with the same settings (run.json)."""
    from racecli.errors import OutputExistsError
    from racecli.io.atomic import write_text_atomic

    run_file = out_dir / "run.json"
    if resume:
        if not run_file.is_file():
            raise InputError(f"--resume: {out_dir} holds no run.json (not a `race eval sim` run directory)")
        try:
            doc = json.loads(run_file.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{run_file}: not valid JSON ({type(exc).__name__})") from None
        prev = doc.get("config") if isinstance(doc, dict) else None
        if not isinstance(prev, dict):
            raise FileFormatError(f"{run_file}: expected a race eval run record (an object with a config); "
                                  f"found {type(doc).__name__}")
        diff = [k for k in RESULT_AFFECTING if prev.get(k, _ADDED_LATER.get(k)) != run_config.get(k)]
        if diff:
            k = diff[0]
            raise InputError(f"--resume: {out_dir} was run with {k}={prev.get(k)!r}, this run has {k}={run_config.get(k)!r} "
                             f"(differing: {', '.join(diff)})")
        return
    if ((out_dir / "results.json").exists() or (out_dir / "episodes").exists()) and not overwrite:
        raise OutputExistsError(out_dir / "results.json")
    import shutil

    # --overwrite replaces race's own files of the previous run (nothing else in the folder)
    for stale in ("results.json", "episodes.csv"):
        (out_dir / stale).unlink(missing_ok=True)
    for stale in ("episodes", "logs"):
        if (out_dir / stale).is_dir():
            shutil.rmtree(out_dir / stale)
    from racecli import SCHEMA_VERSION, __version__

    # run.json first: a folder with episodes always says how they were made (a killed run resumes)
    out_dir.mkdir(exist_ok=True)
    write_text_atomic(run_file, json.dumps({"schema_version": SCHEMA_VERSION, "kind": "race.eval.run", "race_version": __version__,
                                            "config": run_config}, indent=1), overwrite=True)
    (out_dir / "episodes").mkdir(exist_ok=True)
    if run_config.get("logs"):
        (out_dir / "logs").mkdir(exist_ok=True)


def evaluate(task: str, methods: list[str], episodes: int, out_dir, policy=None, command_policy=None, delay: float = 0.0,
             seed: int = 0, workers: int = 1, n_candidates: int = 8, horizon_s: float = 10.0, dataset=None,
             use_tts: bool = True, use_topp: bool = True, robot_name: str = "robosuite_panda", logs: bool = True,
             overwrite: bool = False, progress=None, tts_objective: str = "smoothness", backend: str = "local",
             address: str | None = None, resume: bool = False, margin: float | None = None,
             limits: str | None = None, lookahead: int = 0, smoothing: float = 0.0) -> dict:
    """Run every (method, episode) and write results.json / episodes.csv into ``out_dir``.

    Each finished episode is saved at once (episodes/*.json; its MCAP log under logs/), so an
    interrupted run keeps them and ``resume=True`` runs only the missing ones. Results do not depend
    on ``workers``, ``backend`` or resuming: episodes are seeded by index and merged in job order.
    ``backend="ray"`` runs episodes as Ray tasks (``address``: "auto", HOST:PORT or None for a local
    Ray); logs are then written by the workers, so RUN_DIR must be on a filesystem they share.
    ``lookahead``: predicted states after each chunk that the race methods retime with it;
    ``smoothing``: the race methods' chunk denoising strength (``core.smoothing``, 0 = off)."""
    from racecli import SCHEMA_VERSION, __version__
    from racecli.core.search import OBJECTIVES
    from racecli.errors import InterruptedRunError, UnknownNameError
    from racecli.io.atomic import write_text_atomic
    from racecli.parallel import BACKENDS, run_jobs
    from racecli.runtime.executors import parse_method

    from racecli.sim.robosuite_env import check_task

    import math

    from racecli.io.atomic import check_not_input
    from racecli.learn.finetune import check_checkpoint

    # every option and input is checked before RUN_DIR is touched
    out_dir = Path(out_dir)
    check_task(task)
    if not methods:
        raise InputError("--methods names no method; e.g. --methods state-ff@1,race")
    if len(set(methods)) != len(methods):
        raise InputError(f"--methods lists a method twice: {', '.join(methods)}")
    parsed = [parse_method(m) for m in methods]
    if tts_objective not in OBJECTIVES:
        raise UnknownNameError("objective", tts_objective, OBJECTIVES)
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, BACKENDS)
    if workers < 1:
        raise InputError(f"--workers must be >= 1; found {workers}")
    if any(n.startswith("action-ff") for n, _ in parsed) and not command_policy:
        raise InputError("action-ff methods need --command-policy (a policy trained with --target command)")
    if any(not n.startswith("action-ff") for n, _ in parsed) and not policy:
        raise InputError("state-ff and race methods need --policy (a policy trained with --target state)")
    if episodes < 1:
        raise InputError(f"--episodes must be >= 1; found {episodes}")
    if not 1 <= n_candidates <= 1024:
        raise InputError(f"--n-candidates must be in [1, 1024]; found {n_candidates}")
    if not (math.isfinite(delay) and 0 <= delay <= 10):
        raise InputError(f"--delay must be in [0, 10] seconds; found {delay}")
    if not (math.isfinite(horizon_s) and 0 < horizon_s <= 3600):
        raise InputError(f"--horizon must be in (0, 3600] seconds; found {horizon_s}")
    if lookahead < 0:
        raise InputError(f"--lookahead must be >= 0 waypoints; found {lookahead}")
    from racecli.core.smoothing import check_strength

    smoothing = check_strength(smoothing, "--smoothing")
    check_not_input(out_dir, [policy, command_policy, dataset, limits], what="--out")
    if policy:
        check_checkpoint(Path(policy), "--policy")
    if command_policy:
        check_checkpoint(Path(command_policy), "--command-policy")
    from racecli.robots import DEFAULT_MARGIN, Robot

    Robot.load(robot_name, margin=DEFAULT_MARGIN if margin is None else margin, limits_toml=limits)
    if dataset is None:
        cfg = Path(policy or command_policy) / "race_config.json"
        if cfg.is_file():
            try:
                doc = json.loads(cfg.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise FileFormatError(f"{cfg}: not valid JSON") from None
            dataset = doc.get("dataset") if isinstance(doc, dict) else None
    if dataset is not None and Path(dataset).is_dir():  # a LeRobot dataset converted from robomimic: use the source
        info = Path(dataset) / "meta" / "info.json"
        try:
            doc = json.loads(info.read_text()) if info.is_file() else {}
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise FileFormatError(f"{info}: not valid JSON") from None
        race_meta = doc.get("race", {}) if isinstance(doc, dict) else {}
        dataset = race_meta.get("source", dataset) if isinstance(race_meta, dict) else dataset
    if dataset is None or not str(dataset).endswith((".hdf5", ".h5")):
        raise InputError("give --dataset DEMOS.hdf5 to measure the demonstrations' mean duration (for SOD)")
    check_not_input(out_dir, [policy, command_policy, dataset, limits], what="--out")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir} is a file; expected a run folder")
    if not resume and not out_dir.parent.is_dir():
        raise InputError(f"output folder {out_dir.parent} does not exist")
    demo_duration = demo_duration_of(dataset)
    config = {"methods": methods, "episodes": episodes, "delay": delay, "seed": seed, "n_candidates": n_candidates,
              "horizon_s": horizon_s, "use_tts": use_tts, "use_topp": use_topp, "tts_objective": tts_objective,
              "lookahead": int(lookahead), "smoothing": smoothing, "robot": robot_name, "margin": margin, "limits": str(limits) if limits else None}
    inputs = {"policy": str(policy) if policy else None, "command_policy": str(command_policy) if command_policy else None,
              "dataset": str(dataset)}
    _prepare_run_dir(out_dir, {"task": task, **config, **inputs, "logs": bool(logs)}, resume, overwrite)
    rows: dict = {}
    jobs = []
    for m in methods:
        for e in range(episodes):
            f = _episode_file(out_dir, m, e)
            if resume and f.is_file():
                try:
                    rows[(m, e)] = json.loads(f.read_text())
                    continue
                except json.JSONDecodeError:
                    pass  # a damaged row: run the episode again
            log = str(out_dir / "logs" / f"{_episode_stem(m, e)}.mcap") if logs else None
            jobs.append(((m, e), (m, e, seed * 100_003 + e, delay, n_candidates, horizon_s, use_tts, use_topp, tts_objective, log,
                                       int(lookahead), smoothing)))
    total = len(methods) * episodes
    resumed = len(rows)
    t0 = time.perf_counter()

    def on_result(key, row):
        row = json.loads(json.dumps(row, default=float))  # as a resumed run reads it back
        write_text_atomic(_episode_file(out_dir, *key), json.dumps(row, default=float), overwrite=True)
        rows[key] = row
        if progress:
            progress(len(rows), total, row)

    try:
        stats = run_jobs("racecli.sim.evaluate:_run_one", jobs, init="racecli.sim.evaluate:_init_worker",
                         init_args=(task, inputs["policy"], inputs["command_policy"], robot_name, margin, config["limits"]),
                         backend=backend, workers=workers, address=address, on_result=on_result)
    except KeyboardInterrupt:
        raise InterruptedRunError(f"interrupted: {len(rows)} of {total} episodes finished and kept in {out_dir}; "
                                  f"run again with --resume {out_dir} to finish") from None
    ordered = [rows[(m, e)] for m in methods for e in range(episodes)]
    points = []
    for m, (name, rate) in zip(methods, parsed):
        mrows = [r for r in ordered if r["method"] == m]
        points.append({"method": name, "rate": rate, "delay": delay, **aggregate(mrows, demo_duration)})
    doc = {
        "schema_version": SCHEMA_VERSION, "kind": "race.eval.sim", "race_version": __version__, "task": task,
        "demo_duration": demo_duration, "points": points, "inputs": inputs, "config": config,
        "retries": {"worker_failures": stats.worker_failures, "retried_episodes": stats.retried_jobs},
    }
    from racecli.io.atomic import atomic_path

    with atomic_path(out_dir / "episodes.csv", overwrite=True) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "episode", "seed", "success", "duration", "joint_error", "plans", "fallbacks", "inference_calls"])
        for r in ordered:
            je = r["joint_error_sum"] / r["joint_error_n"] if r["joint_error_n"] else ""
            w.writerow([r["method"], r["episode"], r["seed"], int(r["success"]), f"{r['duration']:.3f}", je, r["plans"], r["fallbacks"], r["inference_calls"]])
    # results.json last: its presence means the run is complete
    write_text_atomic(out_dir / "results.json", json.dumps(doc, indent=1, default=float), overwrite=True)
    doc["seconds"] = time.perf_counter() - t0
    doc["run"] = {**stats.as_dict(), "resumed_episodes": resumed}
    return doc
