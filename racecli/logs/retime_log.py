"""`retime_log`: replay every logged chunk through the core retimer, from the logged joint state at
the moment the chunk takes over (the logged plan's ``t_start`` when there is one, else ``t_ready``)."""

from __future__ import annotations

import re
from collections import Counter, deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from racecli import interrupts
from racecli.core import best_of_n, retime_chunk
from racecli.core.handoff import discard_count
from racecli.core.metrics import path_smoothness
from racecli.errors import InputError
from racecli.io.atomic import sha256_file
from racecli.io.log_reader import ChunkEvent, JointStateEvent, JointStateRecord, LogReader, decode_race_message
from racecli.io.race_log import SCHEMAS, TOPIC_PLAN, RaceLogWriter
from racecli.logs.config import RetimeLogConfig

JOINT_STATE_WINDOW = 512  # joint states kept to find the one at a chunk's take-over time


@dataclass(frozen=True)
class ChunkRow:
    setting: str
    chunk_id: int
    t_start: float
    status: str
    reason: str
    nominal_duration: float
    duration: float
    speedup: float
    k0_size: float
    smoothness: float
    selected: int | None


@dataclass
class SettingSummary:
    name: str
    margin: float
    chunks: int = 0
    ok: int = 0
    fallback: int = 0
    reasons: Counter = field(default_factory=Counter)
    nominal_total: float = 0.0
    retimed_total: float = 0.0
    speedups: list = field(default_factory=list)
    k0_sizes: list = field(default_factory=list)
    smoothness: list = field(default_factory=list)

    def add(self, row: ChunkRow) -> None:
        self.chunks += 1
        self.ok += row.status == "ok"
        self.fallback += row.status != "ok"
        if row.reason:
            self.reasons[row.reason.split(":")[0]] += 1
        self.nominal_total += row.nominal_duration
        self.retimed_total += row.duration
        self.speedups.append(row.speedup)
        self.k0_sizes.append(row.k0_size)
        self.smoothness.append(row.smoothness)

    def as_dict(self) -> dict:
        sp = np.asarray(self.speedups) if self.speedups else np.array([np.nan])
        return {
            "setting": self.name,
            "margin": self.margin,
            "chunks": self.chunks,
            "ok": self.ok,
            "fallback": self.fallback,
            "fallback_reasons": dict(self.reasons),
            "nominal_total_s": self.nominal_total,
            "retimed_total_s": self.retimed_total,
            "total_speedup": self.nominal_total / self.retimed_total if self.retimed_total > 0 else None,
            "speedup_p10": float(np.percentile(sp, 10)),
            "speedup_p50": float(np.percentile(sp, 50)),
            "speedup_p90": float(np.percentile(sp, 90)),
            "k0_size_median": float(np.median(self.k0_sizes)) if self.k0_sizes else None,
            "smoothness_median": float(np.median(self.smoothness)) if self.smoothness else None,
        }


@dataclass(frozen=True)
class RetimeLogReport:
    input: str
    output: str | None
    kind: str
    messages: int
    truncated: bool
    settings: list
    rows: list

    def as_dict(self, detail: bool = False) -> dict:
        d = {
            "input": self.input,
            "output": self.output,
            "log_kind": self.kind,
            "messages": self.messages,
            "truncated": self.truncated,
            "settings": [s.as_dict() for s in self.settings],
        }
        if detail:
            d["chunks"] = [asdict(r) for r in self.rows]
        return d


