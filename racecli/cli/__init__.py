"""The `race` command line: thin commands over the library."""

from __future__ import annotations

import typer

from racecli import __version__
from racecli.cli import data as _data
from racecli.cli import learn as _learn
from racecli.cli import logs as _logs
from racecli.cli import retime as _retime
from racecli.cli import run as _run
from racecli.cli import robots as _robots

app = typer.Typer(
    name="race",
    help="RACE: run imitation-learning policies faster than their demonstrations.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _version(value: bool):
    if value:
        typer.echo(f"race {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
):
    """RACE: run imitation-learning policies faster than their demonstrations."""


app.add_typer(_robots.app, name="robots")
app.command("retime")(_retime.retime)
app.command("retime-log")(_logs.retime_log_cmd)
app.add_typer(_logs.eval_app, name="eval")
app.add_typer(_data.demos_app, name="demos")
app.command("relabel")(_data.relabel)
app.command("convert")(_data.convert)
app.command("report")(_data.report)
app.command("run")(_run.run)
app.command("finetune")(_learn.finetune)


def main() -> None:
    app()
