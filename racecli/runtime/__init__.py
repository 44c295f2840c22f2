"""The runtime a control loop uses: executors that turn timestamped chunks into setpoints."""

from racecli.runtime.executors import EXECUTORS, Chunk, Setpoint, make_executor

__all__ = ["Chunk", "EXECUTORS", "Setpoint", "make_executor"]