def parse_sweep(spec: str | None, margin: float) -> list[tuple[str, float]]:
    """``margin=0.8,0.9,1.0`` -> [("margin=0.8", 0.8), ...]; no sweep -> [("margin=<m>", m)]."""
    if not spec:
        return [(f"margin={margin:g}", margin)]
    key, _, values = spec.partition("=")
    if key.strip() != "margin" or not values.strip(", "):
        raise InputError(f"--sweep must look like margin=0.8,0.9,1.0; found {spec!r} (only margin can be swept)")
    try:
        ms = [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--sweep values must be numbers; found {values!r}") from None
    for m in ms:
        if not 0 < m <= 1:
            raise InputError(f"--sweep margins must be in (0, 1]; found {m}")
    if len(set(ms)) != len(ms):
        raise InputError(f"--sweep lists a margin twice: {values!r}")
    return [(f"margin={m:g}", m) for m in ms]



_PLAN_HEAD = re.compile(rb'\{"chunk_id":(-?[0-9]+),"t_start":([^,}]+)[,}]')


def _plan_start(raw, reader: LogReader) -> tuple[int, float]:
    """(chunk_id, t_start) of a /race/plan message: read from its leading fields when race's writer
    wrote it (a plan holds its samples; decoding them all is most of the cost), else decoded and
    checked like every message (a malformed one is a FileFormatError)."""
    m = _PLAN_HEAD.match(raw.data)
    if m is not None:
        try:
            return int(m.group(1)), float(m.group(2))
        except ValueError:
            pass
    plan = decode_race_message(raw, reader.path, len(reader.joint_names))
    return int(plan.chunk_id), float(plan.t_start)


def _lists_no_plans(path: Path) -> bool:
    """True when the MCAP summary of ``path`` says it holds no plan: no plan channel, or one with
    no message in the summary's statistics (a damaged or missing summary: False, the log is read
    to find out)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
        if summary is None or not summary.chunk_indexes:
            return False
        plans = [cid for cid, c in summary.channels.items() if c.topic == TOPIC_PLAN]
        counts = summary.statistics.channel_message_counts if summary.statistics is not None else None
        return not plans or (counts is not None and all(counts.get(cid, 0) == 0 for cid in plans))
    except Exception:  # a damaged or missing summary: scan
        return False


def _plan_starts(reader: LogReader) -> dict[int, float]:
    """chunk_id -> t_start of the plans logged in the log ``reader`` reads (a LogReader that
    recovers). A file whose MCAP summary counts no plan message has none: nothing is read."""
    if _lists_no_plans(reader.path):
        return {}
    return dict(_plan_start(raw, reader) for raw in reader._records() if raw.topic == TOPIC_PLAN)


READ_AHEAD_LIMIT = 2_000  # messages read ahead for a chunk's plan (a bounded buffer) before the plans are read in a pass of their own


class _Restart(Exception):
    """A take-over time found by reading ahead differs from the one the whole log gives."""


class _TakeOvers:
    """The messages of the main pass, and each chunk's take-over time: its logged plan's
    ``t_start`` (the last plan logged for that chunk id), else its ``t_ready``.

    race writes a chunk's plan shortly after the chunk, so instead of a first pass over the whole
    log for the plans, the main pass reads ahead (buffering what it read) until the chunk's plan,
    a plan of a later chunk (race plans chunks in order: this one has none) or the end. Where that
    rule could differ from the whole log's plans (a plan of a chunk already taken over, or more
    than READ_AHEAD_LIMIT messages to read ahead), the plans are read in a pass of their own: if
    every time used so far agrees, the pass goes on with them, else ``_Restart``. ``starts``
    given: the whole log's plans, read before (no reading ahead)."""

    def __init__(self, events, reader: LogReader, plan_reader, starts: dict | None = None):
        self._events, self._reader, self._plan_reader = events, reader, plan_reader
        self._buf: deque = deque()
        self._found: dict[int, float] = {}
        self._used: dict[int, list] = {}  # chunk id -> [(time used, its t_ready)] (ids may repeat)
        self._latest = -1  # the largest chunk id a plan was read for
        self._end = False
        self._all = starts if starts is not None else ({} if _lists_no_plans(reader.path) else None)

    def __iter__(self):
        buf, events = self._buf, self._events
        while True:
            while buf:
                yield buf.popleft()
            if self._all is not None:  # every plan known: nothing to look out for
                yield from events
                self._end = True
                return
            item = next(events, None)
            if item is None:
                self._end = True
                return
            if item[0].topic == TOPIC_PLAN:
                self._note(item[0])
            yield item

    def _read(self):
        """The next message (noting a plan's start), or None at the end."""
        item = next(self._events, None)
        if item is None:
            self._end = True
        elif item[0].topic == TOPIC_PLAN and self._all is None:
            self._note(item[0])
        return item

    def _note(self, raw) -> None:
        cid, t = _plan_start(raw, self._reader)
        used = self._used.get(cid)
        self._found[cid] = t
        self._latest = max(self._latest, cid)
        if used is not None and any(T != t for T, _ in used):
            self._read_all()

    def _read_ahead(self) -> None:
        item = self._read()
        if item is not None:
            self._buf.append(item)
            if len(self._buf) > READ_AHEAD_LIMIT and self._all is None:
                self._read_all()

    def _read_all(self) -> None:
        starts = _plan_starts(self._plan_reader())
        if any(starts.get(cid, t_ready) != T for cid, used in self._used.items() for T, t_ready in used):
            raise _Restart
        self._all = starts

    def take_over(self, ch: ChunkEvent) -> float:
        while self._all is None and ch.id not in self._found and self._latest <= ch.id and not self._end:
            self._read_ahead()
        starts = self._all if self._all is not None else self._found
        T = starts.get(ch.id, ch.t_ready)
        self._used.setdefault(ch.id, []).append((T, ch.t_ready))
        return T


