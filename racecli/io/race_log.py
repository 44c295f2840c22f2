"""The race run log: MCAP with JSON messages and a jsonschema per channel (docs/log-format.md;
the messages are defined once, in ``io.log_schema``).

``RaceLogWriter`` streams (constant memory: one MCAP chunk buffered), writes to a hidden partial
file beside the target and renames it on close; SIGINT (Ctrl-C) closes the log before the
interrupt propagates, so a stopped control loop keeps its log.
"""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path

import numpy as np

from racecli.io.atomic import check_output, commit_file, temp_file_beside
from racecli.io.log_schema import (
    LOG_SCHEMA_VERSION,
    RACE_TOPICS,
    SCHEMAS,
    TOPIC_CHUNK,
    TOPIC_EPISODE,
    TOPIC_JOINT_STATE,
    TOPIC_PLAN,
    ChunkEvent,
)

CHUNK_BYTES = 128 * 1024  # small MCAP chunks: a crash loses at most this much of a log
__all__ = ["CHUNK_BYTES", "LOG_SCHEMA_VERSION", "RACE_TOPICS", "SCHEMAS", "TOPIC_CHUNK", "TOPIC_EPISODE",
           "TOPIC_JOINT_STATE", "TOPIC_PLAN", "ChunkEvent", "RaceLogWriter", "plan_message"]


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _list(a):
    return None if a is None else np.asarray(a, dtype=float).tolist()


def _finite_or_none(x):
    x = float(x)
    return x if np.isfinite(x) else None


def plan_message(chunk_id: int, t_start: float, result, hz: float = 100.0) -> dict:
    """A /race/plan message from a RetimeResult, its trajectory sampled at ``hz`` (end included)."""
    n = max(2, int(np.ceil(result.duration * hz)) + 1)
    t = np.linspace(0.0, result.duration, n)
    q, _, _ = result.sample(t)
    return {
        "chunk_id": int(chunk_id),
        "t_start": float(t_start),
        "status": result.status,
        "reason": result.reason,
        "duration": float(result.duration),
        "nominal_duration": float(result.nominal_duration),
        "k0": [_finite_or_none(result.k0[0]), _finite_or_none(result.k0[1])],
        "t": (t + t_start).tolist(),
        "q": q.tolist(),
    }


class RaceLogWriter:
    """Write a race log. Use as a context manager, or call ``close()``. A control loop that raises
    keeps what it logged (``keep_on_error``); tools that must not leave partial output pass False.

    >>> with RaceLogWriter("run.mcap", robot="panda", joint_names=robot.joint_names) as log:
    ...     log.joint_state(t, q, qd, q_des=q_des)
    ...     log.chunk(ChunkEvent(0, t_obs, t_ready, 0.05, q_obs, qd_obs, waypoints))
    """

    def __init__(
        self,
        path: str | Path,
        robot: str,
        joint_names,
        overwrite: bool = False,
        extra_metadata: dict | None = None,
        handle_sigint: bool = True,
        keep_on_error: bool = True,
        inputs=(),
    ):
        from mcap.writer import Writer

        from racecli import __version__

        self.path = check_output(path, overwrite, inputs)
        self._overwrite = overwrite
        self._tmp = temp_file_beside(self.path, ".partial")  # unique per writer: concurrent writers never share it
        self._fh = open(self._tmp, "wb")
        self._w = Writer(self._fh, chunk_size=CHUNK_BYTES)
        self._w.start(profile="", library=f"race {__version__}")
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            self._register(topic, schema)
        meta = {
            "schema_version": str(LOG_SCHEMA_VERSION),
            "race_version": __version__,
            "robot": robot,
            "joint_names": json.dumps(list(joint_names)),
        }
        meta.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in (extra_metadata or {}).items()})
        self._w.add_metadata("race", meta)
        self._keep_on_error = keep_on_error
        self._closed = False
        self._lock = threading.Lock()
        self._prev_handler = None
        if handle_sigint and threading.current_thread() is threading.main_thread():
            self._prev_handler = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._on_sigint)

    def _register(self, topic: str, schema: dict) -> int:
        sid = self._w.register_schema(name=schema.get("title", topic), encoding="jsonschema", data=json.dumps(schema).encode())
        cid = self._w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = cid
        return cid

    def add_channel(self, topic: str, schema: dict) -> None:
        if topic not in self._channels:
            self._register(topic, schema)

    def copy_channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str) -> None:
        """Register a channel copied from another log (raw schema), unless the topic exists."""
        if topic not in self._channels:
            sid = self._w.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data) if schema_name else 0
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid)

    def _on_sigint(self, signum, frame):
        self.close()
        prev = self._prev_handler
        if callable(prev):
            prev(signum, frame)
        else:
            raise KeyboardInterrupt

    # ------------------------------------------------------------------ messages
    def write(self, topic: str, t: float, msg: dict) -> None:
        data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
        self.write_raw(topic, _ns(t), data)

    def write_raw(self, topic: str, log_time_ns: int, data: bytes) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError("log is closed")
            self._w.add_message(self._channels[topic], log_time=int(log_time_ns), data=data, publish_time=int(log_time_ns))

    def joint_state(self, t, q, qd, q_des=None, gripper=None) -> None:
        self.write(TOPIC_JOINT_STATE, t, {"t": float(t), "q": _list(q), "qd": _list(qd), "q_des": _list(q_des),
                                          "gripper": None if gripper is None else float(gripper)})

    def chunk(self, c: ChunkEvent) -> None:
        """Log one chunk (``io.log_schema.ChunkEvent``), at its ``t_ready``."""
        self.write(TOPIC_CHUNK, c.t_ready, {
            "id": int(c.id), "t_obs": float(c.t_obs), "t_ready": float(c.t_ready), "dt": float(c.dt),
            "q_obs": _list(c.q_obs), "qd_obs": _list(c.qd_obs), "waypoints": _list(c.waypoints), "gripper": _list(c.gripper),
            "n_candidates": int(c.n_candidates), "selected": None if c.selected is None else int(c.selected),
            "candidates": _list(c.candidates), "discarded": None if c.discarded is None else int(c.discarded),
        })

    def plan(self, chunk_id: int, t_start: float, result, hz: float = 100.0, topic: str = TOPIC_PLAN) -> None:
        self.write(topic, t_start, plan_message(chunk_id, t_start, result, hz))

    def episode(self, episode: int, event: str, t: float, success: bool | None = None) -> None:
        self.write(TOPIC_EPISODE, t, {"episode": int(episode), "event": event, "t": float(t), "success": success})

    # ------------------------------------------------------------------ closing
    def close(self) -> Path:
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            try:
                self._w.finish()
                self._fh.flush()
                self._fh.close()
                commit_file(self._tmp, self.path, self._overwrite)
            except BaseException:
                self._fh.close()
                self._tmp.unlink(missing_ok=True)
                raise
        if self._prev_handler is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._prev_handler)
        return self.path

    def abort(self) -> None:
        """Discard the log (nothing is left at the target path)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._fh.close()
            self._tmp.unlink(missing_ok=True)
        if self._prev_handler is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._prev_handler)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None or exc_type is KeyboardInterrupt or self._keep_on_error:
            self.close()
        else:
            self.abort()
        return False
