"""A simulated SO-101 arm: MuJoCo, built from example-robot-data's ``so101.urdf`` (the model the
``so101`` profile plans with), its six joints driven by position servos modelled like the Feetech
STS3215, and the ``so101-transfer`` task.

The servo (``ServoSpec``): a PD position loop whose torque is bounded by a DC motor's envelope,
``tau in [tau_s * (-1 - w / w0), tau_s * (1 - w / w0)]`` clipped to ``+-tau_s``: the stall torque
``tau_s`` at rest, no motoring torque at the no-load speed ``w0``, braking torque always
available. ``tau_s`` and ``w0`` are the STS3215's datasheet values; the loop gains are race's
choice (the servo's P coefficient has no published unit). The ``so101`` profile's limits (2 rad/s,
1.1 N m) are the largest box inside that envelope: at 2 rad/s the servo still delivers 1.1 N m.
Neither joint friction nor the rotor's reflected inertia is modelled, so the simulated joint
torque is exactly the rigid-body torque the planner computes with pinocchio from the same URDF.

The task (``TransferTask``): close the jaw at marker A, carry it to marker B and open it there,
from a random start pose. It needs no object, so it tests what race changes (timing, limits, the
gripper's pace) without depending on grasp contacts; its success is decided in simulator time.
"""

from __future__ import annotations

import copy
import re
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from racecli.errors import InputError

MOTORS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")
ARM = MOTORS[:5]
URDF = "so_arm_description/urdf/so101.urdf"
MESHES = "so_arm_description/meshes/so101"
TIP_BODY = "gripper_frame_link"
PHYSICS_DT = 0.002
SETTLE = 0.5  # s of holding the start pose before an episode's clock starts


@dataclass(frozen=True)
class ServoSpec:
    """A Feetech STS3215 as simulated (SI units, per joint alike)."""

    stall_torque: float = 1.91  # N m: 19.5 kg cm at 7.4 V (STS3215 C001, 1:345 gearing, datasheet)
    no_load_speed: float = 4.72  # rad/s: 0.222 s / 60 deg at 7.4 V (datasheet)
    kp: float = 20.0  # N m / rad: race's choice (saturates at 5.5 deg of error)
    kv: float = 1.0  # N m s / rad: race's choice (the loop's lag is kv / kp = 50 ms)
    source: str = "Feetech STS3215 datasheet (7.4 V, 1:345): stall 19.5 kg cm, no-load 0.222 s/60 deg; gains: race"

    def torque_bounds(self, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ts, w0 = self.stall_torque, self.no_load_speed
        return np.maximum(-ts, ts * (-1.0 - qd / w0)), np.minimum(ts, ts * (1.0 - qd / w0))


def urdf_path() -> Path:
    from racecli.robots.model import _erd_urdf

    return _erd_urdf(URDF)


def _mjcf_ready_urdf() -> str:
    """The URDF with the ``<mujoco><compiler meshdir=...>`` element MuJoCo needs to find its meshes."""
    path = urdf_path()
    meshdir = path.parent.parent / "meshes" / "so101"
    text = path.read_text()
    element = f'<mujoco><compiler meshdir="{meshdir}" strippath="true" discardvisual="false" fusestatic="false"/></mujoco>'
    return re.sub(r"(<robot\b[^>]*>)", lambda m: m.group(1) + element, text, count=1)


@lru_cache(maxsize=4)
def _compiled(servo: ServoSpec, markers: tuple[tuple[float, ...], ...]):
    import mujoco

    spec = mujoco.MjSpec.from_string(_mjcf_ready_urdf())
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = PHYSICS_DT
    for g in spec.geoms:  # the arm's collision meshes (group 0) touch the floor, not each other; visual ones nothing
        g.contype, g.conaffinity = (2 if g.group == 0 else 0), 0
    floor = spec.worldbody.add_geom()
    floor.name, floor.type, floor.size = "floor", mujoco.mjtGeom.mjGEOM_PLANE, [1.0, 1.0, 0.01]
    floor.contype, floor.conaffinity, floor.rgba, floor.group = 0, 2, [0.82, 0.8, 0.75, 1.0], 2
    for name, pos, rgba in zip(("marker_a", "marker_b"), markers, ([0.9, 0.2, 0.2, 0.6], [0.2, 0.4, 0.9, 0.6])):
        s = spec.worldbody.add_site()
        s.name, s.type, s.size, s.pos, s.rgba = name, mujoco.mjtGeom.mjGEOM_SPHERE, [0.012, 0, 0], list(pos), rgba
    light = spec.worldbody.add_light()
    light.pos, light.dir = [0.3, 0.0, 1.2], [0.0, 0.0, -1.0]
    cam = spec.worldbody.add_camera()
    cam.name, cam.pos = "front", [0.55, 0.0, 0.35]
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = [0.0, 1.0, 0.0, -0.45, 0.0, 0.89]
    for j in MOTORS:
        a = spec.add_actuator()
        a.name, a.target, a.trntype = j, j, mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=servo.kp, kv=servo.kv)
        a.forcelimited = 1
        a.forcerange = [-servo.stall_torque, servo.stall_torque]
    return spec.compile()


