"""`race robots`: list profiles, show one."""

from __future__ import annotations

import typer
from rich.table import Table

from racecli.cli._common import (
    JointsOpt,
    LimitsOpt,
    MarginOpt,
    console,
    handle_errors,
    load_robot,
    print_json,
    print_table,
    provenance,
)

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


@app.command("show")
@handle_errors
def show(
    name: str = typer.Argument(None, help="Profile name (omit with --urdf)."),
    urdf: str = typer.Option(None, "--urdf", help="Show your own URDF robot instead."),
    joints: str = JointsOpt,
    limits: str = LimitsOpt,
    margin: float = MarginOpt,
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
):
    """Print a robot's joints and limits (unscaled, and times the margin)."""
    robot = load_robot(name, urdf, joints, limits, margin)
    desc = robot.describe()
    if json_out:
        print_json({**provenance({"robot": name or urdf}, {"margin": margin}), "robot": desc})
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
