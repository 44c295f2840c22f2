"""race's robot client against lerobot's own RobotClient on the simulated SO-101, same policy,
same lerobot PolicyServer, same seeded start poses. Writes comparison.json (this script's own
summary, not a `race report` input) and README.md; resumable: finished episodes are kept in
episodes.jsonl.

    .venv/bin/python scripts/so101_compare.py --policy DIR --episodes 30 --out docs/results/so101/RUN

Each episode runs in real time (the simulated arm follows the wall clock) until success or
``--limit`` seconds. Metrics come from the simulator's own record of every 2 ms physics step:
time to success (simulator time); limits against the so101 profile's unscaled limits, of the
executed motion (joint velocity and servo torque every step, acceleration as the mean over
200 ms; over 10 ms too, reported only) and of the goal stream the client sent (velocity and
acceleration as means over 100 ms of the held goal, reported only: with race's servo
feed-forward the goal leads the arm by design); jerk around chunk seams (third differences of
the joint positions at 100 Hz, within 0.1 s of each seam); and race's planning time per chunk.
An episode has a violation when the executed velocity, acceleration or torque passes its limit.
``--trace DIR`` also keeps, per race episode, the simulator's record of every physics step, every
goal it received and every torque-guard call (``DIR/<method>-<seed>.npz``), for analysis.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
LEROBOT_METHODS = ("lerobot-weighted_average", "lerobot-latest_only")


def commanded(sim, t_end, window=0.1):
    """Velocity and acceleration of the goal stream a client sent, as means over ``window``
    seconds of the held goal (sampled every 10 ms): robust to the jitter of a client's ticks,
    which a per-command difference turns into spurious speed."""
    t, g = sim.commands()
    if len(t) < 2 or t_end <= t[0] + 2 * window:
        return np.zeros((0, 5)), np.zeros((0, 5))
    grid = np.arange(t[0], t_end, 0.01)
    held = g[np.searchsorted(t, grid, side="right") - 1]
    k = int(round(window / 0.01))
    v = (held[k:] - held[:-k]) / window
    a = (v[k:] - v[:-k]) / window
    return v, a


def metrics(sim, success_time, seams, limit_s) -> dict:
    from racecli.robots import Robot

    lim = Robot.load("so101", margin=1.0).limits
    tr = sim.trajectory()
    t_end = success_time if success_time is not None else limit_s
    keep = tr.t <= t_end
    t, q, qd, tau = tr.t[keep], tr.q[keep], tr.qd[keep], tr.tau[keep]
    # 100 Hz resampling (every 5th physics step)
    q100, qd100, t100 = q[::5], qd[::5], t[::5]
    acc = np.diff(qd100, axis=0) / 0.01
    # executed acceleration as the mean over 200 ms (the change of the measured velocity across
    # 20 samples of 10 ms), which leaves out a servo's millisecond transients
    k = 10
    acc_w = (qd100[2 * k:] - qd100[:-2 * k]) / (2 * k * 0.01) if len(qd100) > 2 * k else np.zeros((0, 5))
    jerk = np.diff(q100, n=3, axis=0) / 0.01**3
    v_ratio = float(np.max(np.abs(qd) / lim.velocity)) if len(qd) else 0.0
    a_ratio = float(np.max(np.abs(acc_w) / lim.acceleration)) if len(acc_w) else 0.0
    a10_ratio = float(np.max(np.abs(acc) / lim.acceleration)) if len(acc) else 0.0
    t_ratio = float(np.max(np.abs(tau) / lim.effort)) if len(tau) else 0.0
    cv, ca = commanded(sim, t_end)
    cv_ratio = float(np.max(np.abs(cv) / lim.velocity)) if len(cv) else 0.0
    ca_ratio = float(np.max(np.abs(ca) / lim.acceleration)) if len(ca) else 0.0
    seam_jerk = []
    for s in seams:
        w = (t100[3:] > s - 0.1) & (t100[3:] < s + 0.1)
        if w.any():
            seam_jerk.append(float(np.max(np.abs(jerk[w[: len(jerk)]]))))
    return {"velocity_ratio": v_ratio, "acceleration_ratio": a_ratio, "acceleration_10ms_ratio": a10_ratio,
            "torque_ratio": t_ratio, "commanded_velocity_ratio": cv_ratio, "commanded_acceleration_ratio": ca_ratio,
            # the arm's own motion: what the limits protect (a goal stream with feed-forward is no motion)
            "violation": bool(max(v_ratio, a_ratio, t_ratio) > 1.0),
            "velocity_violation_s": float(np.sum(np.any(np.abs(qd) > lim.velocity, axis=1)) * 0.002),
            "torque_violation_s": float(np.sum(np.any(np.abs(tau) > lim.effort, axis=1)) * 0.002),
            "seam_jerk": float(np.mean(seam_jerk)) if seam_jerk else None,
            "jerk_p95": float(np.percentile(np.abs(jerk), 95)) if len(jerk) else None,
            **worst_torque(sim, t, tau, qd, lim.effort)}


def worst_torque(sim, t, tau, qd, effort) -> dict:
    """Where the largest torque ratio was: simulator time, joint, the joint's velocity there, how
    long before it the last goal arrived, and the gap between that goal and the one before it
    (a late tick shows as a gap well over 10 ms)."""
    if not len(tau):
        return {}
    k, j = np.unravel_index(int(np.argmax(np.abs(tau) / effort)), tau.shape)
    tc, _ = sim.commands()
    i = int(np.searchsorted(tc, t[k], side="right")) - 1
    return {"torque_peak_t": float(t[k]), "torque_peak_joint": int(j), "torque_peak_qd": float(qd[k, j]),
            "torque_peak_sign": int(np.sign(tau[k, j])),
            "torque_peak_after_goal_s": float(t[k] - tc[i]) if i >= 0 else None,
            "torque_peak_goal_gap_s": float(tc[i] - tc[i - 1]) if i >= 1 else None}


def progress(sim) -> dict:
    """How far a failed episode got: closest approach to A and B (m), whether it carried."""
    t = sim.task
    return {"closest_a": float(t.closest[0]), "closest_b": float(t.closest[1]), "carried": bool(t.carried),
            "carried_time": t.carried_time}


def run_lerobot(method, seed, port, policy, limit_s, camera_height):
    from lerobot.async_inference.configs import RobotClientConfig
    from lerobot.async_inference.robot_client import RobotClient
    from lerobot_robot_race_sim_so101 import RaceSimSO101Config

    agg = method.split("-", 1)[1]
    cfg = RobotClientConfig(policy_type="act", pretrained_name_or_path=str(policy),
                            robot=RaceSimSO101Config(seed=seed, camera_height=camera_height, id="sim"),
                            actions_per_chunk=8, server_address=f"127.0.0.1:{port}", policy_device="cpu",
                            chunk_size_threshold=0.5, aggregate_fn_name=agg, fps=30, task="")
    client = RobotClient(cfg)
    robot = client.robot
    sim = robot.sim
    seams = []
    orig = client._aggregate_action_queues

    def aggregate(actions, fn=None):  # instrumentation only: when each chunk is merged into the queue
        seams.append(time.perf_counter() - robot._t0)
        return orig(actions, fn)

    client._aggregate_action_queues = aggregate
    if not client.start():
        raise RuntimeError("lerobot's client could not start")
    robot.reset(seed)  # the clock starts now, as for race's client
    rx = threading.Thread(target=client.receive_actions, daemon=True)
    ctl = threading.Thread(target=client.control_loop, kwargs={"task": ""}, daemon=True)
    rx.start()
    ctl.start()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s and not sim.task.success:
        time.sleep(0.02)
    client.shutdown_event.set()
    ctl.join(5)
    rx.join(5)
    success_time = sim.task.success_time
    m = metrics(sim, success_time, seams, limit_s)
    client.stop()
    return {"success": success_time is not None, "time": success_time, **m, **progress(sim),
            "chunks": len(seams), "plan_ms": None}


GUARD_CALLS: list | None = None  # with --trace: each torque-guard call of the running episode
PLANS: list | None = None  # with --trace: each chunk the running episode offered its executor


def trace_guard() -> None:
    """Instrumentation only (--trace): record each call of race's torque guard (when, on the
    simulator's clock, what it was given and what it returned)."""
    from racecli.robot_client.loop import ClientRun

    guard = ClientRun._guard

    def traced(self, goal, q, qd, hold):
        out = guard(self, goal, q, qd, hold)
        if GUARD_CALLS is not None:
            GUARD_CALLS.append(np.concatenate([[time.perf_counter() - self.robot._t0, hold], goal, q, qd, out]))
        return out

    ClientRun._guard = traced
    from racecli.core.retime import FALLBACK_KINDS

    kinds = ("",) + FALLBACK_KINDS  # (0: an "ok" plan)

    def traced_taking(take, when):
        """A ClientRun method that takes up a chunk, recording each chunk and its plan."""

        def traced(self, chunk, *args):
            before = self.report.executed
            out = take(self, chunk, *args)
            if PLANS is not None:
                plan = self.ex.last_plan if self.report.executed > before else None
                kind = plan.fallback_kind if plan is not None else ""
                PLANS.append([when(args), chunk.t_obs, float(plan is not None), float(plan.ok) if plan else np.nan,
                              plan.duration if plan else np.nan, plan.nominal_duration if plan else np.nan,
                              float(kinds.index(kind)) if kind in kinds else 9.0,
                              plan.k0[0] if plan else np.nan, plan.k0[1] if plan else np.nan])
            return out

        return traced

    # chunks taken in the control thread (t: the tick), and race-async's planned ahead (t: the take-over)
    ClientRun._take = traced_taking(ClientRun._take, lambda args: args[1])
    ClientRun._apply_ahead = traced_taking(ClientRun._apply_ahead, lambda args: args[1][0].t)


