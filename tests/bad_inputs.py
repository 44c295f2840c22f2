"""The bad-input corpus: every command x the classes of bad input a hostile but realistic user
produces. Each case builds its own small world in a fresh folder, runs one `race` command there and
expects exit 2 (one line on stderr naming what was expected and found, no traceback), every file
byte-identical and nothing new left behind (see test_bad_inputs.py).

A case is (id, argv, setup, needle): ``setup(d)`` builds the world in folder ``d``; ``argv`` may use
``{d}``; ``needle`` must appear in the error line (case-insensitive).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple
    setup: Callable | None = None
    needle: str = ""


CASES: list[Case] = []


def case(id, argv, setup=None, needle=""):
    CASES.append(Case(id, tuple(argv.split()) if isinstance(argv, str) else tuple(argv), setup, needle))


# ------------------------------------------------------------------------------------- worlds
def chunk(d, name="chunk.json", **over):
    doc = json.loads((SAMPLE / "chunk_panda.json").read_text())
    doc.update(over)
    (d / name).write_text(json.dumps(doc))


def raw_chunk(text, name="chunk.json"):
    return lambda d: (d / name).write_text(text)


def with_chunk(**over):
    return lambda d: chunk(d, **over)


def hdf5(d, name="lift.hdf5"):
    shutil.copy(SAMPLE / "lift_ph.hdf5", d / name)


def lerobot(d, name="ds"):
    shutil.copytree(SAMPLE / "lift_lerobot", d / name)


def mcap(d, name="run.mcap"):
    shutil.copy(SAMPLE / "run_panda.mcap", d / name)


def both(*fns):
    def f(d):
        for fn in fns:
            fn(d)

    return f


def mkdir(name):
    return lambda d: (d / name).mkdir(parents=True, exist_ok=True)


def write(name, data):
    def f(d):
        p = d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data) if isinstance(data, bytes) else p.write_text(data)

    return f


def symlink(name, target):
    return lambda d: os.symlink(d / target, d / name)


def h5edit(fn, name="lift.hdf5"):
    """A copy of the Lift demos changed by ``fn(h5py.File)``."""

    def f(d):
        import h5py

        hdf5(d, name)
        with h5py.File(d / name, "r+") as h:
            fn(h)

    return f


def relabeled_hdf5(d, name="lift_states.hdf5"):
    from racecli.datasets.relabel import relabel_robomimic

    hdf5(d, "src.hdf5")
    relabel_robomimic(d / "src.hdf5", d / name)
    (d / "src.hdf5").unlink()


def info_edit(**over):
    def f(d):
        lerobot(d)
        p = d / "ds" / "meta" / "info.json"
        info = json.loads(p.read_text())
        info.update(over)
        p.write_text(json.dumps(info))

    return f


def fake_policy(d, name="pol", type_="diffusion"):
    (d / name).mkdir()
    (d / name / "config.json").write_text(json.dumps({"type": type_}))
    (d / name / "model.safetensors").write_bytes(b"")


def results_json(d, name="results.json", **over):
    doc = {"schema_version": 1, "kind": "race.eval.sim", "task": "Lift", "demo_duration": 2.0, "points": [], **over}
    (d / name).write_text(json.dumps(doc))


def eval_log_json(d, name="eval.json"):
    doc = {"schema_version": 1, "metrics": {"joint_error": 0.01, "success_rate": 1.0}}
    (d / name).write_text(json.dumps(doc))


def pipeline(text, name="p.toml", extra=None):
    def f(d):
        (d / name).write_text(text)
        mcap(d)
        if extra:
            extra(d)

    return f


def truncated(src_fn, name, keep):
    def f(d):
        src_fn(d)
        data = (d / name).read_bytes()
        (d / name).write_bytes(data[:keep] if keep > 0 else data[:len(data) // 2])

    return f


def log_with(d, name="bad.mcap", **chunk_over):
    """A small race log with one chunk whose fields are overridden."""
    from racecli.io.log_schema import ChunkEvent
    from racecli.io.race_log import RaceLogWriter
    from racecli.robots import Robot

    rb = Robot.load("panda")
    q = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7])
    with RaceLogWriter(d / name, "panda", rb.joint_names, handle_sigint=False) as log:
        for k in range(20):
            log.joint_state(0.01 * k, q, np.zeros(7))
        w = q + 0.01 * np.arange(1, 9)[:, None]
        args = dict(id=0, t_obs=0.0, t_ready=0.05, dt=0.05, q_obs=q, qd_obs=np.zeros(7), waypoints=w)
        args.update(chunk_over)
        log.chunk(ChunkEvent(**args))


P_HEAD = '[pipeline]\nname = "p"\nout_dir = "out"\n'
STAGE_RL_ANY = '[[stage]]\nname = "rl"\ntype = "retime_log"\nin = { log = "run.mcap" }\n'  # no robot named
STAGE_RL = STAGE_RL_ANY + 'robot = "panda"\n'

# ------------------------------------------------------------------------------ robots show
case("robots-unknown", "robots show kuka", needle="unknown robot 'kuka'")
case("robots-markup-name", ["robots", "show", "[red]x"], needle="[red]x")
case("robots-margin-zero", "robots show panda --margin 0", needle="margin")
case("robots-margin-big", "robots show panda --margin 1.5", needle="margin")
case("robots-margin-nan", "robots show panda --margin nan", needle="margin")
case("robots-urdf-missing", "robots show --urdf {d}/nope.urdf --limits {d}/l.toml", needle="nope.urdf")
case("robots-urdf-folder", "robots show --urdf {d} --limits {d}/l.toml", write("l.toml", "velocity = [1.0]\n"), needle="urdf")
case("robots-urdf-garbage", "robots show --urdf {d}/a.urdf --limits {d}/l.toml",
     both(write("a.urdf", "not xml at all <<"), write("l.toml", "velocity = [1.0]\n")), needle="a.urdf")
case("robots-limits-missing", "robots show panda --limits {d}/nope.toml", needle="nope.toml")
case("robots-limits-folder", "robots show panda --limits {d}", needle="limits")
case("robots-limits-binary", "robots show panda --limits {d}/l.toml", write("l.toml", b"\x00\xff\xfe binary"), needle="l.toml")
case("robots-limits-bad-toml", "robots show panda --limits {d}/l.toml", write("l.toml", "velocity = [1, \n"), needle="l.toml")
case("robots-limits-wrong-len", "robots show panda --limits {d}/l.toml", write("l.toml", "velocity = [1.0, 2.0]\n"), needle="velocity")
case("robots-limits-negative", "robots show panda --limits {d}/l.toml", write("l.toml", "velocity = [-1, 1, 1, 1, 1, 1, 1]\n"),
     needle="velocity")
case("robots-limits-string", "robots show panda --limits {d}/l.toml", write("l.toml", 'velocity = "fast"\n'), needle="velocity")

# ------------------------------------------------------------------------------------ retime
R = "retime {d}/chunk.json --robot panda"
case("retime-missing", R, needle="not found")
case("retime-markup-path", ["retime", "[/x].json", "--robot", "panda"], needle="[/x].json")
case("retime-markup-robot", ["retime", "{d}/chunk.json", "--robot", "[red]x"], chunk, needle="'[red]x'")
case("retime-chunk-folder", R, mkdir("chunk.json"), needle="folder")
case("retime-not-json", R, raw_chunk("{not json"), needle="JSON")
case("retime-binary", R, write("chunk.json", b"\x89PNG\x00\xff"), needle="chunk.json")
case("retime-json-list", R, raw_chunk("[1, 2, 3]"), needle="object")
case("retime-missing-keys", R, raw_chunk('{"q0": [0]}'), needle="missing")
case("retime-dt-huge", R, with_chunk(dt=1e300), needle="dt")
case("retime-dt-zero", R, with_chunk(dt=0), needle="dt")
case("retime-dt-negative", R, with_chunk(dt=-0.05), needle="dt")
case("retime-dt-nan", R, raw_chunk(json.dumps(json.loads((SAMPLE / "chunk_panda.json").read_text()) | {"dt": float("nan")})),
     needle="dt")
case("retime-dt-string", R, with_chunk(dt="fast"), needle="dt")
case("retime-dt-bool", R, with_chunk(dt=True), needle="dt")
case("retime-q0-strings", R, with_chunk(q0=["a"] * 7), needle="q0")
case("retime-q0-short", R, with_chunk(q0=[0.0] * 3), needle="q0")
case("retime-qd0-nested", R, with_chunk(qd0=[[0.0] * 7]), needle="qd0")
case("retime-waypoints-empty", R, with_chunk(waypoints=[]), needle="waypoints")
case("retime-waypoints-ragged", R, with_chunk(waypoints=[[0.0] * 7, [0.0] * 6]), needle="waypoints")
case("retime-waypoints-wrong-joints", R, with_chunk(waypoints=[[0.0] * 6] * 4), needle="waypoints")
case("retime-waypoints-flat", R, with_chunk(waypoints=[0.0] * 7), needle="waypoints")
case("retime-waypoints-inf", R, raw_chunk(json.dumps(json.loads((SAMPLE / "chunk_panda.json").read_text())
                                                    | {"waypoints": [[1e400] * 7] * 3})), needle="finite")
case("retime-waypoints-huge", R, with_chunk(waypoints=[[1e200] * 7] * 3), needle="waypoints")
case("retime-hz-inf", R + " --out {d}/t.npz --hz inf", chunk, needle="--hz")
case("retime-hz-huge", R + " --out {d}/t.npz --hz 1e12", chunk, needle="--hz")
case("retime-hz-zero", R + " --out {d}/t.npz --hz 0", chunk, needle="--hz")
case("retime-hz-negative", R + " --out {d}/t.npz --hz -5", chunk, needle="--hz")
case("retime-hz-text", R + " --out {d}/t.npz --hz abc", chunk, needle="--hz")
case("retime-margin-two", R + " --margin 2", chunk, needle="margin")
case("retime-margin-negative", R + " --margin -0.5", chunk, needle="margin")
case("retime-gridpoints-zero", R + " --gridpoints 0", chunk, needle="gridpoints")
case("retime-gridpoints-huge", R + " --gridpoints 1000000000", chunk, needle="gridpoints")
case("retime-solver", R + " --solver gurobi", chunk, needle="gurobi")
case("retime-limits-folder", R + " --limits {d}", chunk, needle="limits")
case("retime-no-robot", "retime {d}/chunk.json", chunk, needle="--robot")
case("retime-out-is-input", R + " --out {d}/chunk.json --overwrite", chunk, needle="input")
case("retime-out-symlink-to-input", R + " --out {d}/link.npz --overwrite", both(chunk, symlink("link.npz", "chunk.json")),
     needle="input")
case("retime-out-contains-input", R + " --out {d} --overwrite", chunk, needle="input")
case("retime-out-exists", R + " --out {d}/t.npz", both(chunk, write("t.npz", "old")), needle="--overwrite")
case("retime-out-folder", R + " --out {d}/sub --overwrite", both(chunk, mkdir("sub")), needle="folder")
case("retime-out-no-parent", R + " --out {d}/no/such/t.npz", chunk, needle="does not exist")

# -------------------------------------------------------------------------------- retime-log
L = "retime-log {d}/run.mcap --robot panda"
case("rlog-missing", L, needle="not found")
case("rlog-folder", L, mkdir("run.mcap"), needle="folder")
case("rlog-not-mcap", L, write("run.mcap", "hello"), needle="run.mcap")
case("rlog-empty", L, write("run.mcap", b""), needle="run.mcap")
case("rlog-truncated-head", L, truncated(mcap, "run.mcap", 40), needle="run.mcap")
case("rlog-wrong-robot", "retime-log {d}/run.mcap --robot ur5", mcap, needle="joint")
case("rlog-best-of", L + " --best-of fastest", mcap, needle="fastest")
case("rlog-discard", L + " --discard some", mcap, needle="some")
case("rlog-smoothing", L + " --smoothing -1", mcap, needle="smoothing")
case("rlog-plan-hz-zero", L + " --plan-hz 0 --out {d}/o.mcap", mcap, needle="plan-hz")
case("rlog-plan-hz-inf", L + " --plan-hz inf --out {d}/o.mcap", mcap, needle="plan-hz")
case("rlog-sweep-empty", L + " --sweep margin=,", mcap, needle="sweep")
case("rlog-sweep-text", L + " --sweep margin=a,b", mcap, needle="sweep")
case("rlog-sweep-range", L + " --sweep margin=0.5,2", mcap, needle="sweep")
case("rlog-sweep-dup", L + " --sweep margin=0.9,0.9", mcap, needle="twice")
case("rlog-sweep-key", L + " --sweep speed=1,2", mcap, needle="sweep")
case("rlog-margin", L + " --margin 0", mcap, needle="margin")
case("rlog-out-is-input", L + " --out {d}/run.mcap --overwrite", mcap, needle="input")
case("rlog-out-symlink", L + " --out {d}/o.mcap --overwrite", both(mcap, symlink("o.mcap", "run.mcap")), needle="input")
case("rlog-out-contains-input", L + " --out {d} --overwrite", mcap, needle="input")
case("rlog-out-exists", L + " --out {d}/o.mcap", both(mcap, write("o.mcap", "x")), needle="--overwrite")
case("rlog-out-folder-overwrite", L + " --out {d}/sub --overwrite", both(mcap, mkdir("sub")), needle="folder")
case("rlog-workers-zero", L + " --workers 0", mcap, needle="workers")
case("rlog-address-local", L + " --address auto", mcap, needle="ray")
case("rlog-backend", L + " --backend slurm --workers 2", mcap, needle="slurm")
case("rlog-many-detail", "retime-log {d}/run.mcap {d}/b.mcap --robot panda --detail", both(mcap, lambda d: mcap(d, "b.mcap")),
     needle="--detail")
case("rlog-many-same-name", "retime-log {d}/run.mcap {d}/s/run.mcap --robot panda --out {d}/o",
     both(mcap, mkdir("s"), lambda d: mcap(d, "s/run.mcap")), needle="file name")
case("rlog-many-out-file", "retime-log {d}/run.mcap {d}/b.mcap --robot panda --out {d}/o",
     both(mcap, lambda d: mcap(d, "b.mcap"), write("o", "x")), needle="folder")
case("rlog-many-missing", "retime-log {d}/run.mcap {d}/nope.mcap --robot panda", mcap, needle="nope.mcap")
case("rlog-many-out-is-input-folder", "retime-log {d}/run.mcap {d}/b.mcap --robot panda --out {d} --overwrite",
     both(mcap, lambda d: mcap(d, "b.mcap")), needle="input")
case("rlog-many-out-contains-input", "retime-log {d}/x/run.mcap {d}/x/b.mcap --robot panda --out {d}",
     both(mkdir("x"), lambda d: mcap(d, "x/run.mcap"), lambda d: mcap(d, "x/b.mcap")), needle="input")
case("rlog-many-out-no-parent", "retime-log {d}/run.mcap {d}/b.mcap --robot panda --out {d}/no/o",
     both(mcap, lambda d: mcap(d, "b.mcap")), needle="does not exist")
case("rlog-discarded-negative", "retime-log {d}/bad.mcap --robot panda", lambda d: log_with(d, discarded=-3), needle="discarded")
case("rlog-discarded-too-many", "retime-log {d}/bad.mcap --robot panda", lambda d: log_with(d, discarded=99), needle="discarded")
case("rlog-chunk-dt-zero", "retime-log {d}/bad.mcap --robot panda", lambda d: log_with(d, dt=0.0), needle="dt")

# ---------------------------------------------------------------------------------- eval log
E = "eval log {d}/run.mcap --robot panda"
case("elog-missing", E, needle="not found")
case("elog-not-mcap", E, write("run.mcap", "nope"), needle="run.mcap")
case("elog-demo-negative", E + " --demo-duration -1", mcap, needle="demo-duration")
case("elog-demo-zero", E + " --demo-duration 0", mcap, needle="demo-duration")
case("elog-demo-nan", E + " --demo-duration nan", mcap, needle="demo-duration")
case("elog-wrong-robot", "eval log {d}/run.mcap --robot ur5", mcap, needle="joint")
case("elog-folder", E, mkdir("run.mcap"), needle="folder")

# ------------------------------------------------------------------------------------ relabel
case("relabel-missing", "relabel {d}/nope.hdf5 {d}/o.hdf5", needle="not found")
case("relabel-out-is-input", "relabel {d}/lift.hdf5 {d}/lift.hdf5 --overwrite", hdf5, needle="input")
case("relabel-out-contains-input", "relabel {d}/lift.hdf5 {d} --overwrite", hdf5, needle="input")
case("relabel-out-symlink", "relabel {d}/lift.hdf5 {d}/o.hdf5 --overwrite", both(hdf5, symlink("o.hdf5", "lift.hdf5")), needle="input")
case("relabel-lerobot-out-parent", "relabel {d}/par/ds {d}/par --overwrite", both(mkdir("par"), lambda d: lerobot(d, "par/ds")),
     needle="input")
case("relabel-lerobot-out-inside", "relabel {d}/ds {d}/ds/sub", lerobot, needle="input")
case("relabel-lerobot-out-is-input", "relabel {d}/ds {d}/ds --overwrite", lerobot, needle="input")
case("relabel-out-exists", "relabel {d}/lift.hdf5 {d}/o.hdf5", both(hdf5, write("o.hdf5", "x")), needle="--overwrite")
case("relabel-out-folder", "relabel {d}/lift.hdf5 {d}/sub --overwrite", both(hdf5, mkdir("sub")), needle="folder")
case("relabel-lerobot-out-file", "relabel {d}/ds {d}/o --overwrite", both(lerobot, write("o", "x")), needle="file")
case("relabel-lerobot-out-exists", "relabel {d}/ds {d}/o", both(lerobot, mkdir("o")), needle="--overwrite")
case("relabel-no-parent", "relabel {d}/lift.hdf5 {d}/no/o.hdf5", hdf5, needle="does not exist")
case("relabel-gripper", "relabel {d}/lift.hdf5 {d}/o.hdf5 --gripper foo", hdf5, needle="foo")
case("relabel-lerobot-gripper", "relabel {d}/ds {d}/o --gripper foo", lerobot, needle="foo")
case("relabel-space", "relabel {d}/lift.hdf5 {d}/o.hdf5 --space task", hdf5, needle="task")
case("relabel-format", "relabel {d}/lift.hdf5 {d}/o.hdf5 --format csv", hdf5, needle="csv")
case("relabel-format-mismatch", "relabel {d}/lift.hdf5 {d}/o.hdf5 --format lerobot", hdf5, needle="lerobot")
case("relabel-state-keys", "relabel {d}/lift.hdf5 {d}/o.hdf5 --state-keys nope", hdf5, needle="nope")
case("relabel-lerobot-state-keys", "relabel {d}/ds {d}/o --state-keys x", lerobot, needle="state-keys")
case("relabel-already", "relabel {d}/lift_states.hdf5 {d}/o.hdf5", relabeled_hdf5, needle="already")
case("relabel-text-file", "relabel {d}/lift.hdf5 {d}/o.hdf5", write("lift.hdf5", "text"), needle="HDF5")
case("relabel-empty-file", "relabel {d}/lift.hdf5 {d}/o.hdf5", write("lift.hdf5", b""), needle="lift.hdf5")
case("relabel-truncated", "relabel {d}/lift.hdf5 {d}/o.hdf5", truncated(hdf5, "lift.hdf5", 0), needle="lift.hdf5")
case("relabel-damaged-header", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     lambda d: (hdf5(d), (d / "lift.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 64 + (d / "lift.hdf5").read_bytes()[72:])),
     needle="lift.hdf5")
case("relabel-obs-strings", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.__delitem__("data/demo_0/next_obs/robot0_joint_pos"),
                       h.create_dataset("data/demo_0/next_obs/robot0_joint_pos", data=np.array([b"a"] * 10)))), needle="numbers")
case("relabel-obs-scalar", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.__delitem__("data/demo_0/next_obs/robot0_joint_pos"),
                       h.create_dataset("data/demo_0/next_obs/robot0_joint_pos", data=1.0))), needle="scalar")
case("relabel-actions-group", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.__delitem__("data/demo_0/actions"), h.create_group("data/demo_0/actions"))), needle="group")
case("relabel-actions-nan", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: h["data/demo_0/actions"].__setitem__((0, 0), np.nan)), needle="finite")
case("relabel-actions-1d", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.__delitem__("data/demo_0/actions"), h.create_dataset("data/demo_0/actions", data=np.zeros(5)))),
     needle="2-D")
case("relabel-obs-length", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.__setitem__("tmp", h["data/demo_0/next_obs/robot0_joint_pos"][:3]),
                       h.__delitem__("data/demo_0/next_obs/robot0_joint_pos"),
                       h.move("tmp", "data/demo_0/next_obs/robot0_joint_pos"))), needle="steps")
case("relabel-no-data", "relabel {d}/lift.hdf5 {d}/o.hdf5", h5edit(lambda h: h.move("data", "other")), needle="data")
case("relabel-data-dataset", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: (h.move("data", "other"), h.create_dataset("data", data=np.zeros(3)))), needle="data")
case("relabel-no-demos", "relabel {d}/lift.hdf5 {d}/o.hdf5",
     h5edit(lambda h: [h.move(f"data/{k}", f"data/x{k}") for k in list(h["data"].keys())]), needle="demo")
case("relabel-lerobot-no-info", "relabel {d}/ds {d}/o", mkdir("ds"), needle="info.json")
case("relabel-lerobot-info-not-json", "relabel {d}/ds {d}/o", both(lerobot, write("ds/meta/info.json", "{oops")), needle="JSON")
case("relabel-lerobot-fps", "relabel {d}/ds {d}/o", info_edit(fps="x"), needle="fps")
case("relabel-lerobot-total-frames", "relabel {d}/ds {d}/o", info_edit(total_frames=10**12), needle="total_frames")
case("relabel-lerobot-features", "relabel {d}/ds {d}/o", info_edit(features=[]), needle="features")

# ------------------------------------------------------------------------------------ convert
C = "convert {d}/lift.hdf5 {d}/o --to lerobot"
case("convert-to", "convert {d}/lift.hdf5 {d}/o --to csv", hdf5, needle="csv")
case("convert-same-format", "convert {d}/lift.hdf5 {d}/o.hdf5 --to robomimic", hdf5, needle="already")
case("convert-missing", C, needle="not found")
case("convert-out-contains-input", "convert {d}/p2/lift.hdf5 {d}/p2 --to lerobot --overwrite",
     both(mkdir("p2"), lambda d: hdf5(d, "p2/lift.hdf5")), needle="input")
case("convert-out-symlink", C + " --overwrite", both(hdf5, symlink("o", "lift.hdf5")), needle="input")
case("convert-back-out-inside", "convert {d}/ds {d}/ds/x.hdf5 --to robomimic", lerobot, needle="input")
case("convert-back-out-is-input", "convert {d}/ds {d}/ds --to robomimic --overwrite", lerobot, needle="input")
case("convert-out-exists", C, both(hdf5, mkdir("o")), needle="--overwrite")
case("convert-out-file", C + " --overwrite", both(hdf5, write("o", "x")), needle="file")
case("convert-back-out-folder", "convert {d}/ds {d}/o.hdf5 --to robomimic --overwrite", both(lerobot, mkdir("o.hdf5")), needle="folder")
case("convert-env-args", C, h5edit(lambda h: h["data"].attrs.__setitem__("env_args", "{not json")), needle="env_args")
case("convert-control-freq", C, h5edit(lambda h: h["data"].attrs.__setitem__("env_args", json.dumps({"env_kwargs": {"control_freq": "x"}}))),
     needle="control_freq")
case("convert-actions-1d", C,
     h5edit(lambda h: (h.__delitem__("data/demo_0/actions"), h.create_dataset("data/demo_0/actions", data=np.zeros(5)))),
     needle="2-D")
case("convert-length-mismatch", C,
     h5edit(lambda h: (h.__setitem__("tmp", h["data/demo_1/obs/object"][:3]), h.__delitem__("data/demo_1/obs/object"),
                       h.move("tmp", "data/demo_1/obs/object"))), needle="steps")
case("convert-nan-obs", C, h5edit(lambda h: h["data/demo_2/obs/object"].__setitem__((1, 1), np.inf)), needle="finite")
case("convert-nan-actions", C, h5edit(lambda h: h["data/demo_0/actions"].__setitem__((3, 0), np.nan)), needle="finite")
case("convert-missing-obs", C, h5edit(lambda h: h.__delitem__("data/demo_0/obs/object")), needle="object")
case("convert-damaged", C, truncated(hdf5, "lift.hdf5", 0), needle="lift.hdf5")
case("convert-folder-not-dataset", "convert {d}/x {d}/o.hdf5 --to robomimic", mkdir("x"), needle="info.json")

# ------------------------------------------------------------------------------------- report
case("report-missing", "report {d}/nope.json --out {d}/r.html", needle="not found")
case("report-out-is-input", "report {d}/results.json --out {d}/results.json --overwrite", results_json, needle="input")
case("report-markdown-is-input", "report {d}/results.json --out {d}/r.html --markdown {d}/results.json --overwrite", results_json,
     needle="input")
case("report-out-in-rundir", "report {d}/run --out {d}/run/r.html", both(mkdir("run"), lambda d: results_json(d, "run/results.json")),
     needle="input")
case("report-markdown-same", "report {d}/results.json --out {d}/r.html --markdown {d}/r.html", results_json, needle="same")
case("report-out-exists", "report {d}/results.json --out {d}/r.html", both(results_json, write("r.html", "x")), needle="--overwrite")
case("report-out-folder", "report {d}/results.json --out {d}/sub --overwrite", both(results_json, mkdir("sub")), needle="folder")
case("report-not-json", "report {d}/results.json --out {d}/r.html", write("results.json", "{nope"), needle="JSON")
case("report-json-list", "report {d}/results.json --out {d}/r.html", write("results.json", "[1, 2]"), needle="results")
case("report-binary", "report {d}/results.json --out {d}/r.html", write("results.json", b"\xff\xfe\x00"), needle="results.json")
case("report-schema", "report {d}/results.json --out {d}/r.html", lambda d: results_json(d, schema_version=7), needle="schema_version")
case("report-empty-folder", "report {d}/run --out {d}/r.html", mkdir("run"), needle="no race results")
case("report-points-not-list", "report {d}/results.json --out {d}/r.html", lambda d: results_json(d, points="x"), needle="points")
case("report-input-folder-json", "report {d}/x.json --out {d}/r.html", mkdir("x.json/results.json"), needle="x.json")

# -------------------------------------------------------------------------------------- demos
case("demos-task", "demos generate --task Fly --out {d}/x.hdf5", needle="Fly")
case("demos-n-zero", "demos generate --n 0 --out {d}/x.hdf5", needle="--n")
case("demos-n-negative", "demos generate --n -3 --out {d}/x.hdf5", needle="--n")
case("demos-out-exists", "demos generate --n 1 --out {d}/x.hdf5", write("x.hdf5", "x"), needle="--overwrite")
case("demos-out-folder", "demos generate --n 1 --out {d}/x --overwrite", mkdir("x"), needle="folder")
case("demos-no-parent", "demos generate --n 1 --out {d}/no/x.hdf5", needle="does not exist")
case("demos-camera-twice", "demos generate --n 1 --cameras agentview,agentview --out {d}/x.hdf5", needle="--cameras")
case("so101-n-zero", "demos so101 --n 0 --out {d}/x", needle="--n")
case("so101-camera-negative", "demos so101 --n 1 --camera-height -4 --out {d}/x", needle="--camera-height")
case("so101-out-exists", "demos so101 --n 1 --out {d}/x", mkdir("x"), needle="--overwrite")
case("so101-out-file", "demos so101 --n 1 --out {d}/x --overwrite", write("x", "x"), needle="folder")
case("so101-no-parent", "demos so101 --n 1 --out {d}/no/x", needle="does not exist")
case("demos-camera-size-small", "demos generate --n 1 --cameras agentview --camera-size 2 --out {d}/x.hdf5",
     needle="--camera-size")

# ----------------------------------------------------------------------------------- eval sim
S = "eval sim --policy {d}/pol --dataset {d}/lift.hdf5 --methods race --episodes 1 --out {d}/run"
SW = both(fake_policy, hdf5)
case("sim-policy-missing", "eval sim --policy {d}/nope --dataset {d}/lift.hdf5 --methods race --out {d}/run", hdf5, needle="--policy")
case("sim-policy-not-checkpoint", S, both(mkdir("pol"), hdf5), needle="--policy")
case("sim-policy-file", S, both(write("pol", "x"), hdf5), needle="--policy")
case("sim-command-policy-missing", S + " --methods action-ff@1 --command-policy {d}/nope", SW, needle="--command-policy")
case("sim-no-command-policy", S + " --methods action-ff@1", SW, needle="--command-policy")
case("sim-no-out", "eval sim --policy {d}/pol --dataset {d}/lift.hdf5", SW, needle="--out")
case("sim-task", S + " --task Fly", SW, needle="Fly")
case("sim-methods-bogus", S + " --methods warp@9", SW, needle="warp")
case("sim-methods-empty", S + " --methods ,", SW, needle="--methods")
case("sim-methods-dup", S + " --methods race,race", SW, needle="twice")
case("sim-methods-rate", S + " --methods state-ff@0", SW, needle="state-ff@0")
case("sim-episodes-zero", S + " --episodes 0", SW, needle="--episodes")
case("sim-n-candidates-zero", S + " --n-candidates 0", SW, needle="--n-candidates")
case("sim-margin-two", S + " --margin 2", SW, needle="margin")
case("sim-limits-missing", S + " --limits {d}/nope.toml", SW, needle="nope.toml")
case("sim-limits-bad", S + " --limits {d}/l.toml", both(SW, write("l.toml", "velocity = [1, \n")), needle="l.toml")
case("sim-workers-zero", S + " --workers 0", SW, needle="workers")
case("sim-delay-negative", S + " --delay -1", SW, needle="--delay")
case("sim-delay-inf", S + " --delay inf", SW, needle="--delay")
case("sim-delay-steps-negative", S + " --delay-steps -1", SW, needle="--delay-steps")
case("sim-horizon-zero", S + " --horizon 0", SW, needle="--horizon")
case("sim-horizon-nan", S + " --horizon nan", SW, needle="--horizon")
case("sim-objective", S + " --tts-objective speed", SW, needle="speed")
case("sim-backend", S + " --backend slurm", SW, needle="slurm")
case("sim-address-local", S + " --address auto", SW, needle="ray")
case("sim-lookahead", S + " --lookahead -1", SW, needle="--lookahead")
case("sim-smoothing", S + " --smoothing -2", SW, needle="smoothing")
case("sim-dataset-missing", "eval sim --policy {d}/pol --dataset {d}/nope.hdf5 --methods race --out {d}/run", fake_policy,
     needle="nope.hdf5")
case("sim-dataset-text", S, both(fake_policy, write("lift.hdf5", "text")), needle="lift.hdf5")
case("sim-out-is-policy", "eval sim --policy {d}/pol --dataset {d}/lift.hdf5 --methods race --out {d}/pol --overwrite", SW,
     needle="input")
case("sim-out-contains-dataset", "eval sim --policy {d}/pol --dataset {d}/lift.hdf5 --methods race --out {d} --overwrite", SW,
     needle="input")
case("sim-out-file", S, both(SW, write("run", "x")), needle="file")
case("sim-out-exists", S, both(SW, mkdir("run/episodes"), write("run/results.json", "{}")), needle="--overwrite")
case("sim-resume-missing", S.replace("--out", "--resume"), SW, needle="--resume")
case("sim-resume-list", S.replace("--out", "--resume"), both(SW, write("run/run.json", "[1, 2]")), needle="run.json")
case("sim-resume-not-json", S.replace("--out", "--resume"), both(SW, write("run/run.json", "{x")), needle="run.json")
case("sim-resume-other", S.replace("--out", "--resume") + " --out {d}/other", SW, needle="--resume")

# ----------------------------------------------------------------------------------- finetune
F = "finetune {d}/ds --out {d}/ft --steps 1"
case("ft-missing", F, needle="not found")
case("ft-out-contains-dataset", "finetune {d}/ft/ds --out {d}/ft --overwrite", both(mkdir("ft"), lambda d: lerobot(d, "ft/ds")),
     needle="input")
case("ft-out-inside-dataset", "finetune {d}/ds --out {d}/ds/ft", lerobot, needle="input")
case("ft-out-is-from", "finetune {d}/ds --from {d}/ck --out {d}/ck --overwrite", both(lerobot, lambda d: fake_policy(d, "ck")),
     needle="input")
case("ft-out-exists", F, both(lerobot, mkdir("ft")), needle="--overwrite")
case("ft-out-file", F + " --overwrite", both(lerobot, write("ft", "x")), needle="file")
case("ft-policy", F + " --policy pi0", lerobot, needle="pi0")
case("ft-target", F + " --target joints", lerobot, needle="joints")
case("ft-preset", F + " --preset huge", lerobot, needle="huge")
case("ft-steps-zero", "finetune {d}/ds --out {d}/ft --steps 0", lerobot, needle="--steps")
case("ft-batch-zero", F + " --batch-size 0", lerobot, needle="--batch-size")
case("ft-save-every-negative", F + " --save-every -1", lerobot, needle="--save-every")
case("ft-from-not-checkpoint", F + " --from {d}/ck", both(lerobot, mkdir("ck")), needle="--from")
case("ft-from-wrong-type", F + " --from {d}/ck", both(lerobot, lambda d: fake_policy(d, "ck", "act")), needle="act")
case("ft-resume-nothing", F + " --resume", lerobot, needle="--resume")
case("ft-observations-unknown", F + " --observations state,depth", lerobot, needle="--observations")
case("ft-observations-no-state", F + " --observations environment", lerobot, needle="state")
case("ft-observations-no-images", F + " --target command --observations state,images", lerobot, needle="no images")
case("ft-observations-hdf5-no-images", "finetune {d}/lift_states.hdf5 --out {d}/ft --steps 1 --observations state,images",
     relabeled_hdf5, needle="no images")
case("ft-truncated-hdf5", "finetune {d}/lift_states.hdf5 --out {d}/ft --steps 1",
     truncated(relabeled_hdf5, "lift_states.hdf5", 0), needle="lift_states.hdf5")
case("ft-not-relabeled", "finetune {d}/lift.hdf5 --out {d}/ft --steps 1", hdf5, needle="relabel")
case("ft-lerobot-not-relabeled", F, lerobot, needle="relabel")
case("ft-text-file", "finetune {d}/x.hdf5 --out {d}/ft --steps 1", write("x.hdf5", "text"), needle="x.hdf5")

# ------------------------------------------------------------------------------------ pipeline
RUN = "run {d}/p.toml"
case("run-missing", RUN, needle="not found")
case("run-folder", RUN, mkdir("p.toml"), needle="folder")
case("run-binary", RUN, write("p.toml", b"\x00\xff\xfe\x80"), needle="p.toml")
case("run-bad-toml", RUN, write("p.toml", "[pipeline\n"), needle="TOML")
case("run-empty", RUN, pipeline(P_HEAD), needle="[[stage]]")
case("run-out-escapes", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "../../run.mcap"\n'), needle="outside")
case("run-out-into-input", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "../run.mcap"\n'), needle="outside")
case("run-out-absolute", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "/tmp/race-x.json"\n'), needle="absolute")
case("run-out-dir-absolute", RUN, pipeline('[pipeline]\nout_dir = "/tmp/race-x"\n' + STAGE_RL + 'out = "a.json"\n'), needle="absolute")
case("run-out-dir-escapes", RUN, pipeline('[pipeline]\nout_dir = "../.."\n' + STAGE_RL + 'out = "a.json"\n'), needle="outside")
case("run-out-dir-int", RUN, pipeline('[pipeline]\nout_dir = 3\n' + STAGE_RL + 'out = "a.json"\n'), needle="out_dir")
case("run-out-int", RUN, pipeline(P_HEAD + STAGE_RL + 'out = 5\n'), needle="out")
case("run-out-dir-holds-input", RUN, pipeline('[pipeline]\nout_dir = "."\n' + STAGE_RL + 'out = "a.json"\n'), needle="outside")
case("run-out-dir-contains-input", RUN,
     pipeline('[pipeline]\nout_dir = "o"\n[[stage]]\nname = "rl"\ntype = "retime_log"\nin = { log = "o/run.mcap" }\nout = "a.json"\nrobot = "panda"\n',
              extra=lambda d: ((d / "o").mkdir(), mcap(d, "o/run.mcap"))), needle="input")
case("run-name-path", RUN, pipeline(P_HEAD + '[[stage]]\nname = "../../../../X"\ntype = "retime_log"\nin = { log = "run.mcap" }\n'
                                    'out = "a.json"\n'), needle="identifier")
case("run-name-int", RUN, pipeline(P_HEAD + '[[stage]]\nname = 3\ntype = "retime_log"\nin = { log = "run.mcap" }\nout = "a.json"\n'),
     needle="identifier")
case("run-dup-out", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\n' + STAGE_RL.replace('"rl"', '"rl2"') + 'out = "a.json"\n'),
     needle="collides")
case("run-nested-out", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a"\n' + STAGE_RL.replace('"rl"', '"rl2"') + 'out = "a/b.json"\n'),
     needle="collides")
case("run-out-stamps", RUN, pipeline(P_HEAD + STAGE_RL + 'out = ".race-stages/rl.json"\n'), needle="stage records")
case("run-dup-name", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\n' + STAGE_RL + 'out = "b.json"\n'), needle="duplicate")
case("run-type", RUN, pipeline(P_HEAD + '[[stage]]\nname = "x"\ntype = "teleport"\nout = "a"\n'), needle="teleport")
case("run-unknown-key", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\nspeed = 3\n'), needle="speed")
case("run-string-for-number", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\nmargin = "high"\n'), needle="margin")
case("run-number-for-string", RUN, pipeline(P_HEAD + STAGE_RL_ANY + 'out = "a.json"\nrobot = 5\n'), needle="robot")
case("run-string-for-list", RUN,
     pipeline(P_HEAD + '[[stage]]\nname = "e"\ntype = "eval_sim"\nin = { dataset = "run.mcap" }\nout = "e"\nmethods = "race"\n'),
     needle="methods")
case("run-list-for-input", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rl"\ntype = "retime_log"\nin = { log = ["run.mcap", "run.mcap"] }\n'
                                         'out = "a.json"\n'), needle="list")
case("run-int-input", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rl"\ntype = "retime_log"\nin = { log = 3 }\nout = "a.json"\n'),
     needle="paths")
case("run-input-missing", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rl"\ntype = "retime_log"\nin = { log = "nope.mcap" }\n'
                                        'out = "a.json"\n'), needle="nope.mcap")
case("run-bad-ref", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rp"\ntype = "report"\nin = { results = ["@ghost"] }\nout = "r.html"\n'),
     needle="@ghost")
case("run-missing-in", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rl"\ntype = "retime_log"\nout = "a.json"\n'), needle="missing")
case("run-in-not-table", RUN, pipeline(P_HEAD + '[[stage]]\nname = "rl"\ntype = "retime_log"\nin = "run.mcap"\nout = "a.json"\n'),
     needle="table")
case("run-stage-not-table", RUN, pipeline(P_HEAD + 'stage = 3\n'), needle="stage")
case("run-pipeline-not-table", RUN, pipeline('pipeline = 3\n' + STAGE_RL + 'out = "a.json"\n'), needle="table")
case("run-dup-methods", RUN,
     pipeline(P_HEAD + '[[stage]]\nname = "e"\ntype = "eval_sim"\nin = { dataset = "run.mcap" }\nout = "e"\nmethods = ["race", "race"]\n'),
     needle="twice")
case("run-inf-number", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\nmargin = inf\n'), needle="finite")
case("run-force-unknown", RUN + " --force ghost", pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\n'), needle="ghost")
case("run-out-dir-file", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\n', extra=write("out", "x")), needle="out_dir")
case("run-eval-log-negative", RUN,
     pipeline(P_HEAD + '[[stage]]\nname = "el"\ntype = "eval_log"\nin = { log = "run.mcap" }\nout = "e.json"\ndemo_duration = -2.0\n'),
     needle="demo_duration")
case("run-stage-bad-robot", RUN, pipeline(P_HEAD + STAGE_RL_ANY + 'out = "a.json"\nrobot = "kuka"\n'), needle="kuka")
case("run-stage-no-robot", RUN, pipeline(P_HEAD + STAGE_RL_ANY + 'out = "a.json"\n'), needle="robot")
case("run-stage-bad-sweep", RUN, pipeline(P_HEAD + STAGE_RL + 'out = "a.json"\nsweep = "margin=,"\n'), needle="sweep")
case("run-stage-bad-gripper", RUN,
     pipeline(P_HEAD + '[[stage]]\nname = "r"\ntype = "relabel"\nin = { dataset = "lift.hdf5" }\nout = "o.hdf5"\ngripper = "foo"\n',
              extra=hdf5), needle="foo")
