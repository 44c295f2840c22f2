"""Run independent jobs (eval episodes, log files) on a local process pool or on Ray.

Not a scheduler: ``run_jobs`` hands each job to ``concurrent.futures`` (``backend="local"``) or to
Ray tasks (``backend="ray"``, the optional extra ``race-toolkit[ray]``), calls ``on_result`` in the
driver as results arrive (in completion order; callers order by key), and resubmits a job whose
worker process died or whose node was lost, up to ``max_retries`` times, counting the retries.
An exception raised inside a job is not retried: it fails the run with the job's message.

Jobs name their function and an optional per-process initialiser as "module:function" strings, so
the same job runs in a spawned local process or a Ray worker on another machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from racecli.parallel.worker import call_job  # noqa: F401  (the worker entry point)

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class WorkerPool:
    """Where jobs run. ``backend`` "local": ``workers`` <= 1 runs in this process, more a spawn
    process pool; "ray": Ray tasks (``address`` None starts a local Ray with ``workers`` CPUs;
    "auto" or HOST:PORT joins a running cluster). A job whose worker died is resubmitted up to
    ``max_retries`` times."""

    backend: str = "local"
    workers: int = 1
    address: str | None = None
    max_retries: int = 3

    def __post_init__(self):
        from racecli.errors import InputError, UnknownNameError

        if self.backend not in BACKENDS:
            raise UnknownNameError("backend", self.backend, BACKENDS)
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise InputError(f"--workers must be >= 1; found {self.workers!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise InputError(f"max_retries must be a whole number >= 0; found {self.max_retries!r}")


@dataclass
class RunStats:
    backend: str
    workers: int
    submitted: int = 0
    completed: int = 0
    worker_failures: int = 0  # worker processes that died / nodes lost
    retried_jobs: int = 0  # jobs resubmitted because of those
    attempts: dict = field(default_factory=dict)  # key -> attempts, for jobs that needed more than one

    def as_dict(self) -> dict:
        return {"backend": self.backend, "workers": self.workers, "submitted": self.submitted,
                "completed": self.completed, "worker_failures": self.worker_failures,
                "retried_jobs": self.retried_jobs, "attempts": {str(k): v for k, v in self.attempts.items()}}


def run_jobs(fn: str, jobs: list, *, init: str | None = None, init_args: tuple = (), pool: WorkerPool = WorkerPool(),
             on_result=None) -> RunStats:
    """Run ``fn(job_args)`` for each ``(key, job_args)`` in ``jobs`` on ``pool``; ``on_result(key,
    value)`` in the driver for each. ``init(*init_args)`` runs once per worker process before its
    first job."""
    stats = RunStats(pool.backend, pool.workers, submitted=len(jobs))
    if not jobs:
        return stats
    if pool.backend == "ray":
        from racecli.parallel.ray_backend import run_on_ray

        run_on_ray(fn, jobs, (init, init_args), pool, on_result, stats)
    else:
        from racecli.parallel.local import run_local

        run_local(fn, jobs, (init, init_args), pool, on_result, stats)
    return stats