def save_trace(path: Path, sim) -> None:
    tr = sim.trajectory()
    tc, gc = sim.commands()
    np.savez_compressed(path, t=tr.t, q=tr.q, qd=tr.qd, tau=tr.tau, cmd_t=tc, cmd_goal=gc,
                        guard=np.asarray(GUARD_CALLS) if GUARD_CALLS else np.zeros((0, 2)),
                        # (t taken up, t_obs, executed, ok, duration, nominal duration, fallback kind, K0)
                        plans=np.asarray(PLANS) if PLANS else np.zeros((0, 9)))


def run_race(method, seed, port, policy, limit_s, camera_height, robot, extra, trace_dir=None):
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.run import run_robot_client

    global GUARD_CALLS, PLANS
    robot.config.seed = seed
    robot.reset(seed)
    sim = robot.sim
    cfg = RobotClientConfig(robot="race_sim_so101", server=f"127.0.0.1:{port}", policy=Path(policy), method=method,
                            duration=limit_s, **extra)
    GUARD_CALLS = [] if trace_dir is not None else None
    PLANS = [] if trace_dir is not None else None
    report, _ = run_robot_client(cfg, robot=robot, until=lambda: sim.task.success)
    if trace_dir is not None:
        save_trace(Path(trace_dir) / f"{method}-{seed}.npz", sim)
    st = sim.task.success_time
    return {"success": st is not None, "time": st, **metrics(sim, st, report.seams, limit_s), **progress(sim), "chunks": report.chunks,
            "refused": report.refused, "refusals": sorted(set(report.refusals))[:5], "clamped": report.clamped, "guarded": report.guarded, "fallbacks": report.fallbacks,
            "late_ticks": report.late_ticks, "ticks": report.ticks, "missed": report.missed,
            "stalls": report.stalls, "paused_s": report.paused_s, "stale_guards": report.stale_guards, "stale_reads": report.stale_reads,
            "plan_ms": float(np.mean(report.plan_ms)) if report.plan_ms else None,
            "plan_ms_p95": float(np.percentile(report.plan_ms, 95)) if report.plan_ms else None}


