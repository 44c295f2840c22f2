"""Behaviour kept: `race retime-log` on the shipped sample log gives the figures stored in
tests/data (made before the outer layer was reorganised), per setting and per chunk."""

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from racecli.cli import app

DATA = Path(__file__).parent / "data"
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
runner = CliRunner()


def _close(a, b, path="") -> list:
    """Differences between two JSON values: numbers to 1e-9 relative, the rest exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in _close(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _close(x, y, f"{path}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None or not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            return [f"{path}: {a} != {b}"]
        return []
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


@pytest.mark.parametrize("name", ["sweep", "best_of_duration_smoothing1"])
def test_retime_log_matches_the_stored_figures(name):
    want = json.loads((DATA / f"retime_log_{name}.json").read_text())
    r = runner.invoke(app, ["retime-log", str(SAMPLE / "run_panda.mcap"), "--robot", "panda", "--detail", "--json", *want["argv"]])
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    diffs = _close({k: want[k] for k in want if k != "argv"}, {k: got[k] for k in want if k != "argv"})
    assert not diffs, diffs[:5]
