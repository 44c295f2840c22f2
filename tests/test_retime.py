"""Retimer behaviour: toppra agreement, fallbacks, holds, certification between gridpoints."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import HOME, policy_chunk, smooth_chunk

from racecli.core import retime as R
from racecli.core import retime_chunk, verify_trajectory
from racecli.core.path import chunk_path
from racecli.errors import NonFiniteError, ShapeError, UnknownNameError


def test_reproduces_toppra_duration_with_point_terminal_velocity(robots):
    """Our forward pass with a point terminal set must equal toppra's own parameterization."""
    robot = robots("panda")
    for seed in range(5):
        w, q0, qd0, dt = smooth_chunk(np.random.default_rng(seed), "panda", L=16)
        path = chunk_path(w, q0, qd0, dt, robot.nq)
        grid = np.linspace(0, path.s_end, 49)
        for sd_end in (0.0, 0.5):
            inst = R._instance(robot, path, grid)
            traj = inst.compute_trajectory(1.0, sd_end)
            if traj is None:  # not controllable for this terminal velocity: ours must say so too
                with pytest.raises(R.ProfileError):
                    R.time_optimal_profile(robot, path, grid, 1.0, (sd_end**2, sd_end**2), solver="toppra")
                continue
            _, timing = R.time_optimal_profile(robot, path, grid, 1.0, (sd_end**2, sd_end**2), solver="toppra")
            assert abs(timing.duration - traj.duration) <= 1e-6 * traj.duration
            np.testing.assert_allclose(timing.sd, inst.problem_data.sd_vec, rtol=1e-9, atol=1e-12)


def test_interval_terminal_set_is_never_slower_than_point(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(3), "panda", L=16)
    path = chunk_path(w, q0, qd0, dt, robot.nq)
    grid = np.linspace(0, path.s_end, 49)
    K_int, t_int = R.time_optimal_profile(robot, path, grid, 1.0, (0.0, 1.0))
    _, t_pt = R.time_optimal_profile(robot, path, grid, 1.0, (0.0, 0.0))
    assert t_int.duration < t_pt.duration
    assert K_int[-1, 0] == 0.0 and K_int[-1, 1] == 1.0


def test_between_gridpoint_overshoot_is_removed_by_resolving(robots):
    """The raw TOPP-RA profile exceeds a limit between gridpoints; the returned plan does not,
    and it still starts with the current velocity."""
    robot = robots("panda")
    found = 0
    for seed in range(40):
        w, q0, qd0, dt = smooth_chunk(np.random.default_rng(seed), "panda", L=16, speed=0.6, accel=2.0)
        path = chunk_path(w, q0, qd0, dt, robot.nq)
        grid = np.linspace(0, path.s_end, R.default_gridpoints(16))
        try:
            _, raw = R.time_optimal_profile(robot, path, grid, 1.0)
        except R.ProfileError:
            continue
        raw_ratio = verify_trajectory(robot, R.RetimeResult(
            "ok", "", raw.duration, path.s_end, (0, 1), path, raw, R.dense_ratios(robot, path, raw), 0, len(grid)
        )).max_ratio
        if raw_ratio <= 1.002:
            continue
        found += 1
        res = retime_chunk(robot, w, q0, qd0, dt)
        if res.ok:
            rep = verify_trajectory(robot, res)
            assert rep.max_ratio <= 1.0 + 1e-3
            assert res.rows_added > 0  # the overshoot became constraint rows
            assert len(grid) <= res.gridpoints <= 8 * (len(grid) - 1) + 1  # stages split only where needed
            assert rep.start_velocity_error <= 1e-9
    assert found >= 3, "expected chunks whose raw TOPP-RA profile overshoots between gridpoints"


