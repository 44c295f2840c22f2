"""Real-time scheduling of the control loop's thread (``RobotClientConfig.realtime_priority``).

A control loop at 100 Hz on a busy machine misses ticks: the policy server, a camera and the
desktop share its cores, and a missed tick holds a stale goal on the servos while the arm moves on.
``realtime(priority)`` runs the calling thread under Linux's ``SCHED_FIFO`` at that priority (it
preempts every normal thread, and sleeps between ticks, so the rest of the machine still runs) and
lowers Python's thread switch interval so that the loop waits less for the interpreter lock when
it wakes. Both are restored when the block ends: nothing outlasts the run. A loop that cannot keep
its rate under ``SCHED_FIFO`` would never sleep and hold its core; the control loop sleeps
``REALTIME_YIELD`` after a late tick.

Permission: root, ``CAP_SYS_NICE``, or an ``rtprio`` limit of at least the priority (e.g. in
``/etc/security/limits.conf``: ``@robot - rtprio 50``; ``ulimit -r`` shows it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from racecli.errors import InputError

SWITCH_INTERVAL = 0.0005  # s: Python's thread switch interval while the loop runs real-time (default 0.005)
MAX_PRIORITY = 99
REALTIME_YIELD = 0.0005  # s: a late tick of a real-time loop still sleeps this long (the other threads on its core run)


@contextmanager
def realtime(priority: int) -> Iterator[None]:
    """The calling thread under ``SCHED_FIFO`` at ``priority`` (1-99) for the block; 0: unchanged.
    Raises InputError where the system has no ``SCHED_FIFO`` or the process may not use it."""
    if not priority:
        yield
        return
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        raise InputError(f"--realtime-priority {priority} needs Linux's SCHED_FIFO; this system ({sys.platform}) has none")
    if not 1 <= priority <= MAX_PRIORITY:
        raise InputError(f"--realtime-priority must be 0 (off) or 1-{MAX_PRIORITY}; found {priority}")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        limit = _rtprio_limit()
        raise InputError(f"--realtime-priority {priority}: SCHED_FIFO is not permitted for this process (it needs root, "
                         f"CAP_SYS_NICE or an rtprio limit >= {priority}; found rtprio limit {limit})") from None
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    try:
        yield
    finally:
        sys.setswitchinterval(switch)
        os.sched_setscheduler(0, policy, param)


def _rtprio_limit() -> str:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (ImportError, AttributeError, OSError, ValueError):
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
