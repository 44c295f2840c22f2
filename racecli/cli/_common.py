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


def results_table(title: str | None, columns) -> Any:
    """A rich Table with these column headers (filled with ``add_row``, shown by ``print_table``)."""
    from rich.table import Table

    t = Table(title=title)
    for c in columns:
        t.add_column(c)
    return t


def print_table(table, out: Console | None = None) -> None:
    """A results table that never cuts a value: as a table when it fits the terminal, else as one
    block per row (the first column's value, then every other column's header and value)."""
    from rich.measure import Measurement
    from rich.table import Table
    from rich.text import Text

    out = out or console
    if not isinstance(table, Table):
        out.print(table)
        return
    for c in table.columns:  # values are shown as they are, never read as Rich markup ("race [smoothing 3]")
        c._cells = [Text(v) if isinstance(v, str) else v for v in c._cells]
    if Measurement.get(out, out.options.update_width(100_000), table).maximum <= out.width:
        out.print(table)
        return
    headers = [str(c.header) for c in table.columns]
    cells = [[str(v) for v in c._cells] for c in table.columns]
    key_width = max(len(h) for h in headers[1:]) if len(headers) > 1 else 0
    if table.title:
        out.print(str(table.title), style="bold", highlight=False, markup=False)
    for r in range(table.row_count):
        out.print(f"{headers[0]}: {cells[0][r]}", style="bold", highlight=False, markup=False)
        for h, col in zip(headers[1:], cells[1:]):
            out.print(f"  {h.ljust(key_width)}  {col[r]}", highlight=False, markup=False)


def debug_enabled() -> bool:
    return os.environ.get("RACE_DEBUG", "") not in ("", "0", "false", "no")


def one_line(text: str) -> str:
    """A message as one line (newlines folded), for the one-line error contract."""
    return " ".join(str(text).split())


def print_error(label: str, message: str) -> None:
    """``label: message`` on stderr as plain text: never interpreted as Rich markup."""
    from rich.text import Text

    err_console.print(Text.assemble((f"{label}:", "bold red"), " ", one_line(message)), highlight=False, soft_wrap=True)


def handle_errors(fn):
    """Run a command: a RaceError becomes one line on stderr and its exit code (2; 130 for an
    interrupted run); Ctrl-C exits 130; anything else is an internal error (exit 1). No traceback
    unless RACE_DEBUG=1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from racecli import interrupts

        try:
            result = fn(*args, **kwargs)
            interrupts.check()  # an interrupt a library swallowed still ends the command with 130
            return result
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except RaceError as exc:
            if debug_enabled():
                raise
            print_error("error", str(exc))
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:
            # the file system said no (no space, no permission, read-only, a path that vanished):
            # the user's environment, not a bug; nothing partial was published (atomic outputs)
            if debug_enabled():
                raise
            if exc.errno is None:
                _internal(exc)
            where = f" ({exc.filename})" if exc.filename else ""
            print_error("error", f"{exc.strerror or exc}{where}")
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            if debug_enabled():
                raise
            print_error("interrupted", "stopped by Ctrl-C; no output was written")
            raise typer.Exit(130) from None
        except Exception as exc:
            if debug_enabled():
                raise
            _internal(exc)

    return wrapper


def _internal(exc: BaseException):
    first = str(exc).splitlines()[0] if str(exc) else ""
    print_error("internal error", f"{type(exc).__name__}: {first} (set RACE_DEBUG=1 for the traceback)")
    raise typer.Exit(1) from None


def print_json(obj: Any) -> None:
    """Strict JSON on stdout: NaN and infinities become null (they are not JSON)."""
    sys.stdout.write(json.dumps(json_safe(obj), indent=2, default=_default, allow_nan=False) + "\n")


def json_safe(obj: Any) -> Any:
    """``obj`` with non-finite floats replaced by None and numpy values made plain."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if type(obj).__module__ == "numpy":
        import numpy as np

        if isinstance(obj, np.ndarray):
            return json_safe(obj.tolist())
        if isinstance(obj, (np.floating, np.integer, np.bool_)):
            return json_safe(obj.item())
    return obj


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


# ----------------------------------------------------------------- building commands from configs
def arg(name: str, annotation, help: str):
    """A positional argument for a command built with :func:`command`."""
    import inspect

    return inspect.Parameter(name, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=annotation,
                             default=typer.Argument(..., help=help))


def opt(name: str, annotation, default, *decls: str, help: str | None = None):
    """A keyword option for a command built with :func:`command`."""
    import inspect

    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, annotation=annotation,
                             default=typer.Option(default, *decls, help=help))


def overwrite_opt():
    return opt("overwrite", bool, False, "--overwrite", help="Replace a previous output (never an input).")


def json_opt():
    return opt("json_out", bool, False, "--json", help="Print JSON (with schema_version and provenance).")


def command(fn, *params):
    """``fn`` (keyword arguments) as a typer command whose options are ``params`` (lists are
    flattened: ``cli_parameters(Config)`` gives a config's options), with :func:`handle_errors`."""
    from racecli.config import with_signature

    flat = [q for p in params for q in (p if isinstance(p, list) else [p])]
    return with_signature(handle_errors(fn), flat)
