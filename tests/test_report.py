"""race report: sections, embedded images, determinism, bad input, headless Chromium."""

import base64
import io
import json
import re
import shutil
import subprocess

import pytest
from PIL import Image
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


def _results(task, shift=0.0):
    pts = []
    for method, rate, sr, sod in [("action-ff", 1, 0.9, 1.0), ("action-ff", 2, 0.6, 1.7), ("action-ff", 4, 0.2, 2.6),
                                  ("state-ff", 2, 0.8, 1.8), ("state-ff", 4, 0.5, 2.9), ("race", 1, 0.88, 2.2)]:
        pts.append({"method": method, "rate": rate, "delay": 0.0, "episodes": 50, "sr": sr - shift, "sr_se": 0.05,
                    "sod": sod, "joint_error": 0.01 * rate, "chunk_error": [0.001 * k * rate for k in range(8)],
                    "smoothness": 10.0 / rate, "controllability": 2.0 / rate, "consistency": -0.1 * rate,
                    "fallback_rate": 0.1 if method == "race" else None, "inference_calls": 100})
    return {"schema_version": 1, "kind": "race.eval.sim", "race_version": "0.1.0", "task": task, "points": pts,
            "inputs": {"policy": "p"}, "config": {"episodes": 50},
            "ablation": [{"variant": "race", "sr": 0.86, "sod": 1.74}, {"variant": "w/o TTS", "sr": 0.81, "sod": 1.74}]}


def _retime_log():
    return {"schema_version": 1, "race_version": "0.1.0", "log_kind": "race", "input": "run.mcap", "output": None,
            "messages": 10, "truncated": False, "inputs": {"log": "run.mcap"}, "config": {"margin": 0.9},
            "settings": [{"setting": "margin=0.9", "margin": 0.9, "chunks": 3, "ok": 2, "fallback": 1,
                          "fallback_reasons": {"start state not controllable": 1}, "nominal_total_s": 2.4,
                          "retimed_total_s": 1.5, "total_speedup": 1.6, "speedup_p10": 1.0, "speedup_p50": 1.9,
                          "speedup_p90": 2.2, "k0_size_median": 1.1, "smoothness_median": 3.0}],
            "chunks": [{"setting": "margin=0.9", "chunk_id": i, "t_start": i, "status": "ok", "reason": "",
                        "nominal_duration": 0.8, "duration": 0.5, "speedup": 1.6, "k0_size": 1.0, "smoothness": 2.0,
                        "selected": None} for i in range(3)]}


@pytest.fixture
def runs(tmp_path):
    a, b = tmp_path / "lift", tmp_path / "stack"
    a.mkdir(), b.mkdir()
    (a / "results.json").write_text(json.dumps(_results("Lift")))
    (b / "results.json").write_text(json.dumps(_results("Stack", 0.1)))
    (b / "retime_log.json").write_text(json.dumps(_retime_log()))
    return a, b


def test_report_sections_and_images(runs, tmp_path):
    out = tmp_path / "report.html"
    md = tmp_path / "report.md"
    r = runner.invoke(app, ["report", str(runs[0]), str(runs[1]), "--out", str(out), "--markdown", str(md), "--title", "T"])
    assert r.exit_code == 0, r.output
    page = out.read_text()
    for sec in ("summary", "speed-vs-success", "joint-error", "quality", "ablation", "retime-log", "provenance"):
        assert f"id='{sec}'" in page, sec
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(imgs) == 4  # speed vs success (per task + average), joint error, quality, retime-log
    for b64 in imgs:
        im = Image.open(io.BytesIO(base64.b64decode(b64)))
        im.load()
        assert im.size[0] > 300 and im.size[1] > 100
    assert "http://" not in page and "https://" not in page  # no external assets
    assert "| Lift | race |" in md.read_text() and "| Stack | state-ff@4x |" in md.read_text()
    tables = [[line for line in block.splitlines() if line.startswith("|")] for block in md.read_text().split("\n\n")]
    for table in filter(None, tables):
        assert len({line.count("|") for line in table}) == 1, table[:3]  # every row has its header's cells
    assert "| input or setting | value |" in md.read_text()  # each run's inputs and settings
    assert "SOD" in r.stdout and "report:" in r.stdout
    # deterministic: same input, same bytes except the date line
    out2 = tmp_path / "report2.html"
    runner.invoke(app, ["report", str(runs[0]), str(runs[1]), "--out", str(out2), "--title", "T"])
    strip = lambda s: re.sub(r"<p class='note' id='generated'>.*?</p>", "", s)  # noqa: E731
    assert strip(out2.read_text()) == strip(page)


def test_report_names_race_variants_and_prints_json(runs, tmp_path):
    """Runs of race with different settings are told apart (labels carry the non-default
    settings); --json prints the key rows with provenance."""
    tuned = tmp_path / "tuned"
    tuned.mkdir()
    doc = _results("Lift")
    doc["config"] = {"episodes": 50, "smoothing": 3.0, "lookahead": 7, "n_candidates": 32, "use_tts": False}
    (tuned / "results.json").write_text(json.dumps(doc))
    r = runner.invoke(app, ["report", str(runs[0]), str(tuned), "--out", str(tmp_path / "v.html"), "--json"])
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    assert got["schema_version"] == 1 and got["inputs"]["runs"] == [str(runs[0]), str(tuned)]
    names = [row["method"] for row in got["rows"]]
    assert names.count("race") == 1 and "race [w/o TTS, smoothing 3, look-ahead 7, N=32]" in names
    assert names.count("state-ff@2x") == 2  # baselines keep their names
    assert "race [w/o TTS, smoothing 3, look-ahead 7, N=32]" in (tmp_path / "v.html").read_text()