@dataclass(frozen=True)
class Trajectory:
    """What the simulated arm did, every physics step: time (s), joint position, velocity,
    acceleration (rad, rad/s, rad/s^2) and servo torque (N m), the arm's five joints."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


class SO101Sim:
    """The arm in MuJoCo. ``command(q)`` sets the servos' goal positions (rad, six joints);
    ``advance_to(t)`` runs physics up to simulator time ``t``. Thread-safe."""

    def __init__(self, servo: ServoSpec = ServoSpec(), task: TransferTask | None = None, record: bool = True):
        import mujoco

        self._mj = mujoco
        self.servo = servo
        self.task = task or TransferTask()
        # a copy: the servo envelope is written into its actuators' force ranges every step
        self.model = copy.deepcopy(_compiled(servo, (self.task.marker_a, self.task.marker_b)))
        self.data = mujoco.MjData(self.model)
        self.lock = threading.RLock()
        self.record = record
        self.tip_id = self.model.body(TIP_BODY).id
        self.lower, self.upper = self.model.jnt_range[:, 0].copy(), self.model.jnt_range[:, 1].copy()
        self._log: list[np.ndarray] = []
        self._cmds: list[np.ndarray] = []
        self._rig = None  # the camera's renderer, made at the first frame
        self._snapshot = None  # the state a frame is drawn from (MjData), made at the first frame
        self._render_lock = threading.Lock()  # one frame at a time (the rig, the snapshot)
        self.reset(np.zeros(len(MOTORS)))

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q0) -> None:
        q0 = np.asarray(q0, float)
        if q0.shape != (len(MOTORS),):
            raise InputError(f"an SO-101 start pose has {len(MOTORS)} joint positions; found shape {q0.shape}")
        with self.lock:
            self._mj.mj_resetData(self.model, self.data)
            self.data.qpos[:] = q0
            self.data.ctrl[:] = q0
            # settle under gravity (the servos holding q0, within their envelope as in every step:
            # the force ranges the last episode's final step left would differ) before the clock starts
            for _ in range(int(SETTLE / PHYSICS_DT)):
                self._step()
            self.data.time = 0.0
            self._mj.mj_forward(self.model, self.data)
            self._log, self._cmds = [], []
            self.task.restart()

    def command(self, q_goal) -> None:
        q_goal = np.clip(np.asarray(q_goal, float), self.lower, self.upper)
        with self.lock:
            self.data.ctrl[:] = q_goal
            if self.record:
                self._cmds.append(np.concatenate([[self.data.time], q_goal[:5]]))

    def advance_to(self, t: float) -> None:
        d = self.data
        with self.lock:
            while d.time < t - 1e-9:
                self._step()
                if self.record:
                    self._log.append(np.concatenate([[d.time], d.qpos[:5], d.qvel[:5], d.qacc[:5], d.actuator_force[:5]]))
                self.task.observe(d.time, self.tip(), self.gripper_percent())

    def _step(self) -> None:
        """One physics step, the servos' torque within their envelope at the current velocity."""
        m, d = self.model, self.data
        lo, hi = self.servo.torque_bounds(d.qvel)
        m.actuator_forcerange[:, 0], m.actuator_forcerange[:, 1] = lo, hi
        self._mj.mj_step(m, d)

    def joint_positions(self) -> np.ndarray:
        with self.lock:
            return self.data.qpos.copy()

    def tip(self) -> np.ndarray:
        return self.data.xpos[self.tip_id].copy()

    def gripper_percent(self) -> float:
        return float(rad_to_percent(self.data.qpos[5], self.lower[5], self.upper[5]))

    def trajectory(self) -> Trajectory:
        with self.lock:
            a = np.asarray(self._log) if self._log else np.zeros((0, 21))
        return Trajectory(a[:, 0], a[:, 1:6], a[:, 6:11], a[:, 11:16], a[:, 16:21])

    def commands(self) -> tuple[np.ndarray, np.ndarray]:
        """Every goal sent since the reset: simulator time (s) of each ``command`` and the arm's five
        goal positions (rad, clipped to the joint ranges), in the order they were sent."""
        with self.lock:
            a = np.asarray(self._cmds) if self._cmds else np.zeros((0, 6))
        return a[:, 0], a[:, 1:6]

    def close(self) -> None:
        """Free the camera's GL context (if a frame was rendered)."""
        with self._render_lock:
            self._close_rig()

    def _close_rig(self) -> None:
        rig, self._rig = self._rig, None
        if rig is not None:
            rig.close()

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        """The camera's frame (H, W, 3) uint8, upright (offscreen, EGL when headless). The arm is
        drawn as its collision meshes' convex hulls (group 0), not its visual meshes (group 1,
        322k triangles), and without shadows: about 10 ms a 48 x 64 frame on a software renderer instead of 110."""
        import mujoco

        from racecli.datasets.images import CameraSpec
        from racecli.sim.cameras import CameraRig

        with self._render_lock:  # (the physics goes on meanwhile: the frame is drawn from a copy of the state)
            with self.lock:
                if self._snapshot is None:
                    self._snapshot = mujoco.MjData(self.model)
                snap = self._snapshot
                snap.qpos[:], snap.qvel[:], snap.time = self.data.qpos, self.data.qvel, self.data.time
            mujoco.mj_kinematics(self.model, snap)
            mujoco.mj_camlight(self.model, snap)
            spec = CameraSpec((camera,), height, width)
            if self._rig is None or self._rig.spec != spec:
                self._close_rig()
                self._rig = CameraRig(self.model, spec)
                self._rig.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                self._rig.option.flags[mujoco.mjtVisFlag.mjVIS_CONVEXHULL] = 1
                self._rig.option.geomgroup[0], self._rig.option.geomgroup[1] = 1, 0
            return self._rig.render(snap)[camera]


