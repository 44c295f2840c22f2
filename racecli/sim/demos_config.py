"""`DemosConfig`: the settings of `race demos generate` and of the `demos` pipeline stage."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import at_least, option, validate
from racecli.datasets.images import MAX_SIZE


def _cameras(v) -> str | None:
    names = [c.strip() for c in v]
    if any(not c for c in names) or len(set(names)) != len(names):
        return "a list of distinct camera names, e.g. agentview,robot0_eye_in_hand"
    return None


@dataclass(frozen=True)
class DemosConfig:
    """Scripted closed-loop demonstrations in robosuite (Panda, OSC_POSE deltas at 20 Hz)."""

    task: str = option("Lift", "Task with a scripted demonstrator: Lift|Stack|Can|Square.", choices="racecli.sim.scripted:SCRIPTS",
                       kind="task with a scripted demonstrator")
    n: int = option(50, "Successful demonstrations to keep.", check=at_least(1, 100_000))
    seed: int = option(0, "Seed of the first attempt's initial state.")
    cameras: tuple[str, ...] = option((), "Comma-separated cameras to record at 20 Hz (e.g. agentview,robot0_eye_in_hand), "
                                      "as obs/NAME_image (MuJoCo offscreen, EGL when headless).", check=_cameras)
    camera_size: int = option(84, "Height and width of the camera images.", unit="px", check=at_least(8, MAX_SIZE))

    def __post_init__(self):
        object.__setattr__(self, "cameras", tuple(self.cameras))
        validate(self)


@dataclass(frozen=True)
class SO101DemosConfig:
    """Scripted so101-transfer demonstrations on the simulated SO-101, recorded as a LeRobot dataset
    through lerobot's own LeRobotDataset.create / add_frame (30 fps)."""

    n: int = option(100, "Successful demonstrations to keep.", check=at_least(1, 100_000))
    seed: int = option(0, "Seed of the first attempt's start pose (episode seeds: seed*1000 + attempt).")
    camera_height: int = option(0, "Record the 'front' camera at this height (width 4/3 of it) as an image feature; 0: none.",
                                unit="px", check=at_least(0, MAX_SIZE))

    def __post_init__(self):
        validate(self)
