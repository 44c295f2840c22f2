"""`Robot`: a pinocchio model of an arm with its joint limits and a safety margin.

The model's joints are exactly the arm's joints (grippers and fingers are locked with a pinocchio
reduced model), so every array in race is ordered like ``robot.joint_names``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.errors import (
    FileFormatError,
    InputError,
    RobotModelError,
    ShapeError,
    UnknownRobotError,
    check_finite,
)
from racecli.io.toml_file import read_toml
from racecli.robots.profiles import PROFILES, Profile

DEFAULT_MARGIN = 0.9


@dataclass(frozen=True)
class JointLimits:
    """Unscaled limits, one entry per arm joint (rad, rad/s, rad/s^2, N m)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    effort: np.ndarray

    def scaled(self, margin: float) -> JointLimits:
        """Velocity, acceleration and effort limits times ``margin`` (positions are not scaled)."""
        return JointLimits(
            self.lower, self.upper, self.velocity * margin, self.acceleration * margin, self.effort * margin
        )


def _pin():
    import pinocchio

    return pinocchio


def _erd_urdf(relpath: str) -> Path:
    """Locate a URDF of example-robot-data (its own path search, which survives relocated installs)."""
    try:
        from example_robot_data.utils import getModelPath
    except Exception as exc:  # pragma: no cover - depends on the install
        raise RobotModelError(f"example-robot-data is not importable: {exc}") from exc
    try:
        return (Path(getModelPath(relpath)) / relpath).resolve()
    except Exception as exc:
        raise RobotModelError(f"example-robot-data has no {relpath}: {exc}") from exc


