"""What a worker process runs for one job (local pool and Ray alike)."""

from __future__ import annotations

import importlib
import os

FAULT_ENV = "RACE_FAULT_CRASH_ONCE"  # testing: a path; the first job to create it kills its worker

_INITIALISED: dict = {}


def resolve(name: str):
    module, _, attr = name.partition(":")
    return getattr(importlib.import_module(module), attr)


def _inject_fault() -> None:
    marker = os.environ.get(FAULT_ENV)
    if not marker:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    os._exit(70)  # a hard crash, as when the OOM killer or a lost node takes the worker


def call_job(fn: str, init: str | None, init_args: tuple, job_args):
    """Initialise this process once per (init, init_args), then run fn(job_args)."""
    if init is not None:
        key = (init, repr(init_args))
        if key not in _INITIALISED:
            _INITIALISED.clear()
            resolve(init)(*init_args)
            _INITIALISED[key] = True
    _inject_fault()
    return resolve(fn)(job_args)
