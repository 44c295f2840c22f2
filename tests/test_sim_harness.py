"""The simulated benchmark's harness is the same for every method: the simulator's clock, the
gripper's pace, the time-aligned joint error and the statistics of a point."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from racecli.core import sod_bootstrap_interval, speedup_over_demo, wilson_interval
from racecli.runtime import PolicyChunk, make_executor


def test_wilson_interval_known_values_and_ends():
    lo, hi = wilson_interval([True] * 49 + [False])
    assert lo == pytest.approx(0.8950, abs=1e-3) and hi == pytest.approx(0.9965, abs=1e-3)
    lo, hi = wilson_interval([False] * 30)
    assert lo == 0.0 and 0.10 < hi < 0.12  # not empty at 0 successes
    lo, hi = wilson_interval([True] * 30)
    assert 0.88 < lo < 0.90 and hi == 1.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=80))
def test_wilson_interval_holds_the_rate(succ):
    lo, hi = wilson_interval(succ)
    assert 0.0 <= lo <= np.mean(succ) <= hi <= 1.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.floats(0.5, 5.0)), min_size=1, max_size=60))
def test_sod_bootstrap_interval_holds_the_point_and_repeats(rows):
    succ = [s for s, _ in rows]
    dur = [d for _, d in rows]
    if not any(succ):
        assert all(np.isnan(sod_bootstrap_interval(2.0, dur, succ)))
        return
    sod = speedup_over_demo([2.0], dur, succ)
    lo, hi = sod_bootstrap_interval(2.0, dur, succ)
    assert lo <= sod * (1 + 1e-9) and sod <= hi * (1 + 1e-9)
    assert (lo, hi) == sod_bootstrap_interval(2.0, dur, succ)


def test_sod_bootstrap_interval_narrows_with_more_episodes():
    rng = np.random.default_rng(1)
    widths = []
    for n in (10, 200):
        d = rng.normal(2.0, 0.3, n)
        lo, hi = sod_bootstrap_interval(2.0, d, np.ones(n, bool))
        widths.append(hi - lo)
    assert widths[1] < 0.4 * widths[0]


def test_time_aligned_reference_of_a_baseline():
    """state-ff@2: at a time between two waypoints' due times, the reference is on the line
    between them; the first waypoint of a chunk starts from the previous reference."""
    from racecli.sim.rollout import _Reference

    ex = make_executor("state-ff@2", 0.05)
    w = np.array([[1.0], [2.0], [4.0]])
    ex.on_chunk(PolicyChunk(w, None, 0.0, 0.0), np.zeros(1), np.zeros(1))
    ref = _Reference()
    assert ref.at(ex, 0.0, np.zeros(1))[0] == pytest.approx(0.0)  # from the arm's state toward w[0]
    assert ref.at(ex, 0.0125, np.zeros(1))[0] == pytest.approx(0.5)  # half of w[0]'s 25 ms
    assert ref.at(ex, 0.025 + 0.0125, np.zeros(1))[0] == pytest.approx(1.5)
    assert ref.at(ex, 0.05 + 0.02, np.zeros(1))[0] == pytest.approx(2.0 + 2.0 * 0.8)
    assert ref.at(ex, 0.5, np.zeros(1))[0] == pytest.approx(4.0)  # held at the last one


def test_state_ff_async_is_an_asynchronous_joint_state_baseline():
    ex = make_executor("state-ff-async@2", 0.05)
    assert ex.asynchronous and ex.uses_states and not ex.retimes and ex.pace == 2.0


@pytest.mark.parametrize("hz, k", [(40.0, 2.0), (100.0, 1.0)])
def test_clock_and_gripper_pace_follow_the_simulator(hz, k):
    """robosuite at 40 Hz simulates 24 ms per control step (12 physics steps of 2 ms), not 25; the
    gripper's command moves at the demos' 4 per second times the method's speed-up, per simulated
    second, whatever the control rate."""
    pytest.importorskip("robosuite")
    from racecli.sim.robosuite_env import env_kwargs, make_env, reset_env
    from racecli.sim.rollout import GRIPPER_RATE, _pace_gripper, osc_kwargs

    env = make_env("Lift", osc_kwargs(env_kwargs("Lift"), hz))
    reset_env(env, 3)
    ex = make_executor(f"action-ff@{k:g}", 0.05)
    pace = _pace_gripper(env, ex)
    g = env.robots[0].gripper["right"]
    t0, c0 = env.sim.data.time, g.current_action.copy()
    pace()
    env.step(np.r_[np.zeros(env.action_dim - 1), 1.0])
    step_s = env.sim.data.time - t0
    assert step_s == pytest.approx(int(round(1.0 / hz / 0.002, 6)) * 0.002)
    assert np.abs(g.current_action - c0).max() == pytest.approx(GRIPPER_RATE * k * step_s)


def test_demo_replay_hands_over_the_demonstrations_targets_chunk_after_chunk():
    """scripts/demo_replay.py's stand-in policy: chunk i executes targets i*T_a .. i*T_a+T_a-1
    (after n_obs - 1 past steps, as a policy's chunks are laid out), the last one repeated."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("demo_replay", Path(__file__).parents[1] / "scripts" / "demo_replay.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    actions = np.arange(20.0)[:, None] * np.ones((1, 8))
    s = mod.DemoTargets(actions, n_obs=2, horizon=16, n_action_steps=8)
    for i in range(3):
        raw = s.sample_chunks(None, 1)
        assert raw.shape == (1, 16, 8)
        executed = raw[0, 1:9, 0]
        np.testing.assert_array_equal(executed, np.minimum(np.arange(8 * i, 8 * i + 8), 19))
    s.reset()
    assert s.sample_chunks(None, 1)[0, 1, 0] == 0.0
