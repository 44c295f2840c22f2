"""Read run logs (race's own, or ROS 2 JointState/JointTrajectory recordings) as a stream of events.

Reading is streaming (``mcap.stream_reader``), in file order, in constant memory. Every message is
yielded with its raw record so tools can copy channels verbatim. A truncated file raises
``TruncatedLogError`` carrying how many messages were read before the damage; with
``recover=True`` the stream simply ends there.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import orjson

from racecli.errors import FileFormatError, InputError, RaceError, ShapeError
from racecli.io.log_schema import (
    MESSAGES,
    RACE_TOPICS,
    TOPIC_CHUNK,
    TOPIC_EPISODE,
    TOPIC_JOINT_STATE,
    TOPIC_PLAN,
    ChunkEvent,
    EpisodeEvent,
    JointStateEvent,
    PlanEvent,
)

__all__ = ["ChunkEvent", "EpisodeEvent", "JointStateEvent", "JointStateRecord", "LogInfo", "LogOrderError", "LogReader",
           "PlanEvent", "RawMessage", "TruncatedLogError", "decode_race_message"]

ROS_JOINT_STATE = "sensor_msgs/msg/JointState"
ROS_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"


class TruncatedLogError(FileFormatError):
    def __init__(self, path, n_messages: int, detail: str):
        self.n_messages = n_messages
        super().__init__(
            f"{path} is truncated or damaged after {n_messages} messages ({detail}); pass --recover to go on with those"
        )


class LogOrderError(InputError):
    pass


class RawMessage(NamedTuple):
    """One message as stored, with its channel's topic and schema (a tuple: one is made per message)."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class LogInfo:
    path: Path
    kind: str  # "race" | "ros2"
    metadata: dict
    topics: dict  # topic -> schema name
    n_messages: int = 0
    truncated: bool = False


_LEADING_T = b'{"t":'


class _Where:
    """Where a message is, for error lines: the file, topic and log time (formatted only when an
    error line needs it)."""

    __slots__ = ("path", "raw")

    def __init__(self, path: Path, raw: RawMessage):
        self.path, self.raw = path, raw

    def __str__(self) -> str:
        return f"{self.path}: {self.raw.topic} at t={self.raw.log_time / 1e9:.6f} s"

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


class JointStateRecord(NamedTuple):
    """A race joint state not decoded yet (``LogReader.events(lazy_joint_states=True)``): its time
    ``t``, read from the message's leading ``"t"`` field (the text between ``{"t":`` and the first
    comma, as race's writer puts it first), and ``decode()`` for the whole event,
    parsed and checked as every decoded message is."""

    t: float
    raw: RawMessage
    nq: int
    path: Path

    def decode(self) -> JointStateEvent:
        ev = decode_race_message(self.raw, self.path, self.nq)
        if ev.t != self.t:  # a second "t" later in the object
            raise FileFormatError(f"{_Where(self.path, self.raw)}: malformed message (field t given twice: {self.t} and {ev.t})")
        return ev