def rad_to_percent(q, lo, hi):
    """The gripper as lerobot reports it (RANGE_0_100: 0 closed ... 100 open)."""
    return (np.asarray(q, float) - lo) / (hi - lo) * 100.0


def percent_to_rad(p, lo, hi):
    return lo + np.clip(np.asarray(p, float), 0.0, 100.0) / 100.0 * (hi - lo)


GRIP_OPEN, GRIP_CLOSED = 70.0, 5.0  # the demonstrator's commands (gripper.pos)
CLOSED_BELOW, OPEN_ABOVE = 25.0, 50.0  # what the task counts as closed / open
REACH_TOL = 0.025  # m


@dataclass
class TransferTask:
    """Close the jaw within ``REACH_TOL`` of marker A, then open it within ``REACH_TOL`` of marker B.

    ``success_time`` is the simulator time of success, ``carried_time`` that of closing the jaw
    at A (None until then)."""

    marker_a: tuple[float, float, float] = (0.20, 0.14, 0.06)
    marker_b: tuple[float, float, float] = (0.20, -0.14, 0.06)
    success_time: float | None = None
    carried_time: float | None = None
    closest: list[float] = field(default_factory=lambda: [np.inf, np.inf])

    name = "so101-transfer"

    @property
    def carried(self) -> bool:
        return self.carried_time is not None

    def restart(self) -> None:
        self.success_time, self.carried_time, self.closest = None, None, [np.inf, np.inf]

    def observe(self, t: float, tip: np.ndarray, grip: float) -> None:
        da = float(np.linalg.norm(tip - np.asarray(self.marker_a)))
        db = float(np.linalg.norm(tip - np.asarray(self.marker_b)))
        self.closest = [min(self.closest[0], da), min(self.closest[1], db)]
        if not self.carried and da < REACH_TOL and grip < CLOSED_BELOW:
            self.carried_time = t
        elif self.carried and self.success_time is None and db < REACH_TOL and grip > OPEN_ABOVE:
            self.success_time = t

    @property
    def success(self) -> bool:
        return self.success_time is not None