def wilson(k, n, z=1.96):
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, float(c - h)), min(1.0, float(c + h)))


def summarize(rows, methods):
    out = {}
    for m in methods:
        r = [x for x in rows if x["method"] == m]
        if not r:
            continue
        succ = [x for x in r if x["success"]]
        out[m] = {
            "episodes": len(r), "sr": len(succ) / len(r), "sr_wilson95": wilson(len(succ), len(r)),
            "time_to_success_mean": float(np.mean([x["time"] for x in succ])) if succ else None,
            "episodes_with_violation": sum(x["violation"] for x in r),
            "velocity_ratio_max": max(x["velocity_ratio"] for x in r),
            "acceleration_ratio_max": max(x["acceleration_ratio"] for x in r),
            "torque_ratio_max": max(x["torque_ratio"] for x in r),
            "commanded_velocity_ratio_max": max(x["commanded_velocity_ratio"] for x in r),
            "commanded_acceleration_ratio_max": max(x["commanded_acceleration_ratio"] for x in r),
            "torque_violation_s_mean": float(np.mean([x["torque_violation_s"] for x in r])),
            "seam_jerk_mean": float(np.nanmean([x["seam_jerk"] if x["seam_jerk"] is not None else np.nan for x in r])),
            "plan_ms_mean": (float(np.mean([x["plan_ms"] for x in r if x["plan_ms"] is not None]))
                             if any(x["plan_ms"] is not None for x in r) else None),
            "plan_ms_p95_max": max((x["plan_ms_p95"] for x in r if x.get("plan_ms_p95") is not None), default=None),
            "chunks_per_episode": float(np.mean([x["chunks"] for x in r])),
            "refused": sum(x.get("refused", 0) for x in r),
            "fallback_share": (float(sum(x.get("fallbacks", 0) for x in r) / max(1, sum(x["chunks"] for x in r)))
                               if not m.startswith("lerobot-") else None),
        }
    # paired over the seeds every method solved
    solved = None
    for m in out:
        s = {x["seed"] for x in rows if x["method"] == m and x["success"]}
        solved = s if solved is None else solved & s
    for m in out:
        ts = [x["time"] for x in rows if x["method"] == m and x["seed"] in (solved or set())]
        out[m]["time_paired_mean"] = float(np.mean(ts)) if ts else None
    return out, sorted(solved or [])


