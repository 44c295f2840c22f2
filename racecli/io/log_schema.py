"""The race run log's messages, defined once: each field's name, type, unit and meaning.

From this one model come the JSON Schema the writer registers on every channel, the parsing and checks the
reader applies to every message it decodes (one line naming the field, what was expected and what
was found), and the channel table of docs/log-format.md (a test keeps the document equal to
``markdown_table()``). The events a reader yields and a writer takes are the frozen dataclasses
at the end of this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.errors import FileFormatError, all_finite

LOG_SCHEMA_VERSION = 1
TOPIC_JOINT_STATE = "/race/joint_state"
TOPIC_CHUNK = "/race/chunk"
TOPIC_PLAN = "/race/plan"
TOPIC_EPISODE = "/race/episode"

# field types: JSON Schema of each, and the array depth of the numeric ones
_DEPTH = {"vector": 1, "matrix": 2, "tensor": 3}
_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,)}


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # number | integer | string | boolean | vector | matrix | tensor | enum
    doc: str
    required: bool = True
    nullable: bool = False
    choices: tuple = ()  # for enum
    minimum: float | None = None
    exclusive_minimum: float | None = None
    length: int | None = None  # a vector of exactly this many (nullable) numbers

    def json_schema(self) -> dict:
        if self.type in _DEPTH:
            s: dict = {"type": "number"}
            for _ in range(_DEPTH[self.type]):
                s = {"type": "array", "items": s}
            if self.length is not None:
                s = {"type": "array", "items": {"anyOf": [{"type": "number"}, {"type": "null"}]},
                     "minItems": self.length, "maxItems": self.length}
        elif self.type == "enum":
            s = {"enum": list(self.choices)}
        else:
            s = {"type": self.type}
        if self.minimum is not None:
            s["minimum"] = self.minimum
        if self.exclusive_minimum is not None:
            s["exclusiveMinimum"] = self.exclusive_minimum
        return {"anyOf": [s, {"type": "null"}]} if self.nullable else s

    def parse(self, value, where: object):
        """``value`` as this field holds it (numeric arrays as float ndarrays, checked for depth and
        finiteness; the rest as decoded), or FileFormatError naming the field and what was expected."""
        if value is None:
            if self.nullable or not self.required:
                return None
            raise FileFormatError(f"{where}: {self.name} must be {self.expected()}; found null")
        ok = True
        if self.type in _DEPTH:
            if self.length is not None:
                ok = isinstance(value, list) and len(value) == self.length and all(
                    v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value)
            else:
                try:
                    a = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    ok = False
                except OverflowError:  # an integer beyond the float range
                    raise FileFormatError(f"{where}: {self.name} holds a number beyond the float range") from None
                else:
                    if a.ndim != _DEPTH[self.type]:
                        ok = False
                    elif not all_finite(a):
                        raise FileFormatError(f"{where}: {self.name} holds NaN/inf")
                    else:
                        return a
        elif self.type == "enum":
            ok = value in self.choices
        else:
            ok = isinstance(value, _JSON_TYPES[self.type]) and not (self.type != "boolean" and isinstance(value, bool))
            if ok and self.minimum is not None and value < self.minimum:
                ok = False
            if ok and self.exclusive_minimum is not None and value <= self.exclusive_minimum:
                ok = False
        if not ok:
            raise FileFormatError(f"{where}: {self.name} must be {self.expected()}; found {str(value)[:60]}")
        return value

    def expected(self) -> str:
        what = {"number": "a number", "integer": "an integer", "string": "a string", "boolean": "true or false",
                "vector": "a list of numbers", "matrix": "a list of lists of numbers",
                "tensor": "a list of matrices of numbers"}.get(self.type, "")
        if self.type == "enum":
            what = "one of " + ", ".join(map(str, self.choices))
        if self.length is not None:
            what = f"a list of {self.length} numbers (or nulls)"
        if self.minimum is not None:
            what += f" >= {self.minimum:g}"
        if self.exclusive_minimum is not None:
            what += f" > {self.exclusive_minimum:g}"
        return what + (" or null" if self.nullable else "")


@dataclass(frozen=True)
class MessageSchema:
    topic: str
    title: str
    fields: tuple[Field, ...]

    def json_schema(self) -> dict:
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.title,
            "type": "object",
            "properties": {f.name: f.json_schema() for f in self.fields},
            "required": [f.name for f in self.fields if f.required],
        }

    def parse(self, msg, where: object) -> dict:
        """Every field of a decoded message, parsed and checked (``Field.parse``); absent optional ones are None."""
        if not isinstance(msg, dict):
            raise FileFormatError(f"{where}: expected a JSON object ({self.title}); found {type(msg).__name__}")
        missing = [f.name for f in self.fields if f.required and f.name not in msg]
        if missing:
            raise FileFormatError(f"{where}: {self.title} lacks {', '.join(missing)}")
        return {f.name: f.parse(msg.get(f.name), where) for f in self.fields}

    def markdown_row(self) -> str:
        cells = "; ".join(f"`{f.name}` {f.doc}" + ("" if f.required else " (optional)") for f in self.fields)
        return f"| `{self.topic}` | `{self.title}` | {cells} |"


JOINT_STATE = MessageSchema(TOPIC_JOINT_STATE, "race.JointState", (
    Field("t", "number", "time (s)"),
    Field("q", "vector", "joint positions (rad)"),
    Field("qd", "vector", "joint velocities (rad/s)"),
    Field("q_des", "vector", "the setpoint (rad) or null", required=False, nullable=True),
    Field("gripper", "number", "gripper opening or null", required=False, nullable=True),
))
CHUNK = MessageSchema(TOPIC_CHUNK, "race.Chunk", (
    Field("id", "integer", "chunk number"),
    Field("t_obs", "number", "observation taken (s)"),
    Field("t_ready", "number", "chunk available (s)"),
    Field("dt", "number", "nominal time between waypoints (s)", exclusive_minimum=0),
    Field("q_obs", "vector", "joint positions at `t_obs` (rad)"),
    Field("qd_obs", "vector", "joint velocities at `t_obs` (rad/s)"),
    Field("waypoints", "matrix", "L x n desired joint states (rad)"),
    Field("gripper", "vector", "gripper command per waypoint or null", required=False, nullable=True),
    Field("n_candidates", "integer", "chunks sampled (Best-of-N)", minimum=1),
    Field("selected", "integer", "index of the chosen candidate or null", required=False, nullable=True),
    Field("candidates", "tensor", "N x L x n sampled chunks (rad) or null", required=False, nullable=True),
    Field("discarded", "integer", "leading waypoints dropped as stale or null", required=False, nullable=True,
          minimum=0),
))
PLAN = MessageSchema(TOPIC_PLAN, "race.Plan", (
    Field("chunk_id", "integer", "the chunk planned"),
    Field("t_start", "number", "plan start (s)"),
    Field("status", "enum", "`ok` or `fallback`", choices=("ok", "fallback")),
    Field("reason", "string", "why a plan fell back (empty when ok)", required=False),
    Field("duration", "number", "planned duration (s)"),
    Field("nominal_duration", "number", "L x dt (s)"),
    Field("k0", "vector", "[lo, hi] initial controllable set of the squared path speed, null when unknown", length=2),
    Field("t", "vector", "absolute sample times (s)"),
    Field("q", "matrix", "the plan sampled (rad; 100 Hz by default)"),
))
EPISODE = MessageSchema(TOPIC_EPISODE, "race.Episode", (
    Field("episode", "integer", "episode number"),
    Field("event", "enum", "`start` or `end`", choices=("start", "end")),
    Field("t", "number", "time (s)"),
    Field("success", "boolean", "task success or null", required=False, nullable=True),
))

MESSAGES = {m.topic: m for m in (JOINT_STATE, CHUNK, PLAN, EPISODE)}
RACE_TOPICS = tuple(MESSAGES)
SCHEMAS = {topic: m.json_schema() for topic, m in MESSAGES.items()}


def markdown_table() -> str:
    """The channel table of docs/log-format.md."""
    return "\n".join(["| topic | message | fields |", "| --- | --- | --- |", *(m.markdown_row() for m in MESSAGES.values())])


# ---------------------------------------------------------------------------- the events
@dataclass(frozen=True)
class JointStateEvent:
    t: float
    q: np.ndarray
    qd: np.ndarray
    q_des: np.ndarray | None = None
    gripper: float | None = None


@dataclass(frozen=True)
class ChunkEvent:
    """One chunk as logged: ``waypoints`` (L, n) rad, ``dt`` s apart, from the state (``q_obs``,
    ``qd_obs``) observed at ``t_obs``; ready at ``t_ready``. ``RaceLogWriter.chunk`` takes one."""

    id: int
    t_obs: float
    t_ready: float
    dt: float
    q_obs: np.ndarray
    qd_obs: np.ndarray
    waypoints: np.ndarray
    candidates: np.ndarray | None = None
    gripper: np.ndarray | None = None
    selected: int | None = None
    discarded: int | None = None
    n_candidates: int = 1


@dataclass(frozen=True)
class PlanEvent:
    chunk_id: int
    t_start: float
    status: str
    duration: float
    nominal_duration: float
    k0: tuple
    t: np.ndarray
    q: np.ndarray


@dataclass(frozen=True)
class EpisodeEvent:
    episode: int
    event: str
    t: float
    success: bool | None = None
