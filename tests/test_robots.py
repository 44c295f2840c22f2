import numpy as np
import pinocchio as pin
import pytest

from racecli.errors import FileFormatError, InputError, RobotModelError, ShapeError, UnknownRobotError
from racecli.robots import PROFILES, Robot


@pytest.mark.parametrize("name,nq", [("panda", 7), ("ur5", 6), ("so101", 5), ("robosuite_panda", 7)])
def test_profiles_lock_grippers_and_scale_limits(robots, name, nq):
    r = robots(name)
    assert r.nq == nq and len(r.joint_names) == nq
    assert r.joint_names == PROFILES[name].arm_joints
    for arr in (r.velocity_limit, r.acceleration_limit, r.effort_limit):
        assert arr.shape == (nq,) and np.all(np.isfinite(arr)) and np.all(arr > 0)
    np.testing.assert_allclose(r.velocity_limit, 0.9 * r.limits.velocity)
    np.testing.assert_allclose(r.effort_limit, 0.9 * r.limits.effort)
    np.testing.assert_allclose(r.acceleration_limit, 0.9 * r.limits.acceleration)


def test_panda_limits_come_from_urdf_and_datasheet(robots):
    r = robots("panda", 1.0)
    np.testing.assert_allclose(r.limits.acceleration, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_allclose(r.limits.effort, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(r.limits.velocity, [2.175] * 4 + [2.61] * 3)


def test_robosuite_panda_uses_its_actuator_torque_limits(robots):
    r = robots("robosuite_panda", 1.0)
    np.testing.assert_allclose(r.limits.effort, [80, 80, 80, 80, 80, 12, 12])
    assert r.source.endswith("robot.xml")


def test_inverse_dynamics_matches_mass_matrix_form(robots):
    r = robots("panda")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, qd, qdd = rng.normal(size=(3, 7))
        tau = r.inverse_dynamics(q, qd, qdd)
        data = r.model.createData()
        M = pin.crba(r.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(r.model, data, q, qd)
        np.testing.assert_allclose(tau, M @ qdd + nle, atol=1e-9)
    with pytest.raises(ShapeError, match="7 joint values"):
        r.inverse_dynamics(np.zeros(6), np.zeros(7), np.zeros(7))


def test_unknown_robot_lists_choices():
    with pytest.raises(UnknownRobotError) as e:
        Robot.load("pandaa")
    assert "panda" in str(e.value) and "ur5" in str(e.value)


def test_bad_margin():
    with pytest.raises(InputError, match="margin"):
        Robot.load("panda", margin=1.5)


def test_user_urdf_with_limits_toml(tmp_path, robots):
    urdf = robots("panda").source
    limits = tmp_path / "limits.toml"
    limits.write_text("acceleration = [1, 2, 3, 4, 5, 6, 7]\n[effort]\npanda_joint7 = 5.0\n")
    joints = [f"panda_joint{i}" for i in range(1, 8)]
    r = Robot.from_urdf(urdf, joints, limits, margin=0.5)
    np.testing.assert_allclose(r.acceleration_limit, 0.5 * np.arange(1, 8))
    assert r.limits.effort[6] == 5.0 and r.limits.effort[0] == 87.0
    with pytest.raises(InputError, match="limits TOML"):
        Robot.from_urdf(urdf, joints)
    limits.write_text("velocity = [1, 2]\n")
    with pytest.raises(ShapeError, match="7 values"):
        Robot.from_urdf(urdf, joints, limits)
    limits.write_text("acceleration = [1, 2, 3, 4, 5, 6, 7]\njerk = 3\n")
    with pytest.raises(FileFormatError, match="unknown keys"):
        Robot.from_urdf(urdf, joints, limits)
    limits.write_text("acceleration = [1, 2, 3, 4, 5, 6, 7]\n")
    with pytest.raises(RobotModelError, match="not in"):
        Robot.from_urdf(urdf, ["panda_joint1", "elbow"], limits)
    limits.write_text("acceleration = [1, 2, 3")
    with pytest.raises(FileFormatError, match="not valid TOML"):
        Robot.from_urdf(urdf, joints, limits)
    # fingers are not given: they are locked; the model has the arm joints only
    limits.write_text("acceleration = [1, 2, 3, 4, 5, 6, 7]\n")
    assert Robot.from_urdf(urdf, joints, limits).nq == 7


def test_robosuite_panda_dynamics_match_the_simulator(robots):
    """The planner's model is the simulated arm: joint armature and the gripper's inertia included,
    so M(q) and the bias forces agree with MuJoCo's on the arm's joints."""
    mujoco = pytest.importorskip("mujoco")
    pytest.importorskip("robosuite")
    from racecli.sim.robosuite_env import env_kwargs, make_env
    from racecli.sim.rollout import joint_position_kwargs

    r = robots("robosuite_panda", 1.0)
    np.testing.assert_allclose(r.model.armature, [5.0 / (i + 1) for i in range(7)])
    env = make_env("Lift", joint_position_kwargs(env_kwargs("Lift"), 20))
    env.reset()
    m, d = env.sim.model._model, env.sim.data._data
    arm = env.robots[0]
    vi, pi = arm._ref_joint_vel_indexes, arm._ref_joint_pos_indexes
    rng = np.random.default_rng(1)
    data = r.model.createData()
    for _ in range(4):
        q = rng.uniform(r.limits.lower, r.limits.upper) * 0.6
        qd = rng.normal(0, 1, 7)
        d.qpos[pi], d.qvel[:], d.qvel[vi] = q, 0.0, qd
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, full, d.qM)
        M = pin.crba(r.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(M, full[np.ix_(vi, vi)], atol=2e-3)  # the fingers' opening is ignored
        np.testing.assert_allclose(r.inverse_dynamics(q, qd, np.zeros(7)), d.qfrc_bias[vi], atol=5e-3)


def test_robosuite_profile_never_falls_back_to_another_model(monkeypatch):
    """robosuite_panda plans with robosuite's own model or not at all: without robosuite it names
    the extra to install; a model that cannot be built is an error naming why."""
    import importlib.util
    import xml.etree.ElementTree as ET

    from racecli.errors import DependencyError, RobotModelError
    from racecli.robots import Robot

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "robosuite" else real(name, *a))
    with pytest.raises(DependencyError, match=r"race-toolkit\[sim\]"):
        Robot.load("robosuite_panda")
    monkeypatch.setattr(importlib.util, "find_spec", real)

    def damaged(*a, **k):
        raise ET.ParseError("not well-formed (invalid token): line 1, column 0")

    monkeypatch.setattr(ET, "parse", damaged)
    with pytest.raises(RobotModelError, match="robosuite_panda.*ParseError"):
        Robot.load("robosuite_panda")
