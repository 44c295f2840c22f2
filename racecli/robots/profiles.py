"""The table of built-in robot profiles.

Each profile names where its kinematics/dynamics come from, which joints are the arm (everything
else — grippers, fingers — is locked) and the acceleration limits, which URDFs do not carry.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    source: str  # "erd:<relative urdf path>" (example-robot-data) or "robosuite:<robot>"
    arm_joints: tuple[str, ...]
    acceleration: tuple[float, ...]  # rad/s^2, unscaled
    acceleration_source: str
    # Optional overrides of what the model file says (None: take the model file's value).
    velocity: tuple[float, ...] | None = None
    effort: tuple[float, ...] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    gripper: str | None = None  # robosuite gripper MJCF (models/assets/grippers/<name>.xml) whose inertia the arm carries
    gripper_mount: str = "right_hand"  # the arm body robosuite attaches it to


# Feetech STS3215 (SO-101's servos): the largest velocity x torque box inside the datasheet's envelope.
SO101_VEL, SO101_EFFORT = 2.0, 1.1

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
# Franka Emika Panda datasheet ("Robot and interface specifications"), max joint acceleration.
PANDA_ACCEL = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_VEL = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)

PROFILES: dict[str, Profile] = {
    "panda": Profile(
        name="panda",
        description="Franka Emika Panda, example-robot-data URDF, fingers locked",
        source="erd:panda_description/urdf/panda.urdf",
        arm_joints=PANDA_JOINTS,
        acceleration=PANDA_ACCEL,
        acceleration_source="Franka Emika Panda datasheet",
    ),
    "ur5": Profile(
        name="ur5",
        description="Universal Robots UR5, example-robot-data URDF",
        source="erd:ur_description/urdf/ur5_robot.urdf",
        arm_joints=(
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ),
        # UR does not publish per-joint acceleration limits; these are conservative values
        # (below the controller's 40 rad/s^2 tool-space default) that keep the effort limits binding.
        acceleration=(10.0, 10.0, 10.0, 20.0, 20.0, 20.0),
        acceleration_source="race default (UR publishes none); override with a limits TOML",
    ),
    "so101": Profile(
        name="so101",
        description="SO-101 (LeRobot arm), example-robot-data URDF, gripper locked; Feetech STS3215 servo limits",
        source="erd:so_arm_description/urdf/so101.urdf",
        arm_joints=("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"),
        acceleration=(20.0, 20.0, 20.0, 30.0, 30.0),
        acceleration_source="race default for STS3215 servos (none published); override with a limits TOML",
        # The URDF says 10 rad/s and 10 N m on every joint (placeholders). An STS3215 (7.4 V, 1:345)
        # stalls at 1.91 N m and runs at most 4.72 rad/s unloaded, its torque falling linearly with
        # speed; 2 rad/s and 1.1 N m is the largest box inside that envelope (racecli.sim.so101.ServoSpec).
        velocity=(SO101_VEL,) * 5,
        effort=(SO101_EFFORT,) * 5,
        notes=(
            "velocity and effort: Feetech STS3215 datasheet (7.4 V, 1:345): stall 19.5 kg cm, no-load 0.222 s/60 deg; "
            "the box 2 rad/s x 1.1 N m lies inside its torque-speed line",
            "the simulated SO-101 (robot type race_sim_so101) models the same servo; docs/lerobot.md",
        ),
    ),
    "robosuite_panda": Profile(
        name="robosuite_panda",
        description="robosuite's Panda (MJCF via pinocchio) with its gripper's inertia and its joints' armature, "
                    "torque limits from its actuators' ctrlrange",
        source="robosuite:panda",
        arm_joints=tuple(f"joint{i}" for i in range(1, 8)),
        # the simulator enforces torque limits only: acceleration is bounded by torque, not a datasheet table
        acceleration=(100.0,) * 7,
        acceleration_source="robosuite enforces no acceleration limit (torque-bound); 100 rad/s^2 placeholder",
        velocity=PANDA_VEL,
        gripper="panda_gripper",
        notes=(
            "the PandaGripper's bodies (fingers at 0) are added to joint7's inertia, as robosuite attaches them",
            "armature (reflected rotor inertia) 5/(i+1) kg m^2 as robosuite sets it: it dominates the wrist's inertia",
            "acceleration is left to the torque limits, as in the simulator; use 'panda' for the real arm's datasheet table",
            "joint damping (0.1/0.01 N m s/rad in robosuite) is not part of the planned torque",
        ),
    ),
}