HOME = np.array([0.0, -1.0, 1.2, 0.6, 0.0, percent_to_rad(GRIP_OPEN, -0.174533, 1.74533)])


def start_pose(seed: int) -> np.ndarray:
    """The episode's start pose: the home pose with every arm joint moved up to +-0.25 rad."""
    rng = np.random.default_rng([101, int(seed)])
    q = HOME.copy()
    q[:5] += rng.uniform(-0.25, 0.25, 5)
    return q


def solve_ik(sim: SO101Sim, target, q_start, pitch_down: float = 0.3, iters: int = 200) -> np.ndarray:
    """Arm joints that put the tip at ``target`` (damped least squares on a scratch copy; a soft
    term keeps the jaw pointing down, the wrist roll is held)."""
    mj, m = sim._mj, sim.model
    d = mj.MjData(m)
    q = np.asarray(q_start, float).copy()
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(iters):
        d.qpos[:] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        err = np.asarray(target) - d.xpos[sim.tip_id]
        mj.mj_jacBody(m, d, jacp, jacr, sim.tip_id)
        z = d.xmat[sim.tip_id].reshape(3, 3)[:, 2]
        # keep the tip's z axis close to the world's -z (jaw pointing down)
        zerr = np.cross(z, np.array([0.0, 0.0, -1.0])) * pitch_down
        J = np.vstack([jacp[:, :4], pitch_down * jacr[:, :4]])
        e = np.concatenate([err, zerr])
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e)
        q[:4] = np.clip(q[:4] + dq, sim.lower[:4], sim.upper[:4])
        if np.linalg.norm(err) < 5e-4:
            break
    return q


def _min_jerk(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + (b - a) * s[:, None]


def scripted_commands(sim: SO101Sim, seed: int, fps: float) -> np.ndarray:
    """The demonstrator's goal positions (rad, six joints), one per frame, for the episode ``seed``:
    above A, down, close, up, above B, down, open, back up; a randomised pace, via points and
    pauses per demonstration, like a person on a leader arm."""
    rng = np.random.default_rng([202, int(seed)])
    q = start_pose(seed)
    a, b = np.asarray(sim.task.marker_a), np.asarray(sim.task.marker_b)
    jitter = lambda: rng.normal(0.0, 0.006, 3)
    up = np.array([0.0, 0.0, 0.05])
    lo, hi = sim.lower[5], sim.upper[5]
    g_open, g_closed = percent_to_rad(GRIP_OPEN, lo, hi), percent_to_rad(GRIP_CLOSED, lo, hi)
    speed = rng.uniform(0.9, 1.3)  # rad/s of the largest joint motion, per demonstration
    keys: list[tuple[np.ndarray, float]] = []  # (arm+grip target, hold seconds after)
    cur = q.copy()
    for target, grip, hold in (
        (a + up + jitter(), g_open, 0.0),
        (a + jitter() * 0.5, g_open, rng.uniform(0.0, 0.2)),
        (None, g_closed, rng.uniform(0.1, 0.3)),
        (a + up + jitter(), g_closed, 0.0),
        (b + up + jitter(), g_closed, 0.0),
        (b + jitter() * 0.5, g_closed, rng.uniform(0.0, 0.2)),
        (None, g_open, rng.uniform(0.1, 0.3)),
        (b + up + jitter(), g_open, 0.3),
    ):
        nxt = cur.copy()
        if target is not None:
            nxt = solve_ik(sim, target, cur)
        nxt[5] = grip
        keys.append((nxt, hold))
        cur = nxt
    frames = [q[None]]
    cur = q
    for nxt, hold in keys:
        dist = float(np.max(np.abs(nxt[:5] - cur[:5])))
        dur = max(dist / speed * 1.875, 0.35 if nxt[5] != cur[5] else 0.2) * rng.uniform(0.9, 1.15)
        n = max(2, int(round(dur * fps)))
        frames.append(_min_jerk(cur, nxt, n))
        if hold > 0:
            frames.append(np.repeat(nxt[None], int(round(hold * fps)), axis=0))
        cur = nxt
    return np.vstack(frames)
