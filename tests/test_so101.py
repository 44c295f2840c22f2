"""The simulated SO-101: servo model against the so101 profile, lerobot's plugin discovery,
recording the lerobot way, relabeling, and lerobot-replay driving the simulated robot."""

import inspect
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from racecli.cli import app

pytest.importorskip("lerobot")
pytest.importorskip("mujoco")

runner = CliRunner()
MOTOR_FEATURES = ["shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos", "wrist_roll.pos",
                  "gripper.pos"]


@given(st.floats(0.0, 1.0))
def test_profile_box_lies_inside_the_servo_envelope(frac):
    """At every speed up to the profile's velocity limit the servo can still give the profile's torque
    (both directions), and the profile's limits are not the URDF's placeholders."""
    from racecli.robots import Robot
    from racecli.sim.so101 import ServoSpec

    lim = Robot.load("so101", margin=1.0).limits
    servo = ServoSpec()
    for w in (frac * lim.velocity, -frac * lim.velocity):
        lo, hi = servo.torque_bounds(w)
        assert np.all(hi >= lim.effort - 1e-9) and np.all(lo <= -lim.effort + 1e-9)
    assert np.all(lim.velocity < servo.no_load_speed) and np.all(lim.effort < servo.stall_torque)
    assert np.all(lim.velocity < 10.0) and np.all(lim.effort < 10.0)


def test_servo_torque_follows_the_envelope():
    """A large goal step: the torque never leaves the envelope, speed stays near the no-load speed."""
    from racecli.sim.so101 import HOME, SO101Sim

    sim = SO101Sim()
    sim.reset(HOME)
    sim.command(HOME + np.array([1.0, -0.3, 0.3, 0.6, 1.5, 0.0]))
    sim.advance_to(1.0)
    tr = sim.trajectory()
    qd_before = np.vstack([np.zeros((1, 5)), tr.qd[:-1]])  # the envelope is set from each step's start velocity
    lo, hi = sim.servo.torque_bounds(qd_before)
    assert np.all(tr.tau <= np.maximum(hi, 0) + 1e-6) and np.all(tr.tau >= np.minimum(lo, 0) - 1e-6)
    assert np.abs(tr.tau).max() > 1.8  # it did saturate
    assert np.abs(tr.qd).max() < sim.servo.no_load_speed * 1.25
    # it got there (the arm joints, to within the gravity droop of a P servo)
    assert np.abs(sim.joint_positions()[:5] - np.clip(HOME[:5] + [1.0, -0.3, 0.3, 0.6, 1.5], sim.lower[:5],
                                                          sim.upper[:5])).max() < 0.05
    t, goals = sim.commands()  # what was sent, when (clipped to the ranges)
    assert t.tolist() == [0.0] and np.allclose(goals[0], np.clip(HOME[:5] + [1.0, -0.3, 0.3, 0.6, 1.5], sim.lower[:5],
                                                                 sim.upper[:5]))
    sim.reset(HOME)
    assert len(sim.commands()[0]) == 0


def test_an_episode_starts_at_rest_whatever_the_last_one_did():
    """An episode that ends with the arm moving fast leaves the servos' force ranges set for that
    speed; the next reset settles within the envelope at each step, so the new episode starts
    at rest, as from a fresh simulator."""
    from racecli.sim.so101 import HOME, SO101Sim, start_pose

    fresh = SO101Sim()
    fresh.reset(start_pose(105))
    used = SO101Sim()
    used.reset(HOME)
    used.command(HOME + np.array([1.0, -0.3, 0.3, 0.6, 1.5, 0.0]))
    used.advance_to(0.05)  # (stopped while the joints move at speed)
    assert np.abs(used.data.qvel[:5]).max() > 1.0
    used.reset(start_pose(105))
    assert np.allclose(used.joint_positions(), fresh.joint_positions(), atol=1e-9)
    assert np.abs(used.data.qvel[:5]).max() < 1e-3
    used.advance_to(0.01)
    fresh.advance_to(0.01)
    assert np.allclose(used.trajectory().tau, fresh.trajectory().tau, atol=1e-9)


