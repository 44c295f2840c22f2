"""`race run PIPELINE.toml`."""

from __future__ import annotations

from pathlib import Path

import typer

from racecli.cli._common import console, handle_errors, print_json, print_table, provenance, results_table


@handle_errors
def run(
    pipeline: Path = typer.Argument(..., help="Pipeline TOML (see pipelines/)."),
    force: list[str] = typer.Option([], "--force", help="Rerun this stage (repeatable)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Show the plan; run nothing."),
    json_out: bool = typer.Option(False, "--json"),
):
    """Run a pipeline's stages in order, skipping those whose inputs, options and race version are unchanged."""
    from racecli.errors import UnknownNameError
    from racecli.pipeline.runner import load_pipeline, plan, run_pipeline

    pipe = load_pipeline(pipeline)
    names = [s.name for s in pipe.stages]
    for f in force:
        if f not in names:
            raise UnknownNameError("stage", f, names)
    if dry_run:
        rows = [{"stage": s.name, "type": s.type, "action": why, "out": str(s.out)} for s, why in plan(pipe, set(force))]
        if json_out:
            print_json({**provenance({"pipeline": str(pipeline)}, {"force": force}), "plan": rows})
            return
        t = results_table(f"pipeline {pipe.name} (dry run)", ("stage", "type", "action", "out"))
        for r in rows:
            t.add_row(r["stage"], r["type"], r["action"], r["out"])
        print_table(t)
        return
    with console.status("running pipeline", spinner="dots") as status:
        results = run_pipeline(pipe, set(force), on_stage=lambda s, why: status.update(f"stage {s.name}: {why}"))
    if json_out:
        print_json({**provenance({"pipeline": str(pipeline)}, {"force": force}), "stages": results})
        return
    t = results_table(f"pipeline {pipe.name}", ("stage", "status", "seconds", "out"))
    for r in results:
        t.add_row(r["stage"], r["status"], str(r.get("seconds", "")), r["out"])
    print_table(t)
