"""`record_so101`: scripted ``so101-transfer`` demonstrations recorded the lerobot way.

The simulated arm is lerobot's robot ``race_sim_so101`` (the plugin in
``plugins/lerobot_robot_race_sim_so101``), stepped in lock-step (every ``send_action`` advances it
by one frame), and the frames go through lerobot's own ``hw_to_dataset_features``,
``build_dataset_frame``, ``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` /
``finalize``, as ``lerobot-record`` writes them: ``observation.state`` is the measured joint
positions, ``action`` the demonstrator's goal positions (degrees; the gripper 0-100), like a leader
arm's. Only successful demonstrations are kept.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.errors import InputError
from racecli.io.atomic import atomic_dir
from racecli.sim.demos import DemoReport

FPS = 30
ROBOT_TYPE = "race_sim_so101"
TASK_TEXT = "close the jaw at the red marker, carry it to the blue marker and open it there"
MAX_SECONDS = 30.0
TAIL_SECONDS = 1.0  # recorded after success (as lerobot-record records a fixed episode time)


@dataclass(frozen=True)
class SO101Report(DemoReport):
    mean_success_time: float = float("nan")  # s, simulator time


def make_sim_robot(seed: int = 0, realtime: bool = True, camera_height: int = 0):
    """The plugin's robot through lerobot's own factory (as lerobot's CLIs make it)."""
    try:
        from lerobot.robots import RobotConfig, make_robot_from_config
        from lerobot.utils.import_utils import register_third_party_plugins
    except ImportError as exc:  # pragma: no cover - install dependent
        raise InputError(f"the simulated SO-101 needs lerobot (pip install 'race-toolkit[learn]'): {exc}") from exc
    register_third_party_plugins()
    try:
        cls = RobotConfig.get_choice_class(ROBOT_TYPE)
    except Exception as exc:
        raise InputError(f"lerobot knows no robot type {ROBOT_TYPE!r}: install plugins/lerobot_robot_race_sim_so101 "
                         f"(make does)") from exc
    return make_robot_from_config(cls(seed=seed, realtime=realtime, fps=FPS, camera_height=camera_height))


def record_so101(out: str | Path, n: int, seed: int = 0, *, camera_height: int = 0, overwrite: bool = False,
                 progress=None) -> SO101Report:
    """Record ``n`` successful demonstrations (episode seeds ``seed*1000 + attempt``) to ``out``; with
    ``camera_height``, the ``front`` camera's frames as image features (PNG in the parquet files)."""
    from racecli.datasets.lerobot_io import _lerobot

    LeRobotDataset = _lerobot()  # (offline, no progress bars)
    from lerobot.datasets.utils import build_dataset_frame, hw_to_dataset_features

    from racecli import __version__
    from racecli.sim.so101 import MOTORS, TransferTask, rad_to_percent, scripted_commands

    if n < 1:
        raise InputError(f"n must be at least 1; found {n}")
    robot = make_sim_robot(seed, realtime=False, camera_height=camera_height)
    robot.connect()
    t0 = time.perf_counter()
    attempts = kept = frames = 0
    success_times = []
    features = {**hw_to_dataset_features(robot.action_features, "action"),
                **hw_to_dataset_features(robot.observation_features, "observation", use_video=False)}
    try:
        with atomic_dir(out, overwrite, create=False) as staged:
            ds = LeRobotDataset.create(repo_id="local/so101_transfer", fps=FPS, root=staged, robot_type=ROBOT_TYPE,
                                       features=features, use_videos=False)
            max_attempts = 3 * n + 5
            while kept < n and attempts < max_attempts:
                ep_seed = seed * 1000 + attempts
                attempts += 1
                robot.reset(ep_seed)
                sim = robot.sim
                cmds = scripted_commands(sim, ep_seed, FPS)
                after = 0
                for k in range(min(len(cmds), int(MAX_SECONDS * FPS))):
                    obs = robot.get_observation()
                    c = cmds[k]
                    act = {f"{m}.pos": float(np.degrees(c[i])) for i, m in enumerate(MOTORS[:5])}
                    act["gripper.pos"] = float(rad_to_percent(c[5], sim.lower[5], sim.upper[5]))
                    sent = robot.send_action(act)
                    ds.add_frame({**build_dataset_frame(ds.features, obs, prefix="observation"),
                                  **build_dataset_frame(ds.features, sent, prefix="action"), "task": TASK_TEXT})
                    if sim.task.success:  # the jaw opening and the arm leaving B belong to the task too
                        after += 1
                        if after >= int(TAIL_SECONDS * FPS):
                            break
                if not sim.task.success:
                    ds.clear_episode_buffer()
                    continue
                success_times.append(sim.task.success_time)
                frames += ds.episode_buffer["size"]
                ds.save_episode()
                kept += 1
                if progress is not None:
                    progress(kept, attempts)
            ds.finalize()
            if kept < n:
                raise InputError(f"the {TransferTask.name} script succeeded {kept} times in {attempts} attempts; needed {n}")
            (Path(staged) / "meta" / "race_demos.json").write_text(json.dumps({
                "schema_version": 1, "race_version": __version__, "generator": "race demos so101",
                "task": TransferTask.name, "n": n, "seed": seed, "fps": FPS, "camera_height": camera_height,
                "episode_seeds": "seed*1000 + attempt", "kept": kept, "attempts": attempts,
                "mean_success_time_s": float(np.mean(success_times))}, indent=2))
    finally:
        robot.disconnect()
    return SO101Report(TransferTask.name, kept, attempts, kept / attempts, frames, frames / kept, time.perf_counter() - t0,
                       str(out), mean_success_time=float(np.mean(success_times)))
