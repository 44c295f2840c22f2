"""Ctrl-C that is never lost.

Python ignores an exception raised while it runs a weakref callback or a ``__del__`` ("Exception
ignored in ... KeyboardInterrupt"); h5py and datasets run many of them, so a SIGINT landing there
would let a command finish and publish its output. The ``race`` entry point installs
``install_handler()``: SIGINT records the request and raises KeyboardInterrupt as Python's default
handler does. Long loops and every output commit call ``check()``, which raises again if a request
was recorded, so an interrupted command always ends with exit 130 and no new output.

Importing this module (or racecli) installs nothing; a library user's process keeps its handlers.
"""

from __future__ import annotations

import signal
import threading

_requested = threading.Event()


def requested() -> bool:
    return _requested.is_set()


def check() -> None:
    """Raise KeyboardInterrupt if Ctrl-C was pressed since the handler was installed."""
    if _requested.is_set():
        raise KeyboardInterrupt


def _on_sigint(signum, frame):
    _requested.set()
    raise KeyboardInterrupt


def install_handler() -> None:
    """Record every SIGINT (main thread only; the ``race`` entry point calls it)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_sigint)


def reset() -> None:
    _requested.clear()
