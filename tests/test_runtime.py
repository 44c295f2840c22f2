"""Executors (the runtime a control loop uses): timing, discard, fallback replanning, Best-of-N."""

import numpy as np
import pytest

from conftest import HOME, smooth_chunk
from racecli.errors import InputError, UnknownNameError
from racecli.runtime.executors import Chunk, make_executor, parse_method


def test_parse_method():
    assert parse_method("state-ff@2") == ("state-ff", 2.0)
    assert parse_method("race") == ("race", 1.0)
    with pytest.raises(UnknownNameError, match="race-async"):
        parse_method("race-sync")
    with pytest.raises(InputError, match="own rate"):
        parse_method("race@2")


def test_state_ff_runs_waypoints_k_times_faster():
    w = np.arange(8.0)[:, None] * np.ones((1, 3))
    ex = make_executor("state-ff@2", dt=0.05)
    ex.on_chunk(Chunk(w, np.ones(8), 0.0, 0.0), w[0], np.zeros(3))
    assert ex.setpoint(0.0, None, None).index == 0
    assert ex.setpoint(0.026, None, None).index == 1  # 25 ms per waypoint at 2x
    assert ex.setpoint(0.19, None, None).index == 7
    assert ex.setpoint(5.0, None, None).index == 7  # holds the last one
    assert not ex.wants_inference(0.1, False) and ex.wants_inference(0.2, False)


def test_async_discards_stale_actions():
    w = np.arange(8.0)[:, None]
    ex = make_executor("action-ff-async@1", dt=0.05)
    ex.on_chunk(Chunk(w, None, t_obs=0.0, t_ready=0.1), w[0], None)
    assert ex.setpoint(0.1, None, None).index == 2  # 0.1 s of delay at 20 Hz: two actions passed
    assert ex.wants_inference(0.1, False) and not ex.wants_inference(0.1, True)


def test_race_plan_starts_at_reference_and_continues_smoothly(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=8)
    ex = make_executor("race", dt=dt, robot=robot)
    ex.on_chunk(Chunk(w, np.zeros(8), 0.0, 0.0), q0, qd0)
    assert ex.plan.ok and ex.plan.duration < 8 * dt
    sp = ex.setpoint(0.0, q0, qd0)
    np.testing.assert_allclose(sp.q, q0, atol=1e-9)
    np.testing.assert_allclose(sp.qd, qd0, atol=1e-9)
    # the next chunk takes over from the running plan's reference state, not the (lagging) measurement
    t = 0.5 * ex.plan.duration
    ref = ex.setpoint(t, None, None)
    w2 = ref.q + (w - w[0]) * 0.5
    lagging_q = ref.q - 0.05
    ex.on_chunk(Chunk(w2, np.zeros(8), t, t), lagging_q, np.zeros(7))
    np.testing.assert_allclose(ex.plan.path.q0, ref.q, atol=1e-9)
    np.testing.assert_allclose(ex.plan.path.qd0, ref.qd, atol=1e-9)


def test_race_fallback_replans_after_next_waypoint(robots):
    robot = robots("panda")
    q0 = HOME["panda"]
    w = q0 + np.linspace(0.05, 0.4, 8)[:, None] * np.ones((1, 7))
    ex = make_executor("race", dt=0.05, robot=robot)
    ex.on_chunk(Chunk(w, np.zeros(8), 0.0, 0.0), q0, robot.velocity_limit * 2)  # far too fast: uncontrollable
    assert not ex.plan.ok
    assert not ex.wants_inference(0.049, False) and ex.wants_inference(0.05, False)


def test_race_async_best_of_n_picks_the_smooth_candidate(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(2), "panda", L=8)
    jag = w + 0.05 * np.sin(np.arange(8) * 2.0)[:, None]
    ex = make_executor("race-async", dt=dt, robot=robot)
    ex.on_chunk(Chunk(jag, np.zeros(8), 0.0, 0.0, candidates=np.stack([jag, w]), gripper_candidates=np.zeros((2, 8))), q0, qd0)
    assert ex.selected == 1
    np.testing.assert_allclose(ex.chunk.waypoints, w)
