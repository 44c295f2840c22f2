from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("race_sim_so101")
@dataclass
class RaceSimSO101Config(RobotConfig):
    # the episode: its start pose (racecli.sim.so101.start_pose(seed))
    seed: int = 0
    # True: the simulation follows the wall clock (what lerobot-record, lerobot-replay and the
    # async clients expect of a real arm); False: every send_action advances it by 1 / fps
    realtime: bool = True
    fps: float = 30.0
    # a camera "front" of this height x (4/3 height) pixels in the observation; 0: none
    camera_height: int = 0
