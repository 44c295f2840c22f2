"""race run: a tiny pipeline end to end, skipping, --force, and validation before anything runs."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import HOME
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


@pytest.fixture
def tiny(tmp_path, robots, monkeypatch):
    from racecli.logs.synthetic import SyntheticRun, synthesize_run

    monkeypatch.chdir(tmp_path)
    synthesize_run(tmp_path / "run.mcap", robots("panda"), HOME["panda"], SyntheticRun(episodes=1, demo_duration=1.5, seed=2))
    (tmp_path / "p.toml").write_text("""
[pipeline]
name = "tiny"
out_dir = "out"

[[stage]]
name = "demos"
type = "demos"
out = "lift.hdf5"
task = "Lift"
n = 2

[[stage]]
name = "relabel"
type = "relabel"
in = { dataset = "@demos" }
out = "lift_states.hdf5"

[[stage]]
name = "lerobot"
type = "convert"
in = { dataset = "@relabel" }
out = "lift_lerobot"

[[stage]]
name = "retime"
type = "retime_log"
in = { log = "run.mcap" }
out = "retime.json"
robot = "panda"

[[stage]]
name = "report"
type = "report"
in = { results = ["@retime"] }
out = "report.html"
""")
    return tmp_path


def _statuses(r):
    assert r.exit_code == 0, r.output
    return {s["stage"]: s["status"] for s in json.loads(r.stdout)["stages"]}


def test_tiny_pipeline_runs_skips_and_forces(tiny, monkeypatch):
    st = _statuses(runner.invoke(app, ["run", "p.toml", "--json"]))
    assert set(st.values()) == {"ran"} and len(st) == 5
    assert (tiny / "out" / "report.html").read_text().count("<img") == 1
    assert (tiny / "out" / "lift_lerobot" / "meta" / "info.json").is_file()
    assert set(_statuses(runner.invoke(app, ["run", "p.toml", "--json"])).values()) == {"skipped"}
    st = _statuses(runner.invoke(app, ["run", "p.toml", "--json", "--force", "retime"]))
    assert st == {"demos": "skipped", "relabel": "skipped", "lerobot": "skipped", "retime": "ran", "report": "ran"}
    # a changed option reruns that stage (and what depends on it)
    p = tiny / "p.toml"
    p.write_text(p.read_text().replace('out = "retime.json"', 'out = "retime.json"\nmargin = 0.5'))
    from racecli.pipeline import runner as pipeline_runner

    hashed = []  # each stage's inputs are hashed once per run (a policy or a dataset can be large)
    key = pipeline_runner.stage_key
    monkeypatch.setattr(pipeline_runner, "stage_key", lambda stage: hashed.append(stage.name) or key(stage))
    st = _statuses(runner.invoke(app, ["run", "p.toml", "--json"]))
    assert st["retime"] == "ran" and st["report"] == "ran" and st["relabel"] == "skipped"
    assert sorted(hashed) == sorted({"demos", "relabel", "lerobot", "retime", "report"}), hashed
    r = runner.invoke(app, ["run", "p.toml", "--dry-run", "--json"])
    assert {x["action"] for x in json.loads(r.stdout)["plan"]} == {"skip"}


@pytest.mark.parametrize("edit,needle", [
    (('type = "relabel"', 'type = "relable"'), "unknown stage type"),
    (('n = 2', 'n = 2\ncolour = "red"'), "unknown keys"),
    (('in = { log = "run.mcap" }', 'in = { log = "missing.mcap" }'), "does not exist"),
    (('in = { dataset = "@relabel" }', 'in = { dataset = "@nothing" }'), "names no earlier stage"),
    (('in = { dataset = "@relabel" }', 'in = { dataset = "@relabel", policy = "x" }'), "unknown ['policy']"),
])
def test_bad_pipelines_fail_before_running(tiny, edit, needle):
    p = tiny / "p.toml"
    p.write_text(p.read_text().replace(*edit))
    r = runner.invoke(app, ["run", "p.toml"])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tiny / "out").exists()


@pytest.mark.parametrize("name", sorted(p.name for p in (Path(__file__).resolve().parents[1] / "pipelines").glob("*.toml")))
def test_shipped_pipelines_are_valid(name, monkeypatch):
    """Every pipeline in pipelines/ plans (its stages and options check) without running anything."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    r = runner.invoke(app, ["run", f"pipelines/{name}", "--dry-run", "--json"])
    assert r.exit_code == 0, r.output


