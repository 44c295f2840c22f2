"""`race robot-client` against lerobot's unchanged PolicyServer on the simulated SO-101: the MCAP
log (chunks, plans, joint states) and an independent check of every executed plan; a lost server
and Ctrl-C hold position; bad input is refused."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from racecli.cli import app
from racecli.robot_client.server import free_port, spawn_policy_server

pytest.importorskip("lerobot")
pytest.importorskip("grpc")

runner = CliRunner()
BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "TQDM_DISABLE": "1"}


@pytest.fixture(scope="module")
def act_policy(tmp_path_factory):
    """A tiny ACT camera + state policy, trained for a few steps by lerobot-train on relabeled demos."""
    d = tmp_path_factory.mktemp("rc")
    demos, rel, out = d / "demos", d / "rel", d / "train"
    assert runner.invoke(app, ["demos", "so101", "--n", "2", "--seed", "3", "--camera-height", "24", "--out", str(demos)]).exit_code == 0
    assert runner.invoke(app, ["relabel", str(demos), str(rel)]).exit_code == 0
    r = subprocess.run([str(BIN / "lerobot-train"), "--dataset.repo_id=local/so101_transfer", f"--dataset.root={rel}",
                        "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
                        "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=8", "--policy.n_action_steps=8",
                        "--policy.dim_model=32", "--policy.dim_feedforward=64", "--policy.n_heads=2",
                        "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.latent_dim=8",
                        "--steps=3", "--batch_size=4", "--num_workers=0", "--save_freq=3", "--eval_freq=0",
                        "--wandb.enable=false", f"--output_dir={out}"], capture_output=True, text=True, env=ENV, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    pol = out / "checkpoints" / "last" / "pretrained_model"
    assert (pol / "config.json").is_file()
    cam = d / "robot.toml"
    cam.write_text("camera_height = 24\n")
    return pol, cam


@pytest.fixture()
def server(tmp_path):
    port = free_port()
    p = spawn_policy_server(port, tmp_path / "server.log", env={"TQDM_DISABLE": "1"})
    yield f"127.0.0.1:{port}", p
    p.kill()
    p.wait(10)


def _read_log(path):
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def test_robot_client_runs_and_logs_certified_plans(act_policy, server, tmp_path):
    from racecli.robots import Robot

    pol, cam = act_policy
    addr, _ = server
    log = tmp_path / "run.mcap"
    r = runner.invoke(app, ["robot-client", "--robot", "race_sim_so101", "--robot-config", str(cam), "--server", addr,
                            "--policy", str(pol), "--method", "race-async", "--duration", "4", "--log", str(log), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["chunks"] >= 3 and doc["executed"] + doc["refused"] <= doc["chunks"] and doc["schema_version"]
    topics = _read_log(log)
    assert len(topics["/race/joint_state"]) >= 100 and len(topics["/race/chunk"]) == doc["chunks"]
    assert len(topics.get("/race/plan", [])) == doc["executed"]
    # the independent check, on the log alone: every plan's sampled positions (100 Hz) within the
    # margin-scaled velocity and acceleration limits and the joint limits
    robot = Robot.load("so101", margin=0.9)
    for p in topics.get("/race/plan", []):
        q, t = np.asarray(p["q"]), np.asarray(p["t"])
        assert np.all(q >= robot.limits.lower - 1e-6) and np.all(q <= robot.limits.upper + 1e-6)
        if len(t) > 2:
            v = np.diff(q, axis=0) / np.diff(t)[:, None]
            assert np.all(np.abs(v) <= robot.velocity_limit * 1.01)
            a = np.diff(v, axis=0) / np.diff(t)[1:, None]
            assert np.all(np.abs(a) <= robot.acceleration_limit * 1.05)
    # every setpoint sent lies within the joint limits
    q_des = np.array([m["q_des"] for m in topics["/race/joint_state"]])
    assert np.all(q_des >= robot.limits.lower - 1e-6) and np.all(q_des <= robot.limits.upper + 1e-6)


def _client_process(pol, cam, addr, log, duration):
    return subprocess.Popen([str(BIN / "race"), "robot-client", "--robot-config", str(cam), "--server", addr, "--policy",
                             str(pol), "--duration", str(duration), "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def _wait_for_chunks(log_dir: Path, proc, seconds=90):
    """Until the client has run a while (its partial log grows)."""
    deadline = time.time() + seconds
    while time.time() < deadline:
        parts = list(log_dir.glob(".*partial*"))
        if parts and parts[0].stat().st_size > 20_000:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    pytest.fail("the client wrote no log")


def _running_client(act_policy, addr, tmp_path):
    """`race robot-client` in a subprocess for up to 60 s, once it has run a while; (process, log)."""
    pol, cam = act_policy
    log = tmp_path / "run.mcap"
    p = _client_process(pol, cam, addr, log, 60)
    _wait_for_chunks(tmp_path, p)
    return p, log


def test_ctrl_c_holds_and_keeps_the_log(act_policy, server, tmp_path):
    p, log = _running_client(act_policy, server[0], tmp_path)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert "holds its last setpoint" in err and "Traceback" not in err
    assert log.is_file() and len(_read_log(log)["/race/joint_state"]) > 10


def test_lost_server_holds_and_says_so(act_policy, server, tmp_path):
    addr, proc = server
    p, log = _running_client(act_policy, addr, tmp_path)
    proc.kill()
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "policy server" in lines[0] and "holds its last setpoint" in lines[0]
    assert log.is_file()


@pytest.mark.parametrize("argv,needle", [
    (["--server", "localhost"], "--server"),
    (["--method", "fly"], "--method"),
    (["--method", "action-ff-async@2"], "--method"),
    (["--duration", "0"], "--duration"),
    (["--realtime-priority", "100"], "--realtime-priority"),
    (["--robot", "no_such_robot", "--policy", "{pol}"], "no_such_robot"),
    (["--policy", "{tmp}"], "config.json"),
])
def test_bad_input(argv, needle, act_policy, tmp_path):
    pol, _ = act_policy
    argv = [a.replace("{pol}", str(pol)).replace("{tmp}", str(tmp_path)) for a in argv]
    r = runner.invoke(app, ["robot-client", *argv, "--server-timeout", "2"] if "--server" in argv else
                      ["robot-client", "--server", f"127.0.0.1:{free_port()}", "--server-timeout", "2", *argv])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle.lower() in lines[0].lower(), r.stderr


def test_no_server(act_policy, tmp_path):
    pol, cam = act_policy
    r = runner.invoke(app, ["robot-client", "--server", f"127.0.0.1:{free_port()}", "--server-timeout", "1",
                            "--robot-config", str(cam), "--policy", str(pol), "--log", str(tmp_path / "x.mcap")])
    assert r.exit_code == 2 and "no policy server answers" in r.stderr
    assert not list(tmp_path.iterdir())


def test_robot_config_toml_builds_a_real_so101_follower_with_a_camera(tmp_path, monkeypatch):
    """The TOML of a real arm (port, id, a camera) becomes lerobot's own so101_follower config."""
    import lerobot.robots.so_follower.so_follower as so

    from racecli.errors import FileFormatError, InputError, UnknownNameError
    from racecli.robot_client.run import make_robot

    toml = tmp_path / "follower.toml"
    toml.write_text('port = "/dev/ttyACM0"\nid = "f"\nuse_degrees = true\n'
                    '[cameras.front]\ntype = "opencv"\nindex_or_path = 0\nwidth = 640\nheight = 480\nfps = 30\n')
    try:
        import scservo_sdk  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match="lerobot\\[feetech\\]"):
            make_robot("so101_follower", toml)
    monkeypatch.setattr(so, "FeetechMotorsBus", lambda *a, **k: None)  # no serial port here
    r = make_robot("so101_follower", toml)
    assert r.config.port == "/dev/ttyACM0" and r.config.use_degrees
    assert type(r.config.cameras["front"]).__name__ == "OpenCVCameraConfig" and r.config.cameras["front"].width == 640
    toml.write_text('[cameras.front]\ntype = "webcam"\n')
    with pytest.raises(UnknownNameError, match="opencv"):
        make_robot("so101_follower", toml)
    toml.write_text("speed = 3\n")
    with pytest.raises(FileFormatError, match="no field speed"):
        make_robot("so101_follower", toml)


