"""`Calibration`: how a lerobot robot's features map to a profile's joints.

A lerobot arm reports and takes joint positions as features in its own units (``so101_follower``
with ``use_degrees=True``: ``shoulder_pan.pos`` ... in degrees, ``gripper.pos`` 0-100) and with
its own zero (lerobot's calibration puts 0 at the middle of each joint's range). race plans in the
profile's joints, in radians, from the URDF's zero. Per arm joint:

    q_profile [rad] = radians(sign * feature + offset_deg)
    feature         = sign * (degrees(q_profile) - offset_deg)

The gripper feature is passed through unchanged (it is not planned: the profile locks it).

The default table for the ``so101`` profile is the identity (sign +1, offset 0) on every joint:
that is the simulated SO-101 (``race_sim_so101``), whose encoders read the URDF's angles. A real
arm's offsets depend on where its calibration put each zero; measure them (docs/lerobot.md) and
give a TOML of the same shape as ``Calibration.to_toml()``::

    gripper = "gripper.pos"
    [joints.shoulder_lift]
    feature = "shoulder_lift.pos"
    sign = 1
    offset_deg = -2.5
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, InputError, UnknownNameError
from racecli.io.toml_file import read_toml


@dataclass(frozen=True)
class JointMap:
    joint: str  # the profile's joint
    feature: str  # the robot's feature (e.g. "shoulder_pan.pos")
    sign: float = 1.0
    offset_deg: float = 0.0


@dataclass(frozen=True)
class Calibration:
    joints: tuple[JointMap, ...]  # in the profile's joint order
    gripper: str | None = None

    def __post_init__(self):
        for m in self.joints:
            if m.sign not in (1.0, -1.0):
                raise InputError(f"calibration of {m.joint}: sign must be 1 or -1; found {m.sign}")
            if not math.isfinite(m.offset_deg):
                raise InputError(f"calibration of {m.joint}: offset_deg must be a finite number; found {m.offset_deg}")
        features = [m.feature for m in self.joints] + ([self.gripper] if self.gripper else [])
        if len(set(features)) != len(features):
            raise InputError(f"calibration maps one feature to two joints: {features}")

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(m.feature for m in self.joints) + ((self.gripper,) if self.gripper else ())

    def check(self, joint_names, robot_features) -> None:
        """The table covers the profile's joints in order, and the robot has every feature it names."""
        names = tuple(m.joint for m in self.joints)
        if names != tuple(joint_names):
            raise InputError(f"calibration maps joints {list(names)}; the profile's joints are {list(joint_names)}")
        missing = [f for f in self.features if f not in robot_features]
        if missing:
            raise InputError(f"the robot has no feature {', '.join(missing)}; its features are {', '.join(robot_features)}")

    def to_profile(self, values: dict) -> tuple[np.ndarray, float | None]:
        """(arm joint positions in rad, the gripper feature's value) from a robot observation."""
        q = np.array([math.radians(m.sign * float(values[m.feature]) + m.offset_deg) for m in self.joints])
        return q, (float(values[self.gripper]) if self.gripper else None)

    def to_robot(self, q, gripper: float | None = None) -> dict[str, float]:
        """A robot action from arm joint positions (rad) and a gripper value (the robot's units)."""
        q = np.asarray(q, float)
        out = {m.feature: m.sign * (math.degrees(float(qi)) - m.offset_deg) for m, qi in zip(self.joints, q)}
        if self.gripper and gripper is not None:
            out[self.gripper] = float(gripper)
        return out

    def to_toml(self) -> str:
        lines = [f'gripper = "{self.gripper}"'] if self.gripper else []
        for m in self.joints:
            lines += ["", f"[joints.{m.joint}]", f'feature = "{m.feature}"', f"sign = {m.sign:g}",
                      f"offset_deg = {m.offset_deg:g}"]
        return "\n".join(lines) + "\n"

    @classmethod
    def identity(cls, joint_names, gripper: str | None = "gripper.pos") -> Calibration:
        """``JOINT.pos`` in degrees for every joint, sign +1, offset 0 (the simulated SO-101)."""
        return cls(tuple(JointMap(j, f"{j}.pos") for j in joint_names), gripper)

    @classmethod
    def from_toml(cls, path: str | Path, joint_names) -> Calibration:
        """A table read from TOML; joints it does not name keep the identity mapping."""
        path = Path(path)
        doc = read_toml(path, "calibration file")
        unknown = [k for k in doc if k not in ("joints", "gripper")]
        if unknown:
            raise FileFormatError(f"calibration file {path}: unknown keys {unknown}; valid keys: joints, gripper")
        base = {m.joint: m for m in cls.identity(joint_names).joints}
        tables = doc.get("joints", {})
        if not isinstance(tables, dict):
            raise FileFormatError(f"calibration file {path}: 'joints' must be a table of joint tables")
        for j, t in tables.items():
            if j not in base:
                raise UnknownNameError("joint", j, tuple(joint_names))
            if not isinstance(t, dict) or any(k not in ("feature", "sign", "offset_deg") for k in t):
                raise FileFormatError(f"calibration file {path}: joints.{j} takes feature, sign and offset_deg; found {t!r}")
            feature = t.get("feature", base[j].feature)
            sign, offset = t.get("sign", 1), t.get("offset_deg", 0.0)
            if not isinstance(feature, str) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                   for v in (sign, offset)):
                raise FileFormatError(f"calibration file {path}: joints.{j}: feature is a string, sign and offset_deg "
                                      f"numbers; found {t!r}")
            base[j] = JointMap(j, feature, float(sign), float(offset))
        gripper = doc.get("gripper", "gripper.pos")
        if gripper is not None and not isinstance(gripper, str):
            raise FileFormatError(f"calibration file {path}: gripper must be a feature name; found {gripper!r}")
        return cls(tuple(base[j] for j in joint_names), gripper or None)
