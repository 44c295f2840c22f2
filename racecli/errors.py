"""The one exception family of race.

Every failure a user can cause (bad input, unknown names, infeasible requests) raises a
subclass of :class:`RaceError`. The CLI turns them into one red line and exit code 2.
"""

from __future__ import annotations

from collections.abc import Iterable


class RaceError(Exception):
    """Base class of every error race raises on purpose."""

    exit_code = 2


class InputError(RaceError):
    """An input (array, file, option) is not what was expected."""


class ShapeError(InputError):
    """An array has the wrong shape (e.g. wrong joint count)."""


class NonFiniteError(InputError):
    """An array holds NaN or infinite values."""


class UnknownNameError(RaceError):
    """A name (robot profile, objective, format, ...) is not one of the valid choices."""

    def __init__(self, kind: str, name: str, choices: Iterable[str]):
        self.kind = kind
        self.name = name
        self.choices = sorted(choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.choices)}")


class UnknownRobotError(UnknownNameError):
    def __init__(self, name: str, choices: Iterable[str]):
        super().__init__("robot", name, choices)


class RobotModelError(RaceError):
    """A robot model (URDF, MJCF, limits file) could not be built."""


class FileFormatError(InputError):
    """A file exists but its content is malformed (JSON, TOML, HDF5, MCAP ...)."""


class OutputExistsError(RaceError):
    """The output path exists and --overwrite was not given."""

    def __init__(self, path: object):
        super().__init__(f"output {path} already exists; pass --overwrite to replace it")


class DependencyError(RaceError):
    """An optional dependency (extra) is needed but not installed."""

    def __init__(self, package: str, extra: str):
        super().__init__(
            f"this needs the optional package {package!r}; install it with: pip install 'race-toolkit[{extra}]'"
        )


def all_finite(array) -> bool:
    """Whether every value of a numeric array is finite: a finite sum says so at a third of
    isfinite's cost; only a sum that is not finite (NaN/inf, or finite values overflowing) is
    looked at value by value."""
    import math

    import numpy as np

    try:
        if math.isfinite(np.add.reduce(array, None)):
            return True
    except (TypeError, ValueError):
        pass
    return bool(np.isfinite(array).all())


def check_finite(name: str, array) -> None:
    """Raise NonFiniteError if ``array`` holds NaN/inf (numpy imported lazily by the caller)."""
    import numpy as np

    if not all_finite(array):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise NonFiniteError(f"{name} must be finite; found {array[idx]} at index {idx}")


class JobsFailedError(RaceError):
    """Distributed jobs failed: an error inside a job, or a worker lost more often than retried."""


class InterruptedRunError(RaceError):
    """A run was interrupted (Ctrl-C); what finished is kept and the run can be resumed."""

    exit_code = 130
