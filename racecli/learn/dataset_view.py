"""The LeRobot dataset a run trains on, with `action` = the requested target."""

from __future__ import annotations

import json
from pathlib import Path

from racecli.errors import FileFormatError

TARGETS = ("state", "command")
NEEDED = ("observation.state", "action")


def _relabeled_hint(path) -> str:
    return f"run `race relabel {path} RELABELED` first (it keeps the original as action_command)"


def training_dataset(path: str | Path, target: str, workdir: Path) -> Path:
    """A LeRobot root whose `action` is the target: robomimic HDF5 are converted on the fly."""
    from racecli.datasets.lerobot_io import robomimic_to_lerobot
    from racecli.datasets.relabel import detect_format
    from racecli.errors import UnknownNameError

    if target not in TARGETS:
        raise UnknownNameError("target", target, TARGETS)
    path = Path(path)
    kind = detect_format(path)
    workdir.mkdir(parents=True, exist_ok=True)
    if kind == "robomimic":
        import h5py

        with h5py.File(path) as f:
            first = next(iter(f["data"].values()), None)
            relabeled = first is not None and "actions_command" in first
            has_env = first is not None and "obs" in first and "object" in first["obs"]
        if not has_env:
            raise FileFormatError(f"{path}: needs obs/object (environment state) for Diffusion/ACT without images")
        if target == "state" and not relabeled:
            raise FileFormatError(f"{path} has no desired-state targets (no actions_command); {_relabeled_hint(path)}")
        out = workdir / f"lerobot_{target}"
        if not (out / "meta" / "info.json").is_file():
            robomimic_to_lerobot(path, out, f"race/{path.stem}_{target}", overwrite=True, action_source="actions" if target == "state" else
                                 ("actions_command" if relabeled else "actions"))
        return out
    info = json.loads((path / "meta" / "info.json").read_text())
    feats = info.get("features", {})
    missing = [k for k in NEEDED if k not in feats]
    if missing:
        raise FileFormatError(f"{path}: LeRobot dataset lacks {missing}; found {', '.join(feats)}")
    if "observation.environment_state" not in feats and not any(v.get("dtype") in ("image", "video") for v in feats.values()):
        raise FileFormatError(f"{path}: needs observation.environment_state or images; found {', '.join(feats)}; "
                              "`race convert` a robomimic file with obs/object")
    relabeled = "action_command" in feats
    if target == "state":
        if not relabeled:
            raise FileFormatError(f"{path}: no desired-state targets (no action_command feature); {_relabeled_hint(path)}")
        return path
    if not relabeled:
        return path  # `action` is the original command
    out = workdir / "lerobot_command"
    if not (out / "meta" / "info.json").is_file():
        from racecli.datasets.lerobot_io import command_view

        command_view(path, out)
    return out
