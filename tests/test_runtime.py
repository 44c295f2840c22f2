"""Executors (the runtime a control loop uses): timing, discard, fallback replanning, Best-of-N."""

import numpy as np
import pytest
from conftest import HOME, smooth_chunk

from racecli.errors import InputError, UnknownNameError
from racecli.runtime.executors import DEFERRED, EXECUTED, PLAN_HISTORY, REFUSED, PolicyChunk, make_executor, parse_method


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
    ex.on_chunk(PolicyChunk(w, np.ones(8), 0.0, 0.0), w[0], np.zeros(3))
    assert ex.setpoint(0.0, None, None).index == 0
    assert ex.setpoint(0.026, None, None).index == 1  # 25 ms per waypoint at 2x
    assert ex.setpoint(0.19, None, None).index == 7
    assert ex.setpoint(5.0, None, None).index == 7  # holds the last one
    assert not ex.wants_inference(0.1, False) and ex.wants_inference(0.2, False)


def test_async_discards_stale_actions():
    w = np.arange(8.0)[:, None]
    ex = make_executor("action-ff-async@1", dt=0.05)
    ex.on_chunk(PolicyChunk(w, None, t_obs=0.0, t_ready=0.1), w[0], None)
    assert ex.setpoint(0.1, None, None).index == 2  # 0.1 s of delay at 20 Hz: two actions passed
    assert ex.wants_inference(0.1, False) and not ex.wants_inference(0.1, True)


def test_race_plan_starts_at_reference_and_continues_smoothly(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=8)
    ex = make_executor("race", dt=dt, robot=robot)
    ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, qd0)
    assert ex.plan.ok and ex.plan.duration < 8 * dt
    sp = ex.setpoint(0.0, q0, qd0)
    np.testing.assert_allclose(sp.q, q0, atol=1e-9)
    np.testing.assert_allclose(sp.qd, qd0, atol=1e-9)
    # the next chunk takes over from the running plan's reference state, not the (lagging) measurement
    t = 0.5 * ex.plan.duration
    ref = ex.setpoint(t, None, None)
    w2 = ref.q + (w - w[0]) * 0.5
    lagging_q = ref.q - 0.05
    ex.on_chunk(PolicyChunk(w2, np.zeros(8), t, t), lagging_q, np.zeros(7))
    np.testing.assert_allclose(ex.plan.path.q0, ref.q, atol=1e-9)
    np.testing.assert_allclose(ex.plan.path.qd0, ref.qd, atol=1e-9)


def test_race_refused_chunk_leaves_the_running_plan(robots):
    """``accept`` sees the new plan before anything is taken: a refused chunk changes nothing, also
    once the plan history is full."""
    robot = robots("panda")
    rng = np.random.default_rng(3)
    w, q0, qd0, dt = smooth_chunk(rng, "panda", L=8)
    ex = make_executor("race-async", dt=dt, robot=robot)
    seen = []
    for _ in range(PLAN_HISTORY + 2):  # fill the history
        assert ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, qd0, accept=lambda p: seen.append(p) or True) == EXECUTED
    assert seen[-1] is ex.plan and len(ex.plans) == PLAN_HISTORY
    state = (ex.plan, ex.chunk, ex.t_start, ex.plan_offset, ex.t_handover, ex.chunk_id, ex.replan_at, list(ex.plans))
    t = 0.5 * ex.plan.duration
    w2 = ex.setpoint(t, None, None).q + (w - w[0]) * 0.5
    assert ex.on_chunk(PolicyChunk(w2, np.zeros(8), t, t), q0, qd0, accept=lambda p: False) == REFUSED
    assert (ex.plan, ex.chunk, ex.t_start, ex.plan_offset, ex.t_handover, ex.chunk_id, ex.replan_at, list(ex.plans)) == state


def test_race_async_counts_stale_waypoints_by_the_running_plans_progress(robots):
    """With asynchronous inference the waypoints the reference passed while the chunk was being
    inferred are dropped: by the running plans' progress along their paths (a plan at 2x passes
    twice as many as the nominal pace would), none before the first plan (the arm holds)."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(7), "panda", L=8)
    ex = make_executor("race-async", dt=dt, robot=robot)
    ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.1), q0, qd0)
    assert ex.plan_offset == 0
    plan = ex.plan
    assert plan.ok and plan.speedup > 1.5
    t_obs, t_ready = 0.12, 0.22  # 0.1 s of inference, inside the first plan
    s = plan.timing.evaluate(np.array([t_obs - 0.1, t_ready - 0.1]))[0]
    progress = float(s[1] - s[0])
    assert ex._progress(t_obs, t_ready) == pytest.approx(progress)
    q_ref = ex.setpoint(t_ready, None, None).q
    ex.on_chunk(PolicyChunk(q_ref + (w - w[0]) * 0.3, np.zeros(8), t_obs, t_ready), None, None)
    assert ex.plan_offset == int(np.floor(progress / dt + 1e-9)) > int(np.floor(0.1 / dt))


def test_race_async_request_lead_asks_late_unless_the_plan_is_a_fallback(robots):
    """``request_lead`` (the paper's real-world scheduling): the next chunk is asked for once the
    running one has that long to go before it hands over; without it, at once; a fallback plan
    is replaced at once either way."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(7), "panda", L=8)
    ex = make_executor("race-async", dt=dt, robot=robot)
    assert ex.wants_inference(0.0, False)  # nothing runs yet
    ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, qd0)
    assert ex.plan.ok and ex.wants_inference(0.0, False)
    ex.request_lead = 0.05
    end = ex.t_start + ex.t_handover
    assert not ex.wants_inference(end - 0.06, False) and ex.wants_inference(end - 0.05, False)
    assert not ex.wants_inference(end, True)  # (one inference at a time)
    fb = make_executor("race-async", dt=dt, robot=robot)
    fb.request_lead = 0.05
    fb.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, robot.velocity_limit * 2)  # uncontrollable: a fallback
    assert not fb.plan.ok and fb.wants_inference(0.0, False)