def test_servo_feedforward_removes_the_gravity_sag():
    """With the servo's stiffness and damping given, a held pose is reached (the P servo's sag
    is compensated through the goal); without them the arm sags by degrees."""
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.loop import FEEDFORWARD_MAX, ClientRun
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration
    from racecli.sim.so101 import HOME, SO101Sim

    profile = Robot.load("so101")
    cal = Calibration.identity(profile.joint_names)
    sim = SO101Sim(record=False)
    errors = {}
    for kp in (0.0, 20.0):
        run = ClientRun(RobotClientConfig(servo_kp=kp, servo_kv=1.0), robot=_NoRobot(), link=None, profile=profile,
                        calibration=cal)
        target = HOME[:5] + np.array([0.2, 0.3, -0.3, 0.1, 0.0])  # the arm further out: more gravity torque
        goal = run._goal(target)
        assert np.all(np.abs(goal - target) <= FEEDFORWARD_MAX + 1e-12)
        sim.reset(np.append(target, HOME[5]))
        sim.command(np.append(goal, HOME[5]))
        sim.advance_to(1.5)
        errors[kp] = np.abs(sim.joint_positions()[:5] - target).max()
    assert errors[0.0] > 0.015 and errors[20.0] < 0.05 * errors[0.0], errors  # (1.2 deg of sag; 0.01 deg)


