"""A simulated SO-101 as a lerobot robot plugin (robot type ``race_sim_so101``).

Importing this package registers the config with lerobot's ``RobotConfig`` registry; lerobot's
``make_robot_from_config`` then finds ``RaceSimSO101`` here by its config's name."""

from lerobot_robot_race_sim_so101.config_race_sim_so101 import RaceSimSO101Config
from lerobot_robot_race_sim_so101.race_sim_so101 import RaceSimSO101

__all__ = ["RaceSimSO101", "RaceSimSO101Config"]
