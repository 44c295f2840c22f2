"""The runtime a control loop uses: executors that turn timestamped chunks into setpoints."""

from racecli.runtime.executors import (
    DEFERRED,
    EXECUTED,
    EXECUTORS,
    METHODS,
    REFUSED,
    ActionFF,
    ActionFFAsync,
    ActionFFInpaint,
    Executor,
    Method,
    PolicyChunk,
    Race,
    Setpoint,
    StateFF,
    make_executor,
    parse_method,
)
from racecli.runtime.sail import Sail, speed_profile

__all__ = ["DEFERRED", "EXECUTED", "EXECUTORS", "METHODS", "ActionFF", "ActionFFAsync", "ActionFFInpaint", "PolicyChunk",
           "REFUSED", "Executor", "Method", "Race", "Sail", "Setpoint", "StateFF", "make_executor", "parse_method",
           "speed_profile"]
