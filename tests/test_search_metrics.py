import numpy as np
import pytest
from conftest import CHUNK_KINDS, policy_chunk, smooth_chunk
from hypothesis import given, settings
from hypothesis import strategies as st

from racecli.core import (
    RetimeSettings,
    best_of_n,
    chunk_error,
    consistency,
    controllability,
    joint_error,
    retime_chunk,
    smoothness,
    speedup_over_demo,
    success_rate,
)
from racecli.core import retime as R
from racecli.core.path import chunk_path, curvature_integral
from racecli.core.search import SearchResult, smoothness_scores
from racecli.errors import InputError, ShapeError, UnknownNameError


@settings(max_examples=50)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.05, 1.0))
def test_curvature_integral_matches_quadrature(seed, frac):
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(seed), "panda", L=12)
    path = chunk_path(w, q0, qd0, dt)
    s_end = frac * path.s_end
    s = np.linspace(0, s_end, 20001)
    f = np.sum(path(s, 2) ** 2, axis=1)
    quad = np.trapezoid(f, s)
    assert curvature_integral(path, s_end) == pytest.approx(quad, rel=1e-5, abs=1e-9)


def test_smoothness_prefers_the_smooth_candidate_and_end_index_matters(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=16)
    jag = w.copy()
    jag[8:] += 0.05 * np.sin(np.arange(8))[:, None]  # a bifurcation late in the chunk
    cands = np.stack([jag, w])
    r = best_of_n(robot, cands, q0, qd0, dt)
    assert r.index == 1 and r.scores.shape == (2,) and r.scores[1] > r.scores[0]
    # up to waypoint 6 the candidates are identical: the spline is global, so they still differ
    # there, but far less than over the whole chunk, and s_end changes the scores
    r6 = SearchResult(int(np.argmax(s6 := smoothness_scores(cands, q0, qd0, dt, 6))), s6, "smoothness")
    gap_full = r.scores[1] / r.scores[0]
    gap_6 = r6.scores[1] / r6.scores[0]
    assert 1.0 < gap_6 < gap_full
    assert not np.allclose(r6.scores, r.scores)
    assert smoothness(w, q0, qd0, dt) == pytest.approx(r.scores[1])  # one function, one scale: Best-of-N ranks by it


def test_straight_unaccelerated_path_has_infinite_smoothness():
    q0 = np.zeros(3)
    v = np.array([0.1, -0.2, 0.3])
    w = q0 + v * 0.05 * np.arange(1, 9)[:, None]
    # natural end + clamped start reproduce a straight line exactly
    assert smoothness(w, q0, v, 0.05) > 1e14


def test_controllability_and_duration_objectives(robots):
    robot = robots("panda")
    rng = np.random.default_rng(4)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=16)
    cands = np.stack([w, q0 + 2.5 * (w - q0), q0 + 0.5 * (w - q0)])
    # both solvers score the same quantities (the fast one in one compiled call): K0 of the
    # TOPP-RA profile, and the duration of the plan certified between gridpoints (retime_chunk's)
    G = 49
    noisy = [w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) / 4 for _ in range(4)]
    cands = np.concatenate([cands, np.stack(noisy)])
    grid = np.linspace(0, 16 * dt, G)
    ref_k0, ref_dur = [], []
    for w_ in cands:
        path = chunk_path(w_, q0, qd0, dt, robot.nq)
        try:
            K, _ = R.time_optimal_profile(robot, path, grid, 1.0, solver="toppra")
            ref_k0.append(K[0, 1] - K[0, 0])
        except R.ProfileError:
            ref_k0.append(-np.inf)
        plan = retime_chunk(robot, w_, q0, qd0, dt, RetimeSettings("toppra", G))
        ref_dur.append(-plan.duration if plan.ok and not plan.reason else -np.inf)
    fc = best_of_n(robot, cands, q0, qd0, dt, "controllability", RetimeSettings(gridpoints=G))
    fd = best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(gridpoints=G))
    for backend in ("fast", "toppra"):
        fc = best_of_n(robot, cands, q0, qd0, dt, "controllability", RetimeSettings(backend, G))
        fd = best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(backend, G))
        np.testing.assert_allclose(fc.scores, ref_k0, rtol=1e-6)
        np.testing.assert_allclose(fd.scores, ref_dur, rtol=1e-6)
    np.testing.assert_allclose(fd.scores, ref_dur, rtol=1e-6)
    assert fc.index == int(np.argmax(ref_k0)) and fd.index == int(np.argmax(ref_dur))
    assert np.isfinite(fd.scores).sum() >= 2  # the test separates feasible candidates by duration
    with pytest.raises(UnknownNameError, match="smoothness"):
        best_of_n(robot, cands, q0, qd0, dt, objective="fastest")


