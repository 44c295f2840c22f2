"""Fault injection from outside: kill one busy worker process once, as the OOM killer or a lost
node would. Nothing in race's own code knows about it."""

from __future__ import annotations

import os
import signal
import threading
import time

import psutil


def _cmdline(p) -> str:
    try:
        return " ".join(p.cmdline())
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return ""


def local_pool_worker():
    """A spawn pool worker of this process (not the resource tracker)."""
    me = psutil.Process(os.getpid())
    for p in me.children(recursive=True):
        if "spawn_main" in _cmdline(p):
            return p
    return None


def busy_ray_worker():
    """A Ray worker while it executes race's job function (Ray titles it ``ray::call_job``)."""
    for p in psutil.process_iter():
        if _cmdline(p).startswith("ray::call_job"):
            return p
    return None


class KillOneWorker:
    """``with KillOneWorker(find, ready):`` polls until ``ready()`` and ``find()`` gives a process,
    SIGKILLs it once and records its pid in ``killed``."""

    def __init__(self, find, ready=lambda: True, poll_s: float = 0.005):
        self.find, self.ready, self.poll_s = find, ready, poll_s
        self.killed = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            if self.ready():
                p = self.find()
                if p is not None:
                    try:
                        os.kill(p.pid, signal.SIGKILL)
                        self.killed = p.pid
                        return
                    except ProcessLookupError:
                        pass
            time.sleep(self.poll_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        return False
