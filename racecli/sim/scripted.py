"""Scripted closed-loop demonstrators that look like teleoperation: OSC_POSE delta commands at
20 Hz, a randomised speed per demo, small hesitations, and noise."""

from __future__ import annotations

import numpy as np

OSC_POS_SCALE = 0.05  # m per unit action (robosuite OSC_POSE output_max)
OSC_ROT_SCALE = 0.5  # rad per unit action (robosuite OSC_POSE output_max, rotation)
GRIPPER_DOWN = np.diag([1.0, -1.0, -1.0])  # the end effector's orientation at robosuite's reset (yaw 0): fingers close along world y


class _Script:
    """``env``: the robosuite environment after its reset (where a task's goal is not in the
    observation: the Can's target bin)."""

    def __init__(self, rng: np.random.Generator, env=None):
        self.rng = rng
        self.speed = rng.uniform(0.35, 0.9)  # fraction of the max command per step at full error
        self.phase = 0
        self.hold = 0
        self.pause = 0
        self.grip = -1.0
        self.rot = np.zeros(3)  # OSC_POSE rotation command (only a script that turns the gripper sets it)

    def _move(self, target, eef, tol):
        err = np.asarray(target) - np.asarray(eef)
        a = np.clip(err / OSC_POS_SCALE * 2.0 * self.speed, -self.speed, self.speed)
        a = a + self.rng.normal(0, 0.02, 3)
        return a, bool(np.linalg.norm(err) < tol)

    def _action(self, pos, rot):
        act = np.zeros(7)
        act[:3] = pos
        act[3:6] = rot
        act[6] = self.grip
        return act

    def step(self, obs) -> np.ndarray:
        if self.pause > 0:
            self.pause -= 1
            return self._action(np.zeros(3), np.zeros(3))
        if self.rng.random() < 0.02:
            self.pause = int(self.rng.integers(2, 7))
        return self._action(self.plan(obs), self.rot)


class LiftScript(_Script):
    def plan(self, obs):
        cube, eef = obs["cube_pos"], obs["robot0_eef_pos"]
        if self.phase == 0:  # above the cube
            a, done = self._move(cube + [0, 0, 0.08], eef, 0.012)
        elif self.phase == 1:  # down
            a, done = self._move(cube + [0, 0, -0.005], eef, 0.008)
        elif self.phase == 2:  # close
            self.grip = 1.0
            self.hold += 1
            a, done = np.zeros(3), self.hold > 8
        else:  # lift
            a, _ = self._move(np.array([eef[0], eef[1], cube[2] + 0.15]), eef, 0.01)
            done = False
        if done:
            self.phase += 1
        return a


class StackScript(_Script):
    def plan(self, obs):
        a_pos, b_pos, eef = obs["cubeA_pos"], obs["cubeB_pos"], obs["robot0_eef_pos"]
        if self.phase == 0:
            a, done = self._move(a_pos + [0, 0, 0.08], eef, 0.012)
        elif self.phase == 1:
            a, done = self._move(a_pos + [0, 0, -0.005], eef, 0.008)
        elif self.phase == 2:
            self.grip = 1.0
            self.hold += 1
            a, done = np.zeros(3), self.hold > 8
        elif self.phase == 3:  # up
            a, done = self._move(np.array([eef[0], eef[1], b_pos[2] + 0.12]), eef, 0.015)
        elif self.phase == 4:  # over B (where A must go: keep A's offset from the gripper)
            off = a_pos - eef
            a, done = self._move(np.array([b_pos[0], b_pos[1], b_pos[2] + 0.12]) - off * [1, 1, 0], eef, 0.006)
        elif self.phase == 5:  # down onto B
            off = a_pos - eef
            a, done = self._move(np.array([b_pos[0] - off[0], b_pos[1] - off[1], b_pos[2] + 0.052 - off[2]]), eef, 0.006)
        else:  # release and back off
            self.grip = -1.0
            self.hold += 1
            a = np.array([0, 0, 0.3 * self.speed]) if self.hold > 14 else np.zeros(3)
            done = False
        if done:
            self.phase += 1
            if self.phase == 6:
                self.hold = 0
        return a


class CanScript(_Script):
    """PickPlaceCan: grasp the can in the left bin, carry it above the walls to its quadrant of
    the right bin (``env.target_bin_placements``) and drop it there."""

    CARRY_Z = 1.05  # m: above both bins' walls
    DROP_Z = 0.95

    def __init__(self, rng: np.random.Generator, env):
        super().__init__(rng, env)
        self.target = np.asarray(env.target_bin_placements[env.object_to_id["can"]], float)

    def plan(self, obs):
        can, eef = obs["Can_pos"], obs["robot0_eef_pos"]
        if self.phase == 0:  # above the can
            a, done = self._move(can + [0, 0, 0.10], eef, 0.012)
        elif self.phase == 1:  # down around it (the bin's floor may stop the fingers first)
            a, done = self._move(can, eef, 0.012)
            self.hold += 1
            done = done or self.hold > 40
        elif self.phase == 2:  # close
            self.grip = 1.0
            self.hold += 1
            a, done = np.zeros(3), self.hold > 8
        elif self.phase == 3:  # up, clear of the walls
            a, done = self._move(np.array([eef[0], eef[1], self.CARRY_Z]), eef, 0.02)
        elif self.phase == 4:  # over the target quadrant, the can's offset from the gripper kept
            off = can - eef
            a, done = self._move(np.array([self.target[0], self.target[1], self.CARRY_Z]) - off * [1, 1, 0], eef, 0.015)
        elif self.phase == 5:  # lower
            a, done = self._move(np.array([eef[0], eef[1], self.DROP_Z]), eef, 0.02)
        else:  # release
            self.grip = -1.0
            a, done = np.zeros(3), False
        if done:
            self.phase += 1
            self.hold = 0
        return a