def test_race_fallback_replans_after_next_waypoint(robots):
    robot = robots("panda")
    q0 = HOME["panda"]
    w = q0 + np.linspace(0.05, 0.4, 8)[:, None] * np.ones((1, 7))
    ex = make_executor("race", dt=0.05, robot=robot)
    ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, robot.velocity_limit * 2)  # far too fast: uncontrollable
    assert not ex.plan.ok
    assert not ex.wants_inference(0.049, False) and ex.wants_inference(0.05, False)


def test_race_async_best_of_n_picks_the_smooth_candidate(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(2), "panda", L=8)
    jag = w + 0.05 * np.sin(np.arange(8) * 2.0)[:, None]
    ex = make_executor("race-async", dt=dt, robot=robot)
    ex.on_chunk(PolicyChunk(jag, np.zeros(8), 0.0, 0.0, candidates=np.stack([jag, w]), gripper_candidates=np.zeros((2, 8))), q0, qd0)
    assert ex.selected == 1
    np.testing.assert_allclose(ex.chunk.waypoints, w)


def test_synchronous_race_hands_over_at_the_plan_end_with_its_velocity(robots):
    """The next chunk starts where the running plan ends, at its end velocity, even when the
    control tick that asks for it comes a little later (no restart from rest)."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(3), "panda", L=8)
    ex = make_executor("race", dt=dt, robot=robot)
    ex.on_chunk(PolicyChunk(w, np.zeros(8), 0.0, 0.0), q0, qd0)
    first = ex.plan
    assert first.ok
    t_end = first.duration
    q_end, qd_end, _ = first.sample(np.array([t_end]))
    assert np.linalg.norm(qd_end[0]) > 1e-3  # still moving at its end
    tick = t_end + 0.004  # the control loop's next tick
    assert ex.wants_inference(tick, False)
    w2 = q_end[0] + (w - q0)
    ex.on_chunk(PolicyChunk(w2, np.zeros(8), tick, tick), q_end[0], np.zeros(7))
    assert ex.t_start == pytest.approx(t_end)
    np.testing.assert_allclose(ex.plan.path.q0, q_end[0], atol=1e-9)
    np.testing.assert_allclose(ex.plan.path.qd0, qd_end[0], atol=1e-9)
    sp = ex.setpoint(tick, None, None)  # the reference is continuous across the hand-over
    q_tick, _, _ = first.sample(np.array([t_end]))
    assert np.linalg.norm(sp.q - q_tick[0]) < 0.004 * 2 * np.linalg.norm(qd_end[0]) + 1e-6


def test_race_look_ahead_hands_over_at_the_chunks_last_waypoint(robots):
    """With look-ahead the plan covers the chunk and the next predicted states; the chunk hands
    over when the plan passes its last executed waypoint, at speed, and the next chunk starts at
    that path speed."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(4), "panda", L=15, speed=0.2, wiggle=0.02)
    ex = make_executor("race", dt=dt, robot=robot, lookahead=7)
    ex.on_chunk(PolicyChunk(w[:8], np.zeros(8), 0.0, 0.0, lookahead=w[8:]), q0, qd0)
    plan = ex.plan
    assert plan.ok and plan.path.n_waypoints == 15
    t_h = ex.remaining(0.0)
    assert 0 < t_h < plan.duration
    s_h, sd_h, _ = plan.timing.evaluate(np.array([t_h]))
    assert s_h[0] == pytest.approx(8 * dt, abs=1e-9)
    assert sd_h[0] > 1.0  # not slowed to the nominal pace at the hand-over
    q_h, qd_h, _ = plan.sample(np.array([t_h]))
    # the next chunk continues the path (the policy's prediction was right)
    ex.on_chunk(PolicyChunk(w[8:15], np.zeros(7), t_h, t_h), q_h[0], qd_h[0])
    assert ex.plan.ok, ex.plan.reason
    assert ex.plan.timing.sd[0] == pytest.approx(sd_h[0])
    _, qd_new, _ = ex.plan.sample(np.array([0.0]))
    np.testing.assert_allclose(qd_new[0], qd_h[0], atol=1e-9)


