"""Relabel action-command datasets into desired-next-state targets (paper §3.1).

robomimic: ``actions[t]`` becomes the state reached after step t (``next_obs`` at t) — by default
``[robot0_joint_pos (arm), gripper command]`` — and the original is kept as ``actions_command``.
Streamed demo by demo with h5py's native group copy; written atomically.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from racecli import interrupts
from racecli.datasets.config import RelabelConfig
from racecli.errors import FileFormatError, InputError, NonFiniteError
from racecli.io.atomic import atomic_path, check_not_input, check_output, sha256_file

GRIPPER_MODES = ("command", "state")
SPACES = ("joint", "eef")
DEFAULT_STATE_KEYS = {"joint": ("robot0_joint_pos",), "eef": ("robot0_eef_pos", "robot0_eef_quat")}
GRIPPER_STATE_KEY = "robot0_gripper_qpos"


@dataclass
class RelabelReport:
    input: str
    output: str | None
    format: str
    episodes: int = 0
    frames: int = 0
    action_dim: int = 0
    command_dim: int = 0
    max_abs_diff: list = field(default_factory=list)  # per dim: max |action - command| (when comparable)
    max_step: list = field(default_factory=list)  # per dim: max |action[t+1] - action[t]|
    dry_run: bool = False
    options: dict = field(default_factory=dict)

    def as_dict(self):
        return asdict(self)



def detect_format(path: Path) -> str:
    path = Path(path)
    if path.is_dir():
        if (path / "meta" / "info.json").is_file():
            return "lerobot"
        raise FileFormatError(f"{path} is a folder without meta/info.json (not a LeRobot dataset)")
    if not path.exists():
        raise InputError(f"dataset not found: {path}")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if magic == b"\x89HDF\r\n\x1a\n":
        return "robomimic"
    raise FileFormatError(f"{path}: not an HDF5 file or a LeRobot dataset folder (format auto-detection failed)")


def _read(group, key: str, where: str = "") -> np.ndarray:
    """Read a whole numeric dataset through h5py's low-level API (half the per-call overhead of
    ds[()]); anything else (a group, strings, a damaged object) is a FileFormatError."""
    import h5py

    name = f"{where}{group.name}/{key}"

    def damaged(exc: Exception) -> FileFormatError:
        return FileFormatError(f"{name} cannot be read (damaged file?): {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")

    try:
        kind = group.get(key, getclass=True)
    except (OSError, KeyError, RuntimeError, ValueError) as exc:
        raise damaged(exc) from None
    if kind is not h5py.Dataset:
        found = "a group" if kind is h5py.Group else ("nothing" if kind is None else "a link or other object")
        raise FileFormatError(f"{name} must be a numeric array (an HDF5 dataset); found {found}")
    try:
        ds = h5py.h5d.open(group.id, key.encode())
    except (OSError, KeyError, RuntimeError) as exc:
        raise damaged(exc) from None
    dtype = ds.dtype
    if dtype.kind not in "fiub":
        raise FileFormatError(f"{name} must hold numbers; found dtype {dtype}")
    out = np.empty(ds.shape, dtype=dtype)
    if out.size:
        try:
            ds.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
        except (OSError, RuntimeError) as exc:
            raise damaged(exc) from None
    return out


def _replace_actions(group, new: np.ndarray) -> None:
    """actions -> actions_command, new actions written (h5py's low-level API: no per-call wrappers)."""
    import h5py

    group.id.move(b"actions", b"actions_command")
    new = np.ascontiguousarray(new, dtype=np.float64)
    space = h5py.h5s.create_simple(new.shape)
    ds = h5py.h5d.create(group.id, b"actions", h5py.h5t.py_create(new.dtype), space)
    ds.write(h5py.h5s.ALL, h5py.h5s.ALL, new)


def _targets(demo, name: str, state_keys, gripper: str, where: str):
    """(new actions (T, d), command actions (T, c))."""
    import h5py

    if "actions" not in demo:
        raise FileFormatError(f"{where}: {name} has no 'actions'; keys: {', '.join(sorted(demo.keys()))}")
    cmd = _read(demo, "actions", where + ":")
    if cmd.ndim != 2 or cmd.shape[0] == 0 or cmd.shape[1] == 0:
        raise FileFormatError(f"{where}: {name}/actions must be a non-empty 2-D array (steps x dims); found shape {cmd.shape}")
    if not np.all(np.isfinite(cmd)):
        t, j = np.argwhere(~np.isfinite(cmd))[0]
        raise NonFiniteError(f"{where}: {name}/actions holds {cmd[t, j]} at step {t}, dim {j}; every value must be finite")
    T = cmd.shape[0]
    src = "next_obs" if "next_obs" in demo else "obs"
    if src not in demo:
        raise FileFormatError(f"{where}: {name} has neither next_obs nor obs")
    g_src = demo[src]
    if not isinstance(g_src, h5py.Group):
        raise FileFormatError(f"{where}: {name}/{src} must be a group of observation arrays; found a dataset")
    keys = list(state_keys) + ([GRIPPER_STATE_KEY] if gripper == "state" else [])
    missing = [k for k in keys if k not in g_src]
    if missing:
        raise FileFormatError(f"{where}: {name}/{src} lacks {missing}; available keys: {', '.join(sorted(g_src.keys()))}")

    def reached(k):
        v = _read(g_src, k, where + ":")
        if v.ndim == 0:
            raise FileFormatError(f"{where}: {name}/{src}/{k} must be an array with one row per step; found a scalar")
        if v.shape[0] != T:
            raise FileFormatError(f"{where}: {name}/{src}/{k} has {v.shape[0]} steps; actions have {T}")
        v = v.reshape(T, -1)
        # without next_obs, obs[t+1] is the state reached after step t; the last step repeats the final state
        return v if src == "next_obs" else np.concatenate([v[1:], v[-1:]], axis=0)

    parts = [reached(k) for k in state_keys]
    if gripper == "command":
        parts.append(cmd[:, -1:])
    else:
        g = reached(GRIPPER_STATE_KEY)
        parts.append((g[:, :1] - g[:, 1:2]) if g.shape[1] >= 2 else g)
    new = np.concatenate(parts, axis=1).astype(np.float64, copy=False)
    if not np.all(np.isfinite(new)):
        t, j = np.argwhere(~np.isfinite(new))[0]
        raise NonFiniteError(f"{where}: {name} has NaN/inf in its states (step {t}, dim {j})")
    # (MuJoCo `states` are copied verbatim and not read: only the targets must be finite)
    return new, cmd


def relabel(src, out, cfg: RelabelConfig, *, overwrite: bool = False, dry_run: bool = False, progress=None) -> dict:
    """Relabel the dataset at ``src`` (robomimic HDF5 or LeRobot folder) into ``out`` (same format)."""
    from racecli.errors import InputError

    kind = detect_format(src)
    if cfg.format != "auto" and kind != cfg.format:
        raise InputError(f"--format {cfg.format}, but {src} is a {kind} dataset")
    if kind == "lerobot":
        if cfg.state_keys or cfg.space != "joint":
            raise InputError("--state-keys and --space are for robomimic HDF5; a LeRobot dataset's targets are its "
                             "observation.state")
        from racecli.datasets.lerobot_io import relabel_lerobot

        return {**relabel_lerobot(src, out, cfg, overwrite=overwrite, dry_run=dry_run), "format": "lerobot"}
    return relabel_robomimic(src, out, cfg, overwrite=overwrite, dry_run=dry_run, progress=progress).as_dict()


def relabel_robomimic(in_path, out_path, cfg: RelabelConfig = RelabelConfig(), *, overwrite: bool = False,
                      dry_run: bool = False, progress=None) -> RelabelReport:
    """Relabel a robomimic HDF5 (see the module docstring); ``progress(done, total)`` per demo."""
    import h5py

    from racecli import __version__
    from racecli.datasets.robomimic import demo_names, open_robomimic

    state_keys, gripper, space = cfg.state_keys or None, cfg.gripper, cfg.space
    in_path = Path(in_path)
    keys = tuple(state_keys) if state_keys else DEFAULT_STATE_KEYS[space]
    options = {"state_keys": list(keys), "gripper": gripper, "space": space}
    rep = RelabelReport(str(in_path), None if dry_run else str(out_path), "robomimic", dry_run=dry_run, options=options)
    if not dry_run:
        check_output(out_path, overwrite, (in_path,))
    elif out_path is not None:
        check_not_input(out_path, (in_path,))
    src = open_robomimic(in_path)
    try:
        names = demo_names(src)
        if not names:
            raise FileFormatError(f"{in_path}: 'data' holds no demo_K groups; found {', '.join(src['data'].keys()) or 'nothing'}")
        if "actions_command" in src["data"][names[0]]:
            raise InputError(f"{in_path} is already relabeled (has actions_command); relabel the original dataset")
        where = str(in_path)

        def account(new, cmd):
            rep.episodes += 1
            rep.frames += new.shape[0]
            rep.action_dim, rep.command_dim = new.shape[1], cmd.shape[1]
            if new.shape[1] == cmd.shape[1]:
                d = np.max(np.abs(new - cmd), axis=0)
                rep.max_abs_diff = list(np.maximum(rep.max_abs_diff, d)) if rep.max_abs_diff else list(d)
            if new.shape[0] > 1:  # how far consecutive targets move (per dim)
                step = np.max(np.abs(np.diff(new, axis=0)), axis=0)
                rep.max_step = list(np.maximum(rep.max_step, step)) if rep.max_step else list(step)

        if dry_run:
            for i, name in enumerate(names):
                account(*_targets(src["data"][name], name, keys, gripper, where))
                if progress:
                    progress(i + 1, len(names))
            return rep
        # hash the input for provenance on a second thread while HDF5 copies (both release the GIL)
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=1) as hasher, atomic_path(out_path, overwrite, suffix=".tmp.hdf5", inputs=(in_path,)) as tmp:
            digest_future = hasher.submit(sha256_file, in_path)
            with h5py.File(tmp, "w") as dst:
                for k, v in src.attrs.items():
                    dst.attrs[k] = v
                # one native copy of the whole tree, then each demo is relabeled in place, one at a time
                src.copy(src["data"], dst, name="data")
                data = dst["data"]
                for i, name in enumerate(names):
                    g = data[name]
                    new, cmd = _targets(g, name, keys, gripper, where)
                    _replace_actions(g, new)
                    account(new, cmd)
                    interrupts.check()
                    if progress:
                        progress(i + 1, len(names))
                for k in src.keys():
                    if k != "data":
                        src.copy(src[k], dst, name=k)
                data.attrs["race_relabel"] = json.dumps({
                    "schema_version": 1, "race_version": __version__, "source": str(in_path.resolve()),
                    "source_sha256": digest_future.result(), "options": options,
                    "action_layout": [*keys, "gripper_command" if gripper == "command" else "gripper_width"],
                })
    finally:
        src.close()
    return rep
