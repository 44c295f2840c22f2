"""Behaviour kept: `race retime-log` on the shipped sample log gives the figures stored in
tests/data, per setting and per chunk (stored before the outer layer was reorganised; stored again
when certification moved to cutting planes and local grid refinement, which changed the plans:
same ok counts, total retimed time within 3 %; and again when a slowed entry became part of the
certification loop: the 25 slowed entries 0.005-0.35 % shorter, nothing else changed)."""

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from racecli.cli import app

DATA = Path(__file__).parent / "data"
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
runner = CliRunner()


# smoothness (eq. 2) of a denoised chunk: squared differences of the output of a linear solve,
# whose last digits follow the CPU's BLAS kernels (3.7e-9 relative seen between two x86 CPUs)
LOOSE = {"smoothness": 1e-7}


def _close(a, b, path="") -> list:
    """Differences between two JSON values: numbers to 1e-9 relative (``LOOSE``: per key), the rest exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in _close(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _close(x, y, f"{path}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        rel = LOOSE.get(path.rsplit(".", 1)[-1], 1e-9)
        if a is None or b is None or not math.isclose(a, b, rel_tol=rel, abs_tol=1e-12):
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


# `race eval sim`: 2 seeded Lift episodes of 3 methods with the session's tiny policy (trained with
# fixed seeds), against the figures stored in tests/data. RACE_UPDATE_GOLDEN=1 rewrites the file.
EVAL_ARGV = ["--task", "Lift", "--methods", "state-ff@1,state-ff@2,race", "--episodes", "2", "--horizon", "1.0",
             "--n-candidates", "3", "--seed", "3", "--no-logs"]
EVAL_KEYS = ("sr", "sod", "episodes", "mean_time", "joint_error", "controllability", "fallback_rate",
             "inference_calls", "method", "rate")


def _cpu_capability() -> str:
    """torch's vector kernels, the CPU model and its AVX-512/AMX extensions: two CPUs that torch
    calls the same (AVX512) still train the tiny policy to other last digits where their
    extensions differ (the kernels torch's libraries pick)."""
    import platform

    import torch

    model, flags = platform.processor(), []
    try:
        with open("/proc/cpuinfo") as fh:
            info = fh.read()
    except OSError:
        info = ""
    for line in info.splitlines():
        if line.startswith("model name"):
            model = line.split(":", 1)[1].strip()
        elif line.startswith("flags"):
            flags = sorted(f for f in line.split(":", 1)[1].split() if f.startswith(("avx512", "amx", "avx_vnni")))
            break
    return " ".join([str(torch.backends.cpu.get_cpu_capability()), model, *flags]).strip()


def test_eval_sim_matches_the_stored_figures(tiny_policy, tmp_path):
    import csv
    import os

    raw, pol = tiny_policy
    out = tmp_path / "run"
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), *EVAL_ARGV, "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    got = {"points": [{k: p.get(k) for k in EVAL_KEYS} for p in doc["points"]],
           "episodes": list(csv.DictReader((out / "episodes.csv").open()))}
    path = DATA / "eval_sim_lift.json"
    if os.environ.get("RACE_UPDATE_GOLDEN") == "1":
        path.write_text(json.dumps({"argv": EVAL_ARGV, "cpu_capability": _cpu_capability(), **got}, indent=1) + "\n")
        pytest.skip("stored figures rewritten")
    want = json.loads(path.read_text())
    assert want["argv"] == EVAL_ARGV
    assert [(p["method"], p["rate"], p["episodes"]) for p in got["points"]] == \
        [(p["method"], p["rate"], p["episodes"]) for p in want["points"]]
    if want["cpu_capability"] != _cpu_capability():
        # other vector kernels or another CPU train a slightly different tiny policy: the run's shape is compared, not its digits
        assert [row["method"] for row in got["episodes"]] == [row["method"] for row in want["episodes"]]
        return
    diffs = _close({k: want[k] for k in ("points", "episodes")}, got)
    assert not diffs, diffs[:5]
