"""What a worker process runs for one job (local pool and Ray alike)."""

from __future__ import annotations

import importlib

_INITIALISED: dict = {}


def resolve(name: str):
    module, _, attr = name.partition(":")
    return getattr(importlib.import_module(module), attr)


def call_job(fn: str, init: str | None, init_args: tuple, job_args):
    """Initialise this process once per (init, init_args), then run fn(job_args)."""
    if init is not None:
        key = (init, repr(init_args))
        if key not in _INITIALISED:
            _INITIALISED.clear()
            resolve(init)(*init_args)
            _INITIALISED[key] = True
    return resolve(fn)(job_args)