def test_torque_guard_keeps_the_servo_within_its_effort_limit():
    """A goal far from the arm (a take-over the arm lags behind, a jump in the plan) would make the
    servo push with up to its stall torque, over the profile's effort limit; with the torque
    guard, every 2 ms physics step of the simulated servo stays within the limit, and the arm
    still gets there."""
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.loop import ClientRun
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration
    from racecli.sim.so101 import HOME, SO101Sim

    profile = Robot.load("so101")
    cal = Calibration.identity(profile.joint_names)
    effort = profile.limits.effort
    start = HOME[:5] + np.array([0.0, 0.3, -0.3, 0.0, 0.0])
    target = start + np.array([0.15, -0.12, 0.15, 0.1, 0.0])
    peak, reached = {}, {}
    for guard in (False, True):
        run = ClientRun(RobotClientConfig(servo_kp=20.0, servo_kv=1.0, torque_guard=guard), robot=_NoRobot(), link=None,
                        profile=profile, calibration=cal)
        sim = SO101Sim(record=True)
        sim.reset(np.append(start, HOME[5]))
        for _ in range(100):  # 1 s of 100 Hz ticks
            q, qd = sim.joint_positions()[:5], sim.data.qvel[:5].copy()
            goal = run._guard(run._goal(target), q, qd, 0.01)
            sim.command(np.append(goal, HOME[5]))
            sim.advance_to(sim.data.time + 0.01)
        peak[guard] = float(np.max(np.abs(sim.trajectory().tau) / effort))
        reached[guard] = float(np.abs(sim.joint_positions()[:5] - target).max())
        if guard:
            assert run.report.guarded > 0
    assert peak[False] > 1.2 and peak[True] <= 1.0, peak
    assert reached[True] < 0.01, reached


def test_torque_response_matches_the_matrix_exponential():
    """The guard's eigendecomposition against scipy's expm of the augmented system, on the
    SO-101's mass matrix at a pose."""
    from scipy.linalg import expm

    from racecli.robot_client.torque_guard import ArmState, Servo, torque_response
    from racecli.robots import Robot
    from racecli.sim.so101 import HOME

    p = Robot.load("so101")
    q, qd = HOME[:5] + 0.2, np.array([0.5, -0.3, 0.8, 0.1, -0.4])
    M, tau_ext, kp, kv = p.mass_matrix(q), p.inverse_dynamics(q, qd, np.zeros(5)), 20.0, 1.0
    n = 5
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-kp * Mi, -kv * Mi]])
    B = np.vstack([np.zeros((n, n)), kp * Mi])
    c = np.concatenate([np.zeros(n), -Mi @ tau_ext])
    w = np.array([0.01, -0.02, 0.03, 0.0, 0.01])
    P, r, Pv, rv = torque_response(ArmState(q, qd, p), Servo(kp, kv), [0.004, 0.02])
    for k, t in enumerate([0.004, 0.02]):
        aug = np.zeros((4 * n, 4 * n))
        aug[:2 * n, :2 * n], aug[:2 * n, 2 * n:] = A, np.eye(2 * n)
        E = expm(aug * t)
        z = E[:2 * n, :2 * n] @ np.concatenate([np.zeros(n), qd]) + E[:2 * n, 2 * n:] @ (B @ w + c)
        np.testing.assert_allclose(P[k] @ w + r[k], kp * (w - z[:n]) - kv * z[n:], atol=1e-9)
        np.testing.assert_allclose(Pv[k] @ w + rv[k], z[n:], atol=1e-9)