def _yaw(m: np.ndarray) -> float:
    """The heading of a rotation matrix's x axis in the world's xy plane."""
    return float(np.arctan2(m[1, 0], m[0, 0]))


def _wrap(a, period: float):
    """``a`` moved by whole periods into [-period / 2, period / 2)."""
    return (np.asarray(a) + period / 2) % period - period / 2


class SquareScript(_Script):
    """NutAssemblySquare: turn the fingers across the square nut's handle, grasp it, lift the nut
    clear of the peg while turning it square to the peg (its handle towards the robot or to a
    side, never on the far side, which is at the arm's reach), bring its centre over the peg and
    lower it down the peg. Orientation is commanded as OSC_POSE rotation deltas towards a
    fingers-down pose at the wanted yaw."""

    HANDLE = 0.054  # m: the handle's site from the nut's centre, along the nut's x axis
    CARRY_Z = 1.02  # m: the nut's centre while carried (the peg's top is at 0.95)
    PLACE_Z = 0.845  # m: the nut's centre lowered to just above the table (success: below 0.87)
    NUT_YAWS = (np.pi / 2, np.pi, -np.pi / 2)  # nut headings square to the peg, handle not on the far side

    def __init__(self, rng: np.random.Generator, env):
        super().__init__(rng, env)
        self.peg = np.asarray(env.sim.data.body_xpos[env.peg1_body_id], float).copy()
        self.turn_speed = rng.uniform(0.5, 1.0)
        self.nut_yaw: float | None = None  # the heading the nut is turned to, chosen once it is held

    def _turn(self, eef_quat, yaw: float) -> tuple[np.ndarray, float]:
        """Rotation command towards the fingers-down pose at ``yaw``, and the angle still to go."""
        from scipy.spatial.transform import Rotation

        cur = Rotation.from_quat(eef_quat).as_matrix()
        goal = Rotation.from_euler("z", yaw).as_matrix() @ GRIPPER_DOWN
        err = Rotation.from_matrix(goal @ cur.T).as_rotvec()
        r = np.clip(err / OSC_ROT_SCALE * 2.0 * self.turn_speed, -self.turn_speed, self.turn_speed)
        return r, float(np.linalg.norm(err))

    def plan(self, obs):
        from scipy.spatial.transform import Rotation

        nut, eef = obs["SquareNut_pos"], obs["robot0_eef_pos"]
        R_nut = Rotation.from_quat(obs["SquareNut_quat"]).as_matrix()
        theta = _yaw(R_nut)
        psi = _yaw(Rotation.from_quat(obs["robot0_eef_quat"]).as_matrix())
        handle = nut + R_nut @ np.array([self.HANDLE, 0.0, 0.0])
        across = psi + float(_wrap(theta - psi, np.pi))  # fingers across the handle (the gripper is symmetric)
        self.rot = np.zeros(3)
        if self.phase == 0:  # above the handle, turning
            self.rot, left = self._turn(obs["robot0_eef_quat"], across)
            a, done = self._move(handle + [0, 0, 0.08], eef, 0.012)
            done = done and left < 0.05
        elif self.phase == 1:  # down to it
            self.rot, _ = self._turn(obs["robot0_eef_quat"], across)
            a, done = self._move(handle + [0, 0, -0.002], eef, 0.007)
        elif self.phase == 2:  # close
            self.grip = 1.0
            self.hold += 1
            a, done = np.zeros(3), self.hold > 8
        elif self.phase in (3, 4):  # 3: up and turn the nut square to the peg; 4: its centre over the peg
            if self.nut_yaw is None:
                yaws = np.array(self.NUT_YAWS)
                self.nut_yaw = float(yaws[np.argmin(np.abs(_wrap(yaws - theta, 2 * np.pi)))])
            self.rot, left = self._turn(obs["robot0_eef_quat"], psi + float(_wrap(self.nut_yaw - theta, 2 * np.pi)))
            off = nut - eef
            if self.phase == 3:
                a, done = self._move(np.array([eef[0], eef[1], self.CARRY_Z - off[2]]), eef, 0.015)
                done = done and left < 0.05
            else:
                a, done = self._move(np.array([self.peg[0], self.peg[1], self.CARRY_Z]) - off, eef, 0.004)
        elif self.phase == 5:  # down the peg
            off = nut - eef
            a, done = self._move(np.array([self.peg[0], self.peg[1], self.PLACE_Z]) - off, eef, 0.006)
            self.hold += 1
            done = done or self.hold > 60
        else:  # release and back off upwards
            self.grip = -1.0
            self.hold += 1
            a, done = (np.array([0, 0, 0.4 * self.speed]) if self.hold > 6 else np.zeros(3)), False
        if done:
            self.phase += 1
            self.hold = 0
        return a


SCRIPTS = {"Lift": LiftScript, "Stack": StackScript, "Can": CanScript, "Square": SquareScript}