def test_race_look_ahead_declines_an_uncontrollable_chunk_and_goes_on(robots):
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(4), "panda", L=15, speed=0.2, wiggle=0.02)
    ex = make_executor("race", dt=dt, robot=robot, lookahead=7)
    ex.on_chunk(PolicyChunk(w[:8], np.zeros(8), 0.0, 0.0, lookahead=w[8:]), q0, qd0)
    plan, t_h = ex.plan, ex.remaining(0.0)
    q_h, _, _ = plan.sample(np.array([t_h]))
    back = q_h[0] - np.outer(np.linspace(0.01, 0.3, 8), np.ones(7))  # reverses at once, at speed
    assert ex.on_chunk(PolicyChunk(back, np.zeros(8), t_h, t_h), q_h[0], np.zeros(7)) == DEFERRED
    assert ex.deferred == 1
    assert ex.plan is plan and ex.chunk_id == 0
    s_next = float(plan.timing.evaluate(np.array([t_h + ex.remaining(t_h)]))[0][0])
    assert s_next == pytest.approx(9 * dt, abs=1e-9)  # asks again at the next waypoint
    for bad in (-1, 2.5, "7"):
        with pytest.raises(InputError, match="lookahead"):
            make_executor("race", dt=dt, robot=robot, lookahead=bad)


def test_race_keeps_a_bounded_plan_history(robots):
    """A real control loop runs one executor for hours: only the recent plans are kept."""
    from racecli.runtime.executors import PLAN_HISTORY

    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(8), "panda", L=4)
    ex = make_executor("race", dt=dt, robot=robot)
    for k in range(PLAN_HISTORY + 20):
        ex.on_chunk(PolicyChunk(w, np.zeros(4), float(k), float(k)), q0, qd0)
    assert len(ex.plans) == PLAN_HISTORY and ex.plans[-1][2] is ex.plan and ex.chunk_id == PLAN_HISTORY + 19


def test_race_async_decided_ahead_changes_nothing_until_applied_and_then_continues_the_reference(robots):
    """``decide`` plans a take-over at a future time without touching the executor (a control loop
    plans in another thread while it goes on sampling the running plan); ``apply`` then carries it
    out as ``on_chunk`` would: the new plan starts from where the running one is at the take-over
    time, with its velocity, so the setpoints before and after it are one continuous reference.
    A decision made on another running plan is refused."""
    robot = robots("panda")
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(11), "panda", L=24, speed=0.1)
    ex = make_executor("race-async", dt=dt, robot=robot, lookahead=4)
    ex.on_chunk(PolicyChunk(w[:8], np.zeros(8), 0.0, 0.0, lookahead=w[8:]), q0, qd0)
    plan = ex.plan
    t_switch = 0.45 * plan.duration  # the take-over time the chunk is planned for, ahead of now
    q_s = ex.setpoint(t_switch, None, None)
    state = (ex.plan, ex.chunk, ex.t_start, ex.plan_offset, ex.t_handover, ex.chunk_id, list(ex.plans), ex.deferred)
    chunk = PolicyChunk(w[:8], np.zeros(8), 0.0, t_switch, lookahead=w[8:])  # the policy predicts the same motion
    d = ex.decide(chunk, None, None)
    assert (ex.plan, ex.chunk, ex.t_start, ex.plan_offset, ex.t_handover, ex.chunk_id, list(ex.plans), ex.deferred) == state
    assert d.status == EXECUTED and d.t == t_switch and d.running is plan
    # the control loop went on sampling the running plan up to the take-over
    before = ex.setpoint(t_switch - 0.004, None, None)
    assert ex.apply(d) == EXECUTED and ex.plan is d.plan and ex.t_start == t_switch and ex.chunk_id == 1
    start = ex.setpoint(t_switch, None, None)  # (now from the new plan)
    np.testing.assert_allclose(start.q, q_s.q, atol=1e-9)
    np.testing.assert_allclose(start.qd, q_s.qd, atol=1e-6)
    after = ex.setpoint(t_switch + 0.004, None, None)
    assert np.max(np.abs(after.q - before.q)) < 0.01 * np.max(np.abs(q_s.qd)) + 1e-6  # 8 ms at that speed, no jump
    # the same chunk through on_chunk on a twin executor gives the same plan
    twin = make_executor("race-async", dt=dt, robot=robot, lookahead=4)
    twin.on_chunk(PolicyChunk(w[:8], np.zeros(8), 0.0, 0.0, lookahead=w[8:]), q0, qd0)
    twin.on_chunk(chunk, None, None)
    assert twin.plan.duration == pytest.approx(ex.plan.duration, abs=1e-12) and twin.plan_offset == ex.plan_offset
    with pytest.raises(InputError, match="another running plan"):
        ex.apply(d)
