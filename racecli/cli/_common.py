"""Shared CLI plumbing: one red line and exit 2 for RaceErrors, JSON output, robot options."""

from __future__ import annotations

import functools
import json
import os
import sys
from typing import Any

import typer
from rich.console import Console

from racecli.errors import RaceError

console = Console()
err_console = Console(stderr=True)


def debug_enabled() -> bool:
    return os.environ.get("RACE_DEBUG", "") not in ("", "0", "false", "no")


def handle_errors(fn):
    """Run a command; a RaceError becomes one red line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except RaceError as exc:
            if debug_enabled():
                raise
            err_console.print(f"[bold red]error:[/] {exc}", markup=True, highlight=False, soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            err_console.print("[bold red]interrupted[/]")
            raise typer.Exit(130) from None
        except Exception as exc:
            if debug_enabled():
                raise
            first = str(exc).splitlines()[0] if str(exc) else ""
            err_console.print(
                f"[bold red]internal error:[/] {type(exc).__name__}: {first} (set RACE_DEBUG=1 for the traceback)",
                highlight=False,
                soft_wrap=True,
            )
            raise typer.Exit(1) from None

    return wrapper


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=_default) + "\n")


def _default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def provenance(inputs: dict, config: dict) -> dict:
    from racecli import SCHEMA_VERSION, __version__

    return {"schema_version": SCHEMA_VERSION, "race_version": __version__, "inputs": inputs, "config": config}


def load_robot(robot: str | None, urdf: str | None, joints: str | None, limits: str | None, margin: float):
    from racecli.robots import resolve_robot

    return resolve_robot(robot, urdf, joints, limits, margin)


RobotOpt = typer.Option(None, "--robot", "-r", help="Robot profile (see `race robots`).")
UrdfOpt = typer.Option(None, "--urdf", help="Your own robot's URDF (with --joints and --limits).")
JointsOpt = typer.Option(None, "--joints", help="Comma-separated arm joints of the URDF (others are locked).")
LimitsOpt = typer.Option(None, "--limits", help="Limits TOML: velocity/acceleration/effort arrays or {joint = value} tables.")
MarginOpt = typer.Option(0.9, "--margin", help="Safety margin scaling every limit (paper App. D.1).")
