"""`race robots`: list profiles, show one."""

from __future__ import annotations

import typer
from rich.table import Table

from racecli.cli._common import command, console, handle_errors, json_opt, print_json, print_table, provenance

app = typer.Typer(help="Robot profiles and their limits.", invoke_without_command=True, no_args_is_help=False)


@app.callback()
@handle_errors
def robots(ctx: typer.Context, json_out: bool = typer.Option(False, "--json", help="Print JSON.")):
    """List the built-in robot profiles."""
    if ctx.invoked_subcommand is not None:
        return
    from racecli.robots.profiles import PROFILES

    rows = [
        {"name": p.name, "joints": len(p.arm_joints), "description": p.description, "acceleration_source": p.acceleration_source}
        for p in PROFILES.values()
    ]
    if json_out:
        print_json({**provenance({}, {}), "profiles": rows})
        return
    table = Table(title="robot profiles")
    for col in ("name", "joints", "description"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["name"], str(r["joints"]), r["description"])
    print_table(table)


def _show(name: str | None = None, *, json_out: bool = False, **settings):
    """Print a robot's joints and limits (unscaled, and times the margin)."""
    from racecli.config import from_cli
    from racecli.errors import InputError
    from racecli.robots.config import RobotShowConfig

    if name is not None:
        if settings.get("robot") is not None:
            raise InputError(f"give the profile once: as NAME ({name}) or as --robot ({settings['robot']})")
        settings["robot"] = name
    cfg = from_cli(RobotShowConfig, settings)
    robot = cfg.robot_at(cfg.margin)
    desc = robot.describe()
    if json_out:
        print_json({**provenance({"robot": cfg.robot or cfg.urdf}, {"margin": cfg.margin}), "robot": desc})
        return
    table = Table(title=f"{robot.name}  (margin {robot.margin:g}; planner limits = limit x margin)")
    for col in ("joint", "lower", "upper", "vel rad/s", "acc rad/s^2", "effort N m"):
        table.add_column(col, justify="right" if col != "joint" else "left")
    for j in desc["joints"]:
        table.add_row(
            j["name"], f"{j['lower']:.4g}", f"{j['upper']:.4g}", f"{j['velocity']:.4g}", f"{j['acceleration']:.4g}", f"{j['effort']:.4g}"
        )
    print_table(table)
    console.print(f"source: {robot.source}", highlight=False, soft_wrap=True)
    for note in robot.notes:
        console.print(f"note: {note}", highlight=False)


def _show_command():
    import inspect

    from racecli.config import cli_parameters
    from racecli.robots.config import RobotShowConfig

    name = inspect.Parameter("name", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=str | None,
                             default=typer.Argument(None, help="Profile name (or --robot; omit with --urdf)."))
    return command(_show, name, cli_parameters(RobotShowConfig), json_opt())


app.command("show")(_show_command())
