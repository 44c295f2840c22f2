"""`race robot-client`."""

from __future__ import annotations

from pathlib import Path

import typer

from racecli.cli._common import (
    command,
    json_opt,
    opt,
    overwrite_opt,
    print_error,
    print_json,
    print_table,
    provenance,
    results_table,
)


def _robot_client(*, log: Path | None = None, overwrite=False, json_out=False, **settings):
    """Drive a lerobot robot with race's executors against lerobot's PolicyServer; every chunk is checked against the profile first."""
    from racecli.config import as_dict, from_cli
    from racecli.io.atomic import check_output
    from racecli.robot_client.config import RobotClientConfig
    from racecli.robot_client.run import run_robot_client

    cfg = from_cli(RobotClientConfig, settings)
    if log is not None:
        check_output(log, overwrite)
    try:
        report, profile = run_robot_client(cfg, log_path=log, overwrite=overwrite, stop_on_sigint=True)
    except KeyboardInterrupt:
        print_error("interrupted", "stopped by Ctrl-C; the arm holds its last setpoint" + (f"; log: {log}" if log else ""))
        raise typer.Exit(130) from None
    doc = {**provenance({"policy": str(cfg.policy), "server": cfg.server}, as_dict(cfg)), "log": str(log) if log else None,
           "robot_profile": profile.name, **report.as_dict()}
    if json_out:
        print_json(doc)
        return
    t = results_table(f"robot-client {cfg.method} on {cfg.robot}",
                      ("seconds", "chunks", "executed", "refused", "fallbacks", "plan ms", "inference ms", "late ticks"))
    d = report.as_dict()
    t.add_row(f"{d['seconds']:.1f}", str(d["chunks"]), str(d["executed"]), str(d["refused"]), str(d["fallbacks"]),
              f"{d['plan_ms_mean']:.1f}", f"{d['inference_ms_mean']:.0f}", f"{d['late_ticks']}/{d['ticks']}")
    print_table(t)


def _command():
    from racecli.config import cli_parameters
    from racecli.robot_client.config import RobotClientConfig

    return command(_robot_client, cli_parameters(RobotClientConfig),
                   opt("log", Path | None, None, "--log", help="Write the run to this race MCAP log."), overwrite_opt(), json_opt())


robot_client = _command()
