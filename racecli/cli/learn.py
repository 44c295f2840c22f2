"""`race finetune`."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from racecli.cli._common import console, handle_errors, print_json, provenance


@handle_errors
def finetune(
    dataset: Path = typer.Argument(..., help="LeRobot dataset folder or robomimic HDF5 (converted on the fly)."),
    policy: str = typer.Option("diffusion", "--policy", help="diffusion|act."),
    target: str = typer.Option("state", "--target", help="state: relabeled desired states; command: the original actions."),
    out: Path = typer.Option(..., "--out", help="Output folder (a lerobot checkpoint)."),
    from_ckpt: Path = typer.Option(None, "--from", help="A lerobot checkpoint to fine-tune."),
    steps: int = typer.Option(1000, "--steps"),
    batch_size: int = typer.Option(32, "--batch-size"),
    preset: str = typer.Option("cpu-small", "--preset", help="cpu-small|paper."),
    seed: int = typer.Option(0, "--seed"),
    save_every: int = typer.Option(0, "--save-every", help="Checkpoint every K steps (0: only at the end)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the latest checkpoint in --out."),
    overwrite: bool = typer.Option(False, "--overwrite"),
    json_out: bool = typer.Option(False, "--json"),
):
    """Train or fine-tune a lerobot policy on desired-state (or command) targets."""
    from racecli.learn.finetune import finetune as run

    bar = Progress(TextColumn("[bold]training[/]"), BarColumn(), MofNCompleteColumn(), TextColumn("loss {task.fields[loss]:.4f}"),
                   TextColumn("{task.fields[sps]:.1f} steps/s"), TimeElapsedColumn(), console=console, transient=True,
                   disable=not console.is_terminal)
    import time

    t0 = [time.perf_counter(), 0]
    with bar:
        task = bar.add_task("train", total=steps, loss=float("nan"), sps=0.0)

        def tick(step, total, loss):
            el = time.perf_counter() - t0[0]
            bar.update(task, completed=step, loss=loss, sps=step / el if el > 0 else 0.0)

        rep = run(dataset, policy, target, out, from_ckpt, steps, batch_size, preset, seed, save_every, resume, overwrite, tick)
    doc = {**provenance({"dataset": str(dataset), "from": str(from_ckpt) if from_ckpt else None},
                        {"policy": policy, "target": target, "steps": steps, "batch_size": batch_size, "preset": preset, "seed": seed}),
           **rep.as_dict()}
    if json_out:
        print_json(doc)
        return
    t = Table(title=f"finetune {policy} on {target} targets")
    t.add_column("field")
    t.add_column("value")
    for k in ("out", "steps", "final_loss", "seconds", "step_seconds"):
        v = doc[k]
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    console.print(t)
