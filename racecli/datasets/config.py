"""The configs of the dataset commands: `RelabelConfig` (`race relabel`, the `relabel` stage) and
`ConvertConfig` (`race convert`, the `convert` stage)."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import option, validate

FORMATS = ("auto", "robomimic", "lerobot")


def _to(v) -> str | None:
    return None if v in (None, "lerobot", "robomimic") else "lerobot or robomimic"


@dataclass(frozen=True)
class RelabelConfig:
    """Action commands -> desired next states (paper §3.1)."""

    format: str = option("auto", "Input format: auto|robomimic|lerobot.", choices=FORMATS, kind="format")
    state_keys: tuple[str, ...] = option((), "robomimic obs keys forming the target, comma-separated "
                                         "(default: robot0_joint_pos, or eef pos + quat with --space eef).")
    gripper: str = option("command", "command: keep the gripper command; state: the reached gripper width.",
                          choices="racecli.datasets.relabel:GRIPPER_MODES", kind="gripper mode")
    space: str = option("joint", "joint (robot0_joint_pos) or eef (robot0_eef_pos + quat) targets.",
                        choices="racecli.datasets.relabel:SPACES", kind="space")

    def __post_init__(self):
        object.__setattr__(self, "state_keys", tuple(self.state_keys))
        validate(self)


@dataclass(frozen=True)
class ConvertConfig:
    """robomimic HDF5 <-> LeRobot v3.0."""

    to: str | None = option(None, "Target format: lerobot|robomimic (default: the other one).", check=_to)
    repo_id: str | None = option(None, "LeRobot repo_id to record (default local/<OUT name>).")

    def __post_init__(self):
        validate(self)