class Robot:
    """An arm: pinocchio model (arm joints only), limits, and the safety margin.

    ``velocity_limit``, ``acceleration_limit`` and ``effort_limit`` are the margin-scaled limits the
    planner must respect; ``limits`` holds the unscaled ones.
    """

    def __init__(self, name: str, model, limits: JointLimits, margin: float, source: str, notes=()):
        if not (0.0 < margin <= 1.0):
            raise InputError(f"margin must be in (0, 1]; found {margin}")
        self.name = name
        self.model = model
        self.data = model.createData()
        self.limits = limits
        self.margin = float(margin)
        self.source = source
        self.notes = tuple(notes)
        self.joint_names: tuple[str, ...] = tuple(model.names[i] for i in range(1, model.njoints))
        self.nq = int(model.nq)
        scaled = limits.scaled(self.margin)
        self.velocity_limit = scaled.velocity
        self.acceleration_limit = scaled.acceleration
        self.effort_limit = scaled.effort
        self.lower_limit = limits.lower
        self.upper_limit = limits.upper

    # ------------------------------------------------------------------ construction
    @staticmethod
    def profiles() -> list[str]:
        return sorted(PROFILES)

    @classmethod
    def load(cls, name: str, margin: float = DEFAULT_MARGIN, limits_toml: str | Path | None = None) -> Robot:
        """Load a built-in profile (``race robots`` lists them)."""
        if name not in PROFILES:
            raise UnknownRobotError(name, PROFILES)
        profile = PROFILES[name]
        kind, _, ref = profile.source.partition(":")
        if kind == "erd":
            urdf = _erd_urdf(ref)
            model = _reduced_model_from_urdf(urdf, profile.arm_joints)
            source = str(urdf)
            effort_override = profile.effort
        else:  # robosuite
            model, source, effort_override = _robosuite_model(ref, profile)
        limits = _limits_from_model(model, profile.acceleration, profile.velocity, effort_override)
        if limits_toml is not None:
            limits = _apply_limits_toml(limits, tuple(model.names[i] for i in range(1, model.njoints)), limits_toml)
        return cls(name, model, limits, margin, source, profile.notes)

    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path,
        joints: list[str] | tuple[str, ...] | None = None,
        limits_toml: str | Path | None = None,
        margin: float = DEFAULT_MARGIN,
        name: str | None = None,
    ) -> Robot:
        """A user robot: ``joints`` are the arm joints (others are locked); acceleration limits
        must come from ``limits_toml`` (URDFs carry none)."""
        urdf = Path(urdf)
        if not urdf.is_file():
            raise InputError(f"URDF file not found: {urdf}")
        model = _reduced_model_from_urdf(urdf, tuple(joints) if joints else None)
        nq = model.nq
        nan = np.full(nq, np.nan)
        limits = _limits_from_model(model, nan, None, None)
        if limits_toml is None:
            raise InputError(
                f"a URDF robot needs a limits TOML with 'acceleration' ({nq} values, rad/s^2); none was given"
            )
        limits = _apply_limits_toml(limits, tuple(model.names[i] for i in range(1, model.njoints)), limits_toml)
        return cls(name or urdf.stem, model, limits, margin, str(urdf))

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Joint torques tau = M(q) qdd + C(q, qd) qd + g(q) (pinocchio RNEA)."""
        pin = _pin()
        q = self.check_vector("q", q)
        qd = self.check_vector("qd", qd)
        qdd = self.check_vector("qdd", qdd)
        return np.array(pin.rnea(self.model, self.data, q, qd, qdd))

    def mass_matrix(self, q) -> np.ndarray:
        """The joint-space inertia matrix M(q) (pinocchio CRBA), symmetric."""
        pin = _pin()
        M = np.array(pin.crba(self.model, self.data, self.check_vector("q", q)))
        return np.triu(M) + np.triu(M, 1).T

    def check_vector(self, name: str, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (self.nq,):
            raise ShapeError(f"{name} must have {self.nq} joint values for robot {self.name!r}; found shape {v.shape}")
        check_finite(name, v)
        return v

    def describe(self) -> dict:
        return {
            "name": self.name,
            "source": self.source,
            "margin": self.margin,
            "nq": self.nq,
            "joints": [
                {
                    "name": n,
                    "lower": float(self.limits.lower[i]),
                    "upper": float(self.limits.upper[i]),
                    "velocity": float(self.limits.velocity[i]),
                    "acceleration": float(self.limits.acceleration[i]),
                    "effort": float(self.limits.effort[i]),
                }
                for i, n in enumerate(self.joint_names)
            ],
            "notes": list(self.notes),
        }

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, margin={self.margin})"


# ---------------------------------------------------------------------- helpers
def _reduced_model_from_urdf(urdf: Path, arm_joints: tuple[str, ...] | None):
    from racecli.io.quiet import native_stderr_silenced

    pin = _pin()
    if not urdf.is_file():
        raise InputError(f"--urdf {urdf}: expected a URDF file; found {'a folder' if urdf.is_dir() else 'nothing'}")
    try:
        with native_stderr_silenced():  # urdfdom prints parse errors from C++; the error below says it once
            full = pin.buildModelFromUrdf(str(urdf))
    except Exception as exc:
        raise RobotModelError(f"could not build a model from {urdf}: {str(exc).splitlines()[0] if str(exc) else exc}") from exc
    return _lock_all_but(full, arm_joints, str(urdf))


def _lock_all_but(full, arm_joints: tuple[str, ...] | None, where: str):
    pin = _pin()
    names = [full.names[i] for i in range(1, full.njoints)]
    if arm_joints is None:
        arm_joints = tuple(names)
    missing = [j for j in arm_joints if j not in names]
    if missing:
        raise RobotModelError(f"joints {missing} not in {where}; its joints are: {', '.join(names)}")
    lock_ids = [full.getJointId(n) for n in names if n not in arm_joints]
    model = pin.buildReducedModel(full, lock_ids, pin.neutral(full)) if lock_ids else full
    for i in range(1, model.njoints):
        if model.joints[i].nq != 1 or model.joints[i].nv != 1:
            raise RobotModelError(f"joint {model.names[i]!r} in {where} is not a 1-DoF joint; race handles serial arms")
    order = [model.names[i] for i in range(1, model.njoints)]
    if list(arm_joints) != order:
        raise RobotModelError(f"joints must be given in the model's order {order}; found {list(arm_joints)}")
    return model


def _limits_from_model(model, acceleration, velocity_override, effort_override) -> JointLimits:
    nq = model.nq
    vel = np.array(velocity_override if velocity_override is not None else model.velocityLimit, dtype=float)
    eff = np.array(effort_override if effort_override is not None else model.effortLimit, dtype=float)
    acc = np.array(acceleration, dtype=float)
    if acc.shape != (nq,):
        raise RobotModelError(f"acceleration table needs {nq} values; found {acc.shape[0]}")
    return JointLimits(
        np.array(model.lowerPositionLimit, dtype=float),
        np.array(model.upperPositionLimit, dtype=float),
        vel,
        acc,
        eff,
    )


def _robosuite_model(robot: str, profile: Profile):
    """robosuite's own MJCF through pinocchio, with its actuators' torque limits, its armature and
    the gripper's inertia. No fallback: a model that cannot be built is an error saying why (a
    different model would plan with other limits and inertias than the simulator's)."""
    import importlib.util
    import xml.etree.ElementTree as ET

    from racecli.errors import DependencyError

    pin = _pin()
    spec = importlib.util.find_spec("robosuite")
    if spec is None or spec.origin is None:
        raise DependencyError("robosuite", "sim")
    xml = Path(spec.origin).parent / "models" / "assets" / "robots" / robot / "robot.xml"
    try:
        root = ET.parse(xml).getroot()
        ctrl = {}
        for m in root.iter("motor"):
            lo, hi = (float(v) for v in m.get("ctrlrange").split())
            ctrl[m.get("joint")] = max(abs(lo), abs(hi))
        full = pin.buildModelFromMJCF(str(xml))
        model = _lock_all_but(full, profile.arm_joints, str(xml))
        effort = tuple(ctrl[j] for j in profile.arm_joints)
        _set_robosuite_armature(model, root, profile.arm_joints)
        if profile.gripper:
            gripper_xml = Path(spec.origin).parent / "models" / "assets" / "grippers" / f"{profile.gripper}.xml"
            _attach_gripper(model, gripper_xml, profile.gripper_mount)
    except (OSError, ET.ParseError, KeyError, ValueError, RuntimeError, AttributeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RobotModelError(f"profile {profile.name!r}: cannot build the model from robosuite's {xml} "
                              f"({type(exc).__name__}: {first})") from None
    return model, str(xml), effort


def _set_robosuite_armature(model, root, joints) -> None:
    """The joints' armature (reflected rotor inertia, a diagonal term of M) as robosuite simulates
    it: the MJCF's ``armature`` attribute, else robosuite's default ``5 / (i + 1)`` (RobotModel)."""
    given = {j.get("name"): j.get("armature") for j in root.iter("joint")} if root is not None else {}
    arm = np.array([float(given[j]) if given.get(j) is not None else 5.0 / (i + 1) for i, j in enumerate(joints)])
    model.armature[:] = arm


def _mj_placement(el):
    """SE3 of an MJCF body or inertial element (pos, quat w x y z) in its parent's frame."""
    pin = _pin()
    pos = np.array([float(v) for v in (el.get("pos") or "0 0 0").split()])
    w, x, y, z = (float(v) for v in (el.get("quat") or "1 0 0 0").split())
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), pos)


