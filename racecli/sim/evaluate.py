"""`evaluate`: episodes of every method from the same seeded initial states, in worker processes;
results.json (schema_version 1), episodes.csv and one MCAP log per episode."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, InputError
from racecli.sim.config import EvalConfig


def demo_duration_of(dataset: str | Path, fps: float = 20.0) -> float:
    """The demonstrations' mean duration to their first success (s): a demo's steps up to and
    including the first with reward >= 1, as an episode stops at the step its success is
    detected (robomimic's demos run on for a few steps past it); a demo without rewards, or
    never rewarded, counts whole."""
    from racecli.datasets.robomimic import demo_names, open_robomimic

    f = open_robomimic(dataset)
    try:
        lens = [_steps_to_success(f["data"][n]) for n in demo_names(f)]
    finally:
        f.close()
    if not lens:
        raise FileFormatError(f"{dataset}: no demonstrations to measure")
    return float(np.mean(lens)) / fps


def _steps_to_success(demo) -> int:
    n = int(demo.attrs.get("num_samples", len(demo["actions"])))
    if "rewards" in demo:
        hit = np.flatnonzero(np.asarray(demo["rewards"][:n]) >= 1.0)
        if len(hit):
            return int(hit[0]) + 1
    return n


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run: the run's config and which method, episode and initial state."""

    cfg: EvalConfig
    method: str
    episode: int
    seed: int
    log: str | None  # MCAP log path, or None
    video: str | None = None  # WebM path, or None


_WORKER: dict = {}


def _init_worker(cfg: EvalConfig) -> None:
    """Once per worker process: the environment settings, the policies and the planner's robot."""
    import torch

    torch.set_num_threads(1)
    from racecli.learn.policy_adapter import PolicySampler
    from racecli.robots import DEFAULT_MARGIN, Robot
    from racecli.sim.robosuite_env import env_kwargs
    from racecli.sim.rollout import SimWorld

    _WORKER["world"] = SimWorld(
        cfg.task, env_kwargs(cfg.task),
        Robot.load(cfg.robot, margin=DEFAULT_MARGIN if cfg.margin is None else cfg.margin, limits_toml=cfg.limits),
        PolicySampler(cfg.policy) if cfg.policy else None,
        PolicySampler(cfg.command_policy) if cfg.command_policy else None)


def _run_one(job: EpisodeJob) -> dict:
    """One episode in a worker (after _init_worker); returns the EpisodeResult as a dict."""
    from racecli.io.race_log import RaceLogWriter
    from racecli.sim.rollout import run_episode

    world = _WORKER["world"]
    log = RaceLogWriter(job.log, world.robot.name, world.robot.joint_names, overwrite=True,
                        handle_sigint=False) if job.log else None
    recorder = None
    if job.video:
        from racecli.io.video import FrameRecorder

        recorder = FrameRecorder(f"{job.method}  (episode {job.episode})")
    timers: dict = {}
    try:
        r = run_episode(world, job.method, job.episode, job.seed, job.cfg, log=log, timers=timers, recorder=recorder)
    finally:
        if log is not None:
            log.close()
        if recorder is not None:
            recorder.close()  # its GL context, freed while current
    row = asdict(r)
    row["timers"] = {k: float(v) for k, v in timers.items()}
    if recorder is not None:
        from racecli.io.atomic import atomic_path
        from racecli.io.video import encode_webm

        data = encode_webm(recorder.finish(r.duration if r.success else None), recorder.fps)
        with atomic_path(job.video, overwrite=True) as tmp:
            Path(tmp).write_bytes(data)
        row["video"] = {"path": f"videos/{Path(job.video).name}", "frames": len(recorder.frames), "fps": recorder.fps}
    return row


def paired_episodes(by_method: dict) -> list[int]:
    """The episodes (initial states) every method solved."""
    solved = [{r["episode"] for r in rows if r["success"]} for rows in by_method.values()]
    return sorted(set.intersection(*solved)) if solved else []


def paired_sod(rows: list[dict], paired: list[int], demo_duration: float) -> float | None:
    """SOD over the episodes every compared method solved (None when there are none)."""
    d = [r["duration"] for r in rows if r["episode"] in set(paired)]
    return float(demo_duration / np.mean(d)) if d else None


def source_commit() -> str | None:
    """The git commit race runs from, when it runs from a git checkout (None otherwise)."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def aggregate(rows: list[dict], demo_duration: float) -> dict:
    from racecli.core import sod_bootstrap_interval, speedup_over_demo, success_rate, wilson_interval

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
        "episodes": len(rows), "sr": sr.value, "sr_se": sr.stderr, "sr_wilson95": list(wilson_interval(succ)),
        "sod": speedup_over_demo([demo_duration], durs, succ) if any(succ) else None,
        "sod_bootstrap95": list(sod_bootstrap_interval(demo_duration, durs, succ)) if any(succ) else None,
        "mean_success_duration": float(np.mean([d for d, s in zip(durs, succ) if s])) if any(succ) else None,
        "joint_error": sum(r["joint_error_sum"] for r in rows) / je_n if je_n else None,
        "chunk_error": ce, "smoothness": mean("smoothness"), "controllability": mean("controllability"),
        "consistency": mean("consistency"), "fallback_rate": sum(r["fallbacks"] for r in rows) / plans if plans else None,
        "deferred_rate": deferred / (plans + deferred) if plans else None,
        "smoothing_shift": mean("smoothing_shift"),
        # why plans fell back (core.retime.FALLBACK_KINDS), and how many of a take-over's waypoints
        # the reference had passed during inference (asynchronous race)
        "fallback_kinds": _totals(r.get("fallback_kinds", {}) for r in rows) if plans else None,
        "stale_waypoints": mean("stale"),
        "inference_calls": float(np.mean([r["inference_calls"] for r in rows])),
    }


def _totals(counts) -> dict:
    """The sum of ``{name: count}`` records, by name."""
    from collections import Counter

    return dict(sorted(sum((Counter(c) for c in counts), Counter()).items()))


def costs(rows: list[dict]) -> dict:
    """Wall-clock costs on the machine that ran the point (rows of older runs have none): policy
    inference per call (all N samples of Best-of-N) and the executor's work per chunk (planning,
    ranking, checking, and its setpoints until the next chunk), in ms."""
    tm = [r["timers"] for r in rows if r.get("timers")]
    calls = sum(t.get("calls", 0.0) for t in tm)
    if not tm or not calls:
        return {"inference_ms_per_call": None, "executor_ms_per_chunk": None}
    return {"inference_ms_per_call": 1e3 * sum(t.get("inference", 0.0) for t in tm) / calls,
            "executor_ms_per_chunk": 1e3 * sum(t.get("planning", 0.0) for t in tm) / calls}


RESULT_AFFECTING = ("task", "methods", "episodes", "delay", "seed", "n_candidates", "horizon_s", "use_tts", "use_topp",
                    "tts_objective", "lookahead", "smoothing", "robot", "margin", "limits", "policy", "command_policy", "dataset", "logs",
                    "policy_sha256", "command_policy_sha256", "dataset_sha256")


def input_digest(path) -> str | None:
    """sha256 of an input as a run depends on it: a file's bytes; for a policy folder, its own
    files (weights, config, processors; not checkpoints/ or other sub-folders), by name. A
    retrained or converted policy at the same path therefore has another digest."""
    import hashlib

    from racecli.io.atomic import sha256_file

    if path is None:
        return None
    p = Path(path)
    if p.is_file():
        return sha256_file(p)
    h = hashlib.sha256()
    for f in sorted(x for x in p.iterdir() if x.is_file()):
        h.update(f.name.encode() + b"\0" + sha256_file(f).encode())
    return h.hexdigest()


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
            if k.endswith("_sha256") and not [d for d in diff if not d.endswith("_sha256")]:
                what = k.removesuffix("_sha256")
                then = (prev.get(k) or "not recorded")[:12]
                raise InputError(f"--resume: the {what} {run_config.get(what)} is not what {out_dir}'s episodes were run with "
                                 f"(sha256 {then} then, {str(run_config.get(k))[:12]} now); run it in a new folder")
            raise InputError(f"--resume: {out_dir} was run with {k}={prev.get(k)!r}, this run has {k}={run_config.get(k)!r} "
                             f"(differing: {', '.join(diff)})")
        return
    if ((out_dir / "results.json").exists() or (out_dir / "episodes").exists()) and not overwrite:
        raise OutputExistsError(out_dir / "results.json")
    import shutil

    # --overwrite replaces race's own files of the previous run (nothing else in the folder)
    for stale in ("results.json", "episodes.csv"):
        (out_dir / stale).unlink(missing_ok=True)
    for stale in ("episodes", "logs", "videos"):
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
    if run_config.get("video"):
        (out_dir / "videos").mkdir(exist_ok=True)


def demos_of(cfg: EvalConfig) -> Path:
    """The demonstrations SOD is measured on: ``cfg.dataset``, else the policy's training data (a
    LeRobot dataset converted from robomimic: its source HDF5)."""
    dataset = cfg.dataset
    if dataset is None:
        rc = Path(cfg.policy or cfg.command_policy) / "race_config.json"
        if rc.is_file():
            try:
                doc = json.loads(rc.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise FileFormatError(f"{rc}: not valid JSON") from None
            dataset = doc.get("dataset") if isinstance(doc, dict) else None
    if dataset is not None and Path(dataset).is_dir():
        info = Path(dataset) / "meta" / "info.json"
        try:
            doc = json.loads(info.read_text()) if info.is_file() else {}
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise FileFormatError(f"{info}: not valid JSON") from None
        race_meta = doc.get("race", {}) if isinstance(doc, dict) else {}
        dataset = race_meta.get("source", dataset) if isinstance(race_meta, dict) else dataset
    if dataset is None or not str(dataset).endswith((".hdf5", ".h5")):
        raise InputError("give --dataset DEMOS.hdf5 to measure the demonstrations' mean duration (for SOD)")
    return Path(dataset)


def _check_policy_cameras(policy: Path, task: str, option: str) -> None:
    """A camera policy's cameras are in the task's scene (before any worker starts)."""
    from racecli.datasets.images import CameraSpec

    doc = json.loads((Path(policy) / "config.json").read_text(encoding="utf-8"))
    feats = doc.get("input_features") if isinstance(doc, dict) else None
    wanted = CameraSpec.of_policy(feats if isinstance(feats, dict) else {}).names
    if not wanted:
        return
    from racecli.sim.cameras import scene_cameras
    from racecli.sim.robosuite_env import make_env

    have = scene_cameras(make_env(task).sim.model._model)
    lacking = [c for c in wanted if c not in have]
    if lacking:
        raise InputError(f"{option} {policy} sees the camera{'s' if len(lacking) > 1 else ''} {', '.join(lacking)}, "
                         f"which the {task} scene lacks; its cameras: {', '.join(have)}")


def evaluate(cfg: EvalConfig, out_dir, *, resume: bool = False, overwrite: bool = False, progress=None) -> dict:
    """Run every (method, episode) of ``cfg`` and write results.json / episodes.csv into ``out_dir``.

    Each finished episode is saved at once (episodes/*.json; its MCAP log under logs/), so an
    interrupted run keeps them and ``resume=True`` runs only the missing ones. Results do not depend
    on ``cfg.workers``, ``cfg.backend`` or resuming: episodes are seeded by index and merged in job
    order. ``backend="ray"`` runs episodes as Ray tasks; logs are then written by the workers, so
    RUN_DIR must be on a filesystem they share. ``progress(done, total, row)`` after each episode."""
    from racecli import SCHEMA_VERSION, __version__
    from racecli.errors import InterruptedRunError
    from racecli.io.atomic import check_not_input, write_text_atomic
    from racecli.learn.finetune import check_checkpoint
    from racecli.parallel import run_jobs
    from racecli.robots import DEFAULT_MARGIN, Robot
    from racecli.runtime.executors import parse_method

    # every input is checked before RUN_DIR is touched (the options were, by EvalConfig)
    out_dir = Path(out_dir)
    inputs_given = [cfg.policy, cfg.command_policy, cfg.dataset, cfg.limits]
    check_not_input(out_dir, inputs_given, what="--out")
    if cfg.policy:
        check_checkpoint(cfg.policy, "--policy")
        _check_policy_cameras(cfg.policy, cfg.task, "--policy")
    if cfg.command_policy:
        check_checkpoint(cfg.command_policy, "--command-policy")
        _check_policy_cameras(cfg.command_policy, cfg.task, "--command-policy")
    Robot.load(cfg.robot, margin=DEFAULT_MARGIN if cfg.margin is None else cfg.margin, limits_toml=cfg.limits)
    dataset = demos_of(cfg) if cfg.demo_duration is None else cfg.dataset
    if cfg.dataset is None and dataset is not None:  # inferred from the policy: not checked above
        check_not_input(out_dir, [dataset], what="--out")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir} is a file; expected a run folder")
    if not resume and not out_dir.parent.is_dir():
        raise InputError(f"output folder {out_dir.parent} does not exist")
    methods, episodes, task = list(cfg.methods), cfg.episodes, cfg.task
    parsed = [parse_method(m) for m in methods]
    demo_duration = demo_duration_of(dataset) if cfg.demo_duration is None else float(cfg.demo_duration)
    config = cfg.recorded()
    inputs = {"policy": str(cfg.policy) if cfg.policy else None,
              "command_policy": str(cfg.command_policy) if cfg.command_policy else None,
              "dataset": str(dataset) if dataset is not None else None}
    # what the paths held: a run resumes only onto episodes of the same weights and demonstrations
    inputs.update({f"{k}_sha256": input_digest(v) for k, v in list(inputs.items())})
    _prepare_run_dir(out_dir, {"task": task, **config, **inputs, "logs": cfg.logs}, resume, overwrite)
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
            log = str(out_dir / "logs" / f"{_episode_stem(m, e)}.mcap") if cfg.logs else None
            video = str(out_dir / "videos" / f"{_episode_stem(m, e)}.webm") if e < cfg.video else None
            jobs.append(((m, e), EpisodeJob(cfg, m, e, cfg.seed * 100_003 + e, log, video)))
    total = len(methods) * episodes
    resumed = len(rows)
    t0 = time.perf_counter()

    def on_result(key, row):
        row = json.loads(json.dumps(row, default=float))  # as a resumed run reads it back
        write_text_atomic(_episode_file(out_dir, *key), json.dumps(row, default=float), overwrite=True)
        rows[key] = row
        if progress:
            progress(len(rows), total, row)

    from racecli.io.atomic import sweep_temporaries

    written = [p for _, j in jobs for p in (j.log, j.video)] + [_episode_file(out_dir, *k) for k, _ in jobs]
    try:
        with sweep_temporaries(written):  # a worker killed mid-write leaves its hidden temporaries
            stats = run_jobs("racecli.sim.evaluate:_run_one", jobs, init="racecli.sim.evaluate:_init_worker",
                             init_args=(cfg,), pool=cfg.pool, on_result=on_result)
    except KeyboardInterrupt:
        raise InterruptedRunError(f"interrupted: {len(rows)} of {total} episodes finished and kept in {out_dir}; "
                                  f"run again with --resume {out_dir} to finish") from None
    ordered = [rows[(m, e)] for m in methods for e in range(episodes)]
    points = []
    by_method = {m: [r for r in ordered if r["method"] == m] for m in methods}
    paired = paired_episodes(by_method)
    for m, (name, rate) in zip(methods, parsed):
        points.append({"method": name, "rate": rate, "delay": cfg.delay, **aggregate(by_method[m], demo_duration),
                       "sod_paired": paired_sod(by_method[m], paired, demo_duration), "paired_episodes": len(paired)})
    doc = {
        "schema_version": SCHEMA_VERSION, "kind": "race.eval.sim", "race_version": __version__,
        "commit": source_commit(), "task": task,
        # (wall-clock, so apart from the points, which a re-run reproduces exactly)
        "costs": {m: costs(by_method[m]) for m in methods},
        "demo_duration": demo_duration,
        "demo_duration_to": "first success", "demo_duration_source": "--demo-duration" if cfg.demo_duration is not None else "dataset", "points": points, "inputs": inputs, "config": config,
        "retries": {"worker_failures": stats.worker_failures, "retried_episodes": stats.retried_jobs},
        "videos": [{"method": r["method"], "episode": r["episode"], "seed": r["seed"], "success": r["success"],
                    "duration": r["duration"], **r["video"]} for r in ordered if r.get("video")],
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