def test_plugin_is_a_lerobot_robot_with_so101_follower_features():
    from lerobot.robots import RobotConfig, make_robot_from_config
    from lerobot.robots.so_follower import SO101Follower

    from racecli.sim.so101_record import make_sim_robot

    robot = make_sim_robot(seed=3)  # registers the plugin through lerobot's own discovery
    assert type(robot).__name__ == "RaceSimSO101" and robot.name == "race_sim_so101"
    assert type(make_robot_from_config(RobotConfig.get_choice_class("race_sim_so101")())) is type(robot)
    # so101_follower's motors as its source lists them (building one needs the Feetech SDK)
    src = Path(inspect.getsourcefile(SO101Follower)).read_text()
    assert [f"{m}.pos" for m in re.findall(r'"(\w+)": Motor\(\d', src)] == MOTOR_FEATURES
    assert list(robot.observation_features) == list(robot.action_features) == MOTOR_FEATURES
    robot.connect()
    try:
        obs = robot.get_observation()
        assert list(obs) == MOTOR_FEATURES
        from racecli.sim.so101 import start_pose

        q0 = start_pose(3)
        assert np.allclose([obs[f] for f in MOTOR_FEATURES[:5]], np.degrees(q0[:5]), atol=5.0)  # degrees (less the P servo's gravity droop)
        assert 60 < obs["gripper.pos"] < 80  # 0-100
        with pytest.raises(ValueError, match="gripper.pos"):
            robot.send_action({f: 0.0 for f in MOTOR_FEATURES[:5]})
    finally:
        robot.disconnect()


def test_camera_frames_from_any_thread():
    """lerobot's RobotClient reads frames in its control thread and disconnects from the main one:
    the camera's GL context must serve both (an EGL context is current in one thread at a time)."""
    import threading

    from racecli.sim.so101_record import make_sim_robot

    robot = make_sim_robot(seed=2, realtime=False, camera_height=24)
    robot.connect()
    frames = []
    th = threading.Thread(target=lambda: frames.append(robot.get_observation()["front"]))
    th.start()
    th.join()
    frames.append(robot.sim.render("front", 24, 32))
    assert frames[0].shape == (24, 32, 3) and frames[0].std() > 5  # the arm and the floor, not a blank
    assert np.array_equal(frames[0], frames[1])
    robot.disconnect()  # frees the context in this thread


def test_real_time_camera_delivers_frames_without_blocking_the_reader():
    """In real time the camera renders in its own thread (as lerobot's cameras' async_read): an
    observation does not wait for a frame, frames keep coming at about the camera's fps, a reset
    never hands out a frame of the last episode, and disconnect stops the thread."""
    import time

    from racecli.sim.so101_record import make_sim_robot

    robot = make_sim_robot(seed=2, realtime=True, camera_height=24)
    robot.connect()
    try:
        first = robot.get_observation()["front"]  # (the first frame of an episode is waited for)
        assert first.shape == (24, 32, 3) and first.std() > 5
        calls = []
        render = robot.sim.render
        robot.sim.render = lambda *a: calls.append(time.perf_counter()) or render(*a)
        reads = []
        t_end = time.perf_counter() + 1.0
        while time.perf_counter() < t_end:
            t0 = time.perf_counter()
            robot.get_observation()
            reads.append(time.perf_counter() - t0)
            time.sleep(0.005)
        assert 15 <= len(calls) <= 40, len(calls)  # ~30 fps
        assert np.median(reads) < 0.004  # no frame is drawn inside the read
        robot.sim.render = render
        robot.reset(5)
        assert robot._last_frame is None  # the next read waits for a frame of the new episode
        assert robot.get_observation()["front"].shape == (24, 32, 3)
    finally:
        robot.disconnect()
    assert robot._camera is None


def test_shipped_so101_policy_loads_and_acts():
    """sample_data/so101_policy (the policy of docs/lerobot.md's comparison) loads with lerobot's
    from_pretrained and predicts a chunk of joint targets in so101_follower's units."""
    from racecli.datasets.images import to_policy_image
    from racecli.learn.policy_adapter import PolicySampler
    from racecli.sim.so101_record import make_sim_robot

    policy = Path(__file__).resolve().parent.parent / "sample_data" / "so101_policy"
    sampler = PolicySampler(policy, seed=0)
    assert sampler.type == "act" and sampler.image_features == ("observation.images.front",)
    robot = make_sim_robot(seed=100, realtime=False, camera_height=48)
    robot.connect()
    try:
        obs = robot.get_observation()
    finally:
        robot.disconnect()
    names = list(robot.action_features)
    chunk = sampler.sample_chunks({"observation.state": np.array([obs[n] for n in names], np.float32),
                                   "observation.images.front": to_policy_image(obs["front"])}, 1)
    assert chunk.shape == (1, 16, 6) and np.isfinite(chunk).all()
    state = np.array([obs[n] for n in names])
    assert np.abs(chunk[0, 0, :5] - state[:5]).max() < 15.0  # degrees: the first target is near the arm


