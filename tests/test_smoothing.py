"""Chunk denoising before retiming (core.smoothing) and its use by the RACE executor."""

import numpy as np
import pytest
from conftest import HOME, smooth_chunk
from hypothesis import given, settings
from hypothesis import strategies as st

from racecli.core import retime_chunk, verify_trajectory
from racecli.core.path import chunk_path, curvature_integral, shift_waypoints
from racecli.core.smoothing import smooth_waypoints
from racecli.errors import InputError, ShapeError
from racecli.runtime.executors import EXECUTED, PolicyChunk, make_executor

finite = st.floats(-2.0, 2.0, allow_nan=False)


def _objective(x, w, q0, tangent, dt, strength):
    z = np.vstack([q0 - tangent * dt, q0, x])
    return float(np.sum((x - w) ** 2) + strength * np.sum(np.diff(z, 2, axis=0) ** 2))


@settings(max_examples=60, deadline=None)
@given(q0=st.lists(finite, min_size=3, max_size=3), v=st.lists(finite, min_size=3, max_size=3),
       L=st.integers(1, 20), strength=st.floats(0.0, 50.0))
def test_an_evenly_paced_straight_chunk_is_left_unchanged(q0, v, L, strength):
    q0, v, dt = np.array(q0), np.array(v), 0.05
    w = q0 + dt * np.arange(1, L + 1)[:, None] * v
    np.testing.assert_allclose(smooth_waypoints(w, q0, v, dt, strength), w, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), L=st.integers(1, 16), strength=st.floats(0.01, 30.0))
def test_the_smoothed_chunk_minimises_the_penalised_least_squares_objective(seed, L, strength):
    rng = np.random.default_rng(seed)
    q0, tangent, dt = rng.normal(size=4), rng.normal(size=4), 0.05
    w = q0 + rng.normal(0, 0.05, (L, 4)).cumsum(axis=0)
    x = smooth_waypoints(w, q0, tangent, dt, strength)
    best = _objective(x, w, q0, tangent, dt, strength)
    assert best <= _objective(w, w, q0, tangent, dt, strength) + 1e-12
    for _ in range(5):  # a local perturbation never does better (the objective is convex)
        assert best <= _objective(x + rng.normal(0, 1e-3, x.shape), w, q0, tangent, dt, strength) + 1e-12


def test_smoothing_removes_sampling_noise_and_candidates_are_smoothed_alike(robots):
    rng = np.random.default_rng(0)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=12, wiggle=0.01)
    noisy = w + rng.normal(0, 0.004, (3, *w.shape))
    out = smooth_waypoints(noisy, q0, qd0, dt, 3.0)
    for k in range(3):
        np.testing.assert_allclose(out[k], smooth_waypoints(noisy[k], q0, qd0, dt, 3.0), atol=1e-12)
        assert np.abs(out[k] - w).max() < np.abs(noisy[k] - w).max()  # closer to the clean motion
        raw_curv = curvature_integral(chunk_path(noisy[k], q0, qd0, dt))
        assert curvature_integral(chunk_path(out[k], q0, qd0, dt)) < 0.2 * raw_curv
    assert np.array_equal(smooth_waypoints(noisy, q0, qd0, dt, 0.0), noisy)


def test_bad_smoothing_input_is_named():
    q0 = np.zeros(3)
    for bad in (-1.0, float("nan"), "strong"):
        with pytest.raises(InputError, match="smoothing strength"):
            smooth_waypoints(np.zeros((4, 3)), q0, q0, 0.05, bad)
    with pytest.raises(ShapeError, match=r"\(L >= 1, 3\)"):
        smooth_waypoints(np.zeros((4, 2)), q0, q0, 0.05, 1.0)


