"""Outputs never touch inputs: for every command with an output, OUT equal to, inside or
containing an input (directly or through a symlink) is refused before anything is written, even
with --overwrite. Also: the import of racecli changes nothing in the process; the pipeline's skip
check sees damaged outputs; --json is strict JSON; a planted pickle is never loaded."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from bad_inputs import SAMPLE, fake_policy
from hypothesis import given, settings
from hypothesis import strategies as st
from test_bad_inputs import snapshot
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


def _lerobot(p):
    shutil.copytree(SAMPLE / "lift_lerobot", p)


def _hdf5(p):
    shutil.copy(SAMPLE / "lift_ph.hdf5", p)


def _results(p):
    p.write_text(json.dumps({"schema_version": 1, "kind": "race.eval.sim", "points": []}))


def _policy(p):
    fake_policy(p.parent, p.name)


# command -> (make the input at path P, argv given input path I and output path O)
COMMANDS = {
    "retime": (lambda p: shutil.copy(SAMPLE / "chunk_panda.json", p), lambda i, o: ["retime", i, "--robot", "panda", "--out", o]),
    "retime-log": (lambda p: shutil.copy(SAMPLE / "run_panda.mcap", p), lambda i, o: ["retime-log", i, "--robot", "panda", "--out", o]),
    "eval log": (None, None),
    "relabel-hdf5": (_hdf5, lambda i, o: ["relabel", i, o]),
    "relabel-lerobot": (_lerobot, lambda i, o: ["relabel", i, o]),
    "convert-to-lerobot": (_hdf5, lambda i, o: ["convert", i, o, "--to", "lerobot"]),
    "convert-to-robomimic": (_lerobot, lambda i, o: ["convert", i, o, "--to", "robomimic"]),
    "report": (_results, lambda i, o: ["report", i, "--out", o]),
    "report-markdown": (_results, lambda i, o: ["report", i, "--out", str(Path(o).parent / "elsewhere.html"), "--markdown", o]),
    "finetune-dataset": (_lerobot, lambda i, o: ["finetune", i, "--out", o, "--steps", "1"]),
    "finetune-from": (_policy, lambda i, o: ["finetune", str(SAMPLE / "lift_lerobot"), "--from", i, "--out", o, "--steps", "1"]),
    "eval-sim-policy": (_policy, lambda i, o: ["eval", "sim", "--policy", i, "--dataset", str(SAMPLE / "lift_ph.hdf5"),
                                               "--methods", "race", "--out", o]),
    "eval-sim-dataset": (_hdf5, lambda i, o: ["eval", "sim", "--policy", str(SAMPLE.parent / "missing-is-fine"),
                                              "--dataset", i, "--methods", "race", "--out", o]),
}
COMMANDS.pop("eval log")  # writes nothing


def _place(world: Path, relation: str, via_symlink: bool, make_input) -> tuple[str, str]:
    """(input path, output path) in ``world`` standing in ``relation`` to each other."""
    if relation == "contains":
        (world / "par").mkdir()
        inp = world / "par" / "input"
        make_input(inp)
        out = world / "par"
        if via_symlink:
            os.symlink(world / "par", world / "link")
            out = world / "link"
    elif relation == "inside":
        inp = world / "input"
        make_input(inp)
        if not inp.is_dir():
            return None  # nothing can lie inside a file
        out = inp / "sub"
        if via_symlink:
            os.symlink(inp, world / "link")
            out = world / "link" / "sub"
    else:  # equal
        inp = world / "input"
        make_input(inp)
        out = inp
        if via_symlink:
            os.symlink(inp, world / "link")
            out = world / "link"
    return str(inp), str(out)


@settings(max_examples=60, deadline=None)
@given(command=st.sampled_from(sorted(COMMANDS)), relation=st.sampled_from(["equal", "inside", "contains"]),
       via_symlink=st.booleans(), overwrite=st.booleans())
def test_output_that_touches_an_input_is_refused_before_anything_is_written(tmp_path_factory, command, relation, via_symlink,
                                                                           overwrite):
    world = tmp_path_factory.mktemp("w")
    make_input, argv = COMMANDS[command]
    placed = _place(world, relation, via_symlink, make_input)
    if placed is None:
        return
    inp, out = placed
    before = snapshot(world)
    r = runner.invoke(app, argv(inp, out) + (["--overwrite"] if overwrite else []))
    assert r.exit_code == 2, (command, relation, via_symlink, r.output)
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and "input" in line[0], r.stderr
    assert snapshot(world) == before


def test_import_changes_nothing_in_the_process():
    code = r"""
import json, logging, os, signal
env = dict(os.environ)
levels = {n: logging.getLogger(n).level for n in ("", "toppra", "datasets", "h5py", "numba")}
handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
import racecli, racecli.core, racecli.core.fast, racecli.core.fast.certify, racecli.robots, racecli.io.race_log
import racecli.runtime, racecli.cli
from racecli.robots import Robot
Robot.load("panda")
print(json.dumps({"env": dict(os.environ) == env,
                  "levels": levels == {n: logging.getLogger(n).level for n in levels},
                  "signals": handlers == {s: signal.getsignal(s) for s in handlers},
                  "root_handlers": len(logging.getLogger().handlers)}))
