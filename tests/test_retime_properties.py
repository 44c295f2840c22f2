"""Property tests of the retimer (>= 500 random chunks of 8-32 waypoints, panda and ur5)."""

import numpy as np
from conftest import smooth_chunk
from hypothesis import given, settings
from hypothesis import strategies as st

from racecli.core import retime_chunk, verify_trajectory
from racecli.core.retime import nominal_plan

chunks = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**32 - 1),
        "L": st.integers(8, 32),
        "dt": st.sampled_from([0.05, 0.1, 1 / 30]),
        "speed": st.floats(0.0, 1.2),
        "accel": st.floats(0.0, 3.0),
        "wiggle": st.floats(0.0, 0.15),
        "misalign": st.sampled_from([0.0, 0.0, 0.05, 0.3]),
        "at_rest": st.booleans(),
        "margin": st.sampled_from([0.9, 0.9, 0.5, 1.0]),
    }
)


def _check(robots, name, p):
    robot = robots(name, p["margin"])
    rng = np.random.default_rng(p["seed"])
    w, q0, qd0, dt = smooth_chunk(
        rng, name, p["L"], p["dt"], p["speed"], p["accel"], p["wiggle"], p["misalign"], p["at_rest"]
    )
    res = retime_chunk(robot, w, q0, qd0, dt)
    assert res.status in ("ok", "fallback")
    assert res.nominal_duration == np.float64(p["L"] * dt) or abs(res.nominal_duration - p["L"] * dt) < 1e-12
    slowed = res.status == "fallback" and "entered at" in res.reason
    # the plan starts at the current state with the current velocity (boundary condition); a slowed
    # entry (the fallback when the nominal timing exceeds the limits) along qd0 at a lower speed
    q, qd, _ = res.sample(np.array([0.0]))
    assert np.max(np.abs(q[0] - q0)) <= 1e-6
    if slowed:
        k = float(qd[0] @ qd0 / max(qd0 @ qd0, 1e-300))
        assert 0.0 <= k < 1.0 and np.max(np.abs(qd[0] - k * qd0)) <= 1e-6
    else:
        assert np.max(np.abs(qd[0] - qd0)) <= 1e-6
    # ... and ends at the chunk's last waypoint
    qe, _, _ = res.sample(np.array([res.duration]))
    assert np.max(np.abs(qe[0] - w[-1])) <= 1e-6
    assert np.all(np.diff(res.times) > 0)
    if res.ok or slowed:  # certified: within the limits times the margin, by the independent verifier
        rep = verify_trajectory(robot, res, hz=1000)
        assert rep.max_ratio <= 1.0 + 1e-3, (rep, res.reason, res.solver_scale)
    if res.ok:
        nominal = nominal_plan(robot, w, q0, qd0, dt)
        if verify_trajectory(robot, nominal, hz=1000).max_ratio <= 1.0:
            assert res.duration <= res.nominal_duration * 1.01
    elif slowed:
        assert verify_trajectory(robot, nominal_plan(robot, w, q0, qd0, dt), hz=1000).max_ratio > 1.0
    else:
        assert res.reason
        assert res.duration == res.nominal_duration
    return res


@settings(max_examples=260)
@given(p=chunks)
def test_panda_random_chunks(robots, p):
    _check(robots, "panda", p)


@settings(max_examples=260)
@given(p=chunks)
def test_ur5_random_chunks(robots, p):
    _check(robots, "ur5", p)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=3, max_size=12), st.floats(0.0, 1.0))
def test_time_at_inverts_the_time_law(sds, frac):
    """Timing.time_at is the inverse of the law: s(time_at(s)) == s, and time_at(s(t)) == t where
    the path moves (zero speed only at the ends)."""
    from racecli.core.retime import Timing

    sd = np.array(sds)
    sd[1:-1] = np.maximum(sd[1:-1], 0.05)
    sd[0] = max(sd[0], 0.05) if sd[1] == 0 else sd[0]
    law = Timing(s=np.linspace(0.0, 0.4, len(sd)), sd=sd)
    s_goal = frac * 0.4
    t = law.time_at(s_goal)
    assert 0.0 <= t <= law.duration + 1e-12
    assert abs(float(law.evaluate(np.array([t]))[0][0]) - s_goal) <= 1e-9
    t_mid = frac * law.duration
    s_mid, sd_mid, _ = law.evaluate(np.array([t_mid]))
    if sd_mid[0] > 1e-3:
        assert abs(law.time_at(float(s_mid[0])) - t_mid) <= 1e-9


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["smooth", "raw", "noisy", "misaligned"]), st.integers(4, 24))
def test_the_check_finds_the_exact_velocity_and_acceleration_maxima(seed, kind, G):
    """dense_ratios' velocity and acceleration ratios are the maxima along the whole time law: never
    below 2000 samples per stage, and above them by no more than the samples' spacing explains."""
    from conftest import policy_chunk

    from racecli.core.path import chunk_path
    from racecli.core.plans import Timing
    from racecli.core.retime import dense_ratios
    from racecli.robots import Robot

    robot = Robot.load("panda")
    rng = np.random.default_rng(seed)
    w, q0, qd0, dt = policy_chunk(rng, "panda", kind, L=int(rng.integers(4, 17)))
    path = chunk_path(w, q0, qd0, dt, robot.nq)
    s = np.sort(np.concatenate([[0.0, path.s_end], rng.uniform(0, path.s_end, G - 2)]))
    timing = Timing(s, rng.uniform(0.2, 3.0, G))
    exact = dense_ratios(robot, path, timing)
    # each stage sampled on its own (both one-sided limits at the gridpoints, where u jumps), the
    # knots inside it included (the acceleration has a kink there: the third derivative jumps)
    frac = np.linspace(0.0, 1.0, 2001)
    ss_, uu_, xx_ = [], [], []
    for i in range(G - 1):
        k = path.knots[(path.knots > s[i]) & (path.knots < s[i + 1])]
        si = np.concatenate([s[i] + (s[i + 1] - s[i]) * frac, k])
        ss_.append(si)
        uu_.append(np.full(len(si), timing.u[i]))
        xx_.append(timing.sd[i] ** 2 + 2.0 * timing.u[i] * (si - s[i]))
    ss, u, X = np.concatenate(ss_), np.concatenate(uu_), np.concatenate(xx_)
    d1, d2 = path(ss, 1), path(ss, 2)
    qd = d1 * np.sqrt(np.maximum(X, 0.0))[:, None]
    qdd = d2 * X[:, None] + d1 * u[:, None]
    sampled_v = float(np.max(np.abs(qd) / robot.velocity_limit))
    sampled_a = float(np.max(np.abs(qdd) / robot.acceleration_limit))
    assert exact.velocity >= sampled_v * (1 - 1e-9) and exact.velocity <= sampled_v * (1 + 1e-4)
    assert exact.acceleration >= sampled_a * (1 - 1e-9) and exact.acceleration <= sampled_a * (1 + 1e-4)