class LogReader:
    """Iterate a log's events: ``for raw, event in LogReader(path, joint_names).events(): ...``

    ``joint_names`` are the robot profile's joints; race logs must match their count, ROS 2
    messages are mapped to that order by name.
    """

    def __init__(self, path: str | Path, joint_names, recover: bool = False,
                 joint_state_topic: str = "/joint_states", chunk_topic: str | None = None):
        self.path = Path(path)
        if self.path.is_dir():
            raise InputError(f"log {self.path} is a folder; expected an MCAP file")
        if not self.path.is_file():
            raise InputError(f"log file not found: {self.path}")
        self.joint_names = tuple(joint_names)
        self.recover = recover
        self.joint_state_topic = joint_state_topic
        self.chunk_topic = chunk_topic
        self.info = LogInfo(self.path, "race", {}, {})

    # ------------------------------------------------------------------ low level
    def _records(self) -> Iterator[RawMessage]:
        from racecli.io import mcap_records as M

        schemas: dict[int, tuple] = {}
        channels: dict[int, tuple] = {}  # id -> (topic, schema name, schema encoding, schema data, message encoding)
        n = 0
        make, MESSAGE = tuple.__new__, M.MESSAGE
        with open(self.path, "rb") as fh:
            try:
                for op, rec in M.records(fh):
                    if op == MESSAGE:
                        ch = channels.get(rec[0])
                        if ch is None:
                            raise FileFormatError(f"{self.path}: message on unknown channel {rec[0]}")
                        n += 1
                        self.info.n_messages = n
                        yield make(RawMessage, ch + rec[1:])
                    elif op == M.SCHEMA:
                        schemas[rec[0]] = rec
                    elif op == M.CHANNEL:
                        cid, sid, topic, encoding = rec
                        sch = schemas.get(sid)
                        channels[cid] = (topic, *(sch[1:] if sch is not None else ("", "", b"")), encoding)
                        self.info.topics[topic] = sch[1] if sch is not None else ""
                    elif op == M.METADATA:
                        if rec[0] == "race":
                            self.info.metadata = dict(rec[1])
                    elif op == M.FOOTER:
                        return
            except RaceError:
                raise
            except Exception as exc:  # truncated/damaged: McapDamage, a decompressor's error...
                self.info.truncated = True
                with open(self.path, "rb") as probe:
                    is_mcap = probe.read(8) == M.MAGIC
                if not is_mcap:
                    raise FileFormatError(f"{self.path} is not a readable MCAP file ({type(exc).__name__}: {exc})") from None
                if not self.recover:
                    raise TruncatedLogError(self.path, n, f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__) from None
                return

    # ------------------------------------------------------------------ events
    def events(self, lazy_joint_states: bool = False, skip: tuple[str, ...] = (),
               candidates: bool = True) -> Iterator[tuple[RawMessage, object | None]]:
        """``(raw, event)`` for every message in file order; ``event`` is None for a message that is
        not one of the expected kinds, or on a race topic in ``skip`` (not decoded). With
        ``lazy_joint_states`` race joint states come as ``JointStateRecord`` (time only;
        ``decode()`` parses and checks the rest), for readers that use few of them
        (``retime_log`` needs one per chunk). ``candidates=False``: race chunks come without
        their Best-of-N candidates (``ChunkEvent.candidates`` None; the field is neither
        decoded nor checked), for readers that do not use them."""
        decoders: dict[str, object] = {}
        last_t: dict[str, int] = {}
        ros_chunk_id = 0
        nq = len(self.joint_names)
        first_state_checked = False  # (lazily: the first joint state is decoded, so a log of another robot is refused there)
        race_topics, path, info = frozenset(RACE_TOPICS), self.path, self.info
        record, make = JointStateRecord, tuple.__new__
        for raw in self._records():
            topic, log_time = raw[0], raw[5]  # (RawMessage's topic and log_time)
            prev = last_t.get(topic)
            if prev is not None and log_time < prev:
                raise LogOrderError(
                    f"{path}: timestamps out of order on {topic}: log time {log_time / 1e9:.6f} s after {prev / 1e9:.6f} s"
                )
            last_t[topic] = log_time
            event = None
            if topic in race_topics and raw.message_encoding == "json":
                info.kind = "race"
                if topic in skip:
                    yield raw, None
                    continue
                if lazy_joint_states and topic == TOPIC_JOINT_STATE and first_state_checked:
                    data = raw[7]
                    if data.startswith(_LEADING_T):  # (_leading_t, inline)
                        try:
                            t = float(data[5:data.find(b",", 5)])
                        except ValueError:
                            pass
                        else:
                            yield raw, make(record, (t, raw, nq, path))
                            continue
                first_state_checked = first_state_checked or topic == TOPIC_JOINT_STATE
                event = decode_race_message(raw, self.path, nq, candidates)
            elif raw.schema_name in (ROS_JOINT_STATE, ROS_TRAJECTORY) and raw.message_encoding == "cdr":
                is_js = raw.schema_name == ROS_JOINT_STATE and raw.topic == self.joint_state_topic
                is_chunk = raw.schema_name == ROS_TRAJECTORY and (self.chunk_topic is None or raw.topic == self.chunk_topic)
                if not (is_js or is_chunk):
                    yield raw, None
                    continue
                self.info.kind = "ros2"
                where = _Where(self.path, raw)
                dec = decoders.get(raw.schema_name)
                if dec is None:
                    from mcap.records import Schema
                    from mcap_ros2.decoder import DecoderFactory

                    dec = DecoderFactory().decoder_for("cdr", Schema(id=0, name=raw.schema_name, encoding=raw.schema_encoding, data=raw.schema_data))
                    decoders[raw.schema_name] = dec
                msg = dec(raw.data)
                if is_js:
                    event = self._ros_joint_state(msg, raw, where)
                else:
                    event = self._ros_chunk(msg, raw, where, ros_chunk_id)
                    ros_chunk_id += 1
            yield raw, event

    def _map(self, names, values, where, what):
        names = list(names)
        missing = [j for j in self.joint_names if j not in names]
        if missing:
            raise ShapeError(f"{where}: {what} lacks joints {missing} of the robot; it has {names}")
        v = list(values)
        if len(v) != len(names):
            return None
        return np.array([v[names.index(j)] for j in self.joint_names], dtype=float)

    def _ros_joint_state(self, msg, raw, where):
        t = raw.log_time / 1e9
        q = self._map(msg.name, msg.position, where, "JointState")
        if q is None:
            raise ShapeError(f"{where}: JointState has {len(msg.name)} names but {len(msg.position)} positions")
        qd = self._map(msg.name, msg.velocity, where, "JointState") if len(msg.velocity) else np.zeros_like(q)
        return JointStateEvent(t, q, qd, None, None)

    def _ros_chunk(self, msg, raw, where, cid):
        t = raw.log_time / 1e9
        pts = msg.points
        if len(pts) == 0:
            raise FileFormatError(f"{where}: JointTrajectory has no points")
        w = np.stack([self._map(msg.joint_names, p.positions, where, "JointTrajectory") for p in pts])
        tfs = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in pts])
        d = np.diff(np.concatenate([[0.0], tfs]))
        if np.any(d <= 0):
            raise FileFormatError(f"{where}: JointTrajectory time_from_start must increase from > 0")
        dt = float(np.median(d))
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        t_obs = stamp if stamp > 0 else t
        z = np.full(len(self.joint_names), np.nan)
        return ChunkEvent(cid, t_obs, t, dt, z, z, w, None, None, None)

    def check_topics(self, seen_events: int) -> None:
        if seen_events == 0:
            found = ", ".join(f"{k} ({v})" for k, v in sorted(self.info.topics.items())) or "none"
            raise FileFormatError(
                f"{self.path}: none of the expected topics ({', '.join(RACE_TOPICS)}, or ROS 2 {ROS_JOINT_STATE} on "
                f"{self.joint_state_topic} and {ROS_TRAJECTORY}); topics found: {found}"
            )


