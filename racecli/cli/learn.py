"""`race finetune`."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from racecli.cli._common import console, handle_errors, print_json, provenance


def _finetune(dataset: Path, *, out: Path, from_ckpt=None, resume=False, overwrite=False, json_out=False, **settings):
    """Train or fine-tune a lerobot policy on desired-state (or command) targets."""
    import time

    from racecli.config import as_dict, from_cli
    from racecli.learn.config import FinetuneConfig
    from racecli.learn.finetune import finetune as run

    cfg = from_cli(FinetuneConfig, settings)
    bar = Progress(TextColumn("[bold]training[/]"), BarColumn(), MofNCompleteColumn(), TextColumn("loss {task.fields[loss]:.4f}"),
                   TextColumn("{task.fields[sps]:.1f} steps/s"), TimeElapsedColumn(), console=console, transient=True,
                   disable=not console.is_terminal)
    t0 = [time.perf_counter(), 0]
    with bar:
        task = bar.add_task("train", total=cfg.steps, loss=float("nan"), sps=0.0)

        def tick(step, total, loss):
            el = time.perf_counter() - t0[0]
            bar.update(task, completed=step, loss=loss, sps=step / el if el > 0 else 0.0)

        rep = run(dataset, out, cfg, from_ckpt=from_ckpt, resume=resume, overwrite=overwrite, progress=tick)
    doc = {**provenance({"dataset": str(dataset), "from": str(from_ckpt) if from_ckpt else None}, as_dict(cfg)),
           **rep.as_dict()}
    if json_out:
        print_json(doc)
        return
    t = Table(title=f"finetune {cfg.policy} on {cfg.target} targets")
    t.add_column("field")
    t.add_column("value")
    for k in ("out", "steps", "final_loss", "seconds", "step_seconds"):
        v = doc[k]
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    console.print(t)


def _finetune_command():
    import inspect

    from racecli.config import cli_parameters, with_signature
    from racecli.learn.config import FinetuneConfig

    kw = inspect.Parameter.KEYWORD_ONLY
    params = [
        inspect.Parameter("dataset", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=Path, default=typer.Argument(
            ..., help="LeRobot dataset folder or robomimic HDF5 (converted on the fly).")),
        *cli_parameters(FinetuneConfig),
        inspect.Parameter("out", kw, annotation=Path, default=typer.Option(..., "--out", help="Output folder (a lerobot checkpoint).")),
        inspect.Parameter("from_ckpt", kw, annotation=Path | None, default=typer.Option(
            None, "--from", help="A lerobot checkpoint to fine-tune.")),
        inspect.Parameter("resume", kw, annotation=bool, default=typer.Option(
            False, "--resume", help="Continue from the latest checkpoint in --out.")),
        inspect.Parameter("overwrite", kw, annotation=bool, default=typer.Option(False, "--overwrite")),
        inspect.Parameter("json_out", kw, annotation=bool, default=typer.Option(False, "--json")),
    ]
    return with_signature(handle_errors(_finetune), params)


finetune = _finetune_command()
