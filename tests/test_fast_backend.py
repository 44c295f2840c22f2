"""The fast backend against the toppra reference: compiled RNEA, controllable sets, durations."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import CHUNK_KINDS, policy_chunk, smooth_chunk

from racecli.core import RetimeSettings, retime_chunk, verify_trajectory
from racecli.core import retime as R
from racecli.core.fast.backend import chain_for, fast_controllable_sets, fast_forward, fast_problem
from racecli.core.fast.spline_maps import curvature_form, spline_maps
from racecli.core.path import chunk_path, curvature_integral


@pytest.mark.parametrize("name", ["panda", "ur5", "so101", "robosuite_panda"])
def test_compiled_rnea_matches_pinocchio(robots, name):
    r = robots(name)
    chain = chain_for(r)
    assert chain is not None
    rng = np.random.default_rng(7)
    q, qd, qdd = rng.uniform(-3, 3, (3, 200, r.nq))
    tau = chain.torques(q, qd, qdd)
    for k in range(200):
        np.testing.assert_allclose(tau[k], pin.rnea(r.model, r.data, q[k], qd[k], qdd[k]), rtol=0, atol=1e-10)


def test_spline_maps_reproduce_the_path():
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=16)
    path = chunk_path(w, q0, qd0, dt)
    m = spline_maps(16, dt, 49)
    Y = np.vstack([q0, w, qd0])
    for E, order in ((m.E0, 0), (m.E1, 1), (m.E2, 2)):
        np.testing.assert_allclose(E @ Y, path(m.grid, order), atol=1e-10)
    for e in (3, 15):
        Q = curvature_form(16, dt, e)
        assert np.einsum("kj,kl,lj->", Y, Q, Y) == pytest.approx(curvature_integral(path, path.knots[e + 1]), rel=1e-9)


def test_agreement_with_toppra_on_2000_random_chunks(robots):
    """Same verdict, K0 and duration within 1e-6 relative (L in 8/16/32, G in 20/50/100,
    torque-binding limits included via margin 0.3 cases)."""
    n = agree = 0
    toppra_stage0_nan = 0
    worst = 0.0
    for name in ("panda", "ur5"):
        for seed in range(1000):
            rng = np.random.default_rng(seed)
            margin = 0.3 if seed % 5 == 0 else 0.9  # low margin: torque limits bind
            r = robots(name, margin)
            L = (8, 16, 32)[seed % 3]
            G = (20, 50, 100)[(seed // 3) % 3]
            w, q0, qd0, dt = smooth_chunk(rng, name, L=L, speed=rng.uniform(0, 1.5), accel=rng.uniform(0, 4),
                                          wiggle=rng.uniform(0, 0.15), misalign=(0, 0.1, 0.4)[seed % 3], at_rest=seed % 7 == 0)
            path = chunk_path(w, q0, qd0, dt, r.nq)
            grid = np.linspace(0, path.s_end, G)
            inst = R._instance(r, path, grid)
            K_ref = R.controllable_sets(inst, 0.0, 1.0)
            _, prob = fast_problem(r, chain_for(r), path, G)
            K = fast_controllable_sets(prob)
            n += 1
            ref_bad, bad = np.isnan(K_ref).any(), np.isnan(K).any()
            if ref_bad and not bad and np.isnan(K_ref[0]).any() and not np.isnan(K_ref[1:]).any():
                # toppra's Seidel LP fails at stage 0 when every stage-0 row has a = 0 (at-rest start);
                # the fast set is right there: the plan it gives passes the independent verifier
                toppra_stage0_nan += 1
                res = retime_chunk(r, w, q0, qd0, dt, RetimeSettings(gridpoints=G))
                assert not res.ok or verify_trajectory(r, res).max_ratio <= 1 + 1e-3
                continue
            assert ref_bad == bad, (name, seed)
            if bad:
                agree += 1
                continue
            rel = np.abs(K[0] - K_ref[0]).max() / max(1.0, np.abs(K_ref[0]).max())
            x0 = 0.0 if np.abs(qd0).max() <= R.AT_REST_VELOCITY else 1.0
            if K_ref[0, 0] - 1e-9 <= x0 <= K_ref[0, 1] + 1e-9:
                xs_ref, xs = R.forward_pass(inst, K_ref, x0), fast_forward(prob, K, x0)
                assert np.isnan(xs_ref).any() == np.isnan(xs).any(), (name, seed)
                if not np.isnan(xs).any():
                    d_ref = R.Timing(grid, np.sqrt(xs_ref)).duration
                    d = R.Timing(grid, np.sqrt(np.maximum(xs, 0))).duration
                    rel = max(rel, abs(d - d_ref) / d_ref)
            worst = max(worst, rel)
            assert rel <= 1e-6, (name, seed, rel)
            agree += 1
    assert n == 2000 and agree + toppra_stage0_nan == n
    assert toppra_stage0_nan <= 0.01 * n


def test_fast_and_toppra_backends_give_the_same_plan(robots):
    r = robots("panda")
    for seed in range(20):
        w, q0, qd0, dt = smooth_chunk(np.random.default_rng(seed), "panda", L=16)
        a = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("fast"))
        b = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("toppra"))
        assert a.status == b.status
        assert a.duration == pytest.approx(b.duration, rel=1e-5)
    for kind in CHUNK_KINDS:  # chunks that need cuts and refined stages: the same loop, the same plans
        for seed in range(3):
            w, q0, qd0, dt = policy_chunk(np.random.default_rng(seed), "panda", kind, L=16)
            a = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("fast"))
            b = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("toppra"))
            assert (a.status, a.gridpoints, a.rows_added) == (b.status, b.gridpoints, b.rows_added), (kind, seed)
            assert a.duration == pytest.approx(b.duration, rel=1e-6)
    # slowed entries (start not controllable, nominal timing over the limits): the same entry, grid, rows and plan
    for kind, L, seed in (("noisy", 8, 5001), ("noisy", 16, 3), ("misaligned", 16, 5003), ("misaligned", 32, 5010)):
        w, q0, qd0, dt = policy_chunk(np.random.default_rng(seed), "panda", kind, L=L)
        a = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("fast"))
        b = retime_chunk(r, w, q0, qd0, dt, RetimeSettings("toppra"))
        assert "entered at" in a.reason and a.reason == b.reason, (a.reason, b.reason)
        assert (a.status, a.gridpoints, a.rows_added) == (b.status, b.gridpoints, b.rows_added), (kind, seed)
        assert a.duration == pytest.approx(b.duration, rel=1e-6)
    with pytest.raises(Exception, match="toppra"):
        retime_chunk(r, w, q0, qd0, dt, RetimeSettings("cuda"))


def test_refining_the_grid_in_place_gives_the_problem_a_full_build_gives(robots):
    """fast.certify._refine_problem (split stages built afresh, the rest kept, rows of the new cuts
    added) against _problem on the refined grid: the same lines per stage (as sets), line counts,
    x boxes, stage widths and torque coefficients at the gridpoints."""
    from racecli.core import certification as C
    from racecli.core.fast import certify as FC
    from racecli.core.fast.backend import _limits, y_matrix
    from racecli.core.fast.spline_maps import spline_maps

    r = robots("panda")
    chain, m = chain_for(r), C.METHOD
    vlim, alim, tlim = _limits(r, (1.0, 1.0, 1.0))
    rng = np.random.default_rng(5)
    for kind in CHUNK_KINDS:
        for L in (8, 32):
            path = chunk_path(*policy_chunk(np.random.default_rng(L), "panda", kind, L=L), r.nq)
            maps = spline_maps(path.n_waypoints, path.dt, 41)
            coef = np.empty((4, path.n_waypoints, r.nq))
            FC.path_coefficients(maps.coef, y_matrix(path), coef)
            cuts = np.empty((30, FC.CUT_FIELDS))
            for k in range(30):  # cuts of every kind at random places, 20 already rows, 10 new
                s, j = rng.uniform(0, path.s_end), int(rng.integers(0, r.nq))
                FC._cut(cuts, k, s, False, int(rng.integers(0, 3)), j, *FC._derivatives(coef, path.dt, s, j), rng.normal(), 5.0)
            T, _, CL, CU, S, cnt, box, _ = FC._problem(coef, path.dt, maps.grid, m.torque_points, chain.args, vlim, alim,
                                                       tlim, m.room, cuts, 20)
            worst = rng.uniform(0.9, 1.02, 40)
            grid, Tn, have, deltas, CLn, CUn, Sn, cntn, boxn, fits, pos, top = FC._refine_problem(
                coef, path.dt, maps.grid, worst, 1.005, m.torque_points, chain.args, vlim, alim, tlim, cuts, 30, 20, T,
                np.zeros(40, dtype=bool), CL, CU, S, cnt, box)
            assert fits and len(grid) == 41 + int(np.sum(worst > 1.005)) and not have.any()
            ref = FC._problem(coef, path.dt, grid, m.torque_points, chain.args, vlim, alim, tlim, m.room, cuts, 30)
            np.testing.assert_array_equal(cntn, ref[5])
            np.testing.assert_array_equal(boxn, ref[6])
            np.testing.assert_array_equal(deltas, ref[1])
            np.testing.assert_allclose(Tn[:, :, ::m.torque_points], ref[0][:, :, ::m.torque_points], rtol=1e-13, atol=1e-13)
            for i in range(len(grid)):
                got = sorted(zip(CLn[i, :cntn[i]], CUn[i, :cntn[i]], Sn[i, :cntn[i]]))
                want = sorted(zip(ref[2][i, :ref[5][i]], ref[3][i, :ref[5][i]], ref[4][i, :ref[5][i]]))
                assert got == want, (kind, L, i)


def test_a_check_that_skips_unchanged_stages_gives_the_full_checks_answer(robots):
    """fast.certify.check_plan with ``skip``: a stage marked is not checked again and its ratios
    come from ``stage_r`` of an earlier check of the same law; ratios, worst per stage and cuts
    equal those of a full check."""
    from racecli.core import certification as C
    from racecli.core.fast import certify as FC

    r = robots("panda")
    for kind in CHUNK_KINDS:
        w, q0, qd0, dt = policy_chunk(np.random.default_rng(11), "panda", kind, L=16)
        path = chunk_path(w, q0, qd0, dt, r.nq)
        grid = np.linspace(0.0, path.s_end, 50)
        tim = R.Timing(grid, np.ones(50))  # the nominal timing
        T = np.ascontiguousarray(_fine_torque(r, path, tim))
        have = np.ones(49, dtype=bool)
        base = (np.ascontiguousarray(path.spline.c), float(dt), np.asarray(tim.s, float), np.asarray(tim.sd, float),
                np.asarray(tim.u, float), C.METHOD.torque_points, T[0], T[1], T[2], have, r.velocity_limit,
                r.acceleration_limit, r.effort_limit)
        worst0 = np.empty(49)
        FC.check_plan(*base, np.inf, 0.0, np.empty((1, FC.CUT_FIELDS)), 0, worst0, np.zeros(49, dtype=bool),
                      np.empty((49, 3)))
        above = float(np.median(worst0))  # cuts wherever a stage is above the median
        full_cuts, full_worst, stage_r = np.empty((4096, FC.CUT_FIELDS)), np.empty(49), np.empty((49, 3))
        full = FC.check_plan(*base, above, 0.0, full_cuts, 4096, full_worst, np.zeros(49, dtype=bool), stage_r)
        skip = full_worst <= above  # the stages that gave no cuts
        cuts, worst = np.empty((4096, FC.CUT_FIELDS)), np.empty(49)
        part = FC.check_plan(*base, above, 0.0, cuts, 4096, worst, skip, stage_r.copy())
        assert skip.any() and not skip.all() and full[3] > 0 and part[:3] == full[:3]
        np.testing.assert_array_equal(worst, full_worst)
        np.testing.assert_array_equal(cuts[:part[3]], full_cuts[:full[3]])


def _fine_torque(robot, path, timing):
    from racecli.core import certification as C
    from racecli.core.fast.backend import fast_torque_coefficients

    return fast_torque_coefficients(chain_for(robot), path, C.fine_points(timing.s, C.METHOD.torque_points))