def retime_log(in_path: str | Path, cfg: RetimeLogConfig, out_path: str | Path | None = None, *, overwrite: bool = False,
               keep_rows: bool = True, progress=None) -> RetimeLogReport:
    """Retime every chunk of the log at ``in_path`` under each of ``cfg.settings()``. Writes OUT
    (if given) atomically: the input's channels copied, plus ``/race/plan``
    (``/race/plan/<setting>`` when sweeping; the input's own plans move to ``/race/plan_logged``).
    Leading waypoints the arm passed during inference are dropped as the log says (chunk field
    ``discarded``), else by ``cfg.discard`` (see ``core.handoff.discard_count``). ``cfg.smoothing``
    > 0: each chunk's remaining waypoints are denoised (``core.smoothing``, from the logged state
    along its velocity) before they are retimed, as ``Race(smoothing=...)`` does.
    ``progress(log_time_ns)`` after each chunk."""
    try:
        return _retime_log(Path(in_path), cfg, out_path, overwrite, keep_rows, progress, False)
    except _Restart:  # (a log whose plans are not in chunk order: read them first)
        return _retime_log(Path(in_path), cfg, out_path, overwrite, keep_rows, progress, True)


def _retime_log(in_path: Path, cfg: RetimeLogConfig, out_path, overwrite: bool, keep_rows: bool, progress,
                plans_first: bool) -> RetimeLogReport:
    from racecli.core.smoothing import smooth_waypoints

    settings, best_of, smoothing, discard, plan_hz = cfg.settings(), cfg.best_of, cfg.smoothing, cfg.discard, cfg.plan_hz
    recover, joint_state_topic, chunk_topic = cfg.recover, cfg.joint_state_topic, cfg.chunk_topic
    robots = [(name, m, cfg.robot_at(m)) for name, m in settings]
    joint_names = robots[0][2].joint_names
    reader = LogReader(in_path, joint_names, recover, joint_state_topic, chunk_topic)
    summaries = [SettingSummary(name, m) for name, m, _ in robots]
    rows: list[ChunkRow] = []
    plan_topics = [TOPIC_PLAN if len(robots) == 1 else f"{TOPIC_PLAN}/{name}" for name, _, _ in robots]

    writer = None
    if out_path is not None:
        writer = RaceLogWriter(
            out_path, robots[0][2].name, joint_names, overwrite=overwrite, handle_sigint=False, keep_on_error=False,
            inputs=(in_path,),
            extra_metadata={"source": str(in_path), "source_sha256": sha256_file(in_path),
                            "settings": [n for n, _, _ in robots], "best_of": best_of or "",
                            "config": {"plan_hz": plan_hz, "discard": discard, "recover": recover, "smoothing": smoothing,
                                       "margins": [m for _, m, _ in robots]}},
        )
        for t in plan_topics:
            writer.add_channel(t, SCHEMAS[TOPIC_PLAN])
    n_events = 0
    pending: list[tuple[float, ChunkEvent]] = []
    # bounded: constant memory; race joint states stay undecoded (JointStateRecord) until one is used
    recent: deque[JointStateEvent | JointStateRecord] = deque(maxlen=JOINT_STATE_WINDOW)

    unordered = 0  # joint states in the window whose t is below their predecessor's

    def state_at(T: float) -> JointStateEvent | JointStateRecord | None:
        """The joint state with the largest t at or before T (the last such one from the right
        while the window's t are in order, as they are in race's own logs)."""
        if unordered == 0:
            for js in reversed(recent):
                if js.t <= T + 1e-12:
                    return js
            return None
        best = None
        for js in recent:
            if js.t <= T + 1e-12 and (best is None or js.t >= best.t):
                best = js
        return best

    def resolve(T: float, ch: ChunkEvent, found: JointStateEvent | JointStateRecord | None):
        if found is None:
            raise InputError(f"{in_path}: chunk {ch.id} (takes over at t={T:.6f} s) comes before any joint state")
        js = found.decode() if isinstance(found, JointStateRecord) else found
        for k, (name, _margin, robot) in enumerate(robots):
            waypoints, selected = ch.waypoints, ch.selected
            if best_of and ch.candidates is not None and len(ch.candidates) > 1:
                sr = best_of_n(robot, ch.candidates, js.q, js.qd, ch.dt, objective=best_of)
                selected = sr.index
                waypoints = ch.candidates[sr.index]
            n_stale = ch.discarded if ch.discarded is not None else discard_count(waypoints, js.q, ch.t_obs, T, ch.dt, discard)
            waypoints = waypoints[min(n_stale, len(waypoints) - 1):]
            if smoothing:
                waypoints = smooth_waypoints(waypoints, js.q, js.qd, ch.dt, smoothing)
            res = retime_chunk(robot, waypoints, js.q, js.qd, ch.dt)
            row = ChunkRow(name, ch.id, T, res.status, res.reason, res.nominal_duration, res.duration, res.speedup,
                           res.k0_size, path_smoothness(res.path), selected)  # (the path retime_chunk checked)
            summaries[k].add(row)
            if keep_rows:
                rows.append(row)
            if writer is not None:
                writer.plan(ch.id, T, res, plan_hz, topic=plan_topics[k])

    try:
        def plan_reader():  # (a reader that recovers: a damaged tail's plans are those before it)
            return LogReader(in_path, joint_names, True, joint_state_topic, chunk_topic)

        take_overs = _TakeOvers(reader.events(lazy_joint_states=True, skip=(TOPIC_PLAN,), candidates=bool(best_of)), reader,
                                plan_reader, _plan_starts(plan_reader()) if plans_first else None)
        for raw, ev in take_overs:
            if writer is not None:
                topic = "/race/plan_logged" if raw.topic == TOPIC_PLAN else raw.topic
                writer.copy_channel(topic, raw.schema_name, raw.schema_encoding, raw.schema_data, raw.message_encoding)
                writer.write_raw(topic, raw.log_time, raw.data)
            if ev is None:
                continue
            n_events += 1
            if isinstance(ev, (JointStateEvent, JointStateRecord)):
                if len(recent) == recent.maxlen and len(recent) > 1 and recent[1].t < recent[0].t:
                    unordered -= 1  # (the pair about to leave the window)
                if recent and ev.t < recent[-1].t:
                    unordered += 1
                recent.append(ev)
                while pending and ev.t >= pending[0][0]:
                    T, ch = pending.pop(0)
                    resolve(T, ch, state_at(T))
            elif isinstance(ev, ChunkEvent):
                T = take_overs.take_over(ev) if reader.info.kind == "race" else ev.t_ready
                if recent and recent[-1].t >= T and not pending:
                    resolve(T, ev, state_at(T))
                else:
                    pending.append((T, ev))
                interrupts.check()
                if progress is not None:
                    progress(raw.log_time)
        for T, ch in pending:
            resolve(T, ch, state_at(T))
        reader.check_topics(n_events)
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    return RetimeLogReport(str(in_path), None if out_path is None else str(out_path), reader.info.kind,
                           reader.info.n_messages, reader.info.truncated, summaries, rows)
