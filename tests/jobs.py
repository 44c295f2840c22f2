"""Job functions for the parallel tests (importable by spawned and Ray workers through sys.path /
PYTHONPATH); race's own worker code carries no test hooks."""

import math
import os


def crash_once(args):
    """sqrt(value), except that the first job to create ``marker`` kills its worker process hard,
    as the OOM killer or a lost node would."""
    marker, value = args
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return math.sqrt(value)
    os.close(fd)
    os._exit(70)
