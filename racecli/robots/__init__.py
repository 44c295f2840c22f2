"""Robot models and their limits.

``Robot`` and ``JointLimits`` (pinocchio and numpy behind them) are imported when first used, so
that the configs of this package (``racecli.robots.config``) stay light for the command line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from racecli.robots.profiles import PROFILES

if TYPE_CHECKING:
    from racecli.robots.model import DEFAULT_MARGIN, JointLimits, Robot

__all__ = ["DEFAULT_MARGIN", "PROFILES", "JointLimits", "Robot", "resolve_robot"]


def __getattr__(name):
    if name in ("DEFAULT_MARGIN", "JointLimits", "Robot"):
        from racecli.robots import model

        return getattr(model, name)
    raise AttributeError(f"module 'racecli.robots' has no attribute {name!r}")


def resolve_robot(robot: str | None, urdf: str | None, joints: str | None, limits: str | None, margin: float) -> Robot:
    """A profile (``robot``) or a user URDF with its arm joints (comma-separated) and limits TOML."""
    from racecli.errors import InputError
    from racecli.robots.model import Robot

    if urdf:
        if robot:
            raise InputError("give either --robot or --urdf, not both")
        return Robot.from_urdf(urdf, joints.split(",") if joints else None, limits, margin)
    if not robot:
        raise InputError(f"--robot is required (one of: {', '.join(Robot.profiles())}) or --urdf with --limits")
    return Robot.load(robot, margin=margin, limits_toml=limits)
