"""The `race` command line: thin commands over the library."""

from __future__ import annotations

import os
import sys

import typer
from typer.core import TyperGroup

from racecli import __version__
from racecli.cli import data as _data
from racecli.cli import learn as _learn
from racecli.cli import logs as _logs
from racecli.cli import retime as _retime
from racecli.cli import robot_client as _robot_client
from racecli.cli import robots as _robots
from racecli.cli import run as _run

QUIET_LOGGERS = ("toppra", "datasets", "huggingface_hub", "urllib3", "filelock", "fsspec", "numba", "h5py")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
NUMBA_CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "race", "numba")


def configure_process() -> None:
    """What the `race` command sets for itself (never on import of the library):

    * ``OMP/OPENBLAS/MKL_NUM_THREADS=1`` unless set (latency-critical numeric paths on shared cores),
    * ``HF_HUB_OFFLINE=1`` unless set (race never loads from the Hugging Face hub at run time),
    * ``HF_DATASETS_DISABLE_PROGRESS_BARS=1`` unless set (race shows its own progress),
    * ``NUMBA_CACHE_DIR=~/.cache/race/numba`` unless set (the compiled solver's cache, one
      folder whatever the install),
    * library loggers above (toppra, datasets, ...) at ERROR, a NullHandler on the root logger
      (records no library handler takes are dropped, not printed) and Python warnings off, so
      that a failure is one line (``RACE_DEBUG=1`` keeps them),
    * a SIGINT handler that records every Ctrl-C (``racecli.interrupts``).
    """
    import logging
    import warnings

    from racecli import interrupts
    from racecli.cli._common import debug_enabled

    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")  # race draws its own progress
    os.environ.setdefault("NUMBA_CACHE_DIR", NUMBA_CACHE_DIR)
    if not debug_enabled():
        for name in QUIET_LOGGERS:
            logging.getLogger(name).setLevel(logging.ERROR)
        # records no library handler takes end here, not on stderr (logging's last resort)
        logging.getLogger().addHandler(logging.NullHandler())
        warnings.simplefilter("ignore")
    interrupts.reset()
    interrupts.install_handler()


class RaceGroup(TyperGroup):
    """The root command: usage errors (unknown option, a value of the wrong type) are one line on
    stderr with exit code 2, like every other bad input."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        from racecli.cli._common import print_error

        usage_error, click_exception = _click_errors()
        no_args = getattr(sys.modules[usage_error.__module__], "NoArgsIsHelpError", ())
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except no_args as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except usage_error as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "race"
            print_error("error", f"{where}: {exc.format_message()} (see {where} --help)")
            sys.exit(2)
        except typer.Abort:
            print_error("interrupted", "stopped by Ctrl-C; no output was written")
            sys.exit(130)
        except click_exception as exc:
            print_error("error", exc.format_message())
            sys.exit(exc.exit_code)
        sys.exit(rv if isinstance(rv, int) else 0)


def _click_errors():
    """(UsageError, ClickException) of the click that typer uses (typer >= 0.25 vendors its own)."""
    mro = typer.BadParameter.__mro__
    usage = next(c for c in mro if c.__name__ == "UsageError")
    base = next(c for c in mro if c.__name__ == "ClickException")
    return usage, base


app = typer.Typer(
    name="race",
    cls=RaceGroup,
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
    configure_process()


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
app.command("robot-client")(_robot_client.robot_client)


def main() -> None:
    app()
