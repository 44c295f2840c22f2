"""The tasks beyond Lift and Stack: a scripted demonstrator per task, and one short episode of
`race eval sim` with a tiny policy trained on its demonstrations."""

import json

import h5py
import pytest
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()
ENV_NAMES = {"Can": "PickPlaceCan", "Square": "NutAssemblySquare"}


@pytest.mark.parametrize("task", ["Can", "Square"])
def test_task_demos_and_a_short_episode(task, tmp_path):
    pytest.importorskip("robosuite")
    raw, rel, pol = tmp_path / "demos.hdf5", tmp_path / "states.hdf5", tmp_path / "policy"
    r = runner.invoke(app, ["demos", "generate", "--task", task, "--n", "1", "--seed", "1", "--out", str(raw), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout[r.stdout.index("{"):])
    assert rep["kept"] == 1 and rep["script_success_rate"] > 0
    with h5py.File(raw) as f:
        demo = f["data"]["demo_0"]
        assert demo["rewards"][-1] >= 1.0 and json.loads(f["data"].attrs["env_args"])["env_name"] == ENV_NAMES[task]
    assert runner.invoke(app, ["relabel", str(raw), str(rel)]).exit_code == 0
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(pol), "--steps", "3", "--batch-size", "8"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "run"
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", task, "--methods",
                            "state-ff@1,sail@2,race", "--episodes", "1", "--horizon", "0.5", "--n-candidates", "2",
                            "--no-logs", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    assert doc["task"] == task and [p["method"] for p in doc["points"]] == ["state-ff", "sail", "race"]
    assert all(p["episodes"] == 1 and p["inference_calls"] >= 1 for p in doc["points"])
