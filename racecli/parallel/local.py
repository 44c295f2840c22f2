"""The local backend: this process, or a spawn process pool that is rebuilt when a worker dies."""

from __future__ import annotations

from racecli.parallel.worker import call_job


def die_with_parent(parent: int) -> None:
    """In a pool worker: end when the process that started it does (Linux: PR_SET_PDEATHSIG), so
    that a run killed from outside (SIGTERM, SIGKILL) leaves no worker behind, working through
    the jobs already queued to it and then waiting for ever."""
    import os
    import signal
    import sys

    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent was gone before that
        os._exit(1)


def _stop(pool) -> None:
    """End a process pool at once (an interrupted or failed run): queued jobs are cancelled and the
    workers are terminated, so that none goes on with its episode (or writes its log) after the
    run has ended. A Ctrl-C at a terminal reaches the workers too; a SIGINT sent to this process
    alone does not, and ``shutdown`` would wait for their running jobs."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # (shutdown forgets them)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(timeout=5)
        if proc.is_alive():  # (a worker still starting up on a loaded machine)
            proc.kill()
            proc.join(timeout=5)


def run_local(fn, jobs, initializer: tuple, pool, on_result, stats) -> None:
    """``initializer``: ("module:function" or None, its arguments); ``pool``: a ``WorkerPool``."""
    from racecli.errors import JobsFailedError, RaceError

    init, init_args = initializer
    workers, max_retries = pool.workers, pool.max_retries

    if workers <= 1:
        from racecli.parallel.worker import resolve

        if init is not None:
            resolve(init)(*init_args)
        f = resolve(fn)
        for key, args in jobs:
            value = f(args)
            stats.completed += 1
            if on_result:
                on_result(key, value)
        return
    import multiprocessing as mp
    import os
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    todo = list(jobs)
    attempts: dict = {}
    ctx = mp.get_context("spawn")
    while todo:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),))
        broken = False
        try:
            pending = {pool.submit(call_job, fn, init, init_args, args): (key, args) for key, args in todo}
            todo = []
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    key, args = pending.pop(fut)
                    try:
                        value = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        todo.append((key, args))
                        continue
                    except RaceError:
                        raise
                    except Exception as exc:
                        raise JobsFailedError(f"job {key} failed: {type(exc).__name__}: {exc}") from exc
                    stats.completed += 1
                    if on_result:
                        on_result(key, value)
        except BaseException:
            _stop(pool)
            raise
        pool.shutdown(wait=True)
        if broken:
            stats.worker_failures += 1
            for key, _ in todo:
                attempts[key] = attempts.get(key, 1) + 1
                if attempts[key] > max_retries + 1:
                    raise JobsFailedError(f"job {key}: its worker died {attempts[key] - 1} times (max retries {max_retries})")
            stats.retried_jobs += len(todo)
            stats.attempts.update({k: attempts[k] for k, _ in todo})
