"""The torque guard's view of the arm (robot_client.guard_state): the servo model's state
estimate, the lead from reading the arm to its goal's arrival, and how long a goal is held."""

import numpy as np
import pytest

from racecli.robot_client.guard_state import FILTER, HOLD_WINDOW, HoldTimes, SendLead, ServoObserver


def test_observer_knows_the_velocity_a_new_goal_gives_where_the_filter_lags():
    """The simulated SO-101 (MuJoCo, its STS3215 servo model) read at 100 Hz, each goal arriving
    4 ms after its reading, the goals ramping at up to 1.5 rad/s and then stopping: the
    observer's velocity at each goal's arrival (from the last reading and the goals sent) is
    within 0.1 rad/s of the simulator's, where the filter of the readings' differences is off by
    more than 0.3 rad/s after the stop."""
    pytest.importorskip("mujoco")
    from racecli.robot_client.torque_guard import Servo
    from racecli.robots import Robot
    from racecli.sim.so101 import ServoSpec, SO101Sim

    spec = ServoSpec()
    robot = Robot.load("so101", margin=1.0)
    servo = Servo(spec.kp, spec.kv)
    n = len(robot.joint_names)
    q0 = np.array([0.0, -0.5, 0.8, 0.3, 0.0, 0.2])
    sim = SO101Sim(record=False)
    sim.reset(q0)
    g = sim.joint_positions()[:n] + robot.inverse_dynamics(sim.joint_positions()[:n], np.zeros(n), np.zeros(n)) / servo.kp
    sim.command(np.append(g, q0[5]))
    sim.advance_to(0.2)
    obs = ServoObserver(robot, servo)
    obs.goal_sent(0.0, g)
    plain, q_prev, worst_obs, worst_plain = np.zeros(n), None, 0.0, 0.0
    step = np.array([1.5, -1.5, 1.5, 1.0, 1.0]) * 0.01
    for k in range(30):
        t = 0.2 + 0.01 * k
        q = sim.joint_positions()[:n]
        obs.read(t, q)
        if q_prev is not None:
            plain = (1.0 - FILTER) * plain + FILTER * (q - q_prev) / 0.01
        q_prev = q
        if k < 15:
            g = g + step
        sim.advance_to(t + 0.004)
        _, qd_pred = obs.predict(t + 0.004)
        qd_true = sim.data.qvel[:n].copy()
        obs.goal_sent(t + 0.004, g)
        sim.command(np.append(g, q0[5]))
        if k >= 3:
            worst_obs = max(worst_obs, float(np.max(np.abs(qd_pred - qd_true))))
        if 16 <= k <= 18:
            worst_plain = max(worst_plain, float(np.max(np.abs(plain - qd_true))))
        sim.advance_to(t + 0.01)
    assert worst_obs < 0.1
    assert worst_plain > 0.3


def test_observer_before_any_goal_holds_where_the_arm_is():
    from racecli.robot_client.torque_guard import Servo
    from racecli.robots import Robot

    robot = Robot.load("so101", margin=1.0)
    obs = ServoObserver(robot, Servo(20.0, 1.0))
    with pytest.raises(ValueError):
        obs.predict(0.0)
    q0 = np.array([0.0, -0.5, 0.8, 0.3, 0.0])[: len(robot.joint_names)]
    assert np.array_equal(obs.read(0.0, q0), np.zeros_like(q0))
    q, qd = obs.predict(0.0)
    assert np.array_equal(q, q0) and np.array_equal(qd, np.zeros_like(q0))


def test_send_lead_is_the_elapsed_time_plus_the_median_guard_to_send_time():
    lead = SendLead()
    assert lead.lead(0.002) == pytest.approx(0.002)
    for s in (0.001, 0.003, 0.050, 0.002, 0.001):
        lead.sent(s)
    assert lead.lead(0.004) == pytest.approx(0.004 + 0.002)  # (one slow tick does not move the median)
    assert lead.lead(-1.0) == pytest.approx(0.002)


def test_hold_times_keep_planning_ticks_apart_and_forget_old_ones():
    holds = HoldTimes(first_planning=0.03)
    assert holds.hold(False, 0.01) == 0.01
    assert holds.hold(True, 0.01) == 0.03  # (no planning tick seen yet)
    t = 0.0
    for planning, dt in ((False, 0.010), (False, 0.012), (True, 0.019), (False, 0.010), (False, 0.0)):
        holds.sent(t, planning)
        t += dt
    # a planning tick's goal was held 19 ms (sent, then the chunk planned); the others 10-12 ms
    assert holds.hold(True, 0.01) == pytest.approx(0.019)
    assert holds.hold(False, 0.01) == pytest.approx(0.012)
    assert holds.hold(False, 0.015) == 0.015  # (at least a period)
    for _ in range(HOLD_WINDOW + 1):
        holds.sent(t, False)
        t += 0.010
    assert holds.hold(False, 0.01) == pytest.approx(0.010)  # the 12 ms hold is out of the window
    holds.sent(t - 1.0, False)  # (a clock going back is no hold)
    assert holds.hold(False, 0.005) == pytest.approx(0.010)


def test_a_stall_is_no_hold_but_a_planning_tick_is_one_however_long():
    """A tick that did not plan and whose goal stood longer than ``stall`` was held up by a stall:
    it does not become the hold of the next goals. A planning tick's goal is held while the
    chunk is planned, however long that takes."""
    holds = HoldTimes(first_planning=0.03, stall=0.02)
    t = 0.0
    for planning, dt in ((False, 0.010), (False, 0.130), (True, 0.045), (False, 0.011), (False, 0.0)):
        holds.sent(t, planning)
        t += dt
    assert holds.hold(False, 0.01) == pytest.approx(0.011)
    assert holds.hold(True, 0.01) == pytest.approx(0.045)


def test_call_times_tell_a_call_held_up_from_the_usual_ones():
    """The first calls set what is usual (their median); one that took more than that plus the
    slack was held up and does not change what is usual; slow calls that are the rule are not."""
    from racecli.robot_client.guard_state import CALLS_KNOWN, CallTimes

    calls = CallTimes(slack=0.005)
    assert not any(calls.held_up(0.030) for _ in range(CALLS_KNOWN))  # (a camera read: 30 ms each)
    assert not calls.held_up(0.033)
    assert calls.held_up(0.160)  # (a stall in the read)
    assert not calls.held_up(0.031) and calls.held_up(0.0351 + 0.005)
