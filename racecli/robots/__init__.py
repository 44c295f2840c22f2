"""Robot models and their limits."""

from racecli.robots.model import DEFAULT_MARGIN, JointLimits, Robot
from racecli.robots.profiles import PROFILES

__all__ = ["DEFAULT_MARGIN", "JointLimits", "PROFILES", "Robot", "resolve_robot"]


def resolve_robot(robot: str | None, urdf: str | None, joints: str | None, limits: str | None, margin: float) -> Robot:
    """A profile (``robot``) or a user URDF with its arm joints (comma-separated) and limits TOML."""
    from racecli.errors import InputError

    if urdf:
        if robot:
            raise InputError("give either --robot or --urdf, not both")
        return Robot.from_urdf(urdf, joints.split(",") if joints else None, limits, margin)
    if not robot:
        raise InputError(f"--robot is required (one of: {', '.join(Robot.profiles())}) or --urdf with --limits")
    return Robot.load(robot, margin=margin, limits_toml=limits)