def test_torque_guard_holds_for_coupled_joints_and_long_ticks():
    """Goals stepped from rest to random nearby poses and back, held 10 or 20 ms (a late tick),
    with the velocity estimated from positions as the loop does: the guard's coupled prediction
    keeps every 2 ms physics step of every servo within the limit (a per-joint bound does not:
    a joint pushed hard accelerates its neighbours the other way), and the arm still arrives."""
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.loop import ClientRun
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration
    from racecli.sim.so101 import HOME, SO101Sim

    profile = Robot.load("so101")
    cal = Calibration.identity(profile.joint_names)
    start = HOME[:5] + np.array([0.0, 0.3, -0.3, 0.0, 0.0])
    for tick in (0.01, 0.02):
        for trial in (0, 6, 9):
            target = start + np.random.default_rng(trial).uniform(-0.35, 0.35, 5)
            run = ClientRun(RobotClientConfig(servo_kp=20.0, servo_kv=1.0), robot=_NoRobot(), link=None, profile=profile,
                            calibration=cal)
            sim = SO101Sim(record=True)
            sim.reset(np.append(start, HOME[5]))
            q_prev, qd = sim.joint_positions()[:5], np.zeros(5)
            for i in range(int(1.0 / tick)):
                q = sim.joint_positions()[:5]
                qd = 0.7 * qd + 0.3 * (q - q_prev) / tick
                q_prev = q
                goal = run._guard(run._goal(target if i * tick < 0.5 else start), q, qd, tick)
                sim.command(np.append(goal, HOME[5]))
                sim.advance_to(sim.data.time + tick)
                if abs((i + 1) * tick - 0.5) < 1e-9:
                    assert np.abs(q - target).max() < 0.01, (tick, trial)
            peak = float(np.max(np.abs(sim.trajectory().tau) / profile.limits.effort))
            assert peak <= 1.0, (tick, trial, peak)
            assert run.report.guarded > 0


class _NoRobot:
    action_features = {f"{m}.pos": float for m in ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex",
                                                     "wrist_roll", "gripper")}


def test_waypoints_just_past_a_joint_limit_are_moved_inside_it_and_far_ones_are_not():
    """A chunk whose waypoints pass a joint limit by a few mrad (a servo overshoots its limit, so
    recorded states and the policy's targets do) is moved just inside it, and the resulting plan
    stays within the joint limits; a waypoint far outside is left for the check to refuse."""
    from racecli.core.verify import verify_trajectory
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.loop import CLAMP_MAX, JOINT_INSET, ClientRun
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration
    from racecli.sim.so101 import HOME

    profile = Robot.load("so101")
    run = ClientRun(RobotClientConfig(), robot=_NoRobot(), link=None, profile=profile,
                    calibration=Calibration.identity(profile.joint_names))
    up = profile.limits.upper
    q0 = HOME[:5].copy()
    q0[3] = up[3] - 0.05
    w = q0 + np.linspace(0.0, 1.0, 8)[:, None] * np.array([0.0, 0.0, 0.0, 0.055, 0.0])  # wrist_flex 5 mrad past
    moved = run._into_joint_limits(w[None])[0]
    assert run.report.clamped == 1
    assert moved[:, 3].max() == pytest.approx(up[3] - JOINT_INSET)
    np.testing.assert_array_equal(moved[:, [0, 1, 2, 4]], w[:, [0, 1, 2, 4]])
    from racecli.core import retime_chunk

    plan = retime_chunk(run.profile, moved, q0, np.zeros(5), 1 / 30)
    assert plan.ok and verify_trajectory(run.profile, plan).position_violation <= 1e-9
    far = w.copy()
    far[-1, 3] = up[3] + CLAMP_MAX + 0.01
    np.testing.assert_array_equal(run._into_joint_limits(far[None])[0], far)
    assert run.report.clamped == 1


class _SweepLink:
    """A policy server stand-in: chunks that go on from the observed pose around a circle of
    shoulder_pan and wrist_roll at 1.2 rad/s nominal (race speeds it up to its limits), in
    lerobot's units."""

    R, SPEED = 0.6, 1.2

    def __init__(self, q0, dt, L=8):
        self.c, self.dt, self.L = q0[:5] - np.array([self.R, 0.0, 0.0, 0.0, 0.0]), dt, L

    def infer(self, raw, timestep, n=1, timeout=None):
        from racecli.sim.so101 import MOTORS

        q_obs = np.radians([raw[f"{m}.pos"] for m in MOTORS[:5]])
        phi = np.arctan2(q_obs[4] - self.c[4], q_obs[0] - self.c[0]) + np.arange(1, self.L + 1) * self.SPEED / self.R * self.dt
        q = np.repeat(self.c[None], self.L, axis=0)
        q[:, 0], q[:, 4] = self.c[0] + self.R * np.cos(phi), self.c[4] + self.R * np.sin(phi)
        g = np.full((self.L, 1), raw["gripper.pos"])
        return np.concatenate([np.degrees(q), g], axis=1)[None].repeat(n, axis=0)


