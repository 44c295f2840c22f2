"""Run logs: writer/reader round trip with schema validation, ROS 2 logs, retime-log and eval log."""

import hashlib
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from conftest import HOME, assert_one_line_error
from mcap.reader import make_reader
from typer.testing import CliRunner

from racecli.cli import app
from racecli.io.race_log import SCHEMAS, ChunkEvent, RaceLogWriter
from racecli.logs.synthetic import SyntheticRun, synthesize_run

runner = CliRunner()


@pytest.fixture(scope="module")
def run_log(tmp_path_factory, robots):
    p = tmp_path_factory.mktemp("logs") / "run.mcap"
    synthesize_run(p, robots("panda"), HOME["panda"], SyntheticRun(episodes=1, demo_duration=2.0, seed=1))
    return p


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()




def test_writer_messages_validate_against_their_schemas(run_log):
    counts = {}
    with open(run_log, "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["race"]["joint_names"])[0] == "panda_joint1"
        assert meta["race"]["schema_version"] == "1" and meta["race"]["race_version"]
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            doc = json.loads(message.data)
            jsonschema.validate(doc, json.loads(schema.data))
            assert json.loads(schema.data) == SCHEMAS[channel.topic]
            key = {"/race/chunk": "t_ready", "/race/plan": "t_start"}.get(channel.topic, "t")
            t = doc[key]
            assert message.log_time == round(t * 1e9)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/race/joint_state"] > 50 and counts["/race/chunk"] >= 5
    assert counts["/race/plan"] == counts["/race/chunk"] and counts["/race/episode"] == 2


def test_writer_is_atomic_and_keeps_log_on_interrupt(tmp_path, robots):
    p = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RaceLogWriter(p, "panda", robots("panda").joint_names) as log:
            log.joint_state(0.0, np.zeros(7), np.zeros(7))
            assert not p.exists()  # written beside, renamed on close
            raise KeyboardInterrupt
    assert p.exists()
    with open(p, "rb") as fh:
        assert len(list(make_reader(fh).iter_messages())) == 1
    with pytest.raises(Exception, match="overwrite"):
        RaceLogWriter(p, "panda", robots("panda").joint_names)


def test_retime_log_writes_plans_and_copies_channels(run_log, tmp_path):
    before = _sha(run_log)
    out = tmp_path / "out.mcap"
    r = runner.invoke(app, ["retime-log", str(run_log), "--robot", "panda", "--out", str(out), "--json", "--detail"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    s = doc["settings"][0]
    assert s["chunks"] == s["ok"] + s["fallback"] > 0
    assert s["retimed_total_s"] <= s["nominal_total_s"] + 1e-9
    assert len(doc["chunks"]) == s["chunks"] and doc["schema_version"] == 1
    assert _sha(run_log) == before
    topics = {}
    with open(out, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == "/race/plan":
                jsonschema.validate(json.loads(message.data), SCHEMAS["/race/plan"])
    assert topics["/race/plan"] == s["chunks"] and topics["/race/plan_logged"] == s["chunks"]
    assert topics["/race/joint_state"] > 50
    # an existing OUT is kept without --overwrite
    assert_one_line_error(runner.invoke(app, ["retime-log", str(run_log), "--robot", "panda", "--out", str(out)]), "--overwrite")


def test_sweep_and_best_of(run_log):
    r = runner.invoke(app, ["retime-log", str(run_log), "--robot", "panda", "--sweep", "margin=0.5,1.0", "--best-of", "smoothness", "--json"])
    assert r.exit_code == 0, r.output
    a, b = json.loads(r.stdout)["settings"]
    assert a["setting"] == "margin=0.5" and b["setting"] == "margin=1"
    assert a["retimed_total_s"] >= b["retimed_total_s"]
    assert_one_line_error(runner.invoke(app, ["retime-log", str(run_log), "--robot", "panda", "--sweep", "gain=1,2"]), "--sweep")
    assert_one_line_error(runner.invoke(app, ["retime-log", str(run_log), "--robot", "panda", "--best-of", "speed"]), "smoothness")


def test_eval_log_metrics(run_log):
    r = runner.invoke(app, ["eval", "log", str(run_log), "--robot", "panda", "--demo-duration", "2.0", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)["metrics"]
    assert m["joint_error_source"] == "q_des" and 0 < m["joint_error"] < 0.05
    assert m["episodes"] == 1 and m["success_rate"] in (0.0, 1.0)
    assert m["controllability"] >= 0 and m["smoothness"] > 0 and m["consistency"] <= 0
    if m["success_rate"] == 1.0:
        assert m["sod"] == pytest.approx(2.0 / m["mean_episode_duration"])


def test_truncated_log(run_log, tmp_path):
    data = run_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "o.mcap"
    r = runner.invoke(app, ["retime-log", str(cut), "--robot", "panda", "--out", str(out)])
    assert_one_line_error(r, "truncated", "messages", "--recover")
    assert not out.exists() and not list(tmp_path.glob(".o.mcap*"))
    r = runner.invoke(app, ["retime-log", str(cut), "--robot", "panda", "--recover", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["truncated"] is True and doc["settings"][0]["chunks"] > 0


def _write(tmp_path, name, fn, robots):
    p = tmp_path / name
    with RaceLogWriter(p, "panda", robots("panda").joint_names) as log:
        fn(log)
    return p


def _bad(args, out, *needles):
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert_one_line_error(r, *needles)
    assert not out.exists() and not list(out.parent.glob(f".{out.name}*"))


def test_bad_logs(tmp_path, robots):
    out = tmp_path / "never.mcap"
    w = np.tile(HOME["panda"], (4, 1))
    q = HOME["panda"]
    wrong = _write(tmp_path, "wrong.mcap", lambda log: (log.joint_state(0, q, 0 * q), log.chunk(ChunkEvent(0, 0, 0.1, 0.05, q, 0 * q, w[:, :6]))), robots)
    _bad(["retime-log", str(wrong), "--robot", "panda"], out, "(L, 7)")
    early = _write(tmp_path, "early.mcap", lambda log: (log.chunk(ChunkEvent(0, 0, 0.0, 0.05, q, 0 * q, w)), log.joint_state(0.5, q, 0 * q)), robots)
    _bad(["retime-log", str(early), "--robot", "panda"], out, "before any joint state")

    def disorder(log):
        log.joint_state(1.0, q, 0 * q)
        log.joint_state(0.5, q, 0 * q)

    bad = _write(tmp_path, "order.mcap", disorder, robots)
    _bad(["retime-log", str(bad), "--robot", "panda"], out, "out of order")
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as fh:
        mw = Writer(fh)
        mw.start()
        sid = mw.register_schema("Foo", "jsonschema", b"{}")
        cid = mw.register_channel("/camera", "json", sid)
        mw.add_message(cid, 0, b"{}", 0)
        mw.finish()
    _bad(["retime-log", str(other), "--robot", "panda"], out, "topics found", "/camera")
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all")
    _bad(["retime-log", str(garbage), "--robot", "panda"], out, "MCAP")
    assert_one_line_error(runner.invoke(app, ["eval", "log", str(tmp_path / "missing.mcap"), "--robot", "panda"]), "not found")


JOINT_STATE_DEF = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

TRAJ_DEF = """std_msgs/Header header
string[] joint_names
JointTrajectoryPoint[] points
================================================================================
MSG: trajectory_msgs/JointTrajectoryPoint
float64[] positions
float64[] velocities
float64[] accelerations
float64[] effort
builtin_interfaces/Duration time_from_start
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: builtin_interfaces/Duration
int32 sec
uint32 nanosec
"""


def test_ros2_log(tmp_path, robots):
    from conftest import smooth_chunk
    from mcap_ros2.writer import Writer as Ros2Writer

    names = list(robots("panda").joint_names)
    perm = [3, 0, 6, 1, 5, 2, 4]  # a ROS driver's own joint order, mapped back by name
    p = tmp_path / "ros.mcap"
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=16)
    with open(p, "wb") as fh:
        rw = Ros2Writer(fh)
        js = rw.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        jt = rw.register_msgdef("trajectory_msgs/msg/JointTrajectory", TRAJ_DEF)
        for k in range(3):
            t = 0.1 * k
            q = q0 + qd0 * t
            rw.write_message("/joint_states", js, {"header": {"stamp": {"sec": 0, "nanosec": int(t * 1e9)}, "frame_id": ""},
                             "name": [names[i] for i in perm], "position": [float(q[i]) for i in perm],
                             "velocity": [float(qd0[i]) for i in perm], "effort": []}, log_time=int(t * 1e9), publish_time=int(t * 1e9))
        pts = [{"positions": [float(x[i]) for i in perm], "velocities": [], "accelerations": [], "effort": [],
                "time_from_start": {"sec": 0, "nanosec": int(round((j + 1) * dt * 1e9))}} for j, x in enumerate(w)]
        rw.write_message("/policy/chunk", jt, {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
                         "joint_names": [names[i] for i in perm], "points": pts}, log_time=0, publish_time=0)
        rw.write_message("/joint_states", js, {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""},
                         "name": [names[i] for i in perm], "position": [float(q0[i]) for i in perm],
                         "velocity": [float(qd0[i]) for i in perm], "effort": []}, log_time=int(1e9), publish_time=int(1e9))
        rw.finish()
    out = tmp_path / "ros_out.mcap"
    r = runner.invoke(app, ["retime-log", str(p), "--robot", "panda", "--chunk-topic", "/policy/chunk", "--out", str(out), "--json", "--detail"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["log_kind"] == "ros2" and doc["settings"][0]["chunks"] == 1
    row = doc["chunks"][0]
    # same chunk, same boundary state, in race's own order -> same result as the core retimer
    from racecli.core import retime_chunk

    ref = retime_chunk(robots("panda"), w, q0, qd0, dt)
    assert row["status"] == ref.status and row["duration"] == pytest.approx(ref.duration, rel=1e-9)
    with open(out, "rb") as fh:
        topics = {c.topic for _, c, _ in make_reader(fh).iter_messages()}
    assert {"/joint_states", "/policy/chunk", "/race/plan"} <= topics
    # a JointState lacking a robot joint is refused with the names it has
    r = runner.invoke(app, ["retime-log", str(p), "--robot", "ur5", "--chunk-topic", "/policy/chunk"])
    assert_one_line_error(r, "lacks joints", "shoulder_pan_joint")


def test_sigint_closes_the_log(tmp_path):
    """A control loop stopped with Ctrl-C keeps a complete, readable log."""
    import subprocess
    import sys

    p = tmp_path / "run.mcap"
    code = f"""
import os, signal, time
import numpy as np
from racecli.io.race_log import RaceLogWriter
log = RaceLogWriter({str(p)!r}, "panda", ["j%d" % i for i in range(7)])
for k in range(50):
    log.joint_state(k * 0.01, np.zeros(7), np.zeros(7))
try:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)
except KeyboardInterrupt:
    raise SystemExit(3)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    with open(p, "rb") as fh:
        assert len(list(make_reader(fh).iter_messages())) == 50
    assert not list(tmp_path.glob(".run.mcap*"))


def test_discard_rules():
    from racecli.core.handoff import discard_count
    from racecli.errors import UnknownNameError

    w = np.arange(10.0)[:, None] * np.ones((1, 2))
    assert discard_count(w, w[0], 0.0, 0.12, 0.05, "elapsed") == 2
    assert discard_count(w, w[6] + 0.1, 0.0, 0.12, 0.05, "nearest") == 7
    assert discard_count(w, w[9], 0.0, 5.0, 0.05, "elapsed") == 9  # always keeps one waypoint
    assert discard_count(w, w[9], 0.0, 5.0, 0.05, "none") == 0
    with pytest.raises(UnknownNameError, match="elapsed"):
        discard_count(w, w[0], 0, 0, 0.05, "oldest")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, robots):
    d = tmp_path_factory.mktemp("fleet")
    paths = []
    for k in range(3):
        p = d / f"run{k}.mcap"
        synthesize_run(p, robots("panda"), HOME["panda"], SyntheticRun(episodes=1, demo_duration=1.5, seed=10 + k))
        paths.append(p)
    return paths


def _single(p):
    r = runner.invoke(app, ["retime-log", str(p), "--robot", "panda", "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)["settings"][0]


def _many(paths, out, *extra):
    r = runner.invoke(app, ["retime-log", *map(str, paths), "--robot", "panda", "--out", str(out), "--json", *extra])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout[r.stdout.index("{\n"):])  # (Ray's workers may print before)


def test_retime_several_logs_into_a_folder(fleet, tmp_path):
    singles = [_single(p) for p in fleet]
    doc = _many(fleet, tmp_path / "out", "--workers", "2")
    assert [Path(x["input"]).name for x in doc["logs"]] == [p.name for p in fleet]  # input order, whatever finished first
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [p.name for p in fleet]
    tot = doc["settings"][0]
    assert tot["chunks"] == sum(s["chunks"] for s in singles) and tot["ok"] == sum(s["ok"] for s in singles)
    assert tot["retimed_total_s"] == pytest.approx(sum(s["retimed_total_s"] for s in singles), rel=1e-12)
    assert doc["retries"] == {"worker_failures": 0, "retried_logs": 0}
    # serial gives the same summary; outputs are not replaced without --overwrite
    serial = _many(fleet, tmp_path / "out", "--overwrite")
    assert serial["settings"] == doc["settings"]
    assert_one_line_error(runner.invoke(app, ["retime-log", *map(str, fleet), "--robot", "panda", "--out", str(tmp_path / "out")]),
                          "--overwrite")
    missing = [fleet[0], tmp_path / "nowhere.mcap"]
    assert_one_line_error(runner.invoke(app, ["retime-log", *map(str, missing), "--robot", "panda", "--out", str(tmp_path / "o3")]),
                          "log not found", "nowhere.mcap")
    assert not (tmp_path / "o3").exists()  # nothing left behind
    same_name = [fleet[0], tmp_path / "out" / fleet[0].name]
    assert_one_line_error(runner.invoke(app, ["retime-log", *map(str, same_name), "--robot", "panda", "--out", str(tmp_path / "o2")]),
                          "collide")


def test_retime_several_logs_on_ray(fleet, tmp_path):
    from faults import KillOneWorker, busy_ray_worker

    pytest.importorskip("ray")
    local = _many(fleet, tmp_path / "local")
    with KillOneWorker(busy_ray_worker) as killer:
        on_ray = _many(fleet, tmp_path / "ray", "--backend", "ray", "--workers", "2")
    assert killer.killed is not None
    assert on_ray["settings"] == local["settings"]
    assert on_ray["retries"] == {"worker_failures": 1, "retried_logs": 1}
    assert sorted(p.name for p in (tmp_path / "ray").iterdir()) == [p.name for p in fleet]


def test_retime_log_what_if_smoothing(tmp_path, robots):
    """--smoothing denoises each logged chunk before retiming: on a log of jagged chunks the plans
    get faster; the setting is recorded; the multi-log path gives the same figures."""
    p = synthesize_run(tmp_path / "jagged.mcap", robots("panda"), HOME["panda"], SyntheticRun(episodes=1, demo_duration=1.5,
                       noise=0.006, seed=3))

    def one(*extra):
        r = runner.invoke(app, ["retime-log", str(p), "--robot", "panda", "--json", *extra])
        assert r.exit_code == 0, r.output
        return json.loads(r.stdout)

    raw, smooth = one(), one("--smoothing", "3")
    assert smooth["config"]["smoothing"] == 3.0 and raw["config"]["smoothing"] == 0.0
    a, b = raw["settings"][0], smooth["settings"][0]
    assert a["chunks"] == b["chunks"] > 3
    assert b["total_speedup"] > 1.2 * a["total_speedup"]
    many = _many([p], tmp_path / "out", "--workers", "2", "--smoothing", "3")
    assert many["settings"][0]["total_speedup"] == pytest.approx(b["total_speedup"])
    assert_one_line_error(runner.invoke(app, ["retime-log", str(p), "--robot", "panda", "--smoothing", "-2"]),
                          "--smoothing", "-2")


def test_log_format_doc_is_the_schema_model():
    """docs/log-format.md's channel table is generated from io.log_schema, the model the writer's
    JSON Schemas and the reader's checks come from."""
    from racecli.io.log_schema import MESSAGES, markdown_table

    doc = (Path(__file__).resolve().parents[1] / "docs" / "log-format.md").read_text()
    assert markdown_table() in doc
    for topic, m in MESSAGES.items():
        assert SCHEMAS[topic] == m.json_schema()


def test_reader_checks_each_field_against_the_model(tmp_path, robots):
    """A chunk message with a field of the wrong type is refused by name, with what was expected."""
    from racecli.errors import FileFormatError
    from racecli.io.log_reader import LogReader

    path = tmp_path / "bad.mcap"
    q = np.zeros(7)
    with RaceLogWriter(path, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        log.joint_state(0.0, q, q)
        log.write("/race/chunk", 0.1, {"id": 0, "t_obs": 0.0, "t_ready": 0.1, "dt": "fast", "q_obs": [0.0] * 7,
                                       "qd_obs": [0.0] * 7, "waypoints": [[0.0] * 7], "n_candidates": 1})
    with pytest.raises(FileFormatError, match=r"dt must be a number > 0; found fast"):
        list(LogReader(path, robots("panda").joint_names).events())


@pytest.mark.parametrize("field, value", [("q_obs", [10**400] + [0.0] * 6), ("waypoints", [[0.0] * 6 + [-(10**400)]]),
                                          ("t_ready", 10**400)])
def test_reader_refuses_an_integer_beyond_the_float_range(tmp_path, robots, field, value):
    """JSON integers have no size limit: one too large for a float is a FileFormatError naming the
    message, not an internal error."""
    from racecli.errors import FileFormatError
    from racecli.io.log_reader import LogReader

    path = tmp_path / "huge.mcap"
    q = np.zeros(7)
    msg = {"id": 0, "t_obs": 0.0, "t_ready": 0.1, "dt": 0.05, "q_obs": [0.0] * 7, "qd_obs": [0.0] * 7,
           "waypoints": [[0.0] * 7], "n_candidates": 1, field: value}
    with RaceLogWriter(path, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        log.joint_state(0.0, q, q)
        log.write_raw("/race/chunk", 100_000_000, json.dumps(msg).encode())
    needle = r"/race/chunk at t=0.100000 s: (malformed message|\w+ holds a number beyond the float range)"
    with pytest.raises(FileFormatError, match=needle):
        list(LogReader(path, robots("panda").joint_names).events())


def _rewrite_joint_states(src, dst, robots, edit):
    """``src`` copied message by message into ``dst``, each joint state's JSON passed through
    ``edit(index, dict) -> bytes``."""
    from racecli.io.log_reader import LogReader

    with RaceLogWriter(dst, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        k = 0
        for raw, _ in LogReader(src, robots("panda").joint_names).events():
            data = raw.data
            if raw.topic == "/race/joint_state":
                data = edit(k, json.loads(data))
                k += 1
            log.add_channel(raw.topic, SCHEMAS[raw.topic])
            log.write_raw(raw.topic, raw.log_time, data)


def test_retime_log_decodes_joint_states_lazily_with_the_same_result(run_log, tmp_path, robots):
    """retime-log reads a race joint state's time from its leading field and decodes only the one
    a chunk takes over from; a log whose joint states start with another field is decoded in full.
    Both give the same plans; a malformed joint state where a chunk takes over is still refused by
    name, and one no chunk uses is not decoded."""
    from racecli.errors import FileFormatError
    from racecli.logs.config import RetimeLogConfig
    from racecli.logs.retime_log import retime_log

    reordered = tmp_path / "reordered.mcap"
    _rewrite_joint_states(run_log, reordered, robots, lambda k, m: json.dumps({"q": m.pop("q"), **m}).encode())
    cfg = RetimeLogConfig(robot="panda")
    lazy, full = retime_log(run_log, cfg), retime_log(reordered, cfg)
    assert lazy.rows and lazy.rows == full.rows

    used = {round(r.t_start, 9) for r in lazy.rows}
    times = []
    _rewrite_joint_states(run_log, tmp_path / "probe.mcap", robots, lambda k, m: (times.append(m["t"]), json.dumps(m).encode())[1])
    # the last joint state at or before each take-over is the one decoded
    taken = {max(i for i, t in enumerate(times) if t <= T + 1e-12) for T in used}
    unused = next(i for i in range(1, len(times)) if i not in taken and i + 1 not in taken)  # (the first is always checked)

    def spoil(index):
        def edit(k, m):
            if k == index:
                m["q"] = "broken"
            return json.dumps(m, separators=(",", ":")).encode()
        return edit

    bad_unused = tmp_path / "bad_unused.mcap"
    _rewrite_joint_states(run_log, bad_unused, robots, spoil(unused))
    assert retime_log(bad_unused, cfg).rows == lazy.rows
    bad_used = tmp_path / "bad_used.mcap"
    _rewrite_joint_states(run_log, bad_used, robots, spoil(min(taken)))
    with pytest.raises(FileFormatError, match=r"/race/joint_state at t=.*q must be a list of numbers; found broken"):
        retime_log(bad_used, cfg)


def test_retime_log_refuses_a_malformed_logged_plan(run_log, tmp_path, robots):
    """A logged plan gives its chunk's take-over time; one whose fields break the schema is
    refused by name, not passed over."""
    from racecli.errors import FileFormatError
    from racecli.io.log_reader import LogReader
    from racecli.logs.config import RetimeLogConfig
    from racecli.logs.retime_log import retime_log

    bad = tmp_path / "bad_plan.mcap"
    with RaceLogWriter(bad, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        spoiled = False
        for raw, _ in LogReader(run_log, robots("panda").joint_names).events():
            data = raw.data
            if raw.topic == "/race/plan" and not spoiled:
                data, spoiled = json.dumps({**json.loads(data), "chunk_id": "first"}).encode(), True
            log.add_channel(raw.topic, SCHEMAS[raw.topic])
            log.write_raw(raw.topic, raw.log_time, data)
    assert spoiled
    with pytest.raises(FileFormatError, match=r"/race/plan at t=.*chunk_id must be an integer; found first"):
        retime_log(bad, RetimeLogConfig(robot="panda"))


def _rewrite_plans(src, dst, robots, edit):
    """``src`` copied into ``dst``, the list of its plan messages (decoded) passed through
    ``edit(plans) -> plans`` and written back at the plans' own log times, in that order."""
    from racecli.io.log_reader import LogReader

    msgs = [(raw.topic, raw.log_time, raw.data) for raw, _ in LogReader(src, robots("panda").joint_names).events()]
    plans = edit([json.loads(d) for topic, _, d in msgs if topic == "/race/plan"])
    times = iter([t for topic, t, _ in msgs if topic == "/race/plan"])
    k = iter(plans)
    with RaceLogWriter(dst, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        for topic, t, data in msgs:
            log.add_channel(topic, SCHEMAS[topic])
            if topic == "/race/plan":
                log.write_raw(topic, next(times), json.dumps(next(k)).encode())
            else:
                log.write_raw(topic, t, data)


def _two_pass(path, cfg):
    """retime_log with every logged plan's start read in a pass of its own first (the reference)."""
    from racecli.logs import retime_log as RL

    return RL._retime_log(Path(path), cfg, None, False, True, None, True)


def test_retime_log_finds_take_over_times_in_one_pass(run_log, tmp_path, robots, monkeypatch):
    """A chunk takes over at its logged plan's t_start (else its t_ready). race's own logs are read
    once: each chunk's plan is found by reading ahead. The rows are those of reading every plan
    first, also for a log whose plans are not in chunk order (it is read again with the plans
    first), one without the plan of some chunks, and when reading ahead hits its limit."""
    from racecli.io.log_reader import LogReader
    from racecli.logs import retime_log as RL
    from racecli.logs.config import RetimeLogConfig

    cfg = RetimeLogConfig(robot="panda")
    real = RL._plan_starts
    calls = []
    monkeypatch.setattr(RL, "_plan_starts", lambda reader: (calls.append(reader.path), real(reader))[1])

    one = RL.retime_log(run_log, cfg)
    assert calls == [] and one.rows and one.rows == _two_pass(run_log, cfg).rows
    logged = {r.chunk_id for r in one.rows}
    assert len(logged) >= 4

    swapped = tmp_path / "swapped.mcap"  # the plans of chunks 1 and 2 name each other: chunk 1's comes after chunk 2's

    def swap(plans):
        ids = [p["chunk_id"] for p in plans]
        a, b = ids.index(1), ids.index(2)
        plans[a]["chunk_id"], plans[b]["chunk_id"] = 2, 1
        return plans

    _rewrite_plans(run_log, swapped, robots, swap)
    calls.clear()
    rows = RL.retime_log(swapped, cfg).rows
    assert len(calls) == 2  # (the plans read when the order broke, then again to start over)
    assert rows == _two_pass(swapped, cfg).rows
    assert rows != one.rows  # (the swap moved two take-over times)

    missing = tmp_path / "missing.mcap"  # no plan for chunks 1 and 3: they take over at t_ready
    _rewrite_plans(run_log, missing, robots, lambda plans: [p if p["chunk_id"] not in (1, 3) else {**p, "chunk_id": 10_000 + p["chunk_id"]} for p in plans])
    calls.clear()
    rows = RL.retime_log(missing, cfg).rows
    assert calls == [] and rows == _two_pass(missing, cfg).rows

    planless = tmp_path / "planless.mcap"  # the plan channel without a message: nothing is read ahead
    with RaceLogWriter(planless, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        log.add_channel("/race/plan", SCHEMAS["/race/plan"])
        for raw, _ in LogReader(run_log, robots("panda").joint_names).events():
            if raw.topic != "/race/plan":
                log.add_channel(raw.topic, SCHEMAS[raw.topic])
                log.write_raw(raw.topic, raw.log_time, raw.data)
    assert RL._lists_no_plans(planless) and not RL._lists_no_plans(run_log)
    calls.clear()
    rows = RL.retime_log(planless, cfg).rows
    assert calls == [] and rows == _two_pass(planless, cfg).rows and all(r.t_start > 0 for r in rows)

    monkeypatch.setattr(RL, "READ_AHEAD_LIMIT", 0)
    calls.clear()
    assert RL.retime_log(run_log, cfg).rows == one.rows and len(calls) == 1


def test_retime_log_decodes_candidates_only_for_best_of(run_log, tmp_path, robots):
    """Without --best-of, retime-log neither decodes nor checks a chunk's candidates: a log whose
    candidates are malformed gives the same rows; with --best-of it is refused by name."""
    from racecli.errors import FileFormatError
    from racecli.io.log_reader import LogReader
    from racecli.logs.config import RetimeLogConfig
    from racecli.logs.retime_log import retime_log

    bad = tmp_path / "bad_candidates.mcap"
    with RaceLogWriter(bad, "panda", robots("panda").joint_names, handle_sigint=False) as log:
        for raw, _ in LogReader(run_log, robots("panda").joint_names).events():
            data = raw.data
            if raw.topic == "/race/chunk":
                m = json.loads(data)
                assert m["candidates"] is not None
                data = json.dumps({**m, "candidates": "broken"}).encode()
            log.add_channel(raw.topic, SCHEMAS[raw.topic])
            log.write_raw(raw.topic, raw.log_time, data)
    cfg = RetimeLogConfig(robot="panda")
    assert retime_log(bad, cfg).rows == retime_log(run_log, cfg).rows
    with pytest.raises(FileFormatError, match=r"/race/chunk at t=.*candidates must be a list of matrices"):
        retime_log(bad, RetimeLogConfig(robot="panda", best_of="smoothness"))


@pytest.mark.parametrize("layout", ["logged", "first", "last", "only", "spaced", "null", "four levels", "strings",
                                    "twice", "in a string"])
def test_chunk_decoded_without_candidates_as_if_dropped_after_decoding(run_log, robots, layout):
    """A chunk read without its candidates (``decode_race_message(..., candidates=False)``, which
    cuts the field out of the text before decoding) is the event of the whole text decoded with
    the field dropped, whatever the field's place, spacing or value."""
    from racecli.io.log_reader import LogReader, RawMessage, decode_race_message

    raw = next(r for r, _ in LogReader(run_log, robots("panda").joint_names).events() if r.topic == "/race/chunk")
    m = json.loads(raw.data)
    cands = m.pop("candidates")
    text = json.dumps(m, separators=(",", ":"))
    c = json.dumps(cands, separators=(",", ":"))
    body = text[1:-1]
    data = {
        "logged": raw.data.decode(),
        "first": '{"candidates":' + c + "," + body + "}",
        "last": "{" + body + ',"candidates":' + c + "}",
        "only": '{"candidates":' + c + "}",
        "spaced": "{" + body + ', "candidates": ' + json.dumps(cands, indent=1) + "}",
        "null": "{" + body + ',"candidates":null}',
        "four levels": "{" + body + ',"candidates":[' + c + "," + c + "]}",
        "strings": "{" + body + ',"candidates":[[["a"]]]}',
        "twice": "{" + body + ',"candidates":' + c + ',"candidates":' + c + "}",
        "in a string": '{"note":"\\"candidates\\":[[[1]]]",' + body + "}",
    }[layout].encode()
    msg = RawMessage(*raw[:-1], data)
    whole = json.loads(data)
    whole.pop("candidates", None)
    if layout == "only":
        with pytest.raises(Exception) as full_err:
            decode_race_message(msg._replace(data=json.dumps(whole).encode()), run_log, 7)
        with pytest.raises(type(full_err.value)):
            decode_race_message(msg, run_log, 7, candidates=False)
        return
    expected = decode_race_message(msg._replace(data=json.dumps(whole).encode()), run_log, 7)
    got = decode_race_message(msg, run_log, 7, candidates=False)
    assert got.candidates is None and repr(got) == repr(expected)
