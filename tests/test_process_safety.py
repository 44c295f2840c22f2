"""Whole-process guarantees of the `race` command, in real subprocesses:

* Ctrl-C always ends a command with exit 130, one line and no output (10 repetitions mid-relabel);
* SIGKILL at random moments leaves no output or a complete one under the final name, never a
  partial file, and a rerun succeeds (relabel, convert, retime-log, eval sim; 20 moments each);
* several processes writing the same output leave exactly one complete, valid output (relabel,
  convert, retime-log, report; 20 repetitions).
"""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from bad_inputs import SAMPLE

RACE = [sys.executable, "-c", "from racecli.cli import main; main()"]
ENV = {**os.environ, "COLUMNS": "100"}


def race(*args, cwd=None):
    return subprocess.Popen([*RACE, *map(str, args)], cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def finish(p, timeout=300):
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def visible(d: Path) -> set:
    return {p.name for p in d.iterdir() if not p.name.startswith(".")}


def hidden(d: Path) -> set:
    return {p.name for p in d.iterdir() if p.name.startswith(".")}


# ------------------------------------------------------------------------- what "complete" means
def valid_hdf5(p: Path) -> bool:
    with h5py.File(p, "r") as f:
        return "race_relabel" in f["data"].attrs and len(f["data"].keys()) > 0 and "mask" in f


def valid_lerobot(p: Path) -> bool:
    import pyarrow.parquet as pq

    info = json.loads((p / "meta" / "info.json").read_text())
    frames = sum(pq.read_metadata(f).num_rows for f in (p / "data").rglob("*.parquet"))
    return frames == info["total_frames"] > 0 and (p / "meta" / "stats.json").is_file()


def valid_mcap(p: Path) -> bool:
    from mcap.reader import make_reader

    with open(p, "rb") as fh:
        r = make_reader(fh)
        n = sum(1 for _ in r.iter_messages())
        return r.get_summary() is not None and n > 0


def valid_html(p: Path) -> bool:
    t = p.read_text()
    return t.lstrip().startswith("<!DOCTYPE html>") and t.rstrip().endswith("</html>")


@pytest.fixture(scope="module")
def big_hdf5(tmp_path_factory):
    """The Lift demos repeated to 3000 demonstrations (~260 MB): a relabel takes seconds."""
    p = tmp_path_factory.mktemp("big") / "big.hdf5"
    shutil.copy(SAMPLE / "lift_ph.hdf5", p)
    with h5py.File(p, "r+") as f:
        names = list(f["data"].keys())
        for k in range(len(names), 3000):
            f.copy(f["data"][names[k % len(names)]], f["data"], name=f"demo_{k}")
    return p


def test_ctrl_c_always_ends_with_130_and_no_output(big_hdf5, tmp_path):
    rng = random.Random(0)
    work = tmp_path / "w"
    work.mkdir()
    for rep in range(10):
        p = race("relabel", big_hdf5, work / "out.hdf5", cwd=work)
        deadline = time.time() + 60
        while not hidden(work) and p.poll() is None and time.time() < deadline:  # the copy has begun
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 1.0))
        os.kill(p.pid, signal.SIGINT)
        code, out, err = finish(p)
        assert code == 130, (rep, code, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("interrupted"), (rep, err)
        assert "Traceback" not in err and "Exception ignored" not in err
        assert not any(work.iterdir()), (rep, list(work.iterdir()))  # no output, no temporary


# ------------------------------------------------------------------------------------- SIGKILL
def _kill_at_random_moments(tmp_path, argv, out: Path, valid, n=20, rerun_argv=None, seed=0):
    """Run once (the first run in a fresh install also compiles and caches numba kernels), then
    once more to learn how long the command takes warm; then SIGKILL it n times at uniform random
    moments within that time; after each kill the final name holds nothing or a complete output;
    a rerun succeeds."""
    rng = random.Random(seed)
    code, _, err = finish(race(*argv))
    assert code == 0, err
    assert valid(out)
    t0 = time.perf_counter()
    code, _, err = finish(race(*(rerun_argv(0, out) if rerun_argv else argv)))
    full = time.perf_counter() - t0
    assert code == 0, err
    assert valid(out)
    killed_while_running = 0
    for rep in range(n):
        p = race(*(rerun_argv(rep, out) if rerun_argv else argv))
        time.sleep(rng.uniform(0.0, full))
        if p.poll() is None:
            killed_while_running += 1
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:  # it had finished
            pass
        p.wait()
        p.stdout.close()
        p.stderr.close()
        if out.exists():
            assert valid(out), f"partial output under the final name after a kill at rep {rep}"
    code, _, err = finish(race(*(rerun_argv(n, out) if rerun_argv else argv)))
    assert code == 0, err
    assert valid(out)
    assert killed_while_running >= n // 2  # most kills landed while the command was working
    return full


def test_sigkill_relabel(tmp_path):
    src = tmp_path / "lift.hdf5"
    shutil.copy(SAMPLE / "lift_ph.hdf5", src)
    out = tmp_path / "o.hdf5"
    _kill_at_random_moments(tmp_path, ["relabel", src, out, "--overwrite"], out, valid_hdf5)
    assert visible(tmp_path) == {"lift.hdf5", "o.hdf5"}


def test_sigkill_convert(tmp_path):
    src = tmp_path / "lift.hdf5"
    shutil.copy(SAMPLE / "lift_ph.hdf5", src)
    out = tmp_path / "o"
    _kill_at_random_moments(tmp_path, ["convert", src, out, "--to", "lerobot", "--overwrite"], out, valid_lerobot)
    assert visible(tmp_path) == {"lift.hdf5", "o"}


def test_sigkill_retime_log(tmp_path):
    src = tmp_path / "run.mcap"
    shutil.copy(SAMPLE / "run_panda.mcap", src)
    out = tmp_path / "o.mcap"
    _kill_at_random_moments(tmp_path, ["retime-log", src, "--robot", "panda", "--sweep", "margin=0.5,0.7,0.9,1.0",
                                       "--out", out, "--overwrite"], out, valid_mcap)
    assert visible(tmp_path) == {"run.mcap", "o.mcap"}


def test_sigkill_eval_sim(tiny_policy, tmp_path):
    raw, pol = tiny_policy
    run = tmp_path / "run"
    common = ["eval", "sim", "--policy", pol, "--dataset", raw, "--methods", "state-ff@2,race", "--episodes", "1",
              "--horizon", "0.5"]

    def complete(d: Path) -> bool:
        for f in d.rglob("*"):
            if f.name.startswith(".") or f.is_dir():
                continue
            if f.suffix == ".json":
                json.loads(f.read_text())
            elif f.suffix == ".mcap":
                assert valid_mcap(f), f
            elif f.suffix == ".csv":
                assert len(f.read_text().splitlines()) == 3, f
        return True

    def valid(d: Path) -> bool:
        return complete(d) and (d / "results.json").is_file()

    def rerun(rep: int, d: Path):
        """Even repetitions start the run afresh; odd ones (and the last) resume what the kill left."""
        if rep % 2 == 1 and (d / "run.json").is_file():
            return common + ["--resume", d]
        return common + ["--out", d, "--overwrite"]

    _kill_at_random_moments(tmp_path, common + ["--out", run], run, complete, rerun_argv=rerun)
    assert valid(run)


# --------------------------------------------------------------------------------- concurrency
WRITER = r"""
import json, sys
from typer.testing import CliRunner
from racecli.cli import app
argv, reps = json.loads(sys.argv[1]), int(sys.argv[2])
runner = CliRunner()
codes = [runner.invoke(app, argv).exit_code for _ in range(reps)]
print(json.dumps(codes))
"""


def _concurrent(tmp_path, argv, out: Path, valid, n=3, reps=20):
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, json.dumps([str(a) for a in argv]), str(reps)], env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(n)]
    codes = []
    for p in procs:
        o, e = p.communicate(timeout=900)
        assert p.returncode == 0, e
        codes += json.loads(o.strip().splitlines()[-1])
    assert set(codes) == {0}, codes  # with --overwrite every writer succeeds
    assert valid(out)
    assert not hidden(out.parent), hidden(out.parent)  # every temporary was renamed or removed