class _StallingSim:
    """The simulated SO-101 (the plugin's robot, in real time) whose read stalls once, for
    ``stall`` s, while the arm moves fast; the servos hold their last goal meanwhile."""

    def __init__(self, seed, stall):
        from racecli.sim.so101_record import make_sim_robot

        self.robot = make_sim_robot(seed, realtime=True)
        self.robot.connect()
        self.sim, self.stall, self.action_features = self.robot.sim, stall, self.robot.action_features

    def get_observation(self) -> dict:
        if self.stall and np.abs(self.sim.data.qvel[:5]).max() > 1.2:
            time.sleep(self.stall)
            self.stall = 0.0
        return self.robot.get_observation()

    def send_action(self, action: dict) -> dict:
        return self.robot.send_action(action)


class _Setpoints:
    """A log stand-in that keeps each tick's setpoint (the plan's reference)."""

    def __init__(self):
        self.q_des = []

    def joint_state(self, t, q, qd, q_des=None, gripper=None):
        self.q_des.append(np.asarray(q_des, float))

    def chunk(self, c):
        pass

    def plan(self, *a):
        pass


@pytest.mark.parametrize("pause", [True, False])
def test_a_stalled_loop_does_not_make_the_arm_chase_its_reference(pause, monkeypatch):
    """The loop stalls for 150 ms while the arm runs near its velocity limit (the servos hold
    the last goal). With the run clock paused at the stall, the plan goes on from where it was:
    no setpoint is more than ``STALL_STEP`` periods of motion at the limit from the last, and
    every 2 ms physics step stays within the profile's velocity and effort limits. Timed by the
    wall clock, the reference jumps 150 ms ahead."""
    import racecli.robot_client.loop as loop
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration
    from racecli.sim.so101 import start_pose

    if not pause:
        monkeypatch.setattr(loop, "STALL_STEP", 1e9)
    profile = Robot.load("so101")
    start = start_pose(100)
    robot = _StallingSim(100, stall=0.15)
    cfg = RobotClientConfig(method="race-async", duration=3.0, servo_kp=20.0, servo_kv=1.0, spare_waypoints=2)
    log = _Setpoints()
    run = loop.ClientRun(cfg, robot=robot, link=_SweepLink(start, 1 / cfg.fps), profile=profile,
                         calibration=Calibration.identity(profile.joint_names), log=log)
    try:
        report = run.run()
    finally:
        robot.robot.disconnect()
    assert robot.stall == 0.0 and report.executed > 5  # (it stalled, at speed)
    step = float(np.max(np.abs(np.diff(np.array(log.q_des), axis=0))))
    most = 2.0 * cfg.margin * float(profile.limits.velocity.max()) / cfg.control_hz  # STALL_STEP periods at the limit
    if not pause:
        assert report.stalls == 0 and step > 2 * most, step
        return
    tr = robot.sim.trajectory()
    v = float(np.max(np.abs(tr.qd) / profile.limits.velocity))
    tau = float(np.max(np.abs(tr.tau) / profile.limits.effort))
    assert report.stalls >= 1 and report.paused_s >= 0.1
    assert step <= most * 1.01, (step, most)
    assert v <= 1.0 and tau <= 1.0, (v, tau)


def test_a_torque_guard_held_up_by_a_stall_is_run_again_for_the_arm_as_it_is_then(monkeypatch):
    """The process stalls while the guard runs: its goal was made for where the arm was before
    the stall, so it is made again (for the arm predicted from the later time) before it is sent;
    a guard that was not held up is run once."""
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.guard_state import SendLead
    from racecli.robot_client.loop import ClientRun
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration

    now = [10.0]
    profile = Robot.load("so101")
    run = ClientRun(RobotClientConfig(servo_kp=20.0, servo_kv=1.0), robot=_NoRobot(), link=None, profile=profile,
                    calibration=Calibration.identity(profile.joint_names), clock=lambda: now[0])
    predicted, guarded = [], []

    class Observer:
        def predict(self, t):
            predicted.append(t)
            return np.full(5, t), np.zeros(5)

    def guard(goal, q, qd, hold):
        guarded.append(q[0])
        now[0] += 0.1 if len(guarded) == 1 else 0.001  # (the first guard is held up 100 ms)
        return goal + q[0]

    monkeypatch.setattr(run, "_guard", guard)
    goal, start = run._guarded(np.zeros(5), Observer(), SendLead(), 0.01, 0.01)
    assert predicted == pytest.approx([10.0, 10.1]) and run.report.stale_guards == 1
    assert start == pytest.approx(10.1) and goal == pytest.approx(np.full(5, 10.1))
    goal, start = run._guarded(np.zeros(5), Observer(), SendLead(), 0.01, 0.01)
    assert len(predicted) == 3 and run.report.stale_guards == 1