def _attach_gripper(model, xml: Path, mount: str) -> None:
    """Add a robosuite gripper's bodies (joints at 0) to the inertia of the joint carrying the frame
    ``mount`` (robosuite attaches the gripper's root body to that body of the arm)."""
    import xml.etree.ElementTree as ET

    pin = _pin()
    world = ET.parse(xml).getroot().find("worldbody")
    if world is None or not model.existFrame(mount):
        raise RobotModelError(f"gripper {xml.name}: no worldbody, or the arm has no frame {mount!r}")
    frame = model.frames[model.getFrameId(mount)]
    total = pin.Inertia.Zero()

    def walk(body, M):
        nonlocal total
        M = M * _mj_placement(body)
        inertial = body.find("inertial")
        if inertial is not None:
            mass = float(inertial.get("mass"))
            if inertial.get("fullinertia"):
                xx, yy, zz, xy, xz, yz = (float(v) for v in inertial.get("fullinertia").split())
                I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            else:
                I = np.diag([float(v) for v in inertial.get("diaginertia").split()])
            total += (M * _mj_placement(inertial)).act(pin.Inertia(mass, np.zeros(3), I))
        for child in body.findall("body"):
            walk(child, M)

    for body in world.findall("body"):
        walk(body, frame.placement)
    model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + total


def _apply_limits_toml(limits: JointLimits, joint_names: tuple[str, ...], path: str | Path) -> JointLimits:
    """Override limits from a TOML file.

    Keys ``velocity``, ``acceleration``, ``effort``, ``lower``, ``upper``; each either an array in
    joint order or a table ``{joint_name = value}`` (joints not named keep their value).
    """
    path = Path(path)
    doc = read_toml(path, "limits file")
    valid = ("velocity", "acceleration", "effort", "lower", "upper")
    unknown = [k for k in doc if k not in valid]
    if unknown:
        raise FileFormatError(f"limits file {path}: unknown keys {unknown}; valid keys: {', '.join(valid)}")
    new = {k: getattr(limits, k).copy() for k in valid}
    nq = len(joint_names)
    for key, value in doc.items():
        if isinstance(value, list):
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise FileFormatError(f"limits file {path}: {key!r} must be a list of {nq} numbers; found {value!r}")
            arr = np.asarray(value, dtype=float)
            if arr.shape != (nq,):
                raise ShapeError(f"limits file {path}: {key!r} needs {nq} values; found {arr.shape[0]}")
            new[key] = arr
        elif isinstance(value, dict):
            for j, v in value.items():
                if j not in joint_names:
                    raise FileFormatError(
                        f"limits file {path}: {key}.{j}: unknown joint; joints are {', '.join(joint_names)}"
                    )
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise FileFormatError(f"limits file {path}: {key}.{j} must be a number; found {v!r}")
                new[key][joint_names.index(j)] = float(v)
        else:
            raise FileFormatError(f"limits file {path}: {key!r} must be an array or a table; found {type(value).__name__}")
    for key in ("velocity", "acceleration", "effort"):
        arr = new[key]
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            bad = [joint_names[i] for i in np.flatnonzero(~np.isfinite(arr) | (arr <= 0))]
            raise FileFormatError(f"limits file {path}: {key} limits must be positive and finite; missing or bad for {bad}")
    bad = [joint_names[i] for i in np.flatnonzero(~(new["lower"] <= new["upper"]))]
    if bad:
        raise FileFormatError(f"limits file {path}: lower must not exceed upper; found otherwise for {bad}")
    return JointLimits(**new)
