"""The Ray backend: one Ray task per job; lost workers and nodes are resubmitted by the driver."""

from __future__ import annotations

import os

from racecli.parallel.worker import call_job

_FORWARD_ENV = ("RACE_", "HF_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_", "MUJOCO_GL")


def _ray():
    try:
        import ray
    except ImportError:
        from racecli.errors import DependencyError

        raise DependencyError("ray", "ray") from None
    return ray


def connect(address: str | None, workers: int):
    """Join a cluster (address "auto" or HOST:PORT) or start a local Ray with ``workers`` CPUs.
    Returns (ray, started_here)."""
    ray = _ray()
    if ray.is_initialized():
        return ray, False
    env = {k: v for k, v in os.environ.items() if k.startswith(_FORWARD_ENV)}
    import logging

    kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR, runtime_env={"env_vars": env})
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers, **kw)
    except ConnectionError as exc:
        from racecli.errors import InputError

        raise InputError(f"cannot reach the Ray cluster at {address!r} (start one with `ray start --head`): {exc}") from None
    return ray, True


def run_on_ray(fn, jobs, initializer: tuple, pool, on_result, stats) -> None:
    """``initializer``: ("module:function" or None, its arguments); ``pool``: a ``WorkerPool``."""
    import contextlib
    import sys

    # Ray's driver prints worker deaths ("(raylet) A worker died ...") to stdout: keep stdout for results
    with contextlib.redirect_stdout(sys.stderr):
        _run_on_ray(fn, jobs, initializer, pool, on_result, stats)


def _run_on_ray(fn, jobs, initializer: tuple, pool, on_result, stats) -> None:
    from racecli.errors import JobsFailedError, RaceError

    init, init_args = initializer
    workers, address, max_retries = pool.workers, pool.address, pool.max_retries

    ray, started = connect(address, workers)
    lost = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.ObjectLostError,
            ray.exceptions.OwnerDiedError, ray.exceptions.LocalRayletDiedError)
    # the driver resubmits (counted); Ray's own retries stay off so that every retry is seen here
    task = ray.remote(num_cpus=1, max_retries=0)(call_job)
    attempts: dict = {}
    pending = {}
    try:
        for key, args in jobs:
            pending[task.remote(fn, init, init_args, args)] = (key, args)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            key, args = pending.pop(ref)
            try:
                value = ray.get(ref)
            except lost as exc:
                stats.worker_failures += 1
                attempts[key] = attempts.get(key, 1) + 1
                if attempts[key] > max_retries + 1:
                    raise JobsFailedError(f"job {key}: lost its worker {attempts[key] - 1} times (max retries {max_retries}): "
                                          f"{type(exc).__name__}") from None
                stats.retried_jobs += 1
                stats.attempts[key] = attempts[key]
                pending[task.remote(fn, init, init_args, args)] = (key, args)
                continue
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                if isinstance(cause, RaceError):
                    raise cause from None
                raise JobsFailedError(f"job {key} failed: {type(cause).__name__}: {str(cause).splitlines()[0] if str(cause) else ''}") from None
            stats.completed += 1
            if on_result:
                on_result(key, value)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
