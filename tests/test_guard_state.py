"""The torque guard's view of the arm (robot_client.guard_state): the velocity estimate that
follows a plan's deceleration, the lead from reading the arm to its goal's arrival, and how long
a goal is held."""

import numpy as np
import pytest

from racecli.robot_client.guard_state import FILTER, HOLD_WINDOW, HoldTimes, ReferenceAidedVelocity, SendLead


def _plain_filter(v, raw):
    return (1.0 - FILTER) * v + FILTER * raw


def test_velocity_follows_a_decelerating_plan_where_the_plain_filter_lags():
    """An arm 20 ms behind a plan that brakes from 2 rad/s at 20 rad/s^2, read every 10 ms: the
    plan's velocity plus the filtered velocity of the tracking error is within 0.02 rad/s of the
    arm's own, where the filter of the measured velocity alone lags by about its delay times the
    deceleration."""
    v0, a, lag, dt = 2.0, 20.0, 0.02, 0.01

    def ref(t):
        return np.array([v0 * t - 0.5 * a * t * t]), np.array([v0 - a * t])

    est = ReferenceAidedVelocity()
    plain, q_prev, worst_aided, worst_plain = np.zeros(1), None, 0.0, 0.0
    for k in range(1, 8):
        t = k * dt
        q = ref(t - lag)[0]
        true_v = ref(t - lag)[1]
        if q_prev is not None:
            plain = _plain_filter(plain, (q - q_prev) / dt)
        else:
            plain = true_v.copy()
        q_prev = q
        r_q, r_v = ref(t)
        aided = est.update(t, q, plain, r_q, r_v, plan="one")
        if k >= 4:
            worst_aided = max(worst_aided, float(abs(aided - true_v)[0]))
            worst_plain = max(worst_plain, float(abs(plain - true_v)[0]))
    assert worst_aided < 0.02
    assert worst_plain > 0.2


def test_velocity_without_a_reference_is_the_filtered_one_and_a_new_plan_starts_from_it():
    est = ReferenceAidedVelocity()
    filtered = np.array([0.3, -0.1])
    assert np.array_equal(est.update(0.0, np.zeros(2), filtered), filtered)
    # a plan begins: the estimate is continuous with the filtered one
    first = est.update(0.01, np.zeros(2), filtered, np.zeros(2), np.array([1.0, 1.0]), plan="a")
    assert first == pytest.approx(filtered)
    # the next plan (another object) starts from the filtered estimate again
    est.update(0.02, np.full(2, 0.01), filtered, np.full(2, 0.01), np.array([1.0, 1.0]), plan="a")
    again = est.update(0.03, np.full(2, 0.02), np.array([0.5, 0.5]), np.zeros(2), np.zeros(2), plan="b")
    assert again == pytest.approx([0.5, 0.5])
    # and holding (no reference) gives the filtered estimate back
    assert np.array_equal(est.update(0.04, np.zeros(2), filtered), filtered)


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