def test_report_bad_inputs(tmp_path, runs):
    def err(args, *needles):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, r.output
        line = r.stderr.strip().splitlines()
        assert len(line) == 1 and all(n in line[0] for n in needles), r.stderr

    empty = tmp_path / "empty"
    empty.mkdir()
    err(["report", str(empty), "--out", str(tmp_path / "r.html")], "no race results")
    bad = tmp_path / "bad"
    bad.mkdir()
    doc = _results("Lift")
    doc["schema_version"] = 99
    (bad / "results.json").write_text(json.dumps(doc))
    err(["report", str(bad), "--out", str(tmp_path / "r.html")], "schema_version 99")
    err(["report", str(tmp_path / "missing"), "--out", str(tmp_path / "r.html")], "not found")
    assert not (tmp_path / "r.html").exists()
    existing = tmp_path / "keep.html"
    existing.write_text("keep")
    err(["report", str(runs[0]), "--out", str(existing)], "--overwrite")
    assert existing.read_text() == "keep"


def _chromium():
    """The browser for the render check; tests install nothing (CI's .ci/run installs Debian's
    chromium and sets RACE_REQUIRE_BROWSER=1, so the check cannot silently skip there)."""
    import os

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None and os.environ.get("RACE_REQUIRE_BROWSER") == "1":
        pytest.fail("RACE_REQUIRE_BROWSER=1 but chromium is not on PATH (.ci/run installs it: apt-get install chromium)")
    return exe


def test_report_renders_in_headless_chromium(runs, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install chromium); CI installs it and requires this check")
    out = tmp_path / "report.html"
    assert runner.invoke(app, ["report", str(runs[0]), str(runs[1]), "--out", str(out)]).exit_code == 0
    shot = tmp_path / "shot.png"
    p = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
                        "--window-size=1300,3000", f"--screenshot={shot}", out.as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert shot.exists(), p.stderr[-2000:]
    console_errors = [l for l in p.stderr.splitlines() if "CONSOLE" in l and ("Error" in l or "Uncaught" in l)]
    assert not console_errors, console_errors
    im = Image.open(shot)
    assert im.size == (1300, 3000)
    # the page is not blank: plenty of non-white pixels
    gray = im.convert("L").resize((130, 300))
    assert sum(1 for v in gray.tobytes() if v < 200) > 500


def _thirty_points():
    import numpy as np

    rng = np.random.default_rng(0)
    pts = []
    for delay in (0.0, 0.1):
        for m, rates in (("state-ff", (1, 2, 4)), ("action-ff", (1, 2, 4)), ("action-ff-async", (1, 2))):
            pts += [{"method": m, "rate": float(r), "delay": delay, "sr": rng.uniform(0.2, 1), "sr_se": 0.05,
                     "sod": rng.uniform(0.5, 1.5), "joint_error": 0.05, "chunk_error": list(rng.uniform(0, 0.1, 8)),
                     "smoothness": 1.0, "controllability": 0.5, "consistency": -0.1} for r in rates]
        for v in ("", "smoothing 1", "smoothing 3, look-ahead 7", "w/o TTS", "N=32", "duration", "smoothing 0.3"):
            pts.append({"method": "race-async" if delay else "race", "rate": 1.0, "delay": delay, "variant": v,
                        "sr": rng.uniform(0.8, 1), "sr_se": 0.03, "sod": rng.uniform(1, 2.5), "joint_error": 0.005,
                        "smoothness": 2.0, "controllability": 0.7, "consistency": -0.05})
    return pts


def test_figures_stay_readable_with_thirty_points():
    """Fig. 4 as the paper draws it: a panel per task and delay setting, a legend instead of text on
    the plot; no two rendered texts of any figure overlap."""
    from racecli.report import figures

    pts = _thirty_points()
    assert len(pts) == 30
    fig = figures.speed_vs_success_figure({"Lift": pts, "Stack": pts, "average over tasks": pts})
    assert len(fig.axes) == 6  # 3 rows (tasks, average) x 2 delay settings
    assert [ax.get_title() for ax in fig.axes[:2]] == ["Lift, no delay", "Lift, 0.1 s inference delay"]
    assert all(not ax.texts for ax in fig.axes)  # no labels written on the plots
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "race [smoothing 3, look-ahead 7]" in legend and "state-ff@4x" in legend
    for f in (fig, figures.joint_errors_figure(pts), figures.quality_metrics_figure(pts)):
        assert figures.text_overlaps(f) == []
    # the check itself fails on overlapping labels
    import matplotlib.pyplot as plt

    bad, ax = plt.subplots()
    ax.text(0.5, 0.5, "one label")
    ax.text(0.5, 0.5, "another label")
    assert figures.text_overlaps(bad)


def test_the_average_over_tasks_takes_only_points_every_task_has(tmp_path):
    """A point run on one task only is left out of the average (it would be compared with points
    averaged over other tasks); a task's repeated runs of a point count once."""
    from racecli.report.build import _average_over_tasks
    from racecli.report.inputs import collect

    lift, stack = _results("Lift"), _results("Stack", 0.1)
    lift["points"].append({**lift["points"][-1], "method": "race-async", "delay": 0.1, "sr": 1.0, "sod": 3.0})
    again = {**_results("Lift"), "points": [{**lift["points"][-2], "sr": 0.68}]}  # race on Lift, run again
    for name, doc in (("lift", lift), ("stack", stack), ("lift2", again)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(doc))
    avg = {(p["method"], p["rate"], p["delay"]): p for p in _average_over_tasks(collect([tmp_path / n for n in ("lift", "stack", "lift2")]))}
    assert ("race-async", 1, 0.1) not in avg and ("action-ff", 1, 0.0) in avg
    assert avg[("race", 1, 0.0)]["sr"] == pytest.approx(((0.88 + 0.68) / 2 + 0.78) / 2)
