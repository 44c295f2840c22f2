"""race eval sim: results.json / episodes.csv / logs, determinism across runs and worker counts."""

import json

import pytest
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


def _stable(doc: dict) -> dict:
    """results.json but its wall-clock ``costs``, which a re-run reproduces in keys only."""
    assert set(doc["costs"]) == set(doc["config"]["methods"])
    return {k: v for k, v in doc.items() if k != "costs"}


def _run(pol, raw, out, *extra):
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "state-ff@2,race-async", "--episodes", "2", "--horizon", "1.0",
                            "--delay", "0.1", "--n-candidates", "3", "--out", str(out), "--json", *extra])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    try:  # --json: stdout is the document alone (no library chatter)
        printed = json.loads(r.stdout)
    except json.JSONDecodeError:
        pytest.fail(f"--json stdout is not one JSON document: {r.stdout[:300]!r}")
    assert printed["points"] == doc["points"] and printed["config"] == doc["config"]
    return doc


def test_eval_sim_outputs_and_determinism(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    a = _run(pol, raw, tmp_path / "a")
    assert a["schema_version"] == 1 and a["kind"] == "race.eval.sim" and a["task"] == "Lift"
    pts = {p["method"]: p for p in a["points"]}
    assert set(pts) == {"state-ff", "race-async"} and pts["state-ff"]["rate"] == 2.0
    for p in a["points"]:
        assert p["episodes"] == 2 and 0 <= p["sr"] <= 1 and p["inference_calls"] >= 1
        assert p["joint_error"] is not None and p["joint_error"] >= 0
    race = pts["race-async"]
    assert race["controllability"] is not None and race["fallback_rate"] is not None
    # every fallback has its kind, and every asynchronous take-over its count of stale waypoints
    from racecli.core.retime import FALLBACK_KINDS

    eps = [json.loads(f.read_text()) for f in (tmp_path / "a" / "episodes").glob("race-async_*.json")]
    plans = sum(r["plans"] for r in eps)
    assert set(race["fallback_kinds"]) <= set(FALLBACK_KINDS)
    assert sum(race["fallback_kinds"].values()) == round(race["fallback_rate"] * plans)
    assert sum(len(r["stale"]) for r in eps) == plans and race["stale_waypoints"] >= 0.0
    assert pts["state-ff"]["stale_waypoints"] is None and pts["state-ff"]["fallback_kinds"] is None
    rows = (tmp_path / "a" / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("method,episode,seed,success") and len(rows) == 5
    logs = sorted((tmp_path / "a" / "logs").glob("*.mcap"))
    assert len(logs) == 4
    r = runner.invoke(app, ["eval", "log", str(logs[0]), "--robot", "robosuite_panda", "--json"])
    assert r.exit_code == 0, r.output
    b = _run(pol, raw, tmp_path / "b")
    c = _run(pol, raw, tmp_path / "c", "--workers", "2")
    assert a["points"] == b["points"] == c["points"]


def test_eval_sim_bad_inputs(tiny_policy, tmp_path):
    raw, pol = tiny_policy

    def err(args, *needles):
        r = runner.invoke(app, ["eval", "sim", *args, "--out", str(tmp_path / "x")])
        assert r.exit_code == 2, r.output
        line = r.stderr.strip().splitlines()
        assert len(line) == 1 and all(n in line[0] for n in needles), r.stderr

    err(["--policy", str(pol), "--methods", "action-ff@2"], "--command-policy")
    err(["--policy", str(pol), "--methods", "warp@9"], "unknown method", "race")
    err(["--policy", str(pol), "--task", "Juggle", "--dataset", str(raw)], "unknown task", "Lift")
    err(["--policy", str(pol), "--dataset", str(raw), "--backend", "slurm"], "unknown backend", "local, ray")
    err(["--policy", str(pol), "--dataset", str(raw), "--address", "auto"], "--backend ray")
    err(["--policy", str(pol), "--dataset", str(raw), "--lookahead", "-1"], "--lookahead", "-1")
    err(["--policy", str(pol), "--dataset", str(raw), "--smoothing", "-1"], "--smoothing", "-1")
    assert not (tmp_path / "x").exists()  # checked before the run directory is made


def test_eval_sim_resume_and_settings_check(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    out = tmp_path / "r"
    full = _run(pol, raw, out)
    done = sorted((out / "episodes").glob("*.json"))
    assert len(done) == 4
    # as after an interruption: two episodes missing, no results yet
    done[0].unlink()
    done[3].unlink()
    (out / "results.json").unlink()
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "state-ff@2,race-async", "--episodes", "2", "--horizon", "1.0",
                            "--delay", "0.1", "--n-candidates", "3", "--resume", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout[r.stdout.index("{\n"):])["run"]["resumed_episodes"] == 2
    resumed = json.loads((out / "results.json").read_text())
    assert set(resumed["costs"]) == set(full["costs"])  # (wall-clock: the re-run episodes took their own time)
    assert {k: v for k, v in resumed.items() if k != "costs"} == {k: v for k, v in full.items() if k != "costs"}
    # a resumed run must have the settings of the first
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "state-ff@2,race-async", "--episodes", "2", "--horizon", "1.0",
                            "--delay", "0.2", "--n-candidates", "3", "--resume", str(out)])
    assert r.exit_code == 2 and "delay=0.1" in r.stderr and "delay=0.2" in r.stderr, r.output
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--resume", str(tmp_path)])
    assert r.exit_code == 2 and "run.json" in r.stderr
    # ... and the same weights: run.json records what the policy folder held
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["policy_sha256"] == full["inputs"]["policy_sha256"] and len(run["config"]["dataset_sha256"]) == 64
    run["config"]["policy_sha256"] = "0" * 64  # as if the policy had been retrained in place
    (out / "run.json").write_text(json.dumps(run))
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "state-ff@2,race-async", "--episodes", "2", "--horizon", "1.0",
                            "--delay", "0.1", "--n-candidates", "3", "--resume", str(out)])
    assert r.exit_code == 2 and "the policy" in r.stderr and "000000000000 then" in r.stderr, r.output
    # an existing run is replaced only with --overwrite
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--methods", "state-ff@2",
                            "--episodes", "1", "--horizon", "1.0", "--out", str(out)])
    assert r.exit_code == 2 and "--overwrite" in r.stderr