def test_concurrent_relabel(tmp_path):
    shutil.copy(SAMPLE / "lift_ph.hdf5", tmp_path / "lift.hdf5")
    _concurrent(tmp_path, ["relabel", tmp_path / "lift.hdf5", tmp_path / "o.hdf5", "--overwrite"], tmp_path / "o.hdf5", valid_hdf5)


def test_concurrent_convert(tmp_path):
    shutil.copy(SAMPLE / "lift_ph.hdf5", tmp_path / "lift.hdf5")
    _concurrent(tmp_path, ["convert", tmp_path / "lift.hdf5", tmp_path / "o", "--to", "lerobot", "--overwrite"], tmp_path / "o",
                valid_lerobot)


def test_concurrent_retime_log(tmp_path):
    shutil.copy(SAMPLE / "run_panda.mcap", tmp_path / "run.mcap")
    _concurrent(tmp_path, ["retime-log", tmp_path / "run.mcap", "--robot", "panda", "--out", tmp_path / "o.mcap", "--overwrite"],
                tmp_path / "o.mcap", valid_mcap)


def test_concurrent_report(tmp_path):
    (tmp_path / "in").mkdir()
    r = subprocess.run([*RACE, "eval", "log", SAMPLE / "run_panda.mcap", "--robot", "panda", "--demo-duration", "3", "--json"],
                       capture_output=True, text=True, env=ENV, check=True)
    (tmp_path / "in" / "eval.json").write_text(r.stdout)
    _concurrent(tmp_path, ["report", tmp_path / "in" / "eval.json", "--out", tmp_path / "r.html", "--overwrite"],
                tmp_path / "r.html", valid_html)


def _children(pid: int) -> list[int]:
    out = []
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            ppid = next(line for line in status.read_text().splitlines() if line.startswith("PPid:"))
        except (OSError, StopIteration):
            continue
        if int(ppid.split()[1]) == pid:
            out.append(int(status.parent.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG")
def test_a_killed_parallel_run_leaves_no_worker_behind(tiny_policy, tmp_path):
    """SIGTERM to `race eval sim --workers 2` while its pool runs: the workers end with it instead
    of working through their queued episodes as orphans."""
    raw, pol = tiny_policy
    p = race("eval", "sim", "--policy", pol, "--dataset", raw, "--methods", "state-ff@1,state-ff@2", "--episodes", "6",
             "--horizon", "3", "--workers", "2", "--no-logs", "--out", tmp_path / "run")
    deadline = time.time() + 120
    workers: list[int] = []
    while time.time() < deadline and len(workers) < 2 and p.poll() is None:
        time.sleep(0.2)
        workers = [c for c in _children(p.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text(errors="ignore")]
    assert len(workers) == 2, "the pool did not start"
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=30)
    p.stdout.close()
    p.stderr.close()
    def running(pid: int) -> bool:
        try:
            state = next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("State:"))
        except (OSError, StopIteration):
            return False
        return "Z" not in state  # (a zombie has ended)

    for _ in range(100):
        alive = [w for w in workers if running(w)]
        if not alive:
            break
        time.sleep(0.1)
    assert not alive, f"workers {alive} outlived their run"