def test_best_of_n_scores_on_threads_and_into_the_plans_terminal_set(robots):
    """threads: the same scores, to the bit, on 1 or 3 threads (7 candidates: uneven groups).
    end_at_rest: candidates scored by the plans retime_chunk makes into sdot^2 = 0 (both solvers),
    not into [0, 1]."""
    robot = robots("panda")
    rng = np.random.default_rng(8)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=16)
    cands = np.stack([w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) / 4 for _ in range(7)])
    one = best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(gridpoints=49))
    three = best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(gridpoints=49, threads=3))
    assert np.array_equal(one.scores, three.scores) and one.index == three.index
    assert np.isfinite(one.scores).sum() >= 3
    rest = RetimeSettings(gridpoints=49, end_at_rest=True)
    ref = []
    for w_ in cands:
        plan = retime_chunk(robot, w_, q0, qd0, dt, RetimeSettings("toppra", 49, end_at_rest=True))
        ref.append(-plan.duration if plan.ok and not plan.reason else -np.inf)
    for solver in ("fast", "toppra"):
        r = best_of_n(robot, cands, q0, qd0, dt, "duration", RetimeSettings(solver, 49, end_at_rest=True))
        np.testing.assert_allclose(r.scores, ref, rtol=1e-6)
    assert np.all(best_of_n(robot, cands, q0, qd0, dt, "duration", rest).scores[np.isfinite(ref)]
                  < one.scores[np.isfinite(ref)])  # (ending at rest takes longer)
    with pytest.raises(InputError, match="threads"):
        RetimeSettings(threads=0)


@pytest.mark.parametrize("objective", ["controllability", "duration"])
def test_best_of_n_choice_does_not_depend_on_the_solver(robots, objective):
    """200 random candidate sets (raw-sample-like: random-walk accelerations, some misaligned
    starts): the same index with the fast and the toppra solver."""
    robot = robots("panda")
    rng = np.random.default_rng(11)
    differ = []
    for k in range(200):
        w, q0, qd0, dt = smooth_chunk(rng, "panda", L=8, misalign=0.2 if k % 3 == 0 else 0.0)
        cands = np.stack([w + 0.02 * rng.normal(size=w.shape).cumsum(axis=0) for _ in range(4)])
        a = best_of_n(robot, cands, q0, qd0, dt, objective=objective)
        b = best_of_n(robot, cands, q0, qd0, dt, objective, RetimeSettings("toppra"))
        if a.index != b.index:
            differ.append((k, a.scores, b.scores))
    assert not differ, differ[:2]
    with pytest.raises(ShapeError):
        best_of_n(robot, cands[:, :, :3], q0, qd0, dt)
    with pytest.raises(InputError, match="end_index"):
        smoothness_scores(cands, q0, qd0, dt, end_index=16)


def test_joint_and_chunk_error():
    a = np.zeros((4, 2))
    b = np.array([[3.0, 4.0], [0, 0], [0, 1.0], [0, 0]])
    assert joint_error(a, b) == pytest.approx((5 + 0 + 1 + 0) / 4)
    ce = chunk_error(a, b, [0, 1, 0, 1])
    np.testing.assert_allclose(ce, [3.0, 0.0])
    with pytest.raises(ShapeError):
        joint_error(a, b[:3])
    with pytest.raises(InputError):
        joint_error(a, np.full((4, 2), np.nan))


def test_consistency_controllability_sr_sod():
    prev = np.arange(10.0)[:, None] * np.ones((1, 2))
    new = prev[3:8] + 0.0
    assert consistency(new, prev, start=3) == 0.0
    assert consistency(new + np.array([3.0, 4.0]) / 5 ** 0.5 * 0, prev, 3) == 0.0
    assert consistency(new + 1.0, prev, 3, n=1) == pytest.approx(-np.sqrt(2))
    assert controllability((0.0, 2.5)) == 2.5 and controllability((np.nan, np.nan)) == 0.0
    r = success_rate([1, 1, 0, 1])
    assert r.value == 0.75 and r.stderr == pytest.approx(np.sqrt(0.75 * 0.25 / 4)) and r.n == 4
    # demos 10 s, successful episodes 5 s -> 2x faster
    assert speedup_over_demo([10, 10], [5, 5, 100], [1, 1, 0]) == pytest.approx(2.0)
    assert np.isnan(speedup_over_demo([10], [5], [0]))


def test_batched_smoothness_equals_per_candidate(robots):
    from racecli.core.search import smoothness_scores

    rng = np.random.default_rng(3)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=16)
    cands = np.stack([w + 0.01 * rng.normal(size=w.shape).cumsum(axis=0) for _ in range(6)])
    for e in (None, 5):
        batch = smoothness_scores(cands, q0, qd0, dt, e)
        single = [smoothness(c, q0, qd0, dt, e) for c in cands]
        np.testing.assert_allclose(batch, single, rtol=1e-9)


def test_path_smoothness_is_the_smoothness_of_the_chunk_it_was_made_from():
    """``path_smoothness`` (retime-log scores the path retime_chunk already checked) gives the
    number ``smoothness`` gives for the same chunk, for every kind of chunk."""
    from racecli.core.metrics import path_smoothness
    from racecli.core.path import chunk_path

    for kind in CHUNK_KINDS:
        for seed in range(4):
            w, q0, qd0, dt = policy_chunk(np.random.default_rng(seed), "panda", kind, L=8 + 8 * seed)
            assert path_smoothness(chunk_path(w, q0, qd0, dt)) == smoothness(w, q0, qd0, dt)
