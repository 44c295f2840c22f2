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

__all__ = ["DEFERRED", "EXECUTED", "EXECUTORS", "METHODS", "ActionFF", "ActionFFAsync", "ActionFFInpaint", "PolicyChunk",
           "REFUSED", "Executor", "Method", "Race", "Setpoint", "StateFF", "make_executor", "parse_method"]