"""
    env = {k: v for k, v in os.environ.items() if k not in ("HF_HUB_OFFLINE", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                          "MKL_NUM_THREADS", "NUMBA_CACHE_DIR")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert json.loads(out) == {"env": True, "levels": True, "signals": True, "root_handlers": 0}


def test_the_race_command_sets_what_it_documents():
    code = "import os, signal; from racecli.cli import configure_process; configure_process(); " \
           "print(os.environ['HF_HUB_OFFLINE'], os.environ['OMP_NUM_THREADS'], signal.getsignal(signal.SIGINT).__module__, " \
           "os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k not in ("HF_HUB_OFFLINE", "OMP_NUM_THREADS", "NUMBA_CACHE_DIR")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout.split()
    assert out == ["1", "1", "racecli.interrupts", os.path.join(os.path.expanduser("~"), ".cache", "race", "numba")]


def test_json_output_is_strict(tmp_path):
    """NaN/inf never reach --json output (they are not JSON): they become null."""
    from racecli.cli._common import json_safe

    doc = {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}}
    assert json.loads(json.dumps(json_safe(doc), allow_nan=False)) == {"a": None, "b": [1.0, None], "c": {"d": None}}
    r = runner.invoke(app, ["retime-log", str(SAMPLE / "run_panda.mcap"), "--robot", "panda", "--json"])
    assert r.exit_code == 0, r.output
    json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"--json printed {c}"))


def test_pipeline_rebuilds_a_damaged_or_deleted_output(tmp_path, monkeypatch):
    shutil.copy(SAMPLE / "run_panda.mcap", tmp_path / "run.mcap")
    (tmp_path / "p.toml").write_text('[pipeline]\nout_dir = "out"\n[[stage]]\nname = "rl"\ntype = "retime_log"\n'
                                     'in = { log = "run.mcap" }\nout = "rl.json"\nrobot = "panda"\n')
    monkeypatch.chdir(tmp_path)

    def statuses():
        r = runner.invoke(app, ["run", "p.toml", "--json"])
        assert r.exit_code == 0, r.output
        return [s["status"] for s in json.loads(r.stdout)["stages"]]

    assert statuses() == ["ran"]
    assert statuses() == ["skipped"]
    out = tmp_path / "out" / "rl.json"
    good = out.read_text()
    out.write_text(good[: len(good) // 2])  # damaged
    assert statuses() == ["ran"] and out.read_text() == good
    out.unlink()  # deleted
    assert statuses() == ["ran"] and out.read_text() == good
    assert statuses() == ["skipped"]


def test_a_planted_pickle_is_refused_and_runs_nothing(tmp_path):
    """--resume loads the training state as data only: a pickle that would run a command is refused."""
    torch = pytest.importorskip("torch")
    out = tmp_path / "ft"
    ck = out / "checkpoints" / "step_0000001"
    ck.parent.mkdir(parents=True)
    fake_policy(ck.parent, ck.name)  # a checkpoint folder as race writes them (config.json, model.safetensors)
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({"step": 1, "optimizer": Evil()}, ck / "training_state.pt")
    before = snapshot(tmp_path)
    r = runner.invoke(app, ["finetune", str(SAMPLE / "lift_lerobot"), "--out", str(out), "--resume", "--steps", "2",
                            "--target", "command"])
    assert r.exit_code == 2, r.output
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and "training_state.pt" in line[0] and "pickled" in line[0], r.stderr
    assert not marker.exists()
    assert snapshot(tmp_path) == before


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """The file system refusing a write (ENOSPC here) is the user's environment: one line, exit 2,
    no partial output and no temporary left."""
    import errno

    import racecli.io.atomic as atomic

    def full(tmp, path, overwrite):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(atomic, "commit_file", full)
    shutil.copy(SAMPLE / "lift_ph.hdf5", tmp_path / "lift.hdf5")
    before = snapshot(tmp_path)
    r = runner.invoke(app, ["relabel", str(tmp_path / "lift.hdf5"), str(tmp_path / "o.hdf5")])
    assert r.exit_code == 2, r.output
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and "No space left" in line[0] and "o.hdf5" in line[0], r.stderr
    assert snapshot(tmp_path) == before


def test_pipeline_eval_log_stage_without_demo_duration(tmp_path, monkeypatch):
    """The stage's default (0: no SOD) is the CLI's (no --demo-duration): it runs."""
    shutil.copy(SAMPLE / "run_panda.mcap", tmp_path / "run.mcap")
    (tmp_path / "p.toml").write_text('[pipeline]\nout_dir = "out"\n[[stage]]\nname = "el"\ntype = "eval_log"\n'
                                     'in = { log = "run.mcap" }\nout = "el.json"\nrobot = "panda"\n')
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["run", "p.toml"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "el.json").read_text())
    assert doc["metrics"]["sod"] is None and doc["metrics"]["joint_error"] is not None


def test_a_parallel_run_sweeps_what_a_killed_worker_left_only(tmp_path):
    """``sweep_temporaries`` removes the temporaries of the run's outputs that appeared during the
    run (a worker killed mid-write leaves one), and keeps older ones, other files' and the outputs."""
    from racecli.io.atomic import sweep_temporaries, temp_file_beside, temporaries_of

    out = tmp_path / "run[0].mcap"  # glob characters in the name match literally
    older = temp_file_beside(out, ".partial")
    other = temp_file_beside(tmp_path / "run1.mcap", ".partial")
    with sweep_temporaries([out, None]):
        left = temp_file_beside(out, ".partial")  # what a killed worker left
        out.write_bytes(b"done")
        assert temporaries_of(out) == {older, left}
    assert not left.exists()
    assert older.exists() and other.exists() and out.read_bytes() == b"done"
    with pytest.raises(RuntimeError), sweep_temporaries([out]):
        left = temp_file_beside(out, ".partial")
        raise RuntimeError("the run failed")
    assert not left.exists()
