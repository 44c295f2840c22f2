"""Every command x the bad-input corpus (tests/bad_inputs.py): exit 2, one line on stderr naming
what was expected and found, no traceback, inputs byte-identical, nothing left behind."""

import hashlib
import os
from pathlib import Path

import pytest
from bad_inputs import CASES
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


def snapshot(root: Path) -> dict:
    """Every path under ``root`` (hidden ones too): folders, symlink targets and file digests."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = ("dir",)
            else:
                out[rel] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def test_corpus_covers_every_command():
    assert len(CASES) >= 150
    commands = {c.argv[0] if c.argv[0] not in ("eval", "robots", "demos") else " ".join(c.argv[:2]) for c in CASES}
    assert commands >= {"retime", "retime-log", "eval log", "eval sim", "relabel", "convert", "report", "run", "finetune",
                        "robots show", "demos generate", "demos so101"}
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_cleanly(case, tmp_path, monkeypatch):
    world = tmp_path / "w"
    world.mkdir()
    if case.setup is not None:
        case.setup(world)
    before = snapshot(tmp_path)
    monkeypatch.chdir(world)
    argv = [a.replace("{d}", str(world)) for a in case.argv]
    r = runner.invoke(app, argv)
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert r.exit_code == 2, (r.exit_code, r.output)
    assert "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    assert case.needle.lower() in lines[0].lower(), lines[0]
    assert snapshot(tmp_path) == before


# the same contract in a real `race` process: library output (urdfdom's C++ messages, lerobot's
# and datasets' logging, warnings, robosuite's import chatter) never adds a line
REAL_PROCESS = ["robots-urdf-garbage", "retime-dt-huge", "rlog-not-mcap", "relabel-damaged-header", "relabel-lerobot-fps",
                "convert-nan-obs", "report-points-not-list", "sim-policy-not-checkpoint", "sim-limits-bad",
                "ft-from-wrong-type", "run-out-escapes", "retime-markup-path"]


@pytest.mark.parametrize("case", [c for c in CASES if c.id in REAL_PROCESS], ids=lambda c: c.id)
def test_bad_input_in_a_real_process(case, tmp_path):
    import subprocess
    import sys

    world = tmp_path / "w"
    world.mkdir()
    if case.setup is not None:
        case.setup(world)
    before = snapshot(tmp_path)
    argv = [a.replace("{d}", str(world)) for a in case.argv]
    env = {k: v for k, v in os.environ.items() if k != "RACE_DEBUG"}
    r = subprocess.run([sys.executable, "-c", "from racecli.cli import main; main()", *argv], cwd=world, capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert case.needle.lower() in lines[0].lower()
    assert r.stdout == ""
    assert snapshot(tmp_path) == before


def test_race_debug_shows_the_traceback(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "from racecli.cli import main; main()", "retime", str(tmp_path / "nope.json"),
                        "--robot", "panda"], capture_output=True, text=True, env={**os.environ, "RACE_DEBUG": "1"}, timeout=120)
    assert r.returncode != 0 and "Traceback" in r.stderr and "chunk file not found" in r.stderr