def decode_race_message(raw: RawMessage, path: Path, nq: int, candidates: bool = True):
    """The event of one race message (JSON on a race topic), decoded, parsed and checked; a
    message that is not valid JSON or breaks its schema is a FileFormatError naming where it is.
    ``candidates=False``: a chunk's candidates are left out (None), unchecked."""
    where = _Where(path, raw)
    try:
        if not candidates and raw.topic == TOPIC_CHUNK:
            m = _chunk_without_candidates(raw.data)
        else:
            m = orjson.loads(raw.data)  # (a tenth of json.loads' time)
        return _race_event(raw.topic, m, where, nq)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, OverflowError) as exc:  # (orjson's error is a json.JSONDecodeError)
        raise FileFormatError(f"{where}: malformed message ({type(exc).__name__}: {exc})") from None


_CANDIDATES = b'"candidates":'


def _chunk_without_candidates(data: bytes):
    """A chunk message's JSON, decoded without its ``candidates`` field (N x L x n numbers, most
    of a Best-of-N chunk's bytes). The field is cut out of the text first where its value is a
    3-level array running to the text's last ``]]]`` with no string inside: a cut anywhere else
    would take a quote with it, or leave a text that is not JSON; then the whole text is decoded
    and the field dropped."""
    i = data.find(_CANDIDATES)
    if i >= 0:
        start = i + len(_CANDIDATES)
        end = data.rfind(b"]]]") + 3
        if end > start and data.startswith(b"[[[", start) and data.find(b'"', start, end) < 0:
            if data[end:end + 1] == b",":
                cut = data[:i] + data[end + 1:]
            elif data[i - 1:i] == b",":
                cut = data[:i - 1] + data[end:]
            else:
                cut = b""
            try:
                m = orjson.loads(cut)
            except json.JSONDecodeError:
                m = None
            if isinstance(m, dict) and "candidates" not in m:
                return m
    m = orjson.loads(data)
    if isinstance(m, dict):
        m.pop("candidates", None)
    return m


def _race_event(topic, m, where, nq):
    """The event of one race message, parsed and checked against its schema (``io.log_schema``),
    then against the robot (joint count) and the reading rules (docs/log-format.md)."""
    v = MESSAGES[topic].parse(m, where)
    if topic == TOPIC_JOINT_STATE:
        q, qd = v["q"], v["qd"]
        if q.shape != (nq,) or qd.shape != (nq,):
            raise ShapeError(f"{where}: joint state has {q.shape[0]} joints; the robot has {nq}")
        return JointStateEvent(float(v["t"]), q, qd, v["q_des"], v["gripper"])
    if topic == TOPIC_CHUNK:
        w, c = v["waypoints"], v["candidates"]
        if w.shape[1] != nq or w.shape[0] < 1:
            raise ShapeError(f"{where}: chunk {v['id']} waypoints have shape {w.shape}; the robot needs (L, {nq})")
        if c is not None and c.shape[2] != nq:
            raise ShapeError(f"{where}: chunk {v['id']} candidates have shape {c.shape}; the robot needs (N, L, {nq})")
        dt = float(v["dt"])
        if dt > 10.0:
            raise FileFormatError(f"{where}: chunk {v['id']} dt must be in (0, 10] s; found {dt}")
        disc = v["discarded"]
        if disc is not None and disc >= w.shape[0]:
            raise FileFormatError(f"{where}: chunk {v['id']} discarded must be a count of leading waypoints in "
                                  f"[0, {w.shape[0] - 1}]; found {disc!r}")
        return ChunkEvent(v["id"], float(v["t_obs"]), float(v["t_ready"]), dt, v["q_obs"], v["qd_obs"], w, c,
                          v["gripper"], v["selected"], disc, v["n_candidates"])
    if topic == TOPIC_PLAN:
        return PlanEvent(v["chunk_id"], float(v["t_start"]), v["status"], float(v["duration"]),
                         float(v["nominal_duration"]), tuple(np.nan if x is None else x for x in v["k0"]),
                         v["t"], v["q"])
    if topic == TOPIC_EPISODE:
        return EpisodeEvent(v["episode"], v["event"], float(v["t"]), v["success"])
    return None
