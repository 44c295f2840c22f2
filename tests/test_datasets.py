"""Demonstrations, relabel and convert: round trips, untouched inputs, bad input."""

import hashlib
import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


def _sha(p):
    if p.is_dir():
        h = hashlib.sha256()
        for f in sorted(p.rglob("*")):
            if f.is_file():
                h.update(f.relative_to(p).as_posix().encode() + f.read_bytes())
        return h.hexdigest()
    return hashlib.sha256(p.read_bytes()).hexdigest()




@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    p = d / "lift.hdf5"
    r = runner.invoke(app, ["demos", "generate", "--task", "Lift", "--n", "3", "--seed", "1", "--out", str(p), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["kept"] == 3 and 0 < doc["script_success_rate"] <= 1
    return p


def test_generated_file_is_robomimic_format(demos):
    with h5py.File(demos) as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_name"] == "Lift" and env_args["type"] == 1
        assert env_args["env_kwargs"]["control_freq"] == 20
        assert env_args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["type"] == "OSC_POSE"
        names = sorted(f["data"].keys())
        assert names == ["demo_0", "demo_1", "demo_2"]
        total = 0
        for n in names:
            g = f["data"][n]
            T = g.attrs["num_samples"]
            total += T
            assert g["actions"].shape == (T, 7) and g["states"].shape[0] == T and g["dones"][-1] == 1
            assert "<mujoco" in g.attrs["model_file"]
            for k in ("robot0_joint_pos", "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"):
                assert g["obs"][k].shape[0] == T and g["next_obs"][k].shape[0] == T
            # next_obs[t] is obs[t+1]
            np.testing.assert_allclose(g["next_obs/robot0_joint_pos"][:-1], g["obs/robot0_joint_pos"][1:])
        assert f["data"].attrs["total"] == total
        masks = sorted(x.decode() for x in [*f["mask/train"][()], *f["mask/valid"][()]])
        assert masks == names


def test_states_replay_exactly(demos):
    """`states` is MuJoCo's flattened state: setting it reproduces the logged observation."""
    from racecli.sim.robosuite_env import make_env

    with h5py.File(demos) as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        g = f["data/demo_0"]
        env = make_env("Lift", env_args["env_kwargs"])
        env.reset()
        env.sim.set_state_from_flattened(g["states"][5])
        env.sim.forward()
        q = np.array([env.sim.data.qpos[i] for i in env.robots[0]._ref_joint_pos_indexes])
        np.testing.assert_allclose(q, g["obs/robot0_joint_pos"][5], atol=1e-9)


def test_relabel_round_trip(demos, tmp_path):
    before = _sha(demos)
    out = tmp_path / "rel.hdf5"
    r = runner.invoke(app, ["relabel", str(demos), str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["episodes"] == 3 and doc["action_dim"] == 8 and doc["command_dim"] == 7
    assert _sha(demos) == before
    with h5py.File(demos) as a, h5py.File(out) as b:
        for n in ("demo_0", "demo_1", "demo_2"):
            ga, gb = a["data"][n], b["data"][n]
            T = ga["actions"].shape[0]
            for t in range(T):
                assert np.array_equal(gb["actions"][t, :7], ga["next_obs/robot0_joint_pos"][t])
            np.testing.assert_array_equal(gb["actions"][:, 7], ga["actions"][:, 6])  # gripper command
            np.testing.assert_array_equal(gb["actions_command"][()], ga["actions"][()])
            np.testing.assert_array_equal(gb["states"][()], ga["states"][()])
            np.testing.assert_array_equal(gb["obs/object"][()], ga["obs/object"][()])
            assert gb.attrs["model_file"] == ga.attrs["model_file"]
        assert b["data"].attrs["env_args"] == a["data"].attrs["env_args"]
        prov = json.loads(b["data"].attrs["race_relabel"])
        assert prov["source_sha256"] == before and prov["options"]["gripper"] == "command" and prov["schema_version"] == 1
        np.testing.assert_array_equal(b["mask/train"][()], a["mask/train"][()])
    # gripper as reached state, eef space
    out2 = tmp_path / "rel_eef.hdf5"
    r = runner.invoke(app, ["relabel", str(demos), str(out2), "--space", "eef", "--gripper", "state"])
    assert r.exit_code == 0, r.output
    with h5py.File(demos) as a, h5py.File(out2) as b:
        ga, gb = a["data/demo_1"], b["data/demo_1"]
        np.testing.assert_array_equal(gb["actions"][:, :3], ga["next_obs/robot0_eef_pos"][()])
        np.testing.assert_array_equal(gb["actions"][:, 3:7], ga["next_obs/robot0_eef_quat"][()])
        g = ga["next_obs/robot0_gripper_qpos"][()]
        np.testing.assert_allclose(gb["actions"][:, 7], g[:, 0] - g[:, 1])
    # dry run writes nothing
    out3 = tmp_path / "dry.hdf5"
    r = runner.invoke(app, ["relabel", str(demos), str(out3), "--dry-run"])
    assert r.exit_code == 0 and not out3.exists() and "dry run" in r.stdout
    assert _sha(demos) == before


def test_lerobot_convert_and_relabel(demos, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    before = _sha(demos)
    raw = tmp_path / "lr_raw"
    r = runner.invoke(app, ["convert", str(demos), str(raw), "--to", "lerobot"])
    assert r.exit_code == 0, r.output
    assert _sha(demos) == before
    raw_before = _sha(raw)
    rel = tmp_path / "lr_rel"
    r = runner.invoke(app, ["relabel", str(raw), str(rel), "--json"])
    assert r.exit_code == 0, r.output
    assert _sha(raw) == raw_before
    ds = LeRobotDataset("local/lr_rel", root=rel)
    src = LeRobotDataset("local/lr_raw", root=raw)
    assert {"action", "action_command", "observation.state", "observation.environment_state"} <= set(ds.meta.features)
    assert ds.meta.features["action"]["names"][-1] == "gripper"
    assert "action" in ds.meta.stats and "action_command" in ds.meta.stats
    n = len(ds)
    assert n == len(src)
    for i in range(n - 1):
        fr, nx, s = ds[i], ds[i + 1], src[i]
        np.testing.assert_allclose(fr["action_command"].numpy(), s["action"].numpy())
        if int(fr["episode_index"]) == int(nx["episode_index"]):
            np.testing.assert_allclose(fr["action"][:7].numpy(), nx["observation.state"][:7].numpy())
        else:  # last frame of an episode repeats its own state
            np.testing.assert_allclose(fr["action"][:7].numpy(), fr["observation.state"][:7].numpy())
        assert float(fr["action"][7]) == pytest.approx(float(s["action"][6]))
    # back to robomimic
    back = tmp_path / "back.hdf5"
    r = runner.invoke(app, ["convert", str(rel), str(back), "--to", "robomimic"])
    assert r.exit_code == 0, r.output
    with h5py.File(back) as b, h5py.File(demos) as a:
        np.testing.assert_allclose(b["data/demo_0/obs/robot0_joint_pos"][()], a["data/demo_0/obs/robot0_joint_pos"][()], atol=1e-6)
        np.testing.assert_allclose(b["data/demo_0/actions_command"][()], a["data/demo_0/actions"][()], atol=1e-6)


def _copy_with(demos, tmp_path, name, fn):
    p = tmp_path / name
    shutil.copy(demos, p)
    with h5py.File(p, "r+") as f:
        fn(f)
    return p


def test_relabel_bad_inputs(demos, tmp_path):
    out = tmp_path / "out.hdf5"

    def check(src, *needles, args=()):
        before = _sha(src) if src.exists() else None
        assert_one_line_error(runner.invoke(app, ["relabel", str(src), str(out), *args]), *needles)
        assert not out.exists() and not list(tmp_path.glob(".out.hdf5*"))
        if before:
            assert _sha(src) == before

    trunc = tmp_path / "trunc.hdf5"
    trunc.write_bytes(demos.read_bytes()[: demos.stat().st_size // 2])
    check(trunc, "truncated")
    nodata = tmp_path / "nodata.hdf5"
    with h5py.File(nodata, "w") as f:
        f.create_group("stuff")
    check(nodata, "no 'data' group", "stuff")
    check(demos, "lacks", "available keys", "robot0_joint_pos", args=("--state-keys", "robot0_joint_angles"))

    def put_nan(f):
        a = f["data/demo_1/next_obs/robot0_joint_pos"]
        v = a[()]
        v[3, 2] = np.nan
        a[...] = v

    check(_copy_with(demos, tmp_path, "nan.hdf5", put_nan), "NaN")

    def empty(f):
        g = f["data/demo_2"]
        del g["actions"]
        g.create_dataset("actions", shape=(0, 7), dtype="f8")

    check(_copy_with(demos, tmp_path, "empty.hdf5", empty), "empty")
    check(tmp_path / "missing.hdf5", "not found")
    out.write_bytes(b"keep")
    assert_one_line_error(runner.invoke(app, ["relabel", str(demos), str(out)]), "--overwrite")
    assert out.read_bytes() == b"keep"
    out.unlink()
    assert_one_line_error(runner.invoke(app, ["relabel", str(demos), str(out), "--gripper", "open"]), "gripper mode", "command")
    assert_one_line_error(runner.invoke(app, ["convert", str(demos), str(tmp_path / "x"), "--to", "rlds"]), "lerobot")


def test_killed_relabel_leaves_no_output_and_rerun_succeeds(demos, tmp_path):
    out = tmp_path / "killed.hdf5"
    code = f"""
import os, signal
from racecli.datasets.relabel import relabel_robomimic
def boom(k, n):
    if k == 2:
        os.kill(os.getpid(), signal.SIGKILL)
relabel_robomimic({str(demos)!r}, {str(out)!r}, progress=boom)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120)
    assert r.returncode == -9
    assert not out.exists()
    r = runner.invoke(app, ["relabel", str(demos), str(out)])
    assert r.exit_code == 0 and out.exists()
