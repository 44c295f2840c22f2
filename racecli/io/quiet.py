"""Keeping native libraries' own printing off the one-line error."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading

_LOCK = threading.Lock()


@contextlib.contextmanager
def native_stderr_silenced():
    """Discard what C/C++ code writes to file descriptor 2 inside the block (urdfdom prints its
    parse errors there); Python's own sys.stderr is flushed first and left as it is."""
    with _LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError):
            pass
        try:
            saved = os.dup(2)
        except OSError:  # no fd 2 (an embedded interpreter): nothing to silence
            yield
            return
        with tempfile.TemporaryFile() as sink:
            os.dup2(sink.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
                os.close(saved)
