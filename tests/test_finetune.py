"""race finetune: a tiny training run, lerobot reload, chunk sampling, bad input."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def relabeled(tmp_path_factory):
    d = tmp_path_factory.mktemp("ft")
    raw, rel = d / "lift.hdf5", d / "lift_states.hdf5"
    assert runner.invoke(app, ["demos", "generate", "--task", "Lift", "--n", "2", "--seed", "3", "--out", str(raw)]).exit_code == 0
    assert runner.invoke(app, ["relabel", str(raw), str(rel)]).exit_code == 0
    return raw, rel


def _obs(path):
    with h5py.File(path) as f:
        g = f["data/demo_0"]
        return {"observation.state": np.concatenate([g["obs/robot0_joint_pos"][0], g["obs/robot0_gripper_qpos"][0]]),
                "observation.environment_state": g["obs/object"][0]}, g["actions"][()]


def test_train_save_reload_sample(relabeled, tmp_path):
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    from racecli.learn.policy_adapter import PolicySampler

    _, rel = relabeled
    out = tmp_path / "policy"
    r = runner.invoke(app, ["finetune", str(rel), "--policy", "diffusion", "--target", "state", "--out", str(out),
                            "--steps", "20", "--batch-size", "8", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["steps"] == 20 and np.isfinite(doc["final_loss"])
    log = (out / "train_log.csv").read_text().splitlines()
    assert log[0] == "step,loss,lr,seconds" and len(log) == 21
    assert json.loads((out / "race_config.json").read_text())["target"] == "state"
    policy = DiffusionPolicy.from_pretrained(out)  # lerobot loads it as is
    assert policy.config.horizon == 16 and policy.config.n_obs_steps == 2
    s = PolicySampler(out, seed=0)
    obs, actions = _obs(rel)
    chunks = s.sample_chunks(obs, n=4)
    assert chunks.shape == (4, 16, 8)
    assert np.abs(chunks[0] - chunks[1]).max() > 1e-4  # different noise, different samples
    # robot units: joint targets near the demonstrations' joint range, not normalised values
    lo, hi = actions[:, :7].min(axis=0) - 1.0, actions[:, :7].max(axis=0) + 1.0
    assert np.all(chunks[..., :7].mean(axis=(0, 1)) > lo) and np.all(chunks[..., :7].mean(axis=(0, 1)) < hi)
    # reproducible with a seed
    again = PolicySampler(out, seed=0).sample_chunks(obs, n=4)
    np.testing.assert_allclose(again, chunks)
    # fine-tune from the checkpoint, on command targets this time (same data, the other variant)
    out2 = tmp_path / "policy2"
    r = runner.invoke(app, ["finetune", str(rel), "--target", "command", "--out", str(out2), "--steps", "3",
                            "--batch-size", "4", "--from", str(out)])
    assert r.exit_code == 2 and "shape" in r.stderr  # command targets have 7 dims, the state checkpoint 8
    assert not out2.exists()
    r = runner.invoke(app, ["finetune", str(rel), "--target", "state", "--out", str(out2), "--steps", "3",
                            "--batch-size", "4", "--from", str(out), "--json"])
    assert r.exit_code == 0, r.output


def test_resume_continues(relabeled, tmp_path):
    _, rel = relabeled
    out = tmp_path / "p"
    assert runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "4", "--batch-size", "4", "--save-every", "2"]).exit_code == 0
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "6", "--batch-size", "4", "--resume", "--json"])
    assert r.exit_code == 0, r.output
    steps = [int(l.split(",")[0]) for l in (out / "train_log.csv").read_text().splitlines()[1:]]
    assert steps == [1, 2, 3, 4, 5, 6]


def test_finetune_bad_inputs(relabeled, tmp_path):
    raw, rel = relabeled

    def err(args, *needles):
        r = runner.invoke(app, ["finetune", *args])
        assert r.exit_code == 2, r.output
        line = r.stderr.strip().splitlines()
        assert len(line) == 1 and all(n in line[0] for n in needles), r.stderr

    err([str(raw), "--out", str(tmp_path / "a"), "--steps", "1"], "race relabel")
    err([str(rel), "--policy", "vqbet", "--out", str(tmp_path / "b")], "unknown policy type", "diffusion")
    notckpt = tmp_path / "notckpt"
    notckpt.mkdir()
    err([str(rel), "--out", str(tmp_path / "c"), "--from", str(notckpt)], "not a lerobot checkpoint")
    bare = tmp_path / "bare.hdf5"
    with h5py.File(bare, "w") as f:
        f.create_group("data").create_group("demo_0").create_group("obs")
    err([str(bare), "--out", str(tmp_path / "d")], "obs/object")


def test_ema_saves_the_average_and_resumes_from_the_raw_weights(relabeled, tmp_path):
    import torch
    from safetensors.torch import load_file

    from racecli.learn.averaging import ema_decay
    from racecli.learn.finetune import CKPT_DIR, TRAINING_STATE, load_training_state

    _, rel = relabeled
    out = tmp_path / "ema"
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "4", "--batch-size", "4", "--save-every", "2",
                            "--ema"])
    assert r.exit_code == 0, r.output
    state = load_training_state(out / CKPT_DIR / "step_0000004" / TRAINING_STATE)
    saved = load_file(out / "model.safetensors")
    raw, shadow = state["ema"]["raw"], state["ema"]["shadow"]
    assert state["ema"]["updates"] == 4
    moved = [k for k in shadow if not torch.equal(shadow[k], raw[k])]
    assert moved  # the average lags the raw weights
    for k in moved[:5]:
        torch.testing.assert_close(saved[k], shadow[k])  # the policy file holds the average
    assert ema_decay(1) == pytest.approx(1 - 2 ** -0.75) and ema_decay(10 ** 9) == 0.9999
    # resuming needs the same setting, and goes on from the raw weights
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "6", "--batch-size", "4", "--resume"])
    assert r.exit_code == 2 and "--ema" in r.stderr
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "6", "--batch-size", "4", "--resume", "--ema"])
    assert r.exit_code == 0, r.output
    assert load_training_state(out / CKPT_DIR / "step_0000006" / TRAINING_STATE)["ema"]["updates"] == 6


def test_float16_weights_halve_the_file_and_load_as_float32(relabeled, tmp_path):
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from safetensors.torch import load_file

    _, rel = relabeled
    full, half = tmp_path / "fp32", tmp_path / "fp16"
    for out, extra in ((full, []), (half, ["--weights", "float16"])):
        r = runner.invoke(app, ["finetune", str(rel), "--out", str(out), "--steps", "2", "--batch-size", "4", *extra])
        assert r.exit_code == 0, r.output
    assert (half / "model.safetensors").stat().st_size < 0.55 * (full / "model.safetensors").stat().st_size
    w32, w16 = load_file(full / "model.safetensors"), load_file(half / "model.safetensors")
    k = next(k for k, v in w16.items() if v.is_floating_point())
    assert w16[k].dtype.is_floating_point and w16[k].element_size() == 2
    assert (w16[k].float() - w32[k]).abs().max() < 1e-2  # the same training run, rounded
    p = DiffusionPolicy.from_pretrained(half)
    assert next(p.parameters()).element_size() == 4
    r = runner.invoke(app, ["finetune", str(rel), "--out", str(tmp_path / "x"), "--steps", "2", "--weights", "bf16"])
    assert r.exit_code == 2 and "float16" in r.stderr
