"""LeRobot (v3.0) datasets: convert from/to robomimic HDF5 and relabel, through lerobot's own
dataset classes and tools (``LeRobotDataset.create``, ``dataset_tools.modify_features``)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.datasets.config import ConvertConfig, RelabelConfig
from racecli.datasets.images import camera_of, feature_of, hdf5_cameras, hdf5_key
from racecli.errors import DependencyError, FileFormatError, InputError
from racecli.io.atomic import atomic_dir, check_output
from racecli.io.quiet import native_stderr_silenced

PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]
TASK_TEXT = {"Lift": "lift the cube", "Stack": "stack the red cube on the green cube",
             "PickPlaceCan": "put the can in its bin",
             "NutAssemblySquare": "put the square nut on the square peg"}


def _version() -> str:
    from racecli import __version__

    return __version__


def _lerobot():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TQDM_DISABLE", "1")
    try:
        import datasets

        datasets.disable_progress_bars()
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        return LeRobotDataset
    except ImportError:
        raise DependencyError("lerobot", "learn") from None


def open_lerobot(root: str | Path, repo_id: str | None = None):
    root = Path(root)
    check_videos(root, check_info(root))
    LeRobotDataset = _lerobot()
    try:
        ds = LeRobotDataset(repo_id or f"local/{root.name}", root=root, video_backend=VIDEO_BACKEND)
    except Exception as exc:
        raise FileFormatError(f"{root}: lerobot could not open it ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    n = len(ds.hf_dataset)
    if int(ds.meta.total_frames) != n:
        raise FileFormatError(f"{root}: meta/info.json says total_frames {ds.meta.total_frames}; the data hold {n} frames")
    return ds


def check_info(root: Path) -> dict:
    """meta/info.json of a LeRobot dataset, with the fields race relies on checked."""
    info = root / "meta" / "info.json"
    if not info.is_file():
        raise FileFormatError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    try:
        doc = json.loads(info.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{info} is not valid JSON ({type(exc).__name__})") from None
    if not isinstance(doc, dict):
        raise FileFormatError(f"{info}: expected a JSON object; found {type(doc).__name__}")
    fps = doc.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps) or not 0 < fps <= 10_000:
        raise FileFormatError(f"{info}: fps must be a number in (0, 10000]; found {fps!r}")
    for key in ("total_frames", "total_episodes"):
        v = doc.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise FileFormatError(f"{info}: {key} must be a non-negative integer; found {v!r}")
    if not isinstance(doc.get("features"), dict):
        raise FileFormatError(f"{info}: features must be an object of feature specs; found {type(doc.get('features')).__name__}")
    return doc


VIDEO_BACKEND = "pyav"  # lerobot's default, torchcodec, needs a system FFmpeg; PyAV ships its own


@contextlib.contextmanager
def torchvision_video_warning_off():
    """lerobot's PyAV path goes through torchvision.io, which warns of its own deprecation once per
    process; kept off race's output (the filter is scoped to the block)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*video decoding and encoding capabilities of torchvision")
        yield


def video_features(info: dict) -> tuple[str, ...]:
    return tuple(k for k, v in info["features"].items() if isinstance(v, dict) and v.get("dtype") == "video")


def video_files(root: Path, info: dict) -> list[tuple[str, Path]]:
    """(feature, file) of every video file the episodes of a LeRobot v3 dataset refer to."""
    keys = video_features(info)
    if not keys:
        return []
    import pyarrow.parquet as pq

    template = info.get("video_path")
    if not isinstance(template, str):
        raise FileFormatError(f"{root}/meta/info.json: has video features ({', '.join(keys)}) but no video_path")
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise FileFormatError(f"{root}: no episode metadata (meta/episodes/*/*.parquet)")
    out: dict[tuple[str, Path], None] = {}
    for f in files:
        try:
            table = pq.read_table(f)
        except Exception as exc:  # pyarrow raises several kinds for a damaged file
            raise FileFormatError(f"{f}: not a readable parquet file ({type(exc).__name__})") from None
        for k in keys:
            cols = (f"videos/{k}/chunk_index", f"videos/{k}/file_index")
            if any(c not in table.column_names for c in cols):
                raise FileFormatError(f"{f}: no {cols[0]} / {cols[1]} columns for the video feature {k}")
            for c, i in zip(table.column(cols[0]).to_pylist(), table.column(cols[1]).to_pylist()):
                out[(k, root / template.format(video_key=k, chunk_index=int(c), file_index=int(i)))] = None
    return list(out)


