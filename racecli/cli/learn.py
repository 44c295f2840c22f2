"""`race finetune`."""

from __future__ import annotations

from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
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
)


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
    print_table(t)


def _finetune_command():
    from racecli.config import cli_parameters
    from racecli.learn.config import FinetuneConfig

    return command(_finetune, arg("dataset", Path, "LeRobot dataset folder or robomimic HDF5 (converted on the fly)."),
                   cli_parameters(FinetuneConfig), opt("out", Path, ..., "--out", help="Output folder (a lerobot checkpoint)."),
                   opt("from_ckpt", Path | None, None, "--from", help="A lerobot checkpoint to fine-tune."),
                   opt("resume", bool, False, "--resume", help="Continue from the latest checkpoint in --out."),
                   overwrite_opt(), json_opt())


finetune = _finetune_command()
