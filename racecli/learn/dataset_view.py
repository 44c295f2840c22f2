"""The LeRobot dataset a run trains on, with `action` = the requested target."""

from __future__ import annotations

from pathlib import Path

from racecli.errors import FileFormatError

TARGETS = ("state", "command")
NEEDED = ("observation.state", "action")
OBSERVATION_KINDS = ("state", "environment", "images")


def _kind_of(key: str, spec: dict) -> str | None:
    """environment: observation.environment_state; images: image and video features; state: every
    other observation.* vector (lerobot's own split of a dataset's features)."""
    if not key.startswith("observation."):
        return None
    if key == "observation.environment_state":
        return "environment"
    if isinstance(spec, dict) and spec.get("dtype") in ("image", "video"):
        return "images"
    return "state"


def _chosen(present: set, kinds: tuple[str, ...], where: str) -> tuple[str, ...]:
    """``kinds`` (default: state and images if the dataset has cameras, else state and
    environment), or an error naming a kind the dataset lacks."""
    if not kinds:
        kinds = ("state", "images") if "images" in present else ("state", "environment")
    missing = [k for k in kinds if k not in present]
    if missing:
        found = ", ".join(k for k in OBSERVATION_KINDS if k in present) or "none"
        raise FileFormatError(f"{where} has no {' or '.join(missing)} observations (--observations {','.join(kinds)}); "
                              f"it has: {found}")
    return kinds


def observation_features(features: dict, kinds: tuple[str, ...] = (), where: str = "the dataset") -> tuple[str, ...]:
    """The LeRobot features a policy sees for observation ``kinds`` (see ``_chosen``), in the
    dataset's order."""
    have = {k: _kind_of(k, v) for k, v in features.items()}
    kinds = _chosen({v for v in have.values() if v}, kinds, where)
    return tuple(k for k, v in have.items() if v in kinds)


def check_observations(path: str | Path, kinds: tuple[str, ...]) -> None:
    """The observation kinds a policy is to see are in the dataset (before anything is trained)."""
    from racecli.datasets.relabel import detect_format

    path = Path(path)
    if detect_format(path) == "robomimic":
        from racecli.datasets.images import hdf5_cameras
        from racecli.datasets.robomimic import demo_names, open_robomimic

        f = open_robomimic(path)
        try:
            obs = f["data"][demo_names(f)[0]]["obs"]
            present = {"state"} | ({"environment"} if "object" in obs else set())
            if hdf5_cameras(obs):
                present.add("images")
        finally:
            f.close()
        _chosen(present, kinds, str(path))
        return
    from racecli.datasets.lerobot_io import check_info

    observation_features(check_info(path)["features"], kinds, str(path))


def _relabeled_hint(path) -> str:
    return f"run `race relabel {path} RELABELED` first (it keeps the original as action_command)"


def check_training_data(path: str | Path, target: str) -> tuple[str, bool]:
    """(format, relabeled) of a dataset that can be trained on for ``target``: a readable
    robomimic file or LeRobot folder with the environment state (or images) and, for state
    targets, the relabeled actions; else an error saying what is missing."""
    from racecli.datasets.relabel import detect_format
    from racecli.errors import UnknownNameError

    if target not in TARGETS:
        raise UnknownNameError("target", target, TARGETS)
    path = Path(path)
    kind = detect_format(path)
    if kind == "robomimic":
        from racecli.datasets.robomimic import demo_names, open_robomimic

        f = open_robomimic(path)
        try:
            names = demo_names(f)
            if not names:
                raise FileFormatError(f"{path}: no demo_K groups under data")
            first = f["data"][names[0]]
            relabeled = "actions_command" in first
            has_env = "obs" in first and "object" in first["obs"]
        finally:
            f.close()
        if not has_env:
            raise FileFormatError(f"{path}: needs obs/object (environment state) for Diffusion/ACT without images")
        if target == "state" and not relabeled:
            raise FileFormatError(f"{path} has no desired-state targets (no actions_command); {_relabeled_hint(path)}")
        return kind, relabeled
    from racecli.datasets.lerobot_io import check_info

    info = check_info(path)
    feats = info["features"]
    missing = [k for k in NEEDED if k not in feats]
    if missing:
        raise FileFormatError(f"{path}: LeRobot dataset lacks {missing}; found {', '.join(feats)}")
    if "observation.environment_state" not in feats and not any(
            isinstance(v, dict) and v.get("dtype") in ("image", "video") for v in feats.values()):
        raise FileFormatError(f"{path}: needs observation.environment_state or images; found {', '.join(feats)}; "
                              "`race convert` a robomimic file with obs/object")
    from racecli.datasets.lerobot_io import check_videos

    check_videos(path, info)
    relabeled = "action_command" in feats
    if target == "state" and not relabeled:
        raise FileFormatError(f"{path}: no desired-state targets (no action_command feature); {_relabeled_hint(path)}")
    return kind, relabeled


def training_dataset(path: str | Path, target: str, workdir: Path) -> Path:
    """A LeRobot root whose `action` is the target: robomimic HDF5 are converted on the fly."""
    from racecli.datasets.lerobot_io import robomimic_to_lerobot

    path = Path(path)
    kind, relabeled = check_training_data(path, target)
    workdir.mkdir(parents=True, exist_ok=True)
    if kind == "robomimic":
        out = workdir / f"lerobot_{target}"
        if not (out / "meta" / "info.json").is_file():
            robomimic_to_lerobot(path, out, f"race/{path.stem}_{target}", overwrite=True, action_source="actions" if target == "state" else
                                 ("actions_command" if relabeled else "actions"))
        return out
    if target == "state" or not relabeled:
        return path  # `action` is the state target, or the original command
    out = workdir / "lerobot_command"
    if not (out / "meta" / "info.json").is_file():
        from racecli.datasets.lerobot_io import command_view

        command_view(path, out)
    return out