def test_eval_sim_tts_objectives_are_recorded(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    for obj in ("controllability", "duration"):
        d = _run(pol, raw, tmp_path / obj, "--tts-objective", obj)
        assert d["config"]["tts_objective"] == obj
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--tts-objective", "fastest",
                            "--out", str(tmp_path / "bad")])
    assert r.exit_code == 2 and "smoothness" in r.stderr


def test_eval_sim_look_ahead_is_recorded_and_changes_the_plans(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    base = _run(pol, raw, tmp_path / "la0")
    d = _run(pol, raw, tmp_path / "la7", "--lookahead", "7")
    assert base["config"]["lookahead"] == 0 and d["config"]["lookahead"] == 7
    race0, race7 = base["points"][1], d["points"][1]
    assert race7["deferred_rate"] is not None and race0["deferred_rate"] == 0.0
    assert base["points"][0] == d["points"][0]  # state-ff ignores it
    assert race0 != race7


def test_eval_sim_smoothing_is_recorded_and_moves_race_chunks_only(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    base = _run(pol, raw, tmp_path / "s0")
    d = _run(pol, raw, tmp_path / "s1", "--smoothing", "2")
    assert base["config"]["smoothing"] == 0.0 and d["config"]["smoothing"] == 2.0
    assert base["points"][0] == d["points"][0]  # state-ff ignores it
    assert base["points"][1]["smoothing_shift"] is None
    assert d["points"][1]["smoothing_shift"] > 0  # rad: the executed chunks moved (the tiny policy's are wild)
    assert d["points"][1]["fallback_rate"] != base["points"][1]["fallback_rate"] or d["points"][1]["joint_error"] != base["points"][1]["joint_error"]


def test_eval_sim_local_pool_survives_a_killed_worker(tiny_policy, tmp_path):
    from faults import KillOneWorker, local_pool_worker

    raw, pol = tiny_policy
    clean = _run(pol, raw, tmp_path / "clean")
    episodes = tmp_path / "faulty" / "episodes"
    # a worker is SIGKILLed once the first episode is in (the others are then running)
    with KillOneWorker(local_pool_worker, ready=lambda: episodes.is_dir() and any(episodes.iterdir())) as killer:
        faulty = _run(pol, raw, tmp_path / "faulty", "--workers", "2")
    assert killer.killed is not None  # the fault fired: a worker died mid-run
    assert faulty["retries"]["worker_failures"] == 1 and faulty["retries"]["retried_episodes"] >= 1
    assert faulty["points"] == clean["points"]


def test_eval_sim_on_ray_matches_local_and_retries_a_killed_worker(tiny_policy, tmp_path):
    pytest.importorskip("ray")
    raw, pol = tiny_policy
    local = _run(pol, raw, tmp_path / "local")
    on_ray = _run(pol, raw, tmp_path / "ray", "--backend", "ray", "--workers", "2")  # ray.init(num_cpus=2)
    assert _stable(on_ray) == _stable(local)  # the whole results.json but its wall-clock costs
    from faults import KillOneWorker, busy_ray_worker

    with KillOneWorker(busy_ray_worker) as killer:
        faulty = _run(pol, raw, tmp_path / "ray_faulty", "--backend", "ray", "--workers", "2")
    assert killer.killed is not None
    assert faulty["retries"] == {"worker_failures": 1, "retried_episodes": 1}
    assert faulty["points"] == local["points"]
    assert len(list((tmp_path / "ray_faulty" / "episodes").glob("*.json"))) == 4


def test_inpainting_holds_the_known_actions(tiny_policy):
    import numpy as np

    from racecli.learn.policy_adapter import PolicySampler

    raw, pol = tiny_policy
    s = PolicySampler(pol, seed=3)
    obs = {"observation.state": np.zeros(9), "observation.environment_state": np.zeros(10)}
    free = s.sample_chunks(obs, 2)
    known = free[0, 1:6] + 0.05  # five steps from index 1 on, not what the policy would sample
    held = s.sample_chunks(None, 2, known=known, known_at=1)
    assert held.shape == free.shape
    np.testing.assert_allclose(held[:, 1:6], np.broadcast_to(known, (2, 5, known.shape[1])), atol=1e-4)
    assert not np.allclose(held[:, 6:], free[:, 6:], atol=1e-3)  # the rest is sampled, not copied
    with pytest.raises(Exception, match="shape"):
        s.sample_chunks(None, 1, known=known[:, :3], known_at=1)


def test_eval_sim_inpainting_baseline(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    cmd = tmp_path / "cmd_policy"
    r = runner.invoke(app, ["finetune", str(raw), "--target", "command", "--out", str(cmd), "--steps", "3", "--batch-size", "8"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "sim", "--command-policy", str(cmd), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "action-ff-async@2,action-ff-inpaint@2", "--episodes", "1", "--horizon", "1.0",
                            "--delay", "0.1", "--out", str(tmp_path / "ip"), "--no-logs", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "ip" / "results.json").read_text())
    assert [p["method"] for p in doc["points"]] == ["action-ff-async", "action-ff-inpaint"]
    assert all(p["inference_calls"] > 1 for p in doc["points"])


def test_eval_sim_ctrl_c_keeps_finished_episodes_and_resumes(tiny_policy, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    raw, pol = tiny_policy
    out = tmp_path / "run"
    n = 16  # enough that Ctrl-C after the second lands mid-run on a fast machine
    args = ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift", "--methods", "state-ff@2",
            "--episodes", str(n), "--horizon", "1.0"]
    code = "import sys; from racecli.cli import main; sys.argv = ['race'] + sys.argv[1:]; main()"
    inherited = signal.getsignal(signal.SIGINT)  # (a parent that ignores SIGINT would pass that on to the child)
    proc = subprocess.Popen([sys.executable, "-c", code, *args, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    while time.time() < deadline and len(list((out / "episodes").glob("*.json"))) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    sent_at = len(list((out / "episodes").glob("*.json")))
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (inherited, sent_at, len(list((out / "episodes").glob("*.json"))), stdout[-400:], err)
    kept = sorted((out / "episodes").glob("*.json"))
    assert 2 <= len(kept) < n and "--resume" in err
    assert not (out / "results.json").exists()
    assert len(list((out / "logs").glob("*.mcap"))) >= len(kept)  # every finished episode's log is there
    r = runner.invoke(app, [*args, "--resume", str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout[r.stdout.index("{\n"):])
    assert doc["run"]["resumed_episodes"] == len(kept) and doc["points"][0]["episodes"] == n
    fresh = runner.invoke(app, [*args, "--out", str(tmp_path / "fresh"), "--json"])
    assert fresh.exit_code == 0
    assert _stable(json.loads((tmp_path / "fresh" / "results.json").read_text())) == \
        _stable(json.loads((out / "results.json").read_text()))


def test_aggregate_takes_rows_resumed_from_an_older_run_directory():
    """An episode row written before a metric existed (e.g. smoothing_shift) aggregates with new ones."""
    from dataclasses import asdict

    from racecli.sim.evaluate import aggregate
    from racecli.sim.rollout import EpisodeResult

    new = asdict(EpisodeResult("race", 1, 1, True, 2.0, plans=2, smoothing_shift=[0.01, 0.03]))
    old = asdict(EpisodeResult("race", 0, 0, True, 2.0, plans=2))
    del old["smoothing_shift"], old["deferred"]
    agg = aggregate([old, new], demo_duration=4.0)
    assert agg["smoothing_shift"] == pytest.approx(0.02) and agg["deferred_rate"] == 0.0
    assert aggregate([old], demo_duration=4.0)["smoothing_shift"] is None


def test_eval_sim_video_side_by_side_in_the_report(tiny_policy, tmp_path):
    """--video K records the first K episodes of each method; the videos decode with the recorded
    frame count (frames every 1/20 s of simulation time), and the report embeds them side by side."""
    import base64
    import re
    import shutil
    import subprocess

    from racecli.io.video import FPS, GAP, HEIGHT, WIDTH, decode

    raw, pol = tiny_policy
    out = tmp_path / "run"
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--task", "Lift",
                            "--methods", "state-ff@1,race", "--episodes", "2", "--horizon", "0.5", "--n-candidates", "2",
                            "--video", "1", "--no-logs", "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["video"] == 1
    assert [(v["method"], v["episode"]) for v in doc["videos"]] == [("state-ff@1", 0), ("race", 0)]
    tiles = []
    for v in doc["videos"]:
        frames = decode(out / v["path"])
        assert len(frames) == v["frames"] == int(0.5 * FPS) + 1 and frames[0].shape == (HEIGHT, WIDTH, 3)
        assert abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.1  # the arm moved
        steps = [abs(b.astype(int) - a.astype(int)).mean() for a, b in zip(frames, frames[1:])]
        assert max(steps) < 30, steps  # a scene, not noise (a render context's buffers lost)
        tiles.append(frames)
    assert not any(p.suffix != ".webm" for p in (out / "videos").iterdir())
    report = tmp_path / "r.html"
    assert runner.invoke(app, ["report", str(out), "--out", str(report)]).exit_code == 0
    page = report.read_text()
    embedded = re.findall(r'<video [^>]*src="data:video/webm;base64,([^"]+)"', page)
    assert len(embedded) == 1
    both = decode(base64.b64decode(embedded[0]))
    assert len(both) == max(len(t) for t in tiles) and both[0].shape == (HEIGHT, 2 * WIDTH + GAP, 3)
    exe = shutil.which("chromium")
    if exe is None:
        import os

        assert os.environ.get("RACE_REQUIRE_BROWSER") != "1", "RACE_REQUIRE_BROWSER=1 but chromium is not on PATH"
        return
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,2400"]
    dom = subprocess.run([*flags, "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert "<video" in dom and "data-frames" in dom
    shot = tmp_path / "shot.png"
    subprocess.run([*flags, f"--screenshot={shot}", report.as_uri()], capture_output=True, timeout=120)
    assert shot.exists()


def test_eval_sim_video_count_is_checked(tiny_policy, tmp_path):
    from conftest import assert_one_line_error

    raw, pol = tiny_policy
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(raw), "--episodes", "2", "--video", "3",
                            "--out", str(tmp_path / "run")])
    assert_one_line_error(r, "--video 3", "--episodes 2")
    assert not (tmp_path / "run").exists()


def test_the_shipped_lift_policy_rolls_out(tmp_path):
    """sample_data/lift_policy (what `make demo` rolls out) loads and runs under RACE's recommended settings."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "sample_data"
    r = runner.invoke(app, ["eval", "sim", "--policy", str(root / "lift_policy"), "--dataset", str(root / "lift_ph.hdf5"),
                            "--task", "Lift", "--methods", "race", "--smoothing", "3", "--lookahead", "7", "--episodes", "1",
                            "--horizon", "0.6", "--no-logs", "--out", str(tmp_path / "run"), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["points"][0]["inference_calls"] >= 1 and doc["points"][0]["fallback_rate"] is not None


def test_demo_duration_is_measured_to_each_demos_first_success(tmp_path):
    """SOD's numerator: a demo counts up to and including its first rewarded step (an episode
    stops at the step its success is detected); a demo never rewarded counts whole."""
    import h5py
    import numpy as np

    from racecli.datasets.robomimic import RobomimicWriter
    from racecli.sim.evaluate import demo_duration_of

    p = tmp_path / "demos.hdf5"
    with h5py.File(p, "w") as f:
        w = RobomimicWriter(f, None)
        for n, first in ((42, 39), (30, None)):
            r = np.zeros(n)
            if first is not None:
                r[first:] = 1.0
            w.add_demo(np.zeros((n, 7)), np.zeros((n, 3)), r, np.zeros(n), {}, {})
    assert demo_duration_of(p) == pytest.approx((40 + 30) / 2 / 20.0)


def test_eval_sim_with_a_given_demo_duration_needs_no_dataset(tiny_policy, tmp_path):
    """A committed policy re-runs without its demonstrations: ``--demo-duration`` gives SOD's
    numerator, recorded as given."""
    raw, pol = tiny_policy
    args = ["eval", "sim", "--policy", str(pol), "--task", "Lift", "--methods", "state-ff@2", "--episodes", "1",
            "--horizon", "0.5", "--no-logs", "--json"]
    r = runner.invoke(app, [*args, "--demo-duration", "2.5", "--out", str(tmp_path / "given")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "given" / "results.json").read_text())
    assert doc["demo_duration"] == 2.5 and doc["demo_duration_source"] == "--demo-duration"
    assert doc["inputs"]["dataset"] is None
    r = runner.invoke(app, [*args, "--demo-duration", "0", "--out", str(tmp_path / "zero")])
    assert r.exit_code == 2 and "--demo-duration" in r.stderr
