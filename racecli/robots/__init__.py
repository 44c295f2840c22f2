"""Robot models and their limits."""

from racecli.robots.model import DEFAULT_MARGIN, JointLimits, Robot
from racecli.robots.profiles import PROFILES

__all__ = ["DEFAULT_MARGIN", "JointLimits", "PROFILES", "Robot"]