def test_uncontrollable_start_falls_back_with_reason(robots):
    """Faster than the robot may move: the start is not controllable and the nominal timing is not
    within the limits either, so the fallback enters the path at the top of K0 (a certified plan,
    slower than the arm at the start) and says so."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda")
    qd_bad = robot.velocity_limit * 1.5  # faster than the robot may move
    res = retime_chunk(robot, w, q0, qd_bad, dt)
    assert res.status == "fallback"
    assert "not controllable" in res.reason and "entered at" in res.reason
    assert res.ratios.max <= 1 + 1e-4
    assert verify_trajectory(robot, res).max_ratio <= 1 + 1e-3
    _, qd, _ = res.sample(np.array([0.0]))
    factor = qd[0] / qd_bad
    np.testing.assert_allclose(factor, factor[0])  # the same path direction, slower
    assert 0.0 <= factor[0] < 1.0 / 1.5
    qk = res.path(dt * np.arange(1, 17))  # the path still passes through the waypoints
    np.testing.assert_allclose(qk, w, atol=1e-9)


def test_fallback_at_nominal_rate_when_the_path_itself_is_not_controllable(robots):
    """A path that no timing can follow within the limits (here: a limit below gravity's torque)
    falls back to the chunk's nominal timing, with the reason."""
    robot = robots("panda", 0.05)  # 5 % of the torque limits cannot hold the arm up
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda")
    res = retime_chunk(robot, w, q0, qd0, dt)
    assert res.status == "fallback" and "not controllable" in res.reason
    assert res.duration == pytest.approx(16 * dt)
    qk, _, _ = res.sample(dt * np.arange(1, 17))
    np.testing.assert_allclose(qk, w, atol=1e-9)


def test_zero_motion_chunk_holds_for_nominal_time(robots):
    robot = robots("panda")
    q0 = HOME["panda"]
    w = np.repeat(q0[None, :], 16, axis=0)
    res = retime_chunk(robot, w, q0, np.zeros(7), 0.05)
    assert res.status == "ok" and res.reason.startswith("hold")
    assert res.duration == pytest.approx(0.8)
    q, qd, qdd = res.sample(np.linspace(0, 0.8, 9))
    np.testing.assert_allclose(q, np.repeat(q0[None], 9, axis=0), atol=1e-12)
    assert np.abs(qd).max() < 1e-12


def test_zero_motion_while_moving_is_a_real_path(robots):
    """Waypoints equal to q0 but the arm still moves: not a hold (it must come back)."""
    robot = robots("panda")
    q0 = HOME["panda"]
    w = np.repeat(q0[None, :], 16, axis=0)
    qd0 = np.full(7, 0.2)
    res = retime_chunk(robot, w, q0, qd0, 0.05)
    assert not res.reason.startswith("hold")
    if res.ok:
        assert verify_trajectory(robot, res).max_ratio <= 1 + 1e-3


def test_at_rest_start_uses_zero_path_velocity(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(1), "panda", at_rest=True)
    res = retime_chunk(robot, w, q0, qd0, dt)
    assert res.ok
    assert res.timing.sd[0] == 0.0
    assert res.speedup > 1.0


def test_margin_scales_the_plan(robots):
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(2), "panda", at_rest=True)
    d = [retime_chunk(robots("panda", m), w, q0, qd0, dt).duration for m in (0.5, 0.9, 1.0)]
    assert d[0] > d[1] > d[2]