@pytest.fixture(scope="module")
def so101_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("so101") / "demos"
    r = runner.invoke(app, ["demos", "so101", "--n", "2", "--seed", "7", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    return out, json.loads(r.stdout)


def test_demos_are_a_lerobot_dataset_of_successes(so101_demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out, doc = so101_demos
    assert doc["kept"] == 2 and doc["schema_version"] and doc["task"] == "so101-transfer"
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["robot_type"] == "race_sim_so101" and info["fps"] == 30
    assert info["features"]["observation.state"]["names"] == MOTOR_FEATURES
    assert info["features"]["action"]["names"] == MOTOR_FEATURES
    ds = LeRobotDataset("local/so101_transfer", root=out)
    assert ds.num_episodes == 2
    state = np.stack([ds[i]["observation.state"].numpy() for i in range(0, len(ds), 10)])
    assert np.all(np.abs(state[:, :5]) < 180) and np.all((state[:, 5] >= -1) & (state[:, 5] <= 101))
    meta = json.loads((out / "meta" / "race_demos.json").read_text())
    assert 5.0 < meta["mean_success_time_s"] < 20.0


def test_demos_relabel(so101_demos, tmp_path):
    out, _ = so101_demos
    rel = tmp_path / "rel"
    r = runner.invoke(app, ["relabel", str(out), str(rel)])
    assert r.exit_code == 0, r.output
    assert (rel / "meta" / "info.json").is_file()


def test_demos_refuse_an_existing_output(so101_demos):
    out, _ = so101_demos
    before = sorted(p.name for p in out.iterdir())
    r = runner.invoke(app, ["demos", "so101", "--n", "1", "--out", str(out)])
    assert r.exit_code == 2 and "--overwrite" in r.output
    assert sorted(p.name for p in out.iterdir()) == before


def test_lerobot_replay_drives_the_simulated_robot(so101_demos, tmp_path):
    """lerobot's own replay CLI finds the robot type through its plugin discovery and runs an episode."""
    out, _ = so101_demos
    exe = Path(sys.executable).parent / "lerobot-replay"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_CALIBRATION": str(tmp_path / "calib")}
    r = subprocess.run([str(exe), "--robot.type=race_sim_so101", "--robot.id=sim", "--dataset.repo_id=local/so101_transfer",
                        f"--dataset.root={out}", "--dataset.episode=0", "--play_sounds=false"],
                       capture_output=True, text=True, timeout=240, env=env)
    assert r.returncode == 0, r.stderr[-2000:]


@given(st.lists(st.floats(-170, 170), min_size=5, max_size=5), st.lists(st.sampled_from([1.0, -1.0]), min_size=5, max_size=5),
       st.lists(st.floats(-90, 90), min_size=5, max_size=5))
def test_calibration_round_trip(deg, signs, offsets):
    from racecli.robots.calibration import Calibration, JointMap
    from racecli.sim.so101 import ARM

    cal = Calibration(tuple(JointMap(j, f"{j}.pos", s, o) for j, s, o in zip(ARM, signs, offsets)), "gripper.pos")
    obs = {**{f"{j}.pos": d for j, d in zip(ARM, deg)}, "gripper.pos": 42.0}
    q, g = cal.to_profile(obs)
    assert np.allclose(q, np.radians(np.array(signs) * deg + offsets)) and g == 42.0
    back = cal.to_robot(q, g)
    assert np.allclose([back[f"{j}.pos"] for j in ARM], deg) and back["gripper.pos"] == 42.0


def test_calibration_toml(tmp_path):
    from racecli.errors import RaceError
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration

    joints = Robot.load("so101").joint_names
    ident = Calibration.identity(joints)
    p = tmp_path / "cal.toml"
    p.write_text('[joints.elbow_flex]\nsign = -1\noffset_deg = 12.5\n')
    cal = Calibration.from_toml(p, joints)
    assert cal.joints[2].sign == -1.0 and cal.joints[2].offset_deg == 12.5 and cal.joints[0] == ident.joints[0]
    p.write_text(cal.to_toml())
    assert Calibration.from_toml(p, joints) == cal
    cal.check(joints, MOTOR_FEATURES)
    for text, msg in (('[joints.elbow]\nsign = 1\n', "elbow_flex"), ('[joints.elbow_flex]\nsign = 2\n', "sign must be 1 or -1"),
                      ('[joints.elbow_flex]\noffset = 1\n', "offset_deg"), ("colour = 1\n", "valid keys"),
                      ("[joints\n", "not valid TOML")):
        p.write_text(text)
        with pytest.raises(RaceError, match=msg):
            Calibration.from_toml(p, joints)
    with pytest.raises(RaceError, match="no feature elbow_flex.pos"):
        ident.check(joints, [f for f in MOTOR_FEATURES if f != "elbow_flex.pos"])


def test_the_plugin_does_not_import_robosuite():
    code = ("import sys; from racecli.sim.so101_record import make_sim_robot; r = make_sim_robot(1, realtime=False, "
            "camera_height=24); r.connect(); r.get_observation(); r.disconnect(); print('robosuite' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr[-2000:]
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr  # the GL context freed cleanly at exit

