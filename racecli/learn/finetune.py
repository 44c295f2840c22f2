"""`finetune`: train or fine-tune a lerobot policy (Diffusion, ACT) on desired-state or command targets.

Built on lerobot's own pieces: ``make_policy_config`` / ``make_policy``, ``make_pre_post_processors``
(normalisation from the dataset's stats), the policy's optimizer and scheduler presets, lerobot's
``LeRobotDataset`` with ``resolve_delta_timestamps`` and ``EpisodeAwareSampler``. The step is
lerobot's ``update_policy`` without accelerate: forward, backward, grad clipping, optimizer and
scheduler steps.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from racecli.datasets.lerobot_io import VIDEO_BACKEND, torchvision_video_warning_off
from racecli.errors import DependencyError, FileFormatError, InputError, OutputExistsError
from racecli.learn.config import FinetuneConfig
from racecli.learn.dataset_view import check_observations, check_training_data
from racecli.learn.presets import RACE_KEYS

CKPT_DIR = "checkpoints"
TRAINING_STATE = "training_state.pt"


def check_training_state(path: Path) -> None:
    if not path.is_file():
        raise FileFormatError(f"--resume: {path} is missing; the checkpoint cannot be resumed")


def load_training_state(path: Path) -> dict:
    """The optimizer/scheduler state of a checkpoint, loaded as data only: tensors, numbers,
    strings and containers (``torch.load(weights_only=True)``). A file that needs anything else to
    load (a pickled object, which could run code) is refused."""
    import pickle

    import torch

    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"--resume: {path} is not a plain training state (race loads tensors and numbers only, "
                              f"never pickled objects): {first[:160]}") from None
    if not isinstance(state, dict) or not isinstance(state.get("step"), int) or "optimizer" not in state:
        raise FileFormatError(f"--resume: {path} holds no training state (expected step and optimizer)")
    return state


@dataclass(frozen=True)
class FinetuneReport:
    out: str
    steps: int
    final_loss: float
    seconds: float
    step_seconds: float
    dataset: str
    target: str
    policy: str

    def as_dict(self):
        return asdict(self)


def _imports():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TQDM_DISABLE", "1")
    try:
        import torch  # noqa: F401
        from lerobot.datasets.factory import resolve_delta_timestamps  # noqa: F401
    except ImportError as exc:
        raise DependencyError(str(exc.name or "lerobot"), "learn") from None


def check_checkpoint(path: Path, option: str = "--from") -> str:
    """The policy type of a lerobot checkpoint folder (config.json with a type), or an error."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{option} {path}: not found (expected a lerobot checkpoint folder)")
    cfg = path / "config.json"
    if not cfg.is_file():
        raise FileFormatError(f"{option} {path}: not a lerobot checkpoint (no config.json; expected a folder written by save_pretrained)")
    try:
        doc = json.loads(cfg.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        doc = None
    t = doc.get("type") if isinstance(doc, dict) else None
    if not t or not isinstance(t, str):
        raise FileFormatError(f"{option} {path}: config.json has no policy 'type'; not a lerobot policy checkpoint")
    if not (path / "model.safetensors").is_file():
        raise FileFormatError(f"{option} {path}: no model.safetensors; not a lerobot policy checkpoint")
    return t


@dataclass
class Training:
    """What a checkpoint keeps besides the policy for ``--resume``: the optimizer, the scheduler
    (if any) and the weight average (``--ema``, if any)."""

    optimizer: Any = None
    scheduler: Any = None
    average: Any = None


def save_checkpoint(dirpath: Path, policy, pre, post, training: Training | None = None, step: int = 0,
                    extra: dict | None = None):
    """A checkpoint folder: the policy (the weight average when training keeps one), its
    processors, and the training state (optimizer, scheduler, and the average with the raw
    weights) that ``--resume`` continues from."""
    import torch

    training = training or Training()
    optimizer, scheduler, average = training.optimizer, training.scheduler, training.average

    tmp = dirpath.with_name(f".{dirpath.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if average is not None:
        with average.swapped():
            policy.save_pretrained(tmp)
    else:
        policy.save_pretrained(tmp)
    pre.save_pretrained(tmp)
    post.save_pretrained(tmp)
    state = {"step": step}
    if optimizer is not None:
        state["optimizer"] = optimizer.state_dict()
    if scheduler is not None:
        state["scheduler"] = scheduler.state_dict()
    if average is not None:
        state["ema"] = average.state_dict()
    torch.save(state, tmp / TRAINING_STATE)
    (tmp / "race_train.json").write_text(json.dumps({"step": step, **(extra or {})}, indent=1, default=str))
    if dirpath.exists():
        shutil.rmtree(dirpath)
    os.replace(tmp, dirpath)


def half_weights(model_file: Path) -> None:
    """Rewrite a saved policy's floating-point tensors as float16 (atomically, metadata kept)."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(model_file), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    tensors = {k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in tensors.items()}
    tmp = model_file.with_name(f".{model_file.name}.tmp")
    save_file(tensors, str(tmp), metadata=meta)
    os.replace(tmp, model_file)


def train_step(policy, batch, optimizer, scheduler, clip: float):
    """One update, as lerobot's ``update_policy`` (without accelerate): forward, backward, clip,
    optimizer and scheduler steps, then the policy's own ``update`` hook if it has one."""
    import torch

    loss, _ = policy.forward(batch)
    loss.backward()
    if clip > 0:
        torch.nn.utils.clip_grad_norm_(policy.parameters(), clip)
    optimizer.step()
    optimizer.zero_grad()
    if scheduler is not None:
        scheduler.step()
    if hasattr(policy, "update"):
        policy.update()
    return loss


def finetune(dataset, out, settings: FinetuneConfig, *, from_ckpt=None, resume: bool = False, overwrite: bool = False,
             progress=None) -> FinetuneReport:
    """Train ``settings.policy`` on ``dataset``'s ``settings.target`` targets into the checkpoint
    folder ``out`` (loads with lerobot's ``from_pretrained``), from ``from_ckpt`` if given, or
    continuing the latest checkpoint in ``out`` (``resume``). ``progress(step, total, loss)``."""
    policy_type, target, preset_name = settings.policy, settings.target, settings.preset
    from racecli.datasets.relabel import detect_format
    from racecli.io.atomic import check_not_input
    from racecli.learn.presets import preset

    out = Path(out)
    opts = preset(policy_type, preset_name)
    # OUT is never, never holds and never lies inside the dataset or the starting checkpoint
    check_not_input(out, [dataset, from_ckpt], what="--out")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; expected a checkpoint folder")
    if not out.parent.is_dir():
        raise InputError(f"output folder {out.parent} does not exist")
    detect_format(Path(dataset))
    if from_ckpt is not None:
        t = check_checkpoint(Path(from_ckpt))
        if t != policy_type:
            raise InputError(f"--from {from_ckpt} is a {t!r} policy; --policy says {policy_type!r}")
    resume_dir = None
    if out.exists():
        ckpts = sorted((out / CKPT_DIR).glob("step_*")) if (out / CKPT_DIR).is_dir() else []
        if resume and ckpts:
            resume_dir = ckpts[-1]
            check_checkpoint(resume_dir, "--resume")
            check_training_state(resume_dir / TRAINING_STATE)
        elif resume:
            raise InputError(f"--resume: {out} holds no checkpoint to resume ({CKPT_DIR}/step_*)")
        elif not overwrite:
            raise OutputExistsError(out)
    elif resume:
        raise InputError(f"--resume: {out} does not exist (nothing to resume)")
    check_training_data(dataset, target)
    check_observations(dataset, settings.observations)
    _imports()
    import torch

    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    if resume_dir is not None:
        load_training_state(resume_dir / TRAINING_STATE)  # refused before anything is written or loaded
    if out.exists() and resume_dir is None:
        shutil.rmtree(out)  # --overwrite (checked above: OUT holds no input)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with torchvision_video_warning_off():
            return _train(dataset, out, settings, from_ckpt, resume_dir, progress, opts)
    except BaseException as exc:
        started = (out / "train_log.csv").exists() and len((out / "train_log.csv").read_text().splitlines()) > 1
        if created and not (started and isinstance(exc, KeyboardInterrupt)):
            shutil.rmtree(out, ignore_errors=True)  # nothing worth keeping: no partial output
        raise


def _input_features(features: dict, kinds: tuple[str, ...], dataset) -> dict:
    """lerobot PolicyFeatures of the observations the policy sees (``FinetuneConfig.observations``)."""
    from lerobot.datasets.utils import dataset_to_policy_features

    from racecli.learn.dataset_view import observation_features

    policy_features = dataset_to_policy_features(features)
    return {k: policy_features[k] for k in observation_features(features, kinds, str(dataset))}


def _fit_crop(cfg, fraction: float | None) -> None:
    """Diffusion's crop: ``fraction`` of the cameras' size (``CameraSpec`` refuses cameras of
    different sizes)."""
    from racecli.datasets.images import CameraSpec

    spec = CameraSpec.of_policy(cfg.input_features)
    if spec.names and fraction is not None and hasattr(cfg, "crop_shape"):
        cfg.crop_shape = (max(8, int(spec.height * fraction)), max(8, int(spec.width * fraction)))


def _train(dataset, out, settings: FinetuneConfig, from_ckpt, resume_dir, progress, opts):
    policy_type, target, steps, preset_name = settings.policy, settings.target, settings.steps, settings.preset
    batch_size, seed, save_every, lr = settings.batch_size, settings.seed, settings.save_every, settings.lr
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.sampler import EpisodeAwareSampler
    from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors

    from racecli import __version__
    from racecli.learn.dataset_view import training_dataset

    root = training_dataset(dataset, target, out / ".dataset")
    repo_id = f"race/{Path(root).name}"
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    torch.manual_seed(seed)
    start = resume_dir or (Path(from_ckpt) if from_ckpt else None)
    if start is not None:
        cfg = PreTrainedConfig.from_pretrained(start)
        cfg.pretrained_path = str(start)
        want = tuple(meta.features["action"]["shape"])
        have = tuple(cfg.output_features["action"].shape) if "action" in cfg.output_features else None
        if have is not None and have != want:
            raise InputError(f"{start} predicts actions of shape {have}; the {target} targets of {dataset} have shape {want}")
        lacking = [k for k in cfg.input_features if k not in meta.features]
        if lacking:
            raise InputError(f"{start} sees {', '.join(lacking)}, which {dataset} lacks; it has {', '.join(meta.features)}")
    else:
        lerobot_opts = {k: v for k, v in opts.items() if k not in RACE_KEYS}
        cfg = make_policy_config(policy_type, device="cpu", push_to_hub=False, **lerobot_opts,
                                 **({"optimizer_lr": lr} if lr else {}))
        cfg.input_features = _input_features(meta.features, settings.observations, dataset)
        _fit_crop(cfg, opts.get("crop_fraction"))
    cfg.device = "cpu"
    if hasattr(cfg, "pretrained_backbone_weights"):
        cfg.pretrained_backbone_weights = None  # never fetched: a checkpoint's weights replace them
    delta = resolve_delta_timestamps(cfg, meta)
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=delta, video_backend=VIDEO_BACKEND)
    import contextlib

    with contextlib.redirect_stdout(sys.stderr):  # from a checkpoint lerobot prints "Loading weights ..." (would corrupt --json)
        policy = make_policy(cfg, ds_meta=meta)
    if start is not None:
        pre, post = make_pre_post_processors(cfg, pretrained_path=str(start))
    else:
        pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    optimizer = cfg.get_optimizer_preset().build(policy.parameters())
    sched_cfg = cfg.get_scheduler_preset()
    scheduler = sched_cfg.build(optimizer, steps) if sched_cfg is not None else None
    step0 = 0
    average = None
    if settings.ema:
        from racecli.learn.averaging import WeightAverage

        average = WeightAverage(policy)
    if resume_dir is not None:
        state = load_training_state(resume_dir / TRAINING_STATE)
        step0 = int(state["step"])
        optimizer.load_state_dict(state["optimizer"])
        if scheduler is not None and "scheduler" in state:
            scheduler.load_state_dict(state["scheduler"])
        if average is not None:
            if "ema" not in state:
                raise InputError(f"--resume --ema: {resume_dir} was trained without --ema (it holds no weight average)")
            average.load_state_dict(state["ema"])
        elif "ema" in state:
            raise InputError(f"--resume: {resume_dir} was trained with --ema; resume it with --ema")
    training = Training(optimizer, scheduler, average)
    drop = getattr(cfg, "drop_n_last_frames", 0) or 0
    gen = torch.Generator().manual_seed(seed + step0)
    sampler = EpisodeAwareSampler(meta.episodes["dataset_from_index"], meta.episodes["dataset_to_index"],
                                  drop_n_last_frames=drop, shuffle=True) if drop else None
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=sampler is None, sampler=sampler,
                                         num_workers=0, drop_last=False, generator=gen if sampler is None else None)
    provenance = {"schema_version": 1, "race_version": __version__, "dataset": str(dataset), "training_root": str(root),
                  "target": target, "policy": policy_type, "preset": preset_name,
                  "observations": sorted(cfg.input_features), "video_backend": VIDEO_BACKEND, "from": str(from_ckpt) if from_ckpt else None,
                  "seed": seed, "batch_size": batch_size, "steps": steps, "ema": settings.ema, "weights": settings.weights}
    (out / "race_config.json").write_text(json.dumps({**provenance, "policy_config": json.loads(json.dumps(cfg.__dict__, default=str))}, indent=1))
    log_path = out / "train_log.csv"
    new_log = not log_path.exists()
    logf = open(log_path, "a", newline="")
    writer = csv.writer(logf)
    if new_log:
        writer.writerow(["step", "loss", "lr", "seconds"])
    clip = getattr(cfg.get_optimizer_preset(), "grad_clip_norm", 10.0)
    policy.train()
    t0 = time.perf_counter()
    loss_v = float("nan")
    step = step0

    def batches():
        while True:
            yield from loader

    it = batches()
    step_times = []
    try:
        while step < steps:
            ts = time.perf_counter()
            loss = train_step(policy, pre(next(it)), optimizer, scheduler, clip)
            if average is not None:
                average.update()
            step += 1
            step_times.append(time.perf_counter() - ts)
            loss_v = float(loss.item())
            writer.writerow([step, f"{loss_v:.6f}", f"{optimizer.param_groups[0]['lr']:.3e}", f"{time.perf_counter() - t0:.3f}"])
            if step % 25 == 0:
                logf.flush()
            if progress:
                progress(step, steps, loss_v)
            if save_every and step % save_every == 0 and step < steps:
                save_checkpoint(out / CKPT_DIR / f"step_{step:07d}", policy, pre, post, training, step, provenance)
    except KeyboardInterrupt:
        save_checkpoint(out / CKPT_DIR / f"step_{step:07d}", policy, pre, post, training, step, provenance)
        logf.close()
        raise
    logf.close()
    # the final policy at OUT (what from_pretrained(OUT) loads), and a resumable checkpoint
    save_checkpoint(out / CKPT_DIR / f"step_{step:07d}", policy, pre, post, training, step, provenance)
    for f in (out / CKPT_DIR / f"step_{step:07d}").iterdir():
        if f.name != TRAINING_STATE:
            shutil.copy(f, out / f.name)
    if settings.weights == "float16":
        half_weights(out / "model.safetensors")
    el = time.perf_counter() - t0
    med = sorted(step_times)[len(step_times) // 2] if step_times else float("nan")
    return FinetuneReport(str(out), step, loss_v, el, med, str(dataset), target, policy_type)
