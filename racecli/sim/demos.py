"""`generate_demos`: scripted robosuite demonstrations written as a robomimic HDF5."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from racecli.errors import InputError
from racecli.io.atomic import atomic_path
from racecli.sim.demos_config import DemosConfig

OBS_KEYS = ("robot0_joint_pos", "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_gripper_qvel")


@dataclass(frozen=True)
class DemoReport:
    task: str
    kept: int
    attempts: int
    script_success_rate: float
    frames: int
    mean_length: float
    seconds: float
    out: str

    def as_dict(self):
        return asdict(self)


def _obs(o) -> dict:
    d = {k: np.array(o[k]) for k in OBS_KEYS}
    d["object"] = np.array(o["object-state"])
    return d


def generate_demos(out: str | Path, cfg: DemosConfig, *, overwrite: bool = False, max_attempts: int | None = None,
                   progress=None) -> DemoReport:
    """Run ``cfg.task``'s scripted demonstrator until ``cfg.n`` attempts succeeded (at most
    ``max_attempts``, default 3n + 5) and write them to ``out`` (robomimic HDF5, atomically).
    ``progress(kept, attempts)`` after each attempt."""
    task, n, seed = cfg.task, cfg.n, cfg.seed
    import h5py

    from racecli import __version__
    from racecli.datasets.robomimic import RobomimicWriter
    from racecli.sim.robosuite_env import env_args, env_kwargs, make_env, reset_env
    from racecli.sim.scripted import SCRIPTS

    max_attempts = max_attempts or 3 * n + 5
    kw = env_kwargs(task)
    env = make_env(task, kw)
    horizon = kw["horizon"]
    cameras = None
    if cfg.cameras:
        from racecli.datasets.images import CameraSpec, hdf5_key
        from racecli.sim.cameras import SceneCameras, check_cameras

        spec = CameraSpec(cfg.cameras, cfg.camera_size, cfg.camera_size)
        check_cameras(env.sim.model._model, spec.names)  # before anything is written
        cameras = SceneCameras(spec)
    t0 = time.perf_counter()
    attempts = kept = frames = 0
    try:
        with atomic_path(out, overwrite, suffix=".tmp.hdf5") as tmp:
            with h5py.File(tmp, "w") as f:
                w = RobomimicWriter(f, env_args(task, kw))
                f["data"].attrs["race"] = json.dumps({"race_version": __version__, "generator": "race demos generate",
                                                      "task": task, "n": n, "seed": seed, "cameras": list(cfg.cameras),
                                                      "camera_size": cfg.camera_size if cfg.cameras else None,
                                                      "image_rows": "top-down" if cfg.cameras else None})
                while kept < n and attempts < max_attempts:
                    ep_seed = seed * 100_003 + attempts
                    attempts += 1
                    rng = np.random.default_rng(ep_seed)
                    obs = reset_env(env, ep_seed)
                    script = SCRIPTS[task](rng, env)
                    acts, states, rews, obs_l, next_l = [], [], [], [], []
                    after = 0
                    for _ in range(horizon):
                        states.append(np.array(env.sim.get_state().flatten()))
                        a = script.step(obs)
                        o0 = _obs(obs)
                        if cameras is not None:
                            # rendered from the recorded state, as eval sim renders a policy's observations
                            o0.update({hdf5_key(c): im for c, im in cameras.frames_of(env, states[-1]).items()})
                        obs, r, _, _ = env.step(a)
                        acts.append(a)
                        rews.append(float(r))
                        obs_l.append(o0)
                        next_l.append(_obs(obs))
                        if env._check_success():
                            after += 1
                            if after >= 3:
                                break
                    if after == 0:
                        continue
                    T = len(acts)
                    dones = np.zeros(T, dtype=np.int64)
                    dones[-1] = 1
                    w.add_demo(
                        np.array(acts), np.array(states), np.array(rews), dones,
                        {k: np.stack([o[k] for o in obs_l]) for k in obs_l[0]},  # images: obs only, as they are large
                        {k: np.stack([o[k] for o in next_l]) for k in next_l[0]},
                        env.sim.model.get_xml(),
                        {"seed": ep_seed, "script_speed": script.speed},
                    )
                    kept += 1
                    frames += T
                    if progress is not None:
                        progress(kept, attempts)
                w.finish(seed=seed)
    finally:
        if cameras is not None:
            cameras.close()
    if kept < n:
        Path(out).unlink(missing_ok=True)
        raise InputError(f"the {task} script succeeded {kept} times in {attempts} attempts; needed {n}")
    return DemoReport(task, kept, attempts, kept / attempts, frames, frames / kept, time.perf_counter() - t0, str(out))