def test_race_with_smoothing_plans_a_faster_certified_path_near_the_sampled_chunk(robots):
    """A jagged sample (independent noise per waypoint, as a diffusion policy's) is retimed much
    faster once smoothed; the plan is within the limits (independent verifier) and the executed
    chunk stays within a few mrad of the sample."""
    robot = robots("panda")
    rng = np.random.default_rng(5)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=8, speed=0.4, wiggle=0.01)
    noisy = w + rng.normal(0, 0.004, w.shape)
    raw = make_executor("race", dt=dt, robot=robot)
    raw.on_chunk(PolicyChunk(noisy, np.zeros(8), 0.0, 0.0), q0, qd0)
    sm = make_executor("race", dt=dt, robot=robot, smoothing=3.0)
    sm.on_chunk(PolicyChunk(noisy, np.zeros(8), 0.0, 0.0), q0, qd0)
    assert sm.plan.ok
    assert sm.plan.duration < 0.8 * raw.plan.duration
    assert verify_trajectory(robot, sm.plan).max_ratio <= 1 + 1e-3
    shift = np.abs(sm.chunk.waypoints - noisy).max()
    assert sm.smoothing_shift == [pytest.approx(shift)] and 0 < shift < 0.02
    np.testing.assert_allclose(sm.plan.path.waypoints, sm.chunk.waypoints)
    # what retime_chunk would give on the smoothed waypoints directly
    direct = retime_chunk(robot, sm.chunk.waypoints, q0, qd0, dt)
    assert direct.duration == pytest.approx(sm.plan.duration)
    with pytest.raises(InputError, match="smoothing strength"):
        make_executor("race", dt=dt, robot=robot, smoothing=-0.5)


def test_race_smoothing_spans_the_look_ahead_and_keeps_stale_waypoints(robots):
    robot = robots("panda")
    rng = np.random.default_rng(6)
    q0, v, acc, dt = HOME["panda"], rng.normal(0, 0.2, 7), rng.normal(0, 0.5, 7), 0.05
    motion = lambda tt: q0 + v * tt[:, None] + 0.5 * acc * tt[:, None] ** 2  # noqa: E731  (the demonstrated motion)
    ex = make_executor("race-async", dt=dt, robot=robot, lookahead=7, smoothing=1.0)
    w = motion(dt * np.arange(1, 16))
    ex.on_chunk(PolicyChunk(w[:8], np.zeros(8), 0.0, 0.0, lookahead=w[8:]), q0, v)
    first = ex.plan
    # the next chunk was inferred from the observation at 0.05 s and arrives at 0.15 s
    t_obs, t_ready = 0.05, 0.15
    s_obs = float(first.timing.evaluate(np.array([t_obs]))[0][0])
    cands = motion(s_obs + dt * np.arange(1, 16)) + rng.normal(0, 0.001, (2, 15, 7))
    q_ref, qd_ref, sd_ref = ex._reference(t_ready, None, None)
    chunk = PolicyChunk(cands[0, :8], np.zeros(8), t_obs, t_ready, candidates=cands[:, :8], gripper_candidates=np.zeros((2, 8)),
                  lookahead=cands[0, 8:], lookahead_candidates=cands[:, 8:])
    assert ex.on_chunk(chunk, None, None) == EXECUTED
    assert ex.plan.ok, ex.plan.reason
    k, off = ex.selected, ex.plan_offset
    steps = ex._progress(t_obs, t_ready) / dt
    assert off == int(np.floor(steps + 1e-9)) >= 1
    shifted = shift_waypoints(cands[k], steps - off)  # the reference is a fraction of a step past waypoint off-1
    np.testing.assert_array_equal(ex.chunk.waypoints[:off], shifted[:off])  # stale: not smoothed
    # the unexecuted part and the look-ahead smoothed as one, from the reference along its path tangent
    expect = smooth_waypoints(shifted[off:], q_ref, qd_ref / sd_ref, dt, 1.0)
    np.testing.assert_allclose(ex.chunk.waypoints[off:], expect[: 8 - off], atol=1e-12)
    np.testing.assert_allclose(ex.plan.path.waypoints, expect, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(a=st.lists(finite, min_size=2, max_size=2), b=st.lists(finite, min_size=2, max_size=2),
       L=st.integers(2, 20), f=st.floats(0.0, 0.999))
def test_shifting_a_chunk_by_a_fraction_of_a_step_is_exact_on_evenly_paced_motion(a, b, L, f):
    a, b = np.array(a), np.array(b)
    w = a + np.arange(L)[:, None] * b
    r = shift_waypoints(w, f)
    assert r.shape == (L - 1, 2)
    np.testing.assert_allclose(r, a + (np.arange(L - 1)[:, None] + f) * b, atol=1e-9)


def test_shift_waypoints_checks_its_input():
    with pytest.raises(InputError, match=r"\[0, 1\)"):
        shift_waypoints(np.zeros((4, 2)), 1.0)
    with pytest.raises(ShapeError, match="L >= 2"):
        shift_waypoints(np.zeros((1, 2)), 0.5)
    np.testing.assert_array_equal(shift_waypoints(np.arange(6.0).reshape(3, 2), 0.0), [[0, 1], [2, 3]])
