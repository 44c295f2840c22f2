"""`race demos generate`, `race relabel`, `race convert`."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from racecli.cli._common import arg, command, console, json_opt, opt, overwrite_opt, print_json, print_table, provenance

demos_app = typer.Typer(help="Scripted demonstrations in robosuite (robomimic-format HDF5).", no_args_is_help=True)


def _bar(label: str):
    return Progress(TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    console=console, transient=True, disable=not console.is_terminal)


def _run_demos(title: str, cfg, out: Path, overwrite: bool, json_out: bool, kind: str, record, extra) -> None:
    """The demos commands' shared part: check the output, record with a progress bar, print the
    report (``extra``: (column, format of the report) of the command's own figure)."""
    from racecli.config import as_dict
    from racecli.io.atomic import check_output

    check_output(out, overwrite, kind=kind)
    with _bar(title) as bar:
        t = bar.add_task("demos", total=cfg.n)
        rep = record(lambda k, a: bar.update(t, completed=k))
    if json_out:
        print_json({**provenance({}, as_dict(cfg)), **rep.as_dict()})
        return
    from racecli.cli._common import results_table

    table = results_table(title, ("kept", "attempts", "script success", "frames", extra[0], "seconds", "out"))
    table.add_row(str(rep.kept), str(rep.attempts), f"{rep.script_success_rate:.0%}", str(rep.frames), extra[1](rep),
                  f"{rep.seconds:.1f}", rep.out)
    print_table(table)


def _generate(*, out: Path, overwrite=False, json_out=False, **settings):
    """Run scripted closed-loop demonstrations (Panda, OSC_POSE deltas at 20 Hz) and keep the successes."""
    from racecli.config import from_cli
    from racecli.sim.demos import generate_demos
    from racecli.sim.demos_config import DemosConfig

    cfg = from_cli(DemosConfig, settings)
    _run_demos(f"demos {cfg.task}", cfg, out, overwrite, json_out, "file",
               lambda progress: generate_demos(out, cfg, overwrite=overwrite, progress=progress),
               ("mean length", lambda r: f"{r.mean_length:.1f}"))


def _generate_command():
    from racecli.config import cli_parameters
    from racecli.sim.demos_config import DemosConfig

    return command(_generate, cli_parameters(DemosConfig), opt("out", Path, ..., "--out", help="Output robomimic HDF5."),
                   overwrite_opt(), json_opt())


demos_app.command("generate")(_generate_command())


def _so101(*, out: Path, overwrite=False, json_out=False, **settings):
    """Record scripted so101-transfer demonstrations on the simulated SO-101 as a LeRobot dataset (lerobot's own writer)."""
    from racecli.config import from_cli
    from racecli.sim.demos_config import SO101DemosConfig
    from racecli.sim.so101_record import record_so101

    cfg = from_cli(SO101DemosConfig, settings)
    _run_demos("demos so101-transfer", cfg, out, overwrite, json_out, "dir",
               lambda progress: record_so101(out, cfg.n, cfg.seed, camera_height=cfg.camera_height, overwrite=overwrite,
                                             progress=progress),
               ("mean success s", lambda r: f"{r.mean_success_time:.2f}"))


def _so101_command():
    from racecli.config import cli_parameters
    from racecli.sim.demos_config import SO101DemosConfig

    return command(_so101, cli_parameters(SO101DemosConfig), opt("out", Path, ..., "--out", help="Output LeRobot dataset folder."),
                   overwrite_opt(), json_opt())


demos_app.command("so101")(_so101_command())


def _relabel(src: Path, out: Path, *, overwrite=False, dry_run=False, json_out=False, **settings):
    """Turn action commands into desired-next-state targets (paper §3.1); the original actions are kept."""
    from racecli.config import as_dict, from_cli
    from racecli.datasets.config import RelabelConfig
    from racecli.datasets.relabel import relabel as run

    cfg = from_cli(RelabelConfig, settings)
    with _bar("relabel") as bar:
        t = bar.add_task("demos", total=None)
        doc = run(src, out, cfg, overwrite=overwrite, dry_run=dry_run, progress=lambda k, n: bar.update(t, completed=k, total=n))
    doc = {**provenance({"input": str(src)}, as_dict(cfg)), **doc}
    if json_out:
        print_json(doc)
        return
    table = Table(title=f"relabel {src.name} ({doc['format']}){' — dry run, nothing written' if dry_run else ''}")
    table.add_column("field")
    table.add_column("value")
    for k in ("episodes", "frames", "action_dim", "command_dim", "action_names", "output"):
        if k in doc:
            table.add_row(k, str(doc[k]))
    if doc.get("max_abs_diff"):
        table.add_row("max |action - command|", ", ".join(f"{v:.3g}" for v in doc["max_abs_diff"]))
    if doc.get("max_step"):
        table.add_row("max step between targets", ", ".join(f"{v:.3g}" for v in doc["max_step"]))
    print_table(table)


def _convert(src: Path, out: Path, *, overwrite=False, json_out=False, **settings):
    """Convert robomimic HDF5 <-> LeRobot v3.0 (observation.state, observation.environment_state, action)."""
    from racecli.config import as_dict, from_cli
    from racecli.datasets.config import ConvertConfig
    from racecli.datasets.lerobot_io import convert as run

    cfg = from_cli(ConvertConfig, settings)
    with _bar("convert") as bar:
        t = bar.add_task("episodes", total=None)
        doc = run(src, out, cfg, overwrite=overwrite, progress=lambda k, n: bar.update(t, completed=k, total=n))
    doc = {**provenance({"input": str(src)}, as_dict(cfg)), **doc}
    if json_out:
        print_json(doc)
        return
    console.print(f"converted {src} -> {out}: {doc['episodes']} episodes, {doc['frames']} frames", highlight=False)


def _commands():
    from racecli.config import cli_parameters
    from racecli.datasets.config import ConvertConfig, RelabelConfig

    src = arg("src", Path, "robomimic HDF5 or LeRobot dataset folder.")
    dry = opt("dry_run", bool, False, "--dry-run", help="Print what would change; write nothing.")
    return (command(_relabel, src, arg("out", Path, "Output (same format)."), cli_parameters(RelabelConfig),
                    overwrite_opt(), dry, json_opt()),
            command(_convert, src, arg("out", Path, "Output (the other format)."), cli_parameters(ConvertConfig),
                    overwrite_opt(), json_opt()))


relabel, convert = _commands()


def _report(runs: list[Path], *, out: Path | None = None, markdown=None, overwrite=False, json_out=False, **settings):
    """A self-contained HTML report with the paper's figures."""
    from racecli.config import as_dict, from_cli
    from racecli.errors import InputError
    from racecli.io.atomic import check_output, write_text_atomic
    from racecli.report.build import KEY_HEADERS, _key_cells, build_html, key_rows, plain
    from racecli.report.build import markdown as to_markdown
    from racecli.report.config import ReportConfig
    from racecli.report.inputs import collect

    cfg = from_cli(ReportConfig, settings)
    title = cfg.title
    if out is None and markdown is None:
        raise InputError("no output: give --out REPORT.html, --markdown SUMMARY.md, or both")
    if out is not None:
        check_output(out, overwrite, runs)
    if markdown is not None:
        check_output(markdown, overwrite, runs)
        if out is not None and Path(markdown).resolve() == Path(out).resolve():
            raise InputError(f"--markdown {markdown} is the same file as --out; give two different outputs")
    inputs = collect(runs)
    if out is not None:
        write_text_atomic(out, build_html(inputs, title), overwrite, inputs=runs)
    if markdown is not None:
        write_text_atomic(markdown, to_markdown(inputs, title), overwrite, inputs=runs)
    if json_out:
        print_json({**provenance({"runs": [str(r) for r in runs]}, as_dict(cfg)),
                    "report": None if out is None else str(out), "markdown": None if markdown is None else str(markdown),
                    "rows": key_rows(inputs)})
        return
    table = Table(title=title)
    for h in KEY_HEADERS:
        table.add_column(h)
    for r in key_rows(inputs):
        table.add_row(*_key_cells(r, plain))
    print_table(table)
    for what, path in (("report", out), ("summary", markdown)):
        if path is not None:
            console.print(f"{what}: {path}", highlight=False)


def _report_command():
    from racecli.config import cli_parameters
    from racecli.report.config import ReportConfig

    return command(_report, arg("runs", list[Path], "Run folders or result files (results.json, retime-log/eval-log JSON)."),
                   cli_parameters(ReportConfig), opt("out", Path | None, None, "--out", help="Output HTML file."),
                   opt("markdown", Path | None, None, "--markdown", help="A Markdown summary (a results README, a PR)."),
                   overwrite_opt(), json_opt())


report = _report_command()