def readme(doc) -> str:
    """The run's README: settings and one table."""
    rows = ["| client | SR (95 % CI) | time to success | paired time | violations | exec. v / a / tau | cmd. v / a | seam jerk | plan ms |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for m, r in doc["methods"].items():
        lo, hi = r["sr_wilson95"]

        def f(x, fmt="{:.2f}"):
            return "-" if x is None else fmt.format(x)

        k = round(r["sr"] * r["episodes"])
        rows.append(f"| {m} | {k}/{r['episodes']} = {r['sr']:.2f} ({lo:.2f}-{hi:.2f}) | {f(r['time_to_success_mean'])} s | "
                    f"{f(r['time_paired_mean'])} s | {r['episodes_with_violation']}/{r['episodes']} | "
                    f"{r['velocity_ratio_max']:.2f} / {r['acceleration_ratio_max']:.2f} / {r['torque_ratio_max']:.2f} | "
                    f"{r['commanded_velocity_ratio_max']:.2f} / {r['commanded_acceleration_ratio_max']:.2f} | "
                    f"{f(r['seam_jerk_mean'], '{:.0f}')} | {f(r['plan_ms_mean'])} |")
    c = doc["config"]
    return "\n".join([
        f"# so101-transfer: race robot-client against lerobot's RobotClient ({doc['date']})", "",
        f"Up to {c['episodes']} episodes per client (start-pose seeds {c['seed0']}-{c['seed0'] + c['episodes'] - 1}), "
        f"each until success or {c['limit_s']:.0f} s, in real time on `race_sim_so101` (camera {c['camera_height']} px), "
        f"one lerobot `PolicyServer`, policy `{doc['inputs']['policy']}`. Made by `scripts/so101_compare.py`; "
        "every episode is in `episodes.jsonl`, the summary in `comparison.json`.", "",
        "Ratios are the largest over all episodes, against the `so101` profile's unscaled limits. "
        "*exec.*: the simulated arm's joint velocity (every 2 ms), acceleration (means over 200 ms) and servo torque "
        "(every 2 ms); *cmd.*: the goal stream the client sent (means over 100 ms; with race's servo feed-forward the "
        "goal leads the arm by design, so these are reported, not counted). *violations*: episodes where an executed "
        "ratio passed 1. *paired time*: mean time to "
        f"success over the {len(doc['paired_seeds'])} seeds every client solved. *seam jerk*: mean over seams of the "
        "largest joint jerk (rad/s^3, 100 Hz) within 0.1 s of a chunk taking over.", "",
        *stress(c), *rows, ""])


def stress(c) -> list[str]:
    """The README's lines on a stress run (``--stalls``) or the run-clock ablation."""
    out = []
    if c.get("stalls"):
        ms, every = c["stalls"].split(",")
        out.append(f"**Stress:** the process running the clients was stopped (SIGSTOP) for {ms} ms at random times, "
                   f"{every} s apart on average (`--stalls {c['stalls']}`); the policy server ran on.")
    if c.get("stall_pause") is False:
        out.append("**Ablation (`--no-stall-pause`):** race's run clock followed the wall clock through stalls, so its "
                   "reference jumped ahead after each.")
    return [line for o in out for line in (o, "")]


STALLER = """
import os, random, signal, sys, time
pid, ms, every = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rng = random.Random(0)
while True:
    time.sleep(rng.expovariate(1.0 / every))
    try:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(ms / 1e3)
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:
        break
"""


def stall_spec(spec: str) -> str:
    """``--stalls`` as given, once it is MS,EVERY with both positive numbers."""
    try:
        ms, every = (float(x) for x in spec.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MS,EVERY (e.g. 120,3), found {spec!r}") from None
    if not (ms > 0 and every > 0):
        raise argparse.ArgumentTypeError(f"expected positive MS and EVERY, found {spec!r}")
    return spec


def start_stalls(spec: str) -> subprocess.Popen:
    """A process that stops this one for MS ms at exponentially distributed times, EVERY s apart
    on average (seeded), as a stalling machine holds up the control loop."""
    ms, every = (float(x) for x in spec.split(","))
    return subprocess.Popen([sys.executable, "-c", STALLER, str(os.getpid()), str(ms), str(every)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", required=True)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--limit", type=float, default=30.0)
    ap.add_argument("--camera-height", type=int, default=48)
    ap.add_argument("--methods", default=",".join(LEROBOT_METHODS + ("race-async",)))
    ap.add_argument("--servo-kp", type=float, default=20.0, help="race client: the simulated servo's stiffness")
    ap.add_argument("--servo-kv", type=float, default=1.0)
    ap.add_argument("--lookahead", type=int, default=0)
    ap.add_argument("--actions-per-chunk", type=int, default=0)
    ap.add_argument("--spare-waypoints", type=int, default=None, help="race-async: ask late (see race robot-client)")
    ap.add_argument("--margin", type=float, default=0.9, help="race client: planner limits = profile x margin")
    ap.add_argument("--end-at-rest", action="store_true", help="race: every plan ends at rest (see race robot-client)")
    ap.add_argument("--smoothing", type=float, default=0.0, help="race: denoising strength of each chunk (see race robot-client)")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="race: the control loop's thread under SCHED_FIFO at this priority (see race robot-client)")
    ap.add_argument("--no-torque-guard", action="store_true", help="race: goals not held within the servo's torque limit")
    ap.add_argument("--trace", default=None, help="folder: every race episode's simulator record and torque-guard calls (npz)")
    ap.add_argument("--stalls", default=None, metavar="MS,EVERY", type=stall_spec,
                    help="stress: stop this process (SIGSTOP) for MS milliseconds at random times, on average every EVERY s "
                         "(a machine that stalls the control loop; the policy server runs on)")
    ap.add_argument("--no-stall-pause", action="store_true",
                    help="ablation: the race client's run clock follows the wall clock through stalls (its reference jumps)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if a.no_stall_pause:
        import racecli.robot_client.loop as loop

        loop.STALL_STEP = float("inf")
    if a.trace:
        Path(a.trace).mkdir(parents=True, exist_ok=True)
        trace_guard()
    a.policy = str(Path(a.policy).resolve())  # the server runs in the output folder
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import logging

    logging.disable(logging.WARNING)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ep_file = out / "episodes.jsonl"
    rows = [json.loads(line) for line in ep_file.read_text().splitlines()] if ep_file.exists() else []
    done = {(r["method"], r["seed"]) for r in rows}
    methods = a.methods.split(",")
    from racecli.robot_client.server import free_port, spawn_policy_server

    port = free_port()
    server = spawn_policy_server(port, out / "server.log")
    from racecli.sim.so101_record import make_sim_robot

    robot = make_sim_robot(0, realtime=True, camera_height=a.camera_height)
    robot.connect()
    stalls = start_stalls(a.stalls) if a.stalls else None
    extra = {"n_samples": 1, "margin": a.margin, "servo_kp": a.servo_kp, "servo_kv": a.servo_kv, "lookahead": a.lookahead,
             "actions_per_chunk": a.actions_per_chunk, "spare_waypoints": a.spare_waypoints,
             "end_at_rest": a.end_at_rest, "torque_guard": not a.no_torque_guard, "smoothing": a.smoothing,
             "realtime_priority": a.realtime_priority}
    try:
        for seed in range(a.seed0, a.seed0 + a.episodes):
            for m in methods:
                if (m, seed) in done:
                    continue
                t0 = time.time()
                if m.startswith("lerobot-"):
                    r = run_lerobot(m, seed, port, a.policy, a.limit, a.camera_height)
                else:
                    r = run_race(m, seed, port, a.policy, a.limit, a.camera_height, robot, extra, a.trace)
                r.update(method=m, seed=seed, wall_s=time.time() - t0)
                rows.append(r)
                with open(ep_file, "a") as f:
                    f.write(json.dumps(r) + "\n")
                print(f"{m:26s} seed {seed:3d} success {r['success']!s:5s} t {r['time']} viol {r['violation']} "
                      f"tau {r['torque_ratio']:.2f} wall {r['wall_s']:.1f}", flush=True)
    finally:
        if stalls is not None:
            stalls.kill()
        robot.disconnect()
        server.kill()
    summary, solved = summarize(rows, methods)
    import racecli

    doc = {"schema_version": 1, "race_version": racecli.__version__,
           "commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip(),
           "date": time.strftime("%Y-%m-%d"), "task": "so101-transfer", "robot": "race_sim_so101", "profile": "so101",
           "inputs": {"policy": os.path.relpath(a.policy, ROOT) if Path(a.policy).is_relative_to(ROOT) else str(a.policy)},
           "config": {"episodes": a.episodes, "seed0": a.seed0, "limit_s": a.limit, "camera_height": a.camera_height,
                      "methods": methods, "stalls": a.stalls, "stall_pause": not a.no_stall_pause, "race_client": {"control_hz": 100, **extra},
                      "lerobot_client": {"actions_per_chunk": 8, "chunk_size_threshold": 0.5, "fps": 30}},
           "paired_seeds": solved, "methods": summary}
    (out / "comparison.json").write_text(json.dumps(doc, indent=2))
    (out / "README.md").write_text(readme(doc))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
