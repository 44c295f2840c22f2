"""Sampling chunks from a lerobot checkpoint: ``sample_chunks(obs, n) -> (n, horizon, dim)``,
the full prediction horizon in robot units, n samples for one observation in one batched call.

An observation is ``{feature: array}`` with the features the policy was trained on: 1-D vectors
(``observation.state``, ``observation.environment_state``) and camera images
``observation.images.NAME`` as (3, H, W) float32 in [0, 1] (``datasets.images.to_policy_image``
of an upright (H, W, 3) uint8 frame)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections import deque
from pathlib import Path

import numpy as np

from racecli.datasets.images import CameraSpec, feature_of
from racecli.errors import InputError


class PolicySampler:
    def __init__(self, checkpoint: str | Path, seed: int | None = None):
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        from racecli.learn.finetune import check_checkpoint

        self.type = check_checkpoint(Path(checkpoint))
        cfg = PreTrainedConfig.from_pretrained(checkpoint)
        cfg.device = "cpu"
        if hasattr(cfg, "pretrained_backbone_weights"):
            cfg.pretrained_backbone_weights = None  # never fetched: the checkpoint holds the backbone's weights
        with contextlib.redirect_stdout(sys.stderr):  # lerobot prints "Loading weights ..." (would corrupt --json)
            self.policy = get_policy_class(self.type).from_pretrained(checkpoint, config=cfg)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(cfg, pretrained_path=str(checkpoint))
        self.cfg = cfg
        self.n_obs = int(getattr(cfg, "n_obs_steps", 1))
        self.horizon = int(getattr(cfg, "horizon", getattr(cfg, "chunk_size", 1)))
        self.n_action_steps = int(cfg.n_action_steps)
        self.features = tuple(cfg.input_features)  # the observations it sees
        self._cameras = CameraSpec.of_policy(cfg.input_features)
        self.image_features = tuple(feature_of(c) for c in self._cameras.names)
        self.history: dict[str, deque] = {}
        self.gen = torch.Generator().manual_seed(seed) if seed is not None else None
        self.torch = torch

    @property
    def cameras(self):
        """The cameras it sees (a ``datasets.images.CameraSpec``; no names for a state-only policy)."""
        return self._cameras

    def _check_obs(self, obs: dict) -> None:
        missing = [k for k in self.features if k not in obs]
        if missing:
            raise InputError(f"the policy sees {', '.join(self.features)}; the observation lacks {', '.join(missing)}")
        for k in self.image_features:
            shape = tuple(self.cfg.input_features[k].shape)
            if np.shape(obs[k]) != shape:
                raise InputError(f"observation {k} must be a (3, H, W) image of shape {shape} (floats in [0, 1]); "
                                 f"found shape {np.shape(obs[k])}")

    def _batch(self, last_only: bool):
        """The observation history as a batch of one, normalised, with lerobot's stacked cameras."""
        torch = self.torch
        if last_only:
            batch = {k: torch.from_numpy(q[-1][None]) for k, q in self.history.items()}
        else:
            batch = {k: torch.from_numpy(np.stack(list(q))[None]) for k, q in self.history.items()}
        batch = {k: v for k, v in self.pre(batch).items() if k.startswith("observation.")}
        if self.image_features and not last_only:  # Diffusion's layout: (B, n_obs, cameras, C, H, W)
            batch["observation.images"] = torch.stack([batch[k] for k in self.image_features], dim=-4)
        return batch

    def reseed(self, seed: int) -> None:
        self.gen = self.torch.Generator().manual_seed(int(seed))

    @property
    def stochastic(self) -> bool:
        return self.type == "diffusion"

    def reset(self):
        self.history.clear()

    def set_history(self, observations: list[dict]) -> None:
        """Replace the observation history (oldest first; padded with the oldest to n_obs_steps)."""
        self.history.clear()
        obs = list(observations)[-self.n_obs :]
        obs = [obs[0]] * (self.n_obs - len(obs)) + obs
        for o in obs:
            self._check_obs(o)
            for k in self.features:
                self.history.setdefault(k, deque(maxlen=self.n_obs)).append(np.asarray(o[k], dtype=np.float32))

    def observe(self, obs: dict) -> None:
        """Push one observation ({feature: array}: 1-D vectors, (3, H, W) images in [0, 1]); the
        first one fills the history. Features the policy does not see are ignored."""
        self._check_obs(obs)
        for k in self.features:
            q = self.history.setdefault(k, deque(maxlen=self.n_obs))
            v = np.asarray(obs[k], dtype=np.float32)
            if not q:
                q.extend([v] * self.n_obs)
            else:
                q.append(v)

    def sample_chunks(self, obs: dict | None = None, n: int = 1, known: np.ndarray | None = None,
                      known_at: int = 0) -> np.ndarray:
        """(n, horizon, action_dim) in robot units; diffusion: n different noise samples.

        ``known`` (K, action_dim), robot units: inpainting. The sample's steps known_at ..
        known_at+K-1 (clipped to the horizon) are held to these values through the denoising
        (at each step replaced by the known values noised to that step's level, exactly at the end),
        so the rest of the chunk is sampled consistent with them. Diffusion policies only."""
        torch = self.torch
        if obs is not None:
            self.observe(obs)
        if not self.history:
            raise InputError("sample_chunks needs an observation")
        if n > 1 and not self.stochastic:
            raise InputError(f"{self.type} policies are deterministic in lerobot: Best-of-N needs n=1 or a diffusion policy")
        with torch.no_grad():
            if self.type == "diffusion":
                batch = self._batch(last_only=False)
                d = self.policy.diffusion
                batch = {k: batch[k].expand(n, *batch[k].shape[1:]) for k in batch}
                cond = d._prepare_global_conditioning(batch)
                if known is None or len(known) == 0:
                    actions = d.conditional_sample(n, global_cond=cond, generator=self.gen)  # (n, horizon, dim), normalised
                else:
                    actions = self._inpaint(d, n, cond, np.asarray(known, dtype=np.float64), int(known_at))
            else:
                if known is not None:
                    raise InputError(f"inpainting needs a diffusion policy; this checkpoint is {self.type}")
                actions = self.policy.predict_action_chunk(self._batch(last_only=True))
            out = self.post(actions)
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)

    def _normaliser(self):
        """(offset, scale) with robot = offset + scale * normalised (the post-processor is affine)."""
        if getattr(self, "_affine", None) is None:
            torch = self.torch
            dim = int(self.policy.config.action_feature.shape[0])
            lo = np.asarray(self.post(torch.zeros(1, 1, dim)).numpy(), dtype=np.float64).reshape(dim)
            hi = np.asarray(self.post(torch.ones(1, 1, dim)).numpy(), dtype=np.float64).reshape(dim)
            self._affine = (lo, hi - lo)
        return self._affine

    def _inpaint(self, d, n: int, cond, known: np.ndarray, at: int):
        torch = self.torch
        H = int(d.config.horizon)
        dim = int(d.config.action_feature.shape[0])
        if known.ndim != 2 or known.shape[1] != dim:
            raise InputError(f"known actions must have shape (K, {dim}); found {known.shape}")
        if not 0 <= at < H:
            raise InputError(f"known_at must be in [0, {H - 1}]; found {at}")
        K = min(len(known), H - at)
        offset, scale = self._normaliser()
        with np.errstate(divide="ignore", invalid="ignore"):
            kn = np.where(scale != 0, (known[:K] - offset) / np.where(scale != 0, scale, 1.0), 0.0)
        x0 = torch.from_numpy(kn.astype(np.float32))[None].expand(n, K, dim)
        sched = d.noise_scheduler
        sched.set_timesteps(d.num_inference_steps)
        sample = torch.randn((n, H, dim), generator=self.gen)
        for t in sched.timesteps:
            noise = torch.randn((n, K, dim), generator=self.gen)
            sample[:, at : at + K] = sched.add_noise(x0, noise, torch.full((n,), int(t), dtype=torch.long))
            out = d.unet(sample, torch.full((n,), int(t), dtype=torch.long), global_cond=cond)
            sample = sched.step(out, t, sample, generator=self.gen).prev_sample
        sample[:, at : at + K] = x0
        return sample
