"""`race retime-log` and `race eval log`."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from racecli.cli._common import (
    arg,
    command,
    console,
    json_opt,
    opt,
    overwrite_opt,
    print_json,
    print_table,
    provenance,
    results_table,
)

eval_app = typer.Typer(help="Evaluation: simulated rollouts (`race eval sim`) and metrics on run logs (`race eval log`).", no_args_is_help=True)


def _progress():
    return Progress(TextColumn("[bold]retiming[/]"), BarColumn(), TextColumn("t={task.completed:.1f} s"),
                    TimeElapsedColumn(), console=console, transient=True, disable=not console.is_terminal)


def _retime_log(logs: list[Path], *, out=None, overwrite=False, detail=False, json_out=False, **settings):
    """Replay logged runs through offline retiming: how fast could they have been, were they feasible?"""
    from racecli.config import from_cli
    from racecli.errors import InputError
    from racecli.io.atomic import check_output
    from racecli.logs.config import RetimeLogConfig
    from racecli.logs.retime_log import retime_log

    cfg = from_cli(RetimeLogConfig, settings)
    if len(logs) > 1 or cfg.backend != "local" or cfg.workers > 1:
        if detail:
            raise InputError("--detail is for one log")
        return _retime_many(logs, cfg, out, overwrite, json_out)
    log = logs[0]
    if out is not None:
        check_output(out, overwrite, (log,))
    cfg.robot_at(cfg.settings()[0][1])  # fail fast on a bad robot

    with _progress() as prog:
        task = prog.add_task("retime", total=None)
        t0 = [None]

        def tick(log_time_ns):
            if t0[0] is None:
                t0[0] = log_time_ns
            prog.update(task, completed=(log_time_ns - t0[0]) / 1e9)

        rep = retime_log(log, cfg, out, overwrite=overwrite, keep_rows=detail, progress=tick)
    doc = {**provenance({"log": str(log)}, cfg.recorded()), **rep.as_dict(detail)}
    if json_out:
        print_json(doc)
        return
    table = Table(title=f"retime-log {log.name} ({rep.kind} log, {rep.messages} messages{', truncated' if rep.truncated else ''})")
    for col in ("setting", "chunks", "ok/fb", "nominal->retimed s", "speedup", "p10/p50/p90", "K0 med"):
        table.add_column(col, justify="right")
    for s in doc["settings"]:
        table.add_row(s["setting"], str(s["chunks"]), f"{s['ok']}/{s['fallback']}",
                      f"{s['nominal_total_s']:.2f}->{s['retimed_total_s']:.2f}", f"{s['total_speedup'] or float('nan'):.2f}x",
                      f"{s['speedup_p10']:.2f}/{s['speedup_p50']:.2f}/{s['speedup_p90']:.2f}", f"{s['k0_size_median'] or 0:.3g}")
    print_table(table)
    for s in doc["settings"]:
        if s["fallback_reasons"]:
            console.print(f"{s['setting']} fallback reasons: " + ", ".join(f"{k} x{v}" for k, v in s["fallback_reasons"].items()), highlight=False)
    if detail:
        dt = Table(title="chunks")
        for col in ("setting", "id", "t_start", "status", "nominal", "retimed", "speedup", "K0", "reason"):
            dt.add_column(col)
        for r in rep.rows:
            dt.add_row(r.setting, str(r.chunk_id), f"{r.t_start:.3f}", r.status, f"{r.nominal_duration:.3f}",
                       f"{r.duration:.3f}", f"{r.speedup:.2f}", f"{r.k0_size:.3g}", r.reason)
        print_table(dt)
    if out is not None:
        console.print(f"wrote {out}", highlight=False)


def _retime_many(logs, cfg, out, overwrite, json_out):
    from racecli.logs.retime_many import retime_logs

    cfg.robot_at(cfg.settings()[0][1])  # fail fast on a bad robot
    prog = Progress(TextColumn("[bold]retiming logs[/]"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeElapsedColumn(), console=console, transient=True, disable=not console.is_terminal)
    with prog:
        task = prog.add_task("logs", total=len(logs))
        rep = retime_logs(logs, cfg, out, overwrite=overwrite, progress=lambda k, n: prog.update(task, completed=k))
    doc = {**provenance({"logs": [str(x) for x in logs]}, {**cfg.recorded(), "backend": cfg.backend, "workers": cfg.workers}),
           **rep}
    if json_out:
        print_json(doc)
        return
    table = Table(title=f"retime-log: {len(logs)} logs ({cfg.backend}, {cfg.workers} workers)")
    for col in ("log", "setting", "chunks", "ok/fb", "nominal->retimed s", "speedup"):
        table.add_column(col, justify="right")
    for r in rep["logs"] + [{"input": "all", "settings": rep["settings"]}]:
        for s in r["settings"]:
            table.add_row(Path(r["input"]).name, s["setting"], str(s["chunks"]), f"{s['ok']}/{s['fallback']}",
                          f"{s['nominal_total_s']:.2f}->{s['retimed_total_s']:.2f}", f"{s['total_speedup'] or float('nan'):.2f}x")
    print_table(table)
    if rep["retries"]["retried_logs"]:
        console.print(f"{rep['retries']['retried_logs']} logs retried after {rep['retries']['worker_failures']} lost workers",
                      highlight=False)
    if out is not None:
        console.print(f"wrote {len(logs)} logs into {out}", highlight=False)


def _retime_log_command():
    from racecli.config import cli_parameters
    from racecli.logs.config import RetimeLogConfig

    return command(_retime_log, arg("logs", list[Path], "Run log(s) (race MCAP, or ROS 2 MCAP with JointState/JointTrajectory)."),
                   cli_parameters(RetimeLogConfig),
                   opt("out", Path | None, None, "--out", help="Write OUT.mcap: input channels plus the retimed /race/plan "
                       "(several logs: a folder, one output per input)."),
                   overwrite_opt(), opt("detail", bool, False, "--detail", help="Per-chunk rows."), json_opt())


retime_log_cmd = _retime_log_command()


def _eval_log(log: Path, *, json_out=False, **settings):
    """Metrics from a run log: joint error, chunk-level error, smoothness, controllability, consistency, SR, SOD."""
    from racecli.config import as_dict, from_cli
    from racecli.logs.config import EvalLogConfig
    from racecli.logs.eval_log import eval_log

    cfg = from_cli(EvalLogConfig, settings)
    m = eval_log(log, cfg)
    doc = {**provenance({"log": str(log)}, {**as_dict(cfg), "robot": cfg.robot or cfg.urdf}), "metrics": m.as_dict()}
    if json_out:
        print_json(doc)
        return
    table = Table(title=f"eval log {log.name}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    fmt = lambda v: "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))  # noqa: E731
    for k, v in m.as_dict().items():
        if k == "chunk_error":
            v = ", ".join("n/a" if x is None else f"{x:.3g}" for x in v) or "n/a"
        table.add_row(k, fmt(v) if not isinstance(v, str) else v)
    print_table(table)


def _eval_log_command():
    from racecli.config import cli_parameters
    from racecli.logs.config import EvalLogConfig

    return command(_eval_log, arg("log", Path, "Run log (race MCAP or ROS 2 MCAP)."), cli_parameters(EvalLogConfig), json_opt())


eval_app.command("log")(_eval_log_command())


def _eval_sim(*, delay_steps=None, out=None, resume=None, overwrite=False, json_out=False, **settings):
    """Simulated rollouts in robosuite: RACE against the paper's baselines, same initial states for all."""
    from rich.live import Live

    from racecli.config import from_cli
    from racecli.errors import InputError
    from racecli.sim.config import EvalConfig
    from racecli.sim.evaluate import evaluate

    if resume is not None:
        if out is not None and Path(out).resolve() != Path(resume).resolve():
            raise InputError(f"--resume {resume} and --out {out} name different run directories")
        out = resume
    if out is None:
        raise InputError("--out RUN_DIR is required (or --resume RUN_DIR)")
    if delay_steps is not None and delay_steps < 0:
        raise InputError(f"--delay-steps must be >= 0 policy steps; found {delay_steps}")
    if delay_steps is not None:
        from racecli.sim.rollout import POLICY_DT

        settings["delay"] = delay_steps * POLICY_DT
    cfg = from_cli(EvalConfig, settings)
    d, task, episodes = cfg.delay, cfg.task, cfg.episodes
    live_rows: dict = {}

    def render():
        t = results_table(f"eval sim {task} (delay {d:g} s)", ("method", "episodes", "successes", "mean duration s"))
        for m, (n, k, dur) in live_rows.items():
            t.add_row(m, str(n), str(k), f"{dur / max(k, 1):.2f}" if k else "-")
        return t

    with Live(render(), console=console, transient=True, refresh_per_second=2, redirect_stdout=False) as live:
        def tick(k, total, r):
            n, s, dur = live_rows.get(r["method"], (0, 0, 0.0))
            live_rows[r["method"]] = (n + 1, s + int(r["success"]), dur + (r["duration"] if r["success"] else 0.0))
            live.update(render())

        doc = evaluate(cfg, out, resume=resume is not None, overwrite=overwrite, progress=tick)
    if json_out:
        print_json(doc)
        return
    t = results_table(f"eval sim {task}: {episodes} episodes per method, delay {d:g} s (demo mean {doc['demo_duration']:.2f} s)",
                      ("method", "SR [95 % CI]", "SOD [95 % CI]", "paired SOD", "joint error", "fallback rate", "K0",
                       "smoothness", "consistency", "ms inference / executor"))
    f = lambda v: "n/a" if v is None else f"{v:.3g}"  # noqa: E731
    for m, p in zip(cfg.methods, doc["points"]):
        label = p["method"] if p["method"].startswith("race") else f"{p['method']}@{p['rate']:g}x"
        lo, hi = p["sr_wilson95"]
        cost = doc["costs"][m]
        sod = f(p["sod"]) + (" [{:.3g}, {:.3g}]".format(*p["sod_bootstrap95"]) if p["sod_bootstrap95"] else "")
        t.add_row(label, f"{p['sr']:.2f} [{lo:.2f}, {hi:.2f}]", sod, f(p["sod_paired"]) + f" ({p['paired_episodes']} ep.)",
                  f(p["joint_error"]), f(p["fallback_rate"]), f(p["controllability"]), f(p["smoothness"]), f(p["consistency"]),
                  f"{f(cost['inference_ms_per_call'])} / {f(cost['executor_ms_per_chunk'])}")
    print_table(t)
    run = doc["run"]
    extra = []
    if run["resumed_episodes"]:
        extra.append(f"{run['resumed_episodes']} episodes resumed")
    if run["retried_jobs"]:
        extra.append(f"{run['retried_jobs']} episodes retried after {run['worker_failures']} lost workers")
    console.print(f"results: {out}/results.json ({run['backend']}, {run['workers']} workers"
                  + "".join(f"; {x}" for x in extra) + ")", highlight=False)


def _eval_sim_command():
    from racecli.config import cli_parameters
    from racecli.sim.config import EvalConfig

    return command(_eval_sim, cli_parameters(EvalConfig),
                   opt("delay_steps", int | None, None, "--delay-steps", help="Inference delay in policy steps (App. E.6); sets --delay."),
                   opt("out", Path | None, None, "--out", help="RUN_DIR: results.json, episodes.csv, episodes/*.json, logs/*.mcap."),
                   opt("resume", Path | None, None, "--resume", help="RUN_DIR of an interrupted run: run only its missing episodes."),
                   overwrite_opt(), json_opt())


eval_app.command("sim")(_eval_sim_command())
