"""The SAIL-style executor: adaptive speed, latency-aware scheduling, continuous reference with
velocity feed-forward, error-adaptive guidance."""

import numpy as np
import pytest

from racecli.errors import InputError
from racecli.runtime import PolicyChunk, Sail, make_executor, speed_profile

DT = 0.05


def straight(L=8, n=7, step=0.01):
    return np.arange(1, L + 1)[:, None] * step * np.ones(n)[None, :]


def test_speed_profile_slows_at_gripper_changes_and_sharp_turns_only():
    w = straight(12)
    c = speed_profile(w, np.full(12, -1.0), np.zeros(7), rate=3.0)
    assert np.all(c == 3.0)  # straight, gripper constant: full speed
    g = np.full(12, -1.0)
    g[6:] = 1.0  # closes at waypoint 6
    c = speed_profile(w, g, np.zeros(7), rate=3.0, gripper_window=2)
    assert np.all(c[4:9] == 1.0) and np.all(c[:4] == 3.0) and np.all(c[9:] == 3.0)
    # a change against the command before the chunk counts at its first waypoint
    c = speed_profile(w, np.full(12, 1.0), np.zeros(7), rate=3.0, gripper_window=2, gripper0=-1.0)
    assert np.all(c[:3] == 1.0) and np.all(c[3:] == 3.0)
    # a right-angle turn at waypoint 5
    w2 = w.copy()
    w2[5:, 0] = w2[4, 0]  # joint 0 stops, the others go on: the direction turns
    w2[5:, 1:] = w2[4, 1:]
    w2[5:, 0] -= np.arange(1, 8) * 0.01
    c = speed_profile(w2, None, np.zeros(7), rate=2.0)
    assert c[4] == 1.0 and c[5] == 1.0 and np.all(c[:4] == 2.0) and np.all(c[6:] == 2.0)


def test_waypoints_run_at_their_timestamps_and_stale_ones_are_dropped():
    ex = Sail(DT, rate=2.0)
    w = straight(8)
    ex.on_chunk(PolicyChunk(w, np.full(8, -1.0), 0.0, 0.0), np.zeros(7), np.zeros(7))
    # at 2x each waypoint takes 25 ms: waypoint k is reached at (k + 1) * 25 ms, linearly between
    for k in range(8):
        sp = ex.setpoint((k + 1) * DT / 2 + 1e-12, w[k], np.zeros(7))
        assert np.allclose(sp.q, w[k], atol=1e-8)
    sp = ex.setpoint(0.5 * DT / 2, np.zeros(7), np.zeros(7))
    assert np.allclose(sp.q, 0.5 * w[0]) and np.allclose(sp.qd, w[0] / (DT / 2))  # velocity feed-forward
    assert ex.remaining(0.0) == pytest.approx(8 * DT / 2)
    # a chunk observed at 0.2 s, ready at 0.26 s: the waypoints due at 0.225 and 0.25 s are dropped
    ref = ex.setpoint(0.26, w[-1], np.zeros(7)).q
    ex.on_chunk(PolicyChunk(w + 0.1, np.full(8, -1.0), 0.2, 0.26), w[-1], np.zeros(7))
    assert ex.offset == 2
    assert np.allclose(ex.setpoint(0.26, w[-1], np.zeros(7)).q, ref)  # the reference is continuous at the take-over
    assert np.allclose(ex.setpoint(0.275 + 1e-12, w[-1], np.zeros(7)).q, w[2] + 0.1, atol=1e-8)  # on its timestamp


def test_complex_segments_run_slow_and_the_gripper_paces_with_them():
    ex = Sail(DT, rate=4.0, gripper_window=1)
    g = np.full(8, -1.0)
    g[4:] = 1.0
    ex.on_chunk(PolicyChunk(straight(8), g, 0.0, 0.0), np.zeros(7), np.zeros(7))
    assert list(ex.speeds) == [4, 4, 4, 1, 1, 1, 4, 4]
    assert ex.remaining(0.0) == pytest.approx(5 * DT / 4 + 3 * DT)
    ex.setpoint(3 * DT / 4 + 0.01, np.zeros(7), np.zeros(7))
    assert ex.pace == 1.0  # approaching waypoint 3: slow
    ex.setpoint(0.01, np.zeros(7), np.zeros(7))
    assert ex.pace == 4.0


def test_inference_is_asked_for_one_latency_and_a_waypoint_before_the_chunk_ends():
    ex = Sail(DT, rate=2.0)
    assert ex.wants_inference(0.0, False) and not ex.wants_inference(0.0, True)
    ex.on_chunk(PolicyChunk(straight(8), None, 0.0, 0.1), np.zeros(7), np.zeros(7))
    end = 0.0 + 8 * DT / 2  # timestamps run from the observation
    lead = 0.1 + DT / 2
    assert not ex.wants_inference(end - lead - 0.005, False)
    assert ex.wants_inference(end - lead + 0.005, False)


def test_guidance_only_while_the_arm_tracks_its_reference():
    ex = Sail(DT, rate=2.0, error_threshold=0.05)
    w = straight(8)
    g = np.full(8, 1.0)
    ex.on_chunk(PolicyChunk(w, g, 0.0, 0.0), np.zeros(7), np.zeros(7))
    sp = ex.setpoint(0.06, np.zeros(7), np.zeros(7))
    ex.setpoint(0.061, sp.q + 0.001, np.zeros(7))  # tracking within the threshold
    known = ex.unexecuted(0.061)
    assert known.shape == (8 - sp.index, 8) and np.allclose(known[:, -1], 1.0) and np.allclose(known[0, :7], w[sp.index])
    ex.setpoint(0.062, sp.q + 0.1, np.zeros(7))  # 0.26 rad off
    assert ex.unexecuted(0.062) is None
    assert ex.guided == 1 and ex.unguided == 1


def test_sail_is_a_rated_method():
    ex = make_executor("sail@3", DT)
    assert isinstance(ex, Sail) and ex.rate == 3.0 and ex.asynchronous and ex.inpaints and ex.continuous_reference
    with pytest.raises(InputError, match="slow"):
        Sail(DT, rate=1.0, slow=2.0)
