"""The robot: lerobot's ``Robot`` interface over ``racecli.sim.so101.SO101Sim``."""

from __future__ import annotations

import threading
import time

import numpy as np
from lerobot.robots.robot import Robot

from lerobot_robot_race_sim_so101.config_race_sim_so101 import RaceSimSO101Config


class RaceSimSO101(Robot):
    config_class = RaceSimSO101Config
    name = "race_sim_so101"

    def __init__(self, config: RaceSimSO101Config):
        super().__init__(config)
        self.config = config
        self.sim = None
        self._t0 = 0.0
        self._frame_t, self._last_frame = None, None
        # in real time, the camera renders in its own thread, as a real camera delivers frames
        # (lerobot's cameras' async_read): reading an observation does not wait for a frame
        self._camera: threading.Thread | None = None
        self._camera_stop = threading.Event()
        self._camera_lock = threading.Lock()

    @property
    def _motors_ft(self) -> dict[str, type]:
        from racecli.sim.so101 import MOTORS

        return {f"{m}.pos": float for m in MOTORS}

    @property
    def _cameras_ft(self) -> dict[str, tuple]:
        h = self.config.camera_height
        return {"front": (h, h * 4 // 3, 3)} if h > 0 else {}

    @property
    def observation_features(self) -> dict:
        return {**self._motors_ft, **self._cameras_ft}

    @property
    def action_features(self) -> dict:
        return self._motors_ft

    @property
    def is_connected(self) -> bool:
        return self.sim is not None

    def connect(self, calibrate: bool = True) -> None:
        from racecli.sim.so101 import SO101Sim

        self.sim = SO101Sim()
        self.reset(self.config.seed)
        if self.config.realtime and self.config.camera_height > 0:
            self._camera_stop.clear()
            self._camera = threading.Thread(target=self._camera_loop, name="race-sim-camera", daemon=True)
            self._camera.start()

    def _render(self):
        h = self.config.camera_height
        return self.sim.render("front", h, h * 4 // 3)

    def _camera_loop(self) -> None:
        period = 1.0 / self.config.fps
        next_t = time.perf_counter()
        while not self._camera_stop.wait(max(0.0, next_t - time.perf_counter())):
            frame = self._render()
            with self._camera_lock:
                self._last_frame = frame
            next_t = max(next_t + period, time.perf_counter())

    def reset(self, seed: int) -> None:
        """Start an episode: the start pose of ``seed``, the clock at zero."""
        from racecli.sim.so101 import start_pose

        self.sim.reset(start_pose(seed))
        with self._camera_lock:
            self._frame_t, self._last_frame = None, None  # (no frame of the last episode)
        self._t0 = time.perf_counter()

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: the simulated encoders read the URDF's joint angles."""

    def configure(self) -> None:
        """The simulated servos are configured when the simulation is built."""

    def _advance(self) -> None:
        if self.config.realtime:
            self.sim.advance_to(time.perf_counter() - self._t0)

    def get_observation(self) -> dict:
        from racecli.sim.so101 import MOTORS, rad_to_percent

        self._require()
        self._advance()
        q = self.sim.joint_positions()
        obs = {f"{m}.pos": float(np.degrees(q[i])) for i, m in enumerate(MOTORS[:5])}
        obs["gripper.pos"] = float(rad_to_percent(q[5], self.sim.lower[5], self.sim.upper[5]))
        if self.config.camera_height > 0:
            obs["front"] = self._frame()
        return obs

    def _frame(self):
        """The camera's latest frame, as a camera delivers them (lerobot's cameras' ``read_latest``):
        in real time, the camera thread's (it draws one every 1/fps s; the first of an episode is
        waited for); in lock-step, a new one once per 1/fps of simulator time."""
        if self._camera is not None:
            with self._camera_lock:
                frame = self._last_frame
            if frame is None:  # the first frame of an episode: wait for it once
                frame = self._render()
                with self._camera_lock:
                    if self._last_frame is None:  # (unless the camera thread's came first)
                        self._last_frame = frame
            return frame
        t = self.sim.time
        if self._frame_t is None or t - self._frame_t >= 1.0 / self.config.fps - 1e-9 or t < self._frame_t:
            self._last_frame, self._frame_t = self._render(), t
        return self._last_frame

    def send_action(self, action: dict) -> dict:
        from racecli.sim.so101 import MOTORS, percent_to_rad

        self._require()
        self._advance()
        missing = [f"{m}.pos" for m in MOTORS if f"{m}.pos" not in action]
        if missing:
            raise ValueError(f"race_sim_so101: the action lacks {', '.join(missing)}; it needs {list(self.action_features)}")
        goal = np.radians([float(action[f"{m}.pos"]) for m in MOTORS[:5]])
        goal = np.clip(goal, self.sim.lower[:5], self.sim.upper[:5])
        g = float(np.clip(float(action["gripper.pos"]), 0.0, 100.0))
        self.sim.command(np.append(goal, percent_to_rad(g, self.sim.lower[5], self.sim.upper[5])))
        if not self.config.realtime:
            self.sim.advance_to(self.sim.time + 1.0 / self.config.fps)
        return {**{f"{m}.pos": float(np.degrees(goal[i])) for i, m in enumerate(MOTORS[:5])}, "gripper.pos": g}

    def disconnect(self) -> None:
        if self._camera is not None:
            self._camera_stop.set()
            self._camera.join(5)
            self._camera = None
        if self.sim is not None:
            self.sim.close()
        self.sim = None

    def _require(self) -> None:
        if self.sim is None:
            from lerobot.utils.errors import DeviceNotConnectedError

            raise DeviceNotConnectedError(f"{self} is not connected")
