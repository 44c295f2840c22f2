"""The configs of the commands on run logs: `RetimeLogConfig` (`race retime-log`, the `retime_log`
stage and its jobs, one log file each) and `EvalLogConfig` (`race eval log`, the `eval_log` stage)."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import at_least, in_range, non_negative, option, optional, positive, validate
from racecli.robots.config import RobotChoice

OBJECTIVES = "racecli.core.search:OBJECTIVES"
DISCARD_MODES = "racecli.core.handoff:DISCARD_MODES"
BACKENDS = "racecli.parallel:BACKENDS"


def _best_of(v) -> str | None:
    from racecli.core.search import OBJECTIVES as names

    if v is not None and v not in names:
        from racecli.errors import UnknownNameError

        raise UnknownNameError("objective", v, names)
    return None


def _sweep(v) -> str | None:
    if v is not None:
        from racecli.logs.retime_log import parse_sweep

        parse_sweep(v, 0.9)  # names what is wrong
    return None


@dataclass(frozen=True)
class LogReading(RobotChoice):
    """How a run log is read: the robot whose joints it holds, the ROS 2 topics, truncation."""

    recover: bool = option(False, "Go on with the messages before a truncation.")
    chunk_topic: str | None = option(None, "ROS 2: JointTrajectory topic holding the chunks.")
    joint_state_topic: str = option("/joint_states", "ROS 2: JointState topic.")


@dataclass(frozen=True)
class EvalLogConfig(LogReading):
    """The metrics core on a run log."""

    demo_duration: float | None = option(None, "Mean demonstration duration, for SOD.", unit="s", check=optional(positive))

    def __post_init__(self):
        validate(self)
        self.check_robot()


@dataclass(frozen=True)
class RetimeLogConfig(LogReading):
    """Replay logged runs through offline retiming: the robot, the settings compared, how the log
    is read and where the work runs."""

    margin: float = option(0.9, "Safety margin scaling every limit (paper App. D.1).", check=in_range(0.0, 1.0, lo_open=True))
    sweep: str | None = option(None, "Compare settings in one pass, e.g. margin=0.8,0.9,1.0.", check=_sweep)
    best_of: str | None = option(None, "Re-select among logged candidates: smoothness|controllability|duration.",
                                 check=_best_of)
    smoothing: float = option(0.0, "Denoise each chunk with this strength before retiming (what-if; 0: off, as logged).",
                              check=non_negative)
    discard: str = option("elapsed", "Stale leading waypoints when the log does not say: elapsed|nearest|none.",
                          choices=DISCARD_MODES, kind="discard mode")
    plan_hz: float = option(100.0, "Sampling rate of the plans written to --out.", unit="Hz",
                            check=in_range(0.0, 10_000.0, lo_open=True))
    backend: str = option("local", "Several logs: local (process pool) | ray.", choices=BACKENDS, kind="backend")
    workers: int = option(1, "Several logs: files retimed at once.", check=at_least(1))
    address: str | None = option(None, "Ray cluster: auto or HOST:PORT (default: start a local Ray).")

    def __post_init__(self):
        validate(self)
        self.check_robot()
        from racecli.errors import InputError

        if self.address is not None and self.backend != "ray":
            raise InputError("--address is for --backend ray")

    @property
    def pool(self):
        """Where the jobs run (``parallel.WorkerPool``)."""
        from racecli.parallel import WorkerPool

        return WorkerPool(self.backend, self.workers, self.address)

    def settings(self) -> list[tuple[str, float]]:
        """The compared settings: (name, margin) per swept margin, or the one margin."""
        from racecli.logs.retime_log import parse_sweep

        return parse_sweep(self.sweep, self.margin)

    def recorded(self) -> dict:
        """What the outputs record of the settings."""
        return {"robot": self.robot or self.urdf, "sweep": self.sweep, "margin": self.margin, "best_of": self.best_of,
                "smoothing": self.smoothing}
