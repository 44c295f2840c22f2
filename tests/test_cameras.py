"""Camera observations end to end: a LeRobot video dataset made by lerobot's own API through
relabel, finetune (vision policies) and sampling; broken video files; simulated cameras through
demos, convert, finetune and eval sim."""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error
from typer.testing import CliRunner

from racecli.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
SIZE = 32
STATE_NAMES = [f"panda_joint{i}" for i in range(1, 8)] + ["gripper_left", "gripper_right"]


def _frame(ep: int, t: int) -> np.ndarray:
    """A frame that moves with t: a bright square on a gradient."""
    img = np.zeros((SIZE, SIZE, 3), dtype=np.uint8)
    img[..., 0] = np.linspace(0, 200, SIZE, dtype=np.uint8)[None, :]
    img[..., 2] = 60 + 40 * ep
    x = (2 + t) % (SIZE - 8)
    img[8:16, x: x + 8] = 255
    return img


@pytest.fixture(scope="module")
def video_dataset(tmp_path_factory):
    """A LeRobot v3 dataset with one video feature, written by lerobot's LeRobotDataset.create."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("video") / "cam_ds"
    feats = {"observation.state": {"dtype": "float32", "shape": (9,), "names": STATE_NAMES},
             "observation.images.front": {"dtype": "video", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]},
             "action": {"dtype": "float32", "shape": (7,), "names": ["dx", "dy", "dz", "dax", "day", "daz", "gripper"]}}
    ds = LeRobotDataset.create("test/cam_ds", fps=20, features=feats, root=root, robot_type="panda", use_videos=True)
    rng = np.random.default_rng(0)
    for ep in range(2):
        q = rng.normal(0, 0.3, 9).astype(np.float32)
        for t in range(24):
            q = q + rng.normal(0, 0.01, 9).astype(np.float32)
            ds.add_frame({"observation.state": q, "observation.images.front": _frame(ep, t),
                          "action": rng.normal(0, 0.1, 7).astype(np.float32), "task": "move"})
        ds.save_episode()
    ds.finalize()
    return root


def _files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*.mp4"))}


@pytest.fixture(scope="module")
def relabeled_video(video_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("video_rel") / "cam_rel"
    r = runner.invoke(app, ["relabel", str(video_dataset), str(out)])
    assert r.exit_code == 0, r.output
    return out


def test_relabel_copies_the_videos_byte_for_byte_and_they_decode(video_dataset, relabeled_video):
    from racecli.datasets.lerobot_io import open_lerobot

    before = _files(video_dataset)
    assert before and _files(relabeled_video) == before
    ds = open_lerobot(relabeled_video)  # PyAV decodes them (lerobot's default, torchcodec, needs a system FFmpeg)
    assert ds.video_backend == "pyav"
    assert "action_command" in ds.meta.features
    item = ds[5]
    img = item["observation.images.front"]
    assert tuple(img.shape) == (3, SIZE, SIZE)
    want = _frame(0, 5).astype(np.float32) / 255.0
    got = np.moveaxis(img.numpy(), 0, -1)
    assert np.abs(got - want).mean() < 0.06  # AV1 is lossy; the moving square is where it was drawn


@pytest.mark.parametrize("policy", ["diffusion", "act"])
def test_vision_policy_trains_offline_and_samples_from_an_image(relabeled_video, tmp_path, policy):
    from racecli.learn.policy_adapter import PolicySampler

    out = tmp_path / f"{policy}_img"
    r = runner.invoke(app, ["finetune", str(relabeled_video), "--policy", policy, "--preset", "cpu-small-image",
                            "--steps", "3", "--batch-size", "4", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["steps"] == 3 and np.isfinite(doc["final_loss"])
    rc = json.loads((out / "race_config.json").read_text())
    assert rc["observations"] == ["observation.images.front", "observation.state"] and rc["video_backend"] == "pyav"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["pretrained_backbone_weights"] is None  # trained from scratch: nothing fetched
    if policy == "diffusion":
        assert cfg["crop_shape"] == [int(SIZE * 0.9)] * 2
    s = PolicySampler(out, seed=0)
    assert s.cameras.names == ("front",) and (s.cameras.height, s.cameras.width) == (SIZE, SIZE)
    from racecli.datasets.images import to_policy_image

    obs = {"observation.state": np.zeros(9), "observation.images.front": to_policy_image(_frame(0, 3))}
    n = 2 if policy == "diffusion" else 1
    chunks = s.sample_chunks(obs, n=n)
    assert chunks.shape == (n, 16, 8) and np.all(np.isfinite(chunks))
    from racecli.errors import InputError

    with pytest.raises(InputError, match="observation.images.front"):
        s.sample_chunks({"observation.state": np.zeros(9)})
    with pytest.raises(InputError, match=r"\(3, 32, 32\)"):
        s.sample_chunks({"observation.state": np.zeros(9), "observation.images.front": np.zeros((SIZE, SIZE, 3))})
    if policy == "diffusion":  # a camera the simulated scene lacks is refused before anything runs
        r = runner.invoke(app, ["eval", "sim", "--policy", str(out), "--dataset", str(ROOT / "sample_data" / "lift_ph.hdf5"),
                                "--episodes", "1", "--methods", "race", "--out", str(tmp_path / "ev")])
        assert_one_line_error(r, "--policy", "camera front", "agentview")
        assert not (tmp_path / "ev").exists()


def test_observation_kinds_are_checked(relabeled_video, tmp_path):

    r = runner.invoke(app, ["finetune", str(relabeled_video), "--observations", "state,environment", "--steps", "1",
                            "--out", str(tmp_path / "p")])
    assert_one_line_error(r, "no environment observations", "it has: state, images")
    r = runner.invoke(app, ["finetune", str(relabeled_video), "--observations", "images", "--steps", "1",
                            "--out", str(tmp_path / "p")])
    assert_one_line_error(r, "--observations", "includes state")
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("damage", ["missing", "garbage"])
def test_a_broken_video_file_is_named(video_dataset, tmp_path, damage):

    ds = tmp_path / "ds"
    shutil.copytree(video_dataset, ds)
    video = sorted(ds.rglob("*.mp4"))[0]
    if damage == "missing":
        video.unlink()
    else:
        video.write_bytes(b"\x00not a video" * 100)
    before = {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()}
    rel = video.relative_to(ds)
    r = runner.invoke(app, ["relabel", str(ds), str(tmp_path / "out")])
    assert_one_line_error(r, str(rel) if damage == "missing" else str(video))
    r = runner.invoke(app, ["finetune", str(ds), "--target", "command", "--steps", "1", "--out", str(tmp_path / "pol")])
    assert_one_line_error(r, str(rel) if damage == "missing" else str(video))
    assert not (tmp_path / "out").exists() and not (tmp_path / "pol").exists()
    assert {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()} == before  # the input is untouched


@pytest.fixture(scope="module")
def camera_demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("camdemos")
    raw = d / "lift_cam.hdf5"
    r = runner.invoke(app, ["demos", "generate", "--task", "Lift", "--n", "2", "--seed", "4", "--cameras",
                            "agentview,robot0_eye_in_hand", "--camera-size", str(SIZE), "--out", str(raw)])
    assert r.exit_code == 0, r.output
    return raw


def test_demos_record_upright_camera_frames_that_eval_renders_the_same(camera_demos):
    from racecli.sim.cameras import CameraRig, CameraSpec
    from racecli.sim.robosuite_env import make_env, reset_env

    with h5py.File(camera_demos) as f:
        g = f["data/demo_0"]
        frames = g["obs/agentview_image"][()]
        hand = g["obs/robot0_eye_in_hand_image"][()]
        states = g["states"][()]
        seed = int(g.attrs["seed"])
        meta = json.loads(f["data"].attrs["race"])
    assert frames.dtype == np.uint8 and frames.shape == (len(states), SIZE, SIZE, 3) and hand.shape == frames.shape
    assert meta["cameras"] == ["agentview", "robot0_eye_in_hand"] and meta["image_rows"] == "top-down"
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0  # the arm moved
    # upright: agentview sees the white table at the bottom of the image and the darker scene above
    assert frames[0][-4:].mean() > frames[0][:4].mean()
    env = make_env("Lift")
    reset_env(env, seed)
    rig = CameraRig(env.sim.model._model, CameraSpec(("agentview",), SIZE, SIZE))
    try:
        k = len(states) // 2
        again = rig.render_state(states[k])["agentview"]  # what eval sim renders for a recorded state
    finally:
        rig.close()
    np.testing.assert_array_equal(again, frames[k])


def test_unknown_camera_names_the_valid_ones(tmp_path):

    r = runner.invoke(app, ["demos", "generate", "--task", "Lift", "--n", "1", "--cameras", "frontveiw",
                            "--out", str(tmp_path / "d.hdf5")])
    assert_one_line_error(r, "frontveiw", "agentview", "robot0_eye_in_hand")
    assert not (tmp_path / "d.hdf5").exists()


def test_camera_demos_convert_train_and_roll_out(camera_demos, tmp_path):
    rel, lr, pol = tmp_path / "rel.hdf5", tmp_path / "lerobot", tmp_path / "pol"
    assert runner.invoke(app, ["relabel", str(camera_demos), str(rel)]).exit_code == 0
    r = runner.invoke(app, ["convert", str(rel), str(lr), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads((lr / "meta" / "info.json").read_text())
    for cam in ("agentview", "robot0_eye_in_hand"):
        f = info["features"][f"observation.images.{cam}"]
        assert f["dtype"] == "video" and f["shape"] == [SIZE, SIZE, 3]
    assert r.stderr == ""  # the video encoder's banner is kept off the terminal
    r = runner.invoke(app, ["finetune", str(lr), "--preset", "cpu-small-image", "--steps", "2", "--batch-size", "4",
                            "--out", str(pol)])
    assert r.exit_code == 0, r.output
    rc = json.loads((pol / "race_config.json").read_text())
    assert "observation.environment_state" not in rc["observations"]  # a camera policy: no privileged object state
    out = tmp_path / "eval"
    r = runner.invoke(app, ["eval", "sim", "--policy", str(pol), "--dataset", str(camera_demos), "--methods",
                            "state-ff@1,race", "--episodes", "1", "--horizon", "0.5", "--n-candidates", "2",
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    import csv

    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert {row["method"] for row in rows} == {"state-ff@1", "race"}
    assert all(int(row["inference_calls"]) >= 1 for row in rows)


def test_lerobot_train_trains_on_the_relabeled_video_dataset(relabeled_video, tmp_path):
    """lerobot's own CLI on race's output (PyAV for decoding: docs/cameras.md), and race samples
    the checkpoint it writes."""
    import os
    import subprocess
    import sys

    from racecli.datasets.images import to_policy_image
    from racecli.learn.policy_adapter import PolicySampler

    exe = Path(sys.executable).with_name("lerobot-train")
    out = tmp_path / "lerobot_train"
    cmd = [str(exe), "--dataset.repo_id=local/cam_rel", f"--dataset.root={relabeled_video}", "--dataset.video_backend=pyav",
           "--policy.type=diffusion", "--policy.push_to_hub=false", "--policy.device=cpu", "--policy.n_obs_steps=1",
           "--policy.horizon=16", "--policy.n_action_steps=8", "--policy.down_dims=[64,128,256]",
           f"--policy.crop_shape=[{int(SIZE * 0.9)},{int(SIZE * 0.9)}]", "--steps=2", "--batch_size=4", "--num_workers=0",
           "--save_freq=2", f"--output_dir={out}"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert r.returncode == 0, r.stderr[-2000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    s = PolicySampler(ckpt, seed=0)
    assert s.cameras.names == ("front",)
    chunks = s.sample_chunks({"observation.state": np.zeros(9), "observation.images.front": to_policy_image(_frame(1, 2))}, n=2)
    assert chunks.shape == (2, 16, 8)


def test_convert_back_to_robomimic_keeps_the_cameras(relabeled_video, tmp_path):
    out = tmp_path / "back.hdf5"
    r = runner.invoke(app, ["convert", str(relabeled_video), str(out)])
    assert r.exit_code == 0, r.output
    assert r.stderr == ""
    with h5py.File(out) as f:
        frames = f["data/demo_1/obs/front_image"][()]
    assert frames.dtype == np.uint8 and frames.shape == (24, SIZE, SIZE, 3)
    assert np.abs(frames[7].astype(float) - _frame(1, 7)).mean() < 15  # AV1 is lossy


def _green_share(img) -> float:
    """Share of pixels in robosuite's collision-mesh green (the visual scene has none)."""
    i = img.astype(int)
    return float(np.mean((i[..., 1] > i[..., 0] + 60) & (i[..., 1] > i[..., 2] + 60)))


def test_frames_show_the_visual_scene_not_the_collision_meshes(camera_demos):
    from racecli.io.video import FrameRecorder
    from racecli.sim.robosuite_env import make_env, reset_env

    with h5py.File(camera_demos) as f:
        frames = f["data/demo_0/obs/agentview_image"][()]
    assert _green_share(frames[0]) < 0.001
    env = make_env("Lift")
    reset_env(env, 0)
    rec = FrameRecorder("x")
    try:
        rec.capture(env, 0.0)
    finally:
        rec.close()
    assert _green_share(rec.frames[0]) < 0.001