def check_videos(root: str | Path, info: dict) -> None:
    """Every video file of a LeRobot dataset (``info``: its checked meta/info.json) is there and
    decodes (its first frame, with the feature's size); else an error naming the file."""
    root = Path(root)
    pairs = video_files(root, info)
    if not pairs:
        return
    try:
        import av
    except ImportError:
        raise DependencyError("av", "learn") from None
    for key, path in pairs:
        if not path.is_file():
            raise FileFormatError(f"{root}: the video file {path.relative_to(root)} of {key} is missing")
        shape = info["features"][key].get("shape") or ()
        try:
            with native_stderr_silenced(), av.open(str(path)) as container:
                frame = next(container.decode(video=0), None)
        except (av.error.FFmpegError, ValueError, OSError) as exc:
            raise FileFormatError(f"{path}: not a readable video of {key} ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        if frame is None:
            raise FileFormatError(f"{path}: the video of {key} holds no frames")
        if len(shape) == 3 and (frame.height, frame.width) != tuple(shape[:2]):
            raise FileFormatError(f"{path}: frames of {frame.height} x {frame.width}; meta/info.json says {key} is "
                                  f"{shape[0]} x {shape[1]}")


def _env_args(src, in_path) -> dict:
    raw = src["data"].attrs.get("env_args", "{}")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    try:
        doc = json.loads(raw) if isinstance(raw, str) else None
    except json.JSONDecodeError:
        doc = None
    if not isinstance(doc, dict) or not isinstance(doc.get("env_kwargs", {}), dict):
        raise FileFormatError(f"{in_path}: data attribute env_args must be a JSON object (robomimic's env metadata); "
                              f"found {str(raw)[:60]!r}")
    return doc


def _fps(env_args: dict, in_path) -> int:
    v = env_args.get("env_kwargs", {}).get("control_freq", 20)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not 1 <= v <= 10_000 or v != int(v):
        raise FileFormatError(f"{in_path}: env_args control_freq must be a whole number of Hz in [1, 10000]; found {v!r}")
    return int(v)


def _read_demo(g, name: str, keys: tuple, action_source: str, in_path) -> dict:
    """One demo's arrays, checked: 2-D float arrays, one row per step, finite."""
    out = {}
    for k in keys:
        if k not in g:
            raise FileFormatError(f"{in_path}: {name} lacks {k}; keys: {', '.join(sorted(g.keys()))}")
        ds = g[k]
        if not hasattr(ds, "shape") or not hasattr(ds, "dtype"):
            raise FileFormatError(f"{in_path}: {name}/{k} must be a dataset (array); found a group")
        if ds.dtype.kind not in "fiu":
            raise FileFormatError(f"{in_path}: {name}/{k} must hold numbers; found dtype {ds.dtype}")
        v = ds[()]
        if v.ndim != 2 or v.shape[0] == 0:
            raise FileFormatError(f"{in_path}: {name}/{k} must be a 2-D array (steps x dims); found shape {v.shape}")
        if not np.all(np.isfinite(v)):
            t, j = np.argwhere(~np.isfinite(v))[0]
            raise FileFormatError(f"{in_path}: {name}/{k} holds {v[t, j]} at step {t}, dim {j}; every value must be finite")
        out[k] = v
    n = out[action_source].shape[0]
    bad = {k: v.shape[0] for k, v in out.items() if v.shape[0] != n}
    if bad:
        raise FileFormatError(f"{in_path}: {name} has {n} steps of {action_source} but " +
                              ", ".join(f"{k} has {m}" for k, m in bad.items()))
    return out


def robomimic_to_lerobot(in_path, out_dir, repo_id: str | None = None, task: str | None = None,
                         overwrite: bool = False, progress=None, action_source: str = "actions") -> dict:
    """observation.state = [robot0_joint_pos, robot0_gripper_qpos], observation.environment_state =
    object, action = actions (and action_command = actions_command when relabeled).
    ``action_source="actions_command"`` makes the original commands the `action` (no action_command)."""
    from racecli.datasets.robomimic import demo_names, open_robomimic

    LeRobotDataset = _lerobot()
    out_dir = Path(out_dir)
    check_output(out_dir, overwrite, (in_path,), kind="dir")
    src = open_robomimic(in_path)
    try:
        names = demo_names(src)
        if not names:
            raise FileFormatError(f"{in_path}: no demo_K groups under data")
        env_args = _env_args(src, in_path)
        fps = _fps(env_args, in_path)
        task = task or TASK_TEXT.get(env_args.get("env_name", ""), env_args.get("env_name", "task"))
        g0 = src["data"][names[0]]
        if "obs" not in g0 or action_source not in g0:
            raise FileFormatError(f"{in_path}: {names[0]} needs obs and {action_source}; keys: {', '.join(sorted(g0.keys()))}")
        relabeled = "actions_command" in g0 and action_source == "actions"
        keys = ("obs/robot0_joint_pos", "obs/robot0_gripper_qpos", "obs/object", action_source) + (("actions_command",) if relabeled else ())
        for k in ("robot0_joint_pos", "robot0_gripper_qpos", "object"):
            if k not in g0["obs"]:
                raise FileFormatError(f"{in_path}: obs lacks {k!r}; available keys: {', '.join(sorted(g0['obs'].keys()))}")
        first = _read_demo(g0, names[0], keys, action_source, in_path)
        a_dim = first[action_source].shape[1]
        nj = first["obs/robot0_joint_pos"].shape[1]
        arm = PANDA_ARM if nj == 7 else [f"joint{i}" for i in range(nj)]
        state_names = arm + ["gripper_left", "gripper_right"]
        if relabeled:
            act_names = arm + ["gripper"] if a_dim == nj + 1 else [f"a{i}" for i in range(a_dim)]
            cmd_dim = first["actions_command"].shape[1]
        else:
            act_names = ["dx", "dy", "dz", "dax", "day", "daz", "gripper"] if a_dim == 7 else [f"a{i}" for i in range(a_dim)]
        features = {
            "observation.state": {"dtype": "float32", "shape": (len(state_names),), "names": state_names},
            "observation.environment_state": {"dtype": "float32", "shape": (first["obs/object"].shape[1],), "names": None},
            "action": {"dtype": "float32", "shape": (a_dim,), "names": act_names},
        }
        if relabeled:
            cmd_names = ["dx", "dy", "dz", "dax", "day", "daz", "gripper"] if cmd_dim == 7 else [f"c{i}" for i in range(cmd_dim)]
            features["action_command"] = {"dtype": "float32", "shape": (cmd_dim,), "names": cmd_names}
        cameras = hdf5_cameras(g0["obs"])
        for cam, key in cameras.items():
            h, w = g0["obs"][key].shape[1:3]
            features[feature_of(cam)] = {"dtype": "video", "shape": (int(h), int(w), 3), "names": ["height", "width", "channels"]}
        dims = {k: v.shape[1] for k, v in first.items()}
        # every demo is read and checked before anything is written
        for name in names[1:]:
            d = _read_demo(src["data"][name], name, keys, action_source, in_path)
            for k, v in d.items():
                if v.shape[1] != dims[k]:
                    raise FileFormatError(f"{in_path}: {name}/{k} has {v.shape[1]} dims; {names[0]} has {dims[k]}")
            _check_images(src["data"][name], name, cameras, features, len(d[action_source]), in_path)
        _check_images(g0, names[0], cameras, features, len(first[action_source]), in_path)
        plan = _Conversion(str(in_path), tuple(names), keys, action_source, relabeled, features, fps, task,
                           repo_id or f"local/{out_dir.name}", cameras)
        with atomic_dir(out_dir, overwrite, (in_path,), create=False) as staged:
            frames = _write_lerobot(LeRobotDataset, src, plan, staged, progress)
    finally:
        src.close()
    return {"episodes": len(names), "frames": frames, "features": list(features), "output": str(out_dir)}


@dataclass(frozen=True)
class _Conversion:
    """What robomimic_to_lerobot checked and decided before writing anything."""

    in_path: str
    names: tuple  # demo groups, in order
    keys: tuple  # arrays read per demo
    action_source: str  # actions or actions_command
    relabeled: bool  # also write action_command
    features: dict
    fps: int
    task: str
    repo_id: str
    cameras: dict  # camera -> obs key of its frames (written as video features)


def _check_images(g, name: str, cameras: dict, features: dict, steps: int, in_path) -> None:
    """Every camera of the first demo, in every demo: (steps, H, W, 3) uint8, the same size."""
    for cam, key in cameras.items():
        if key not in g["obs"]:
            raise FileFormatError(f"{in_path}: {name}/obs lacks {key} (the first demo has camera {cam})")
        ds = g["obs"][key]
        want = (steps, *features[feature_of(cam)]["shape"])
        if getattr(ds, "dtype", None) != np.uint8 or tuple(ds.shape) != want:
            raise FileFormatError(f"{in_path}: {name}/obs/{key} must be uint8 frames of shape {want}; "
                                  f"found {getattr(ds, 'dtype', type(ds).__name__)} {tuple(getattr(ds, 'shape', ()))}")


def _write_lerobot(LeRobotDataset, src, plan: _Conversion, staged, progress) -> int:
    """Write the checked demos into a new LeRobot dataset at ``staged``; returns the frame count."""
    names, keys, action_source, relabeled, features, fps, task, repo_id, in_path = (
        plan.names, plan.keys, plan.action_source, plan.relabeled, plan.features, plan.fps, plan.task, plan.repo_id,
        plan.in_path)
    ds = LeRobotDataset.create(repo_id, fps=fps, features=features, root=staged,
                               robot_type="panda", use_videos=bool(plan.cameras))
    frames = 0
    for i, name in enumerate(names):
        d = _read_demo(src["data"][name], name, keys, action_source, in_path)
        state = np.concatenate([d["obs/robot0_joint_pos"], d["obs/robot0_gripper_qpos"]], axis=1).astype(np.float32)
        env = d["obs/object"].astype(np.float32)
        act = d[action_source].astype(np.float32)
        cmd = d["actions_command"].astype(np.float32) if relabeled else None
        frames_of = {feature_of(cam): src["data"][name]["obs"][key][()] for cam, key in plan.cameras.items()}
        for t in range(act.shape[0]):
            fr = {"observation.state": state[t], "observation.environment_state": env[t], "action": act[t], "task": task}
            if relabeled:
                fr["action_command"] = cmd[t]
            for feat, video in frames_of.items():
                fr[feat] = video[t]
            ds.add_frame(fr)
        with native_stderr_silenced() if plan.cameras else contextlib.nullcontext():  # the AV1 encoder's banner
            ds.save_episode()
        frames += act.shape[0]
        if progress:
            progress(i + 1, len(names))
    with native_stderr_silenced() if plan.cameras else contextlib.nullcontext():
        ds.finalize()
    info_path = staged / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["race"] = {"schema_version": 1, "race_version": _version(), "source": str(Path(in_path).resolve()),
                    "converted_from": "robomimic", "relabeled": relabeled}
    info_path.write_text(json.dumps(info, indent=4))
    return frames


def _is_gripper(name: str) -> bool:
    n = name.lower()
    return "gripper" in n or "finger" in n


def relabel_lerobot(in_dir, out_dir, cfg: RelabelConfig = RelabelConfig(), *, overwrite: bool = False,
                    dry_run: bool = False) -> dict:
    """``action`` becomes the next frame's ``observation.state`` within each episode (last frame
    repeats), mapped by feature names; the original is kept as ``action_command``; stats recomputed;
    videos copied as files."""
    from lerobot.datasets.compute_stats import get_feature_stats
    from lerobot.datasets.dataset_tools import modify_features
    from lerobot.datasets.utils import load_stats, write_stats

    gripper = cfg.gripper
    in_dir, out_dir = Path(in_dir), Path(out_dir)
    if not dry_run:
        check_output(out_dir, overwrite, (in_dir,), kind="dir")
    ds = open_lerobot(in_dir)
    feats = ds.meta.features
    for k in ("observation.state", "action"):
        if k not in feats:
            raise FileFormatError(f"{in_dir}: LeRobot dataset lacks feature {k!r}; features: {', '.join(feats)}")
    if "action_command" in feats:
        raise InputError(f"{in_dir} is already relabeled (has action_command)")
    s_names = list(feats["observation.state"].get("names") or [f"s{i}" for i in range(feats["observation.state"]["shape"][0])])
    a_names = list(feats["action"].get("names") or [f"a{i}" for i in range(feats["action"]["shape"][0])])
    if isinstance(s_names, dict):
        s_names = list(next(iter(s_names.values())))
    if isinstance(a_names, dict):
        a_names = list(next(iter(a_names.values())))
    hf = ds.hf_dataset.with_format("numpy")
    state = np.asarray(hf["observation.state"], dtype=np.float32)
    action = np.asarray(hf["action"], dtype=np.float32)
    ep = np.asarray(hf["episode_index"])
    gidx = np.asarray(hf["index"])
    for key, arr in (("observation.state", state), ("action", action)):
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise FileFormatError(f"{in_dir}: {key} must be a non-empty (frames x dims) array; found shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            t, j = np.argwhere(~np.isfinite(arr))[0]
            raise FileFormatError(f"{in_dir}: {key} holds {arr[t, j]} at frame {t}, dim {j}; every value must be finite")
    # next frame's state within the episode; the last frame repeats its own state
    nxt = state.copy()
    same = ep[1:] == ep[:-1]
    nxt[:-1][same] = state[1:][same]
    if set(a_names) <= set(s_names):
        new_names = a_names
        new = np.stack([nxt[:, s_names.index(n)] for n in a_names], axis=1)
    else:
        arm = [n for n in s_names if not _is_gripper(n)]
        cols = [nxt[:, s_names.index(n)] for n in arm]
        if gripper == "command":
            cols.append(action[:, -1])
        else:
            g = [s_names.index(n) for n in s_names if _is_gripper(n)]
            cols.append(nxt[:, g[0]] - nxt[:, g[1]] if len(g) >= 2 else nxt[:, g[0]])
        new = np.stack(cols, axis=1)
        new_names = arm + ["gripper"]
    report = {"episodes": int(ds.meta.total_episodes), "frames": int(len(ep)), "action_names": new_names,
              "command_names": a_names, "output": None if dry_run else str(out_dir)}
    if dry_run:
        return report
    with atomic_dir(out_dir, overwrite, (in_dir,), create=False) as staged:
        mid = staged.with_name("mid")
        # lerobot's tool takes per-frame callables for vector features (2-D arrays trip pandas)
        pos = {int(g): i for i, g in enumerate(gidx)}
        new32 = new.astype(np.float32)

        def by_index(values):
            return lambda row, _ep, _frame: values[pos[int(row["index"])]]

        a_info = dict(feats["action"])
        tmp = modify_features(ds, add_features={"action_command": (by_index(action), {**a_info})}, remove_features=["action"],
                              output_dir=mid, repo_id=ds.repo_id)
        modify_features(tmp, add_features={"action": (by_index(new32), {"dtype": "float32", "shape": (new.shape[1],), "names": new_names})},
                        output_dir=staged, repo_id=ds.repo_id)
        shutil.rmtree(mid, ignore_errors=True)
        stats = load_stats(staged) or {}
        stats["action"] = get_feature_stats(new, axis=(0,), keepdims=False)
        stats["action_command"] = get_feature_stats(action, axis=(0,), keepdims=False)
        write_stats(stats, staged)
    return report


def convert(src, out, cfg: ConvertConfig, *, overwrite: bool = False, progress=None) -> dict:
    """robomimic HDF5 -> LeRobot v3.0 or back (``cfg.to``; default: the other format)."""
    from racecli.datasets.relabel import detect_format

    kind = detect_format(src)
    to = cfg.to or ("lerobot" if kind == "robomimic" else "robomimic")
    if kind == to:
        raise InputError(f"{src} is already a {to} dataset")
    if to == "lerobot":
        return robomimic_to_lerobot(src, out, cfg.repo_id, None, overwrite, progress)
    return lerobot_to_robomimic(src, out, overwrite)


def lerobot_to_robomimic(in_dir, out_path, overwrite: bool = False) -> dict:
    """Back to HDF5: obs/robot0_joint_pos + robot0_gripper_qpos from observation.state (split by
    names), obs/object from observation.environment_state, actions (+ actions_command), and each
    video feature observation.images.NAME as obs/NAME_image (decoded frames, uint8)."""
    import h5py

    from racecli.datasets.robomimic import RobomimicWriter
    from racecli.io.atomic import atomic_path

    check_output(out_path, overwrite, (in_dir,))
    ds = open_lerobot(in_dir)
    hf = ds.hf_dataset.with_format("numpy")
    feats = ds.meta.features
    for k in ("observation.state", "action"):
        if k not in feats:
            raise FileFormatError(f"{in_dir}: LeRobot dataset lacks feature {k!r}; features: {', '.join(feats)}")
    s_names = list(feats["observation.state"].get("names") or [])
    state = np.asarray(hf["observation.state"], dtype=np.float64)
    action = np.asarray(hf["action"], dtype=np.float64)
    cmd = np.asarray(hf["action_command"], dtype=np.float64) if "action_command" in feats else None
    env = np.asarray(hf["observation.environment_state"], dtype=np.float64) if "observation.environment_state" in feats else None
    ep = np.asarray(hf["episode_index"])
    grip = [i for i, n in enumerate(s_names) if _is_gripper(n)]
    arm = [i for i in range(state.shape[1]) if i not in grip]
    for key, arr in (("observation.state", state), ("action", action), ("action_command", cmd),
                     ("observation.environment_state", env)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise FileFormatError(f"{in_dir}: {key} holds NaN/inf; every value must be finite")
    with atomic_path(out_path, overwrite, suffix=".tmp.hdf5", inputs=(in_dir,)) as tmp:
        with h5py.File(tmp, "w") as f:
            w = RobomimicWriter(f, {"env_name": "unknown", "type": 1, "env_kwargs": {"control_freq": ds.meta.fps}})
            for e in np.unique(ep):
                idx = np.flatnonzero(ep == e)
                o = {"robot0_joint_pos": state[idx][:, arm]}
                if grip:
                    o["robot0_gripper_qpos"] = state[idx][:, grip]
                if env is not None:
                    o["object"] = env[idx]
                nx = {k: np.concatenate([v[1:], v[-1:]]) for k, v in o.items()}
                for key in ds.meta.video_keys:  # camera frames back to obs/NAME_image (obs only, as race writes them)
                    with torchvision_video_warning_off():
                        o[hdf5_key(camera_of(key))] = np.stack([_frame_uint8(ds[int(i)][key]) for i in idx])
                g_name = w.add_demo(action[idx], np.zeros((len(idx), 0)), np.zeros(len(idx)),
                                    np.eye(1, len(idx), len(idx) - 1, dtype=np.int64)[0], o, nx)
                if cmd is not None:
                    f["data"][g_name].create_dataset("actions_command", data=cmd[idx])
            w.finish()
    return {"episodes": int(len(np.unique(ep))), "frames": int(len(ep)), "output": str(out_path)}


def _frame_uint8(img) -> np.ndarray:
    """A decoded frame as lerobot gives it, (3, H, W) floats in [0, 1], as (H, W, 3) uint8."""
    a = np.asarray(img.numpy() if hasattr(img, "numpy") else img, dtype=np.float32)
    return np.clip(np.rint(np.moveaxis(a, 0, -1) * 255.0), 0, 255).astype(np.uint8)


def command_view(in_dir, out_dir) -> dict:
    """A copy of a relabeled LeRobot dataset whose `action` is the original command again."""
    from lerobot.datasets.compute_stats import get_feature_stats
    from lerobot.datasets.dataset_tools import modify_features
    from lerobot.datasets.utils import load_stats, write_stats

    ds = open_lerobot(in_dir)
    hf = ds.hf_dataset.with_format("numpy")
    cmd = np.asarray(hf["action_command"], dtype=np.float32)
    pos = {int(g): i for i, g in enumerate(np.asarray(hf["index"]))}
    info = dict(ds.meta.features["action_command"])
    out_dir = Path(out_dir)
    modify_features(ds, add_features=None, remove_features=["action", "action_command"], output_dir=out_dir.with_name(out_dir.name + ".mid"), repo_id=ds.repo_id)
    mid = open_lerobot(out_dir.with_name(out_dir.name + ".mid"))
    modify_features(mid, add_features={"action": (lambda row, _e, _f: cmd[pos[int(row["index"])]], info)}, output_dir=out_dir, repo_id=ds.repo_id)
    shutil.rmtree(out_dir.with_name(out_dir.name + ".mid"), ignore_errors=True)
    stats = load_stats(out_dir) or {}
    stats["action"] = get_feature_stats(cmd, axis=(0,), keepdims=False)
    write_stats(stats, out_dir)
    return {"output": str(out_dir)}
