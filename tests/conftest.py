import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# the compiled solver's cache, shared with the `race` processes the tests start (which set it themselves)
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "race", "numba"))
settings.register_profile(
    "race", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.load_profile("race")

HOME = {
    "panda": np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]),
    "ur5": np.array([0.0, -1.2, 1.4, -1.6, -1.5, 0.0]),
    "so101": np.zeros(5),
    "robosuite_panda": np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]),
}


@pytest.fixture(scope="session")
def robots():
    from racecli.robots import Robot

    cache = {}

    def get(name, margin=0.9):
        key = (name, margin)
        if key not in cache:
            cache[key] = Robot.load(name, margin=margin)
        return cache[key]

    return get


def smooth_chunk(rng, robot_name, L=16, dt=0.05, speed=0.3, accel=0.5, wiggle=0.05, misalign=0.0, at_rest=False):
    """A chunk like a policy's: smooth joint motion sampled at the policy rate, q0/qd0 consistent
    with it, optionally misaligned (qd0 off by ``misalign`` rad/s)."""
    q0 = HOME[robot_name]
    n = q0.shape[0]
    tt = dt * np.arange(1, L + 1)[:, None]
    v = np.zeros(n) if at_rest else rng.normal(0, speed, n)
    a = rng.normal(0, accel, n)
    amp = rng.normal(0, wiggle, n)
    f = rng.uniform(0.3, 1.5)
    w = q0 + v * tt + 0.5 * a * tt**2 + amp * (np.sin(2 * np.pi * f * tt) - 2 * np.pi * f * tt * (1 if at_rest else 0))
    qd0 = np.zeros(n) if at_rest else v + amp * 2 * np.pi * f + rng.normal(0, misalign, n) * (misalign > 0)
    return w, q0, qd0, dt


CHUNK_KINDS = ("smooth", "raw", "noisy", "misaligned")


def policy_chunk(rng, robot_name, kind: str, L=16, dt=0.05):
    """A chunk shaped like one a policy samples, for the retiming benchmark mix:

    - ``smooth``: ``smooth_chunk``'s (constant acceleration plus one slow wiggle);
    - ``raw``: random-walk accelerations (the jerk of every step drawn afresh);
    - ``noisy``: ``raw`` with 3 mrad of independent noise on every waypoint;
    - ``misaligned``: ``raw`` with the start velocity off by 0.1 rad/s per joint."""
    if kind == "smooth":
        return smooth_chunk(rng, robot_name, L=L, dt=dt)
    if kind not in CHUNK_KINDS:
        raise ValueError(kind)
    q0 = HOME[robot_name]
    n = q0.shape[0]
    v0 = rng.normal(0, 0.3, n)
    acc = rng.normal(0, 0.5, n) + np.cumsum(rng.normal(0, 0.6, (L, n)), axis=0)
    v = v0 + np.cumsum(acc * dt, axis=0)
    w = q0 + np.cumsum(v * dt, axis=0)
    if kind == "noisy":
        w = w + rng.normal(0, 3e-3, w.shape)
    qd0 = v0 + (rng.normal(0, 0.1, n) if kind == "misaligned" else 0.0)
    return w, q0, qd0, dt


def assert_one_line_error(result, *needles):
    """A CLI failure as race reports one: exit code 2, one line on stderr naming what went wrong, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory):
    """(raw Lift demos, a 5-step state policy trained on them): enough to run `race eval sim`."""
    from typer.testing import CliRunner

    from racecli.cli import app

    runner = CliRunner()
    d = tmp_path_factory.mktemp("evsim")
    raw, rel, pol = d / "lift.hdf5", d / "lift_states.hdf5", d / "policy"
    assert runner.invoke(app, ["demos", "generate", "--task", "Lift", "--n", "2", "--seed", "5", "--out", str(raw)]).exit_code == 0
    assert runner.invoke(app, ["relabel", str(raw), str(rel)]).exit_code == 0
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(pol), "--steps", "5", "--batch-size", "8"])
    assert r.exit_code == 0, r.output
    return raw, pol
