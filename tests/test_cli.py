"""CLI behaviour: outputs, errors (one line, exit 2), nothing written on failure."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error, smooth_chunk
from typer.testing import CliRunner

from racecli.cli import app

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"

runner = CliRunner()


def _chunk_file(tmp_path, name="chunk.json", **over):
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=16)
    doc = {"q0": q0.tolist(), "qd0": qd0.tolist(), "dt": dt, "waypoints": w.tolist(), **over}
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p




def test_version_and_help():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip().startswith("race ")
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0 and "retime" in r.stdout and "robots" in r.stdout


def test_cli_import_is_light():
    """`race --help` (and `import racecli`) must not import the heavy stack: numpy only, no scipy,
    pinocchio, toppra, numba, mcap, h5py, torch, lerobot, robosuite or matplotlib."""
    heavy = ("scipy", "pinocchio", "toppra", "numba", "mcap", "h5py", "torch", "lerobot", "robosuite", "matplotlib")
    code = f"import sys, racecli.cli; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_robots_list_and_show_json():
    r = runner.invoke(app, ["robots"])
    assert r.exit_code == 0 and "so101" in r.stdout and "robosuite_panda" in r.stdout
    r = runner.invoke(app, ["robots", "show", "ur5", "--json", "--margin", "0.5"])
    assert r.exit_code == 0
    doc = json.loads(r.stdout)
    assert doc["schema_version"] == 1 and doc["robot"]["nq"] == 6
    assert doc["robot"]["joints"][0]["name"] == "shoulder_pan_joint"
    assert_one_line_error(runner.invoke(app, ["robots", "show", "kuka"]), "unknown robot 'kuka'", "panda")


def test_retime_json_and_npz(tmp_path):
    chunk = _chunk_file(tmp_path)
    before = hashlib.sha256(chunk.read_bytes()).hexdigest()
    out = tmp_path / "traj.npz"
    r = runner.invoke(app, ["retime", str(chunk), "--robot", "panda", "--json", "--out", str(out), "--hz", "500"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert {"status", "duration", "nominal_duration", "speedup", "k0", "reason"} <= set(doc)
    assert doc["status"] == "ok" and doc["speedup"] > 1 and doc["max_limit_ratio"] <= 1.001
    assert doc["nominal_duration"] == pytest.approx(0.8)
    z = np.load(out)
    assert set(z.files) >= {"t", "q", "qd", "qdd"}
    assert z["q"].shape == (len(z["t"]), 7)
    assert z["t"][-1] == pytest.approx(doc["duration"])
    assert json.loads(str(z["meta"]))["race_version"]
    assert hashlib.sha256(chunk.read_bytes()).hexdigest() == before
    # table output
    r = runner.invoke(app, ["retime", str(chunk), "--robot", "panda"])
    assert r.exit_code == 0 and "speedup" in r.stdout
    # the toppra reference solver gives the same plan
    r = runner.invoke(app, ["retime", str(chunk), "--robot", "panda", "--json", "--solver", "toppra"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["duration"] == pytest.approx(doc["duration"], rel=1e-6)
    assert_one_line_error(runner.invoke(app, ["retime", str(chunk), "--robot", "panda", "--solver", "gurobi"]), "fast", "toppra")


def test_retime_existing_out_needs_overwrite(tmp_path):
    chunk = _chunk_file(tmp_path)
    out = tmp_path / "traj.npz"
    out.write_bytes(b"keep me")
    assert_one_line_error(runner.invoke(app, ["retime", str(chunk), "--robot", "panda", "--out", str(out)]), "--overwrite")
    assert out.read_bytes() == b"keep me"
    r = runner.invoke(app, ["retime", str(chunk), "--robot", "panda", "--out", str(out), "--overwrite"])
    assert r.exit_code == 0 and out.read_bytes() != b"keep me"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".traj")]


def test_retime_bad_inputs(tmp_path):
    w, q0, qd0, dt = smooth_chunk(np.random.default_rng(0), "panda", L=16)
    wrong = _chunk_file(tmp_path, "wrong.json", waypoints=w[:, :6].tolist())
    assert_one_line_error(runner.invoke(app, ["retime", str(wrong), "--robot", "panda"]), "waypoints", "(L >= 1, 7)", "(16, 6)")
    nan = tmp_path / "nan.json"
    nan.write_text(_chunk_file(tmp_path).read_text().replace(str(w[2][3]), "NaN", 1))
    assert_one_line_error(runner.invoke(app, ["retime", str(nan), "--robot", "panda"]), "finite")
    assert_one_line_error(runner.invoke(app, ["retime", str(_chunk_file(tmp_path)), "--robot", "fr3"]), "unknown robot", "panda")
    bad = tmp_path / "bad.json"
    bad.write_text('{"q0": [0, 0')
    assert_one_line_error(runner.invoke(app, ["retime", str(bad), "--robot", "panda"]), "not valid JSON")
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps({"q0": [0] * 7, "dt": 0.05}))
    assert_one_line_error(runner.invoke(app, ["retime", str(missing), "--robot", "panda"]), "missing keys", "qd0", "waypoints")
    assert_one_line_error(runner.invoke(app, ["retime", str(tmp_path / "nope.json"), "--robot", "panda"]), "not found")
    neg = _chunk_file(tmp_path, "neg.json", dt=-0.05)
    assert_one_line_error(runner.invoke(app, ["retime", str(neg), "--robot", "panda"]), "dt")


def test_debug_env_shows_traceback(tmp_path, monkeypatch):
    monkeypatch.setenv("RACE_DEBUG", "1")
    r = runner.invoke(app, ["robots", "show", "kuka"])
    assert r.exit_code != 0 and r.exception is not None and type(r.exception).__name__ == "UnknownRobotError"


def test_tables_never_cut_a_value_at_80_columns():
    """A table wider than the terminal is printed as one block per row: every value whole, no
    ellipsis, no line over 80 columns; a table that fits stays a table."""
    import io

    from rich.console import Console
    from rich.table import Table

    from racecli.cli._common import print_table

    values = [["retime_log", "margin=0.5", "n/a", "50", "0.98 ± 0.02", "2.33", "0.00521", "0.516"],
              ["a-rather-long-source-name", "race [smoothing 3, look-ahead 7]", "0.1", "50", "0.96 ± 0.03", "1.68",
               "0.005", "0.31"]]
    wide = Table(title="key table")
    for h in ("source", "method", "delay s", "episodes", "SR", "SOD / speedup", "joint error", "fallback rate"):
        wide.add_column(h)
    for row in values:
        wide.add_row(*row)
    buf = io.StringIO()
    print_table(wide, Console(file=buf, width=80, color_system=None))
    lines = buf.getvalue().splitlines()
    assert "…" not in buf.getvalue() and max(map(len, lines)) <= 80
    for row in values:
        for v in row:
            assert any(v in line for line in lines), v
    small = Table(title="fits")
    small.add_column("a")
    small.add_row("1")
    buf = io.StringIO()
    print_table(small, Console(file=buf, width=80, color_system=None))
    assert "┃" in buf.getvalue() or "│" in buf.getvalue()


def test_command_tables_at_80_columns(tmp_path):
    """The demo's last table (race report of a retime-log and an eval-log run) at 80 columns."""
    import io

    from rich.console import Console

    import racecli.cli._common as common

    log = SAMPLE / "run_panda.mcap"
    rl, el = tmp_path / "rl.json", tmp_path / "el.json"
    r = runner.invoke(app, ["retime-log", str(log), "--robot", "panda", "--sweep", "margin=0.5,0.9,1.0", "--json"])
    assert r.exit_code == 0, r.output
    rl.write_text(r.stdout)
    el.write_text(runner.invoke(app, ["eval", "log", str(log), "--robot", "panda", "--json"]).stdout)
    buf = io.StringIO()
    saved = common.console
    common.console = Console(file=buf, width=80, color_system=None)
    try:
        import racecli.cli.data as data

        data.console = common.console
        r = runner.invoke(app, ["report", str(rl), str(el), "--out", str(tmp_path / "r.html")])
    finally:
        common.console = saved
        data.console = saved
    assert r.exit_code == 0, r.output
    text = buf.getvalue()
    assert "…" not in text and max(map(len, text.splitlines())) <= 80
    assert "margin=0.5" in text and "logged run" in text
