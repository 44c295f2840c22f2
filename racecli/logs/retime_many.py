"""`race retime-log` over several logs: one job per file (local pool or Ray), one summary for all."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from racecli.logs.config import RetimeLogConfig


@dataclass(frozen=True)
class LogJob:
    """One log to retime: the run's config, the input and its output (or None)."""

    cfg: RetimeLogConfig
    log: str
    out: str | None
    overwrite: bool


def _retime_one(job: LogJob) -> dict:
    """Worker: retime one log; returns its report and the per-setting samples the summary merges."""
    from racecli.logs.retime_log import retime_log

    rep = retime_log(job.log, job.cfg, job.out, overwrite=job.overwrite, keep_rows=False)
    samples = {s.name: {"speedups": list(map(float, s.speedups)), "k0_sizes": list(map(float, s.k0_sizes)),
                        "smoothness": list(map(float, s.smoothness)), "reasons": dict(s.reasons)} for s in rep.settings}
    return {"report": rep.as_dict(), "samples": samples}


def output_paths(logs: list[Path], out_dir: Path | None) -> list[Path | None]:
    """One output per input inside ``out_dir`` (the input's file name); names must not collide."""
    from racecli.errors import InputError

    if out_dir is None:
        return [None] * len(logs)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out must be a folder when retiming several logs; found the file {out_dir}")
    seen: dict = {}
    for log in logs:
        if log.name in seen:
            raise InputError(f"two inputs share the file name {log.name!r} ({seen[log.name]} and {log}); "
                             "their outputs would collide in --out")
        seen[log.name] = log
    return [out_dir / log.name for log in logs]


def retime_logs(logs: list[Path], cfg: RetimeLogConfig, out_dir: Path | None = None, *, overwrite: bool = False,
                progress=None) -> dict:
    """Retime every log under ``cfg`` (one job each, on ``cfg.backend`` with ``cfg.workers``);
    returns the per-log reports and a summary per setting over all of them.
    ``progress(done, total)`` after each file."""
    from racecli.errors import InputError
    from racecli.io.atomic import check_output
    from racecli.logs.retime_log import SettingSummary
    from racecli.parallel import run_jobs

    outs = output_paths(logs, out_dir)
    for log in logs:
        if not Path(log).is_file():
            raise InputError(f"log not found: {log}")
    if out_dir is not None:  # only once the inputs are there: nothing is left behind otherwise
        from racecli.io.atomic import check_not_input

        check_not_input(out_dir, logs, what="--out folder")
        if not out_dir.parent.is_dir():
            raise InputError(f"output folder {out_dir.parent} does not exist")
        if out_dir.is_dir():  # a new folder holds no previous output
            for out in outs:
                check_output(out, overwrite, tuple(logs))
        out_dir.mkdir(exist_ok=True)
    settings = cfg.settings()
    jobs = [(k, LogJob(cfg, str(log), str(out) if out else None, overwrite)) for k, (log, out) in enumerate(zip(logs, outs))]
    results: dict = {}

    def on_result(k, value):
        results[k] = value
        if progress:
            progress(len(results), len(jobs))

    from racecli.io.atomic import sweep_temporaries

    with sweep_temporaries(outs):  # a worker killed mid-write leaves its hidden partial file
        stats = run_jobs("racecli.logs.retime_many:_retime_one", jobs, pool=cfg.pool, on_result=on_result)
    merged = {}
    for name, margin in settings:
        s = SettingSummary(name, margin)
        for k in range(len(jobs)):
            rep = next(x for x in results[k]["report"]["settings"] if x["setting"] == name)
            smp = results[k]["samples"][name]
            s.chunks += rep["chunks"]
            s.ok += rep["ok"]
            s.fallback += rep["fallback"]
            s.reasons.update(smp["reasons"])
            s.nominal_total += rep["nominal_total_s"]
            s.retimed_total += rep["retimed_total_s"]
            s.speedups += smp["speedups"]
            s.k0_sizes += smp["k0_sizes"]
            s.smoothness += smp["smoothness"]
        merged[name] = s.as_dict()
    return {"logs": [results[k]["report"] for k in range(len(jobs))], "settings": list(merged.values()),
            "retries": {"worker_failures": stats.worker_failures, "retried_logs": stats.retried_jobs},
            "run": stats.as_dict()}
