"""Policy presets: config overrides for lerobot's DiffusionConfig / ACTConfig."""

from __future__ import annotations

from racecli.errors import UnknownNameError

POLICIES = ("diffusion", "act")
PRESETS = {
    "diffusion": {
        # small enough for 2 CPU cores; DDIM with 10 inference steps
        "cpu-small": dict(n_obs_steps=2, horizon=16, n_action_steps=8, down_dims=(64, 128, 256),
                          diffusion_step_embed_dim=64, noise_scheduler_type="DDIM", num_train_timesteps=100,
                          num_inference_steps=10, drop_n_last_frames=7),
        # the paper's simulation setting: prediction horizon 32, action horizon 16
        "paper": dict(n_obs_steps=2, horizon=32, n_action_steps=16, drop_n_last_frames=15),
    },
    "act": {
        "cpu-small": dict(n_obs_steps=1, chunk_size=16, n_action_steps=8, dim_model=128, dim_feedforward=512,
                          n_heads=4, n_encoder_layers=2, n_decoder_layers=1, latent_dim=16),
        "paper": dict(n_obs_steps=1, chunk_size=32, n_action_steps=16),
    },
}


def preset(policy: str, name: str) -> dict:
    if policy not in PRESETS:
        raise UnknownNameError("policy type", policy, POLICIES)
    if name not in PRESETS[policy]:
        raise UnknownNameError("preset", name, PRESETS[policy])
    return dict(PRESETS[policy][name])
