"""racecli.parallel: results by key whatever the worker count, lost workers resubmitted and
counted, a job's own error fails the run with one line."""

import pytest

from racecli.errors import JobsFailedError, UnknownNameError
from racecli.parallel import WorkerPool, run_jobs

JOBS = [(k, float(k * k)) for k in range(8)]


def _collect(**kw):
    out = {}
    stats = run_jobs("math:sqrt", JOBS, on_result=lambda k, v: out.__setitem__(k, v), pool=WorkerPool(**kw))
    return out, stats


def test_local_serial_and_pool_give_the_same_results():
    serial, s1 = _collect(workers=1)
    pooled, s2 = _collect(workers=2)
    assert serial == pooled == {k: float(k) for k in range(8)}
    assert s1.completed == s2.completed == 8 and s2.worker_failures == 0


def _crashing(marker, **kw):
    out = {}
    jobs = [(k, (str(marker), v)) for k, v in JOBS]
    stats = run_jobs("jobs:crash_once", jobs, on_result=lambda k, v: out.__setitem__(k, v), pool=WorkerPool(**kw))
    return out, stats


def test_a_killed_worker_is_replaced_and_counted(tmp_path):
    out, stats = _crashing(tmp_path / "crash", workers=2)
    assert (tmp_path / "crash").exists()
    assert out == {k: float(k) for k in range(8)}
    assert stats.worker_failures == 1 and stats.retried_jobs >= 1 and stats.completed == 8


def test_job_errors_and_bad_options():
    with pytest.raises(JobsFailedError, match="job 1 failed: ValueError"):
        run_jobs("math:sqrt", [(0, 1.0), (1, -1.0)], pool=WorkerPool(workers=2))
    with pytest.raises(UnknownNameError, match="local, ray"):
        WorkerPool(backend="slurm")
    with pytest.raises(Exception, match="--workers"):
        WorkerPool(workers=0)


def test_ray_backend_same_results_and_retry(tmp_path, monkeypatch):
    import os
    from pathlib import Path

    pytest.importorskip("ray")
    # Ray's workers inherit the environment: they find tests/jobs.py on PYTHONPATH
    tests_dir = str(Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [tests_dir, os.environ.get("PYTHONPATH")])))
    out, stats = _crashing(tmp_path / "crash", backend="ray", workers=2)
    assert out == {k: float(k) for k in range(8)}
    assert stats.worker_failures == 1 and stats.retried_jobs == 1 and stats.attempts


def test_an_interrupted_pool_leaves_no_worker_running():
    """Ctrl-C while workers are busy: the run ends at once and no worker goes on with its job (a
    SIGINT sent to the parent alone does not reach them)."""
    import multiprocessing as mp
    import time

    def interrupt(key, value):
        raise KeyboardInterrupt

    before = {p.pid for p in mp.active_children()}  # (other tests' children are not this pool's)
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run_jobs("time:sleep", [(0, 0.0), (1, 60.0), (2, 60.0)], on_result=interrupt, pool=WorkerPool(workers=2))
    assert time.perf_counter() - t0 < 30

    def ours_alive():
        return [p for p in mp.active_children() if p.pid not in before and p.is_alive()]

    deadline = time.monotonic() + 10  # (a terminated worker may take a moment to be reaped on a loaded machine)
    while ours_alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert ours_alive() == []