def test_bad_inputs_raise_race_errors(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda")
    with pytest.raises(ShapeError, match="7"):
        retime_chunk(robot, w[:, :6], q0, qd0, dt)
    bad = w.copy()
    bad[3, 2] = np.nan
    with pytest.raises(NonFiniteError, match="waypoints"):
        retime_chunk(robot, bad, q0, qd0, dt)
    with pytest.raises(ShapeError):
        retime_chunk(robot, w, q0[:5], qd0, dt)
    with pytest.raises(Exception, match="dt"):
        retime_chunk(robot, w, q0, qd0, -1.0)


def test_verifier_catches_a_plan_that_is_too_fast(robots):
    """The verifier is not a rubber stamp: the nominal timing of a fast chunk exceeds the limits."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", speed=3.0, accel=8.0)
    nominal = R.nominal_plan(robot, w, q0, qd0, dt)
    assert verify_trajectory(robot, nominal).max_ratio > 1.0


def test_start_speed_keeps_the_robot_velocity(robots):
    """A plan started at path speed sigma: tangent qd0 / sigma, sdot_0 = sigma, so the reference
    starts at the robot's velocity qd0; bad values are refused."""
    from racecli.errors import InputError

    robot = robots("panda")
    w, q0, tangent, dt = smooth_chunk(np.random.default_rng(5), "panda", L=8, speed=0.2)
    qd0 = 1.5 * tangent  # the robot already runs the chunk's path at 1.5x
    res = retime_chunk(robot, w, q0, qd0, dt, start_speed=1.5)
    assert res.ok and res.reason == "", res.reason
    np.testing.assert_allclose(res.path.qd0, tangent)
    assert res.timing.sd[0] == pytest.approx(1.5)
    _, qd, _ = res.sample(np.array([0.0]))
    np.testing.assert_allclose(qd[0], qd0, atol=1e-9)
    assert verify_trajectory(robot, res).max_ratio <= 1 + 1e-3
    for bad in (0.0, -1.0, float("nan"), "fast"):
        with pytest.raises(InputError, match="start_speed"):
            retime_chunk(robot, w, q0, qd0, dt, start_speed=bad)


def test_infeasible_nominal_timing_falls_back_to_a_certified_slowed_entry(robots):
    """Moving fast into a chunk that reverses at once: the start is not controllable and the nominal
    timing exceeds the limits, so the fallback enters the path slower; it is certified along the
    whole path and its one departure is the lower start velocity."""
    robot = robots("panda")
    q0 = HOME["panda"].copy()
    qd0 = np.zeros(7)
    qd0[0] = 1.2  # rad/s, within the velocity limit
    w = q0 - np.outer(np.linspace(0.004, 0.06, 8), np.eye(7)[0])  # straight back
    res = retime_chunk(robot, w, q0, qd0, 0.05)
    assert res.status == "fallback" and "entered at" in res.reason, res.reason
    nominal = R.nominal_plan(robot, w, q0, qd0, 0.05)
    assert nominal.ratios.max > 1.0
    assert res.ratios.max <= 1 + 1e-4
    _, qd, _ = res.sample(np.array([0.0]))
    assert 0.0 <= qd[0, 0] < qd0[0] - 1e-6
    assert verify_trajectory(robot, res).max_ratio <= 1 + 1e-3
    # fallback=False (a caller that will decline the chunk): answered at once, no fallback searched
    quick = retime_chunk(robot, w, q0, qd0, 0.05, fallback=False)
    assert quick.status == "fallback" and "not controllable" in quick.reason and "entered at" not in quick.reason
    assert quick.duration == pytest.approx(nominal.duration)
    assert res.fallback_kind == "slowed entry" and quick.fallback_kind == "start not controllable"
    assert nominal.fallback_kind == "other" and retime_chunk(robot, w, q0, np.zeros(7), 0.05).fallback_kind == ""
    with pytest.raises(UnknownNameError, match="slowed entry"):
        R.nominal_plan(robot, w, q0, qd0, 0.05, kind="tired")
    quick = retime_chunk(robot, w, q0, qd0, 0.05, start_speed=1.5, fallback=False)
    assert quick.status == "fallback" and "from path speed" in quick.reason and "entered at" not in quick.reason


def test_every_plan_says_which_kind_of_fallback_it_is(robots):
    """RetimeResult.fallback_kind on raw-sample-like chunks, some started too fast: "" for an ok
    plan, else one of FALLBACK_KINDS, and the one its reason words (a slowed entry is entered at
    the top of K0; a refused start keeps the nominal timing)."""
    robot = robots("panda")
    rng = np.random.default_rng(21)
    seen = set()
    for k in range(60):
        w, q0, qd0, dt = policy_chunk(rng, "panda", ("raw", "noisy", "misaligned")[k % 3], L=8)
        if k % 4 == 0:
            qd0 = qd0 + rng.choice([-1.0, 1.0], 7) * 0.8 * robot.velocity_limit
        res = retime_chunk(robot, w, q0, qd0, dt)
        seen.add(res.fallback_kind)
        if res.ok:
            assert res.fallback_kind == ""
            continue
        assert res.fallback_kind in R.FALLBACK_KINDS
        assert (res.fallback_kind == "slowed entry") == ("entered at" in res.reason), res.reason
        if res.fallback_kind == "start not controllable":
            assert "not controllable" in res.reason and res.duration == pytest.approx(res.nominal_duration)
    assert {"", "slowed entry"} <= seen, seen


def test_certified_plans_are_the_same_or_shorter_than_before_the_cutting_planes():
    """72 fixed chunks (panda and ur5, smooth / raw / noisy / misaligned, L = 8, 16, 32) whose plans
    were stored before certification added constraint rows (it tightened every limit of a kind
    and refined the grid instead). On the grid each stored plan was solved on, today's plan is the
    same or shorter, and certified; no chunk that had a plan lost it."""
    from racecli.core import RetimeSettings
    from racecli.robots import Robot

    doc = json.loads((Path(__file__).parent / "data" / "certified_plans_before_cuts.json").read_text())
    models = {name: Robot.load(name) for name in ("panda", "ur5")}
    shorter = same = 0
    for c in doc["chunks"]:
        robot = models[c["robot"]]
        chunk = policy_chunk(np.random.default_rng(c["seed"]), c["robot"], c["kind"], L=c["L"])
        if c["status"] != "ok":
            continue
        res = retime_chunk(robot, *chunk, RetimeSettings(gridpoints=c["gridpoints"]))
        assert res.ok, (c, res.reason)
        assert res.duration <= c["duration"] * (1 + 1e-9), c
        assert verify_trajectory(robot, res).max_ratio <= 1.0 + 1e-3, c
        if res.duration < c["duration"] * (1 - 1e-9):
            shorter += 1
        else:
            same += 1
    assert shorter + same == sum(c["status"] == "ok" for c in doc["chunks"]) >= 50


def test_slowed_entries_are_certified_and_no_slower_than_when_each_entry_was_a_separate_call():
    """169 fixed chunks (panda and ur5, noisy / misaligned) whose start is not controllable and
    whose nominal timing exceeds the limits: the certification loop now enters slower itself,
    keeping its grid and rows, where each entry tried was a separate certification from the
    original grid. Every chunk is still a certified slowed entry; durations moved by at most
    0.1 % (different grids and rows), and more chunks got shorter than longer."""
    from racecli.core import RetimeSettings
    from racecli.robots import Robot

    doc = json.loads((Path(__file__).parent / "data" / "slowed_entries_before_one_loop.json").read_text())
    models = {name: Robot.load(name) for name in ("panda", "ur5")}
    shorter = longer = 0
    for c in doc["chunks"]:
        robot = models[c["robot"]]
        res = retime_chunk(robot, *policy_chunk(np.random.default_rng(c["seed"]), c["robot"], c["kind"], L=c["L"]),
                           RetimeSettings())
        assert res.status == "fallback" and "entered at" in res.reason, (c, res.reason)
        assert res.ratios.max <= 1 + 1e-4, c
        assert verify_trajectory(robot, res).max_ratio <= 1.0 + 1e-3, c
        assert abs(res.duration / c["duration"] - 1) <= 1e-3, (c, res.duration)
        shorter += res.duration < c["duration"] * (1 - 1e-9)
        longer += res.duration > c["duration"] * (1 + 1e-9)
    assert len(doc["chunks"]) >= 150 and shorter > longer


@pytest.mark.parametrize("solver", ["fast", "toppra"])
def test_end_at_rest_plans_stop_at_the_last_waypoint_within_the_limits(robots, solver):
    """``RetimeSettings(end_at_rest=True)``: the certified plan ends with zero velocity at the last
    waypoint, passes the independent verifier, is no faster than the free-end plan, and both
    solvers give the same duration."""
    from racecli.core.solvers import RetimeSettings

    robot = robots("panda")
    durations = {}
    for seed in range(4):
        w, q0, qd0, dt = smooth_chunk(np.random.default_rng(20 + seed), "panda", L=16)
        free = retime_chunk(robot, w, q0, qd0, dt, RetimeSettings(solver))
        rest = retime_chunk(robot, w, q0, qd0, dt, RetimeSettings(solver, end_at_rest=True))
        assert rest.ok, rest.reason
        q_end, qd_end, _ = rest.sample(np.array([rest.duration]))
        np.testing.assert_allclose(q_end[0], w[-1], atol=1e-9)
        assert np.max(np.abs(qd_end[0])) < 1e-6
        assert verify_trajectory(robot, rest).max_ratio <= 1.0 + 1e-3
        assert rest.duration >= free.duration - 1e-9
        durations[seed] = rest.duration
    other = "toppra" if solver == "fast" else "fast"
    for seed, d in durations.items():
        w, q0, qd0, dt = smooth_chunk(np.random.default_rng(20 + seed), "panda", L=16)
        assert retime_chunk(robot, w, q0, qd0, dt, RetimeSettings(other, end_at_rest=True)).duration == pytest.approx(d, rel=1e-6)