def _interrupt(out: Path, stage: str) -> None:
    """Make a finished stage look as a run interrupted with the same inputs and options leaves it."""
    stamps = out / ".race-stages"
    key = json.loads((stamps / f"{stage}.json").read_text())["key"]
    (stamps / f"{stage}.json").unlink()
    (stamps / f"{stage}.started.json").write_text(json.dumps({"key": key}))


def test_interrupted_training_and_evaluation_stages_resume(tiny_policy, tmp_path, monkeypatch):
    """finetune goes on from its latest checkpoint and eval_sim keeps its finished episodes, only
    while the stage's inputs and options are those it was interrupted with."""
    raw, _ = tiny_policy
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.toml").write_text(f"""
[pipeline]
name = "resume"
out_dir = "out"

[[stage]]
name = "policy"
type = "finetune"
in = {{ dataset = "{raw.parent / 'lift_states.hdf5'}" }}
out = "policy"
steps = 4
save_every = 2
batch_size = 8

[[stage]]
name = "eval"
type = "eval_sim"
in = {{ policy = "@policy" }}
out = "eval"
task = "Lift"
methods = ["state-ff@2"]
episodes = 2
horizon = 1.0
demo_duration = 2.0
""")
    assert set(_statuses(runner.invoke(app, ["run", "p.toml", "--json"])).values()) == {"ran"}
    out = tmp_path / "out"
    first = json.loads((out / "eval" / "results.json").read_text())
    assert first["demo_duration"] == 2.0 and first["demo_duration_source"] == "--demo-duration" and first["inputs"]["dataset"] is None
    # evaluation interrupted after its first episode
    kept, lost = sorted((out / "eval" / "episodes").glob("*.json"))
    lost.unlink()
    (out / "eval" / "results.json").unlink()
    _interrupt(out, "eval")
    r = runner.invoke(app, ["run", "p.toml", "--dry-run", "--json"])
    assert [x["action"] for x in json.loads(r.stdout)["plan"]] == ["skip", "run (resumes where it was interrupted)"]
    inode = kept.stat().st_ino
    assert _statuses(runner.invoke(app, ["run", "p.toml", "--json"])) == {"policy": "skipped", "eval": "ran"}
    assert kept.stat().st_ino == inode and lost.is_file()  # the finished episode was kept, the missing one run
    again = json.loads((out / "eval" / "results.json").read_text())
    assert again["points"] == first["points"]
    # training interrupted after its first checkpoint: it goes on from there
    ckpts = out / "policy" / "checkpoints"
    shutil.rmtree(ckpts / "step_0000004")
    _interrupt(out, "policy")
    inode = (ckpts / "step_0000002" / "model.safetensors").stat().st_ino
    st = _statuses(runner.invoke(app, ["run", "p.toml", "--json"]))
    assert st == {"policy": "ran", "eval": "ran"}
    assert (ckpts / "step_0000002" / "model.safetensors").stat().st_ino == inode and (ckpts / "step_0000004").is_dir()
    # an interrupted stage whose options changed since starts again
    _interrupt(out, "eval")
    p = tmp_path / "p.toml"
    p.write_text(p.read_text().replace("episodes = 2", "episodes = 1"))
    r = runner.invoke(app, ["run", "p.toml", "--dry-run", "--json"])
    assert [x["action"] for x in json.loads(r.stdout)["plan"]] == ["skip", "run"]
