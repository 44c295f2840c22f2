"""`RobotChoice`: how a command names its robot (a built-in profile, or a URDF with its joints and
limits); the configs of the commands that plan or read joint states extend it."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import at_least, in_range, option, optional, validate
from racecli.core.solvers import DEFAULT_SETTINGS


@dataclass(frozen=True)
class RobotChoice:
    robot: str | None = option(None, "Robot profile (see `race robots`).", flag=("--robot", "-r"))
    urdf: str | None = option(None, "Your own robot's URDF (with --joints and --limits).")
    joints: str | None = option(None, "Comma-separated arm joints of the URDF (others are locked).")
    limits: str | None = option(None, "Limits TOML: velocity/acceleration/effort arrays or {joint = value} tables.")

    def check_robot(self) -> None:
        """A profile or a URDF is named, not both; a profile name is a known one."""
        from racecli.errors import InputError, UnknownRobotError
        from racecli.robots.profiles import PROFILES

        if self.robot is not None and self.urdf is not None:
            raise InputError("give either --robot or --urdf, not both")
        if self.robot is None and self.urdf is None:
            raise InputError(f"--robot is required (one of: {', '.join(sorted(PROFILES))}) or --urdf with --limits")
        if self.robot is not None and self.robot not in PROFILES:
            raise UnknownRobotError(self.robot, PROFILES)

    def robot_at(self, margin: float):
        """The robot with its limits scaled by ``margin``."""
        from racecli.robots import resolve_robot

        return resolve_robot(self.robot, self.urdf, self.joints, self.limits, margin)


@dataclass(frozen=True)
class RobotShowConfig(RobotChoice):
    """`race robots show`: a robot's joints and limits, unscaled and times the margin."""

    margin: float = option(0.9, "Safety margin scaling every limit (paper App. D.1).",
                           check=in_range(0.0, 1.0, lo_open=True))

    def __post_init__(self):
        validate(self)
        self.check_robot()


@dataclass(frozen=True)
class RetimeConfig(RobotChoice):
    """`race retime`: one chunk, time-optimally, on a robot at a margin."""

    margin: float = option(0.9, "Safety margin scaling every limit (paper App. D.1).",
                           check=in_range(0.0, 1.0, lo_open=True))
    gridpoints: int | None = option(DEFAULT_SETTINGS.gridpoints, "Number of gridpoints (default: 3 per waypoint + 1, "
                                    "at least 41).", check=optional(at_least(2, 10_000)))
    solver: str = option(DEFAULT_SETTINGS.solver, "fast (compiled, default) | toppra (the reference).",
                         choices="racecli.core.solvers:SOLVERS", kind="solver")
    hz: float = option(1000.0, "Sampling rate of --out.", unit="Hz", check=in_range(0.0, 100_000.0, lo_open=True))

    def __post_init__(self):
        validate(self)
        self.check_robot()
