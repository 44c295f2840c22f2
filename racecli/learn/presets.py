"""Policy presets: config overrides for lerobot's DiffusionConfig / ACTConfig.

Vision backbones are always trained from scratch (``pretrained_backbone_weights=None``): race never
fetches weights at run time. ``crop_fraction`` (race's, not lerobot's) sets Diffusion's random crop
(centre crop at inference) to that fraction of the dataset's image size."""

from __future__ import annotations

from racecli.errors import UnknownNameError

POLICIES = ("diffusion", "act")
PRESETS = {
    "diffusion": {
        # small enough for 2 CPU cores; DDIM with 10 inference steps
        "cpu-small": dict(n_obs_steps=2, horizon=16, n_action_steps=8, down_dims=(64, 128, 256),
                          diffusion_step_embed_dim=64, noise_scheduler_type="DDIM", num_train_timesteps=100,
                          num_inference_steps=10, drop_n_last_frames=7),
        # cpu-small for camera observations (robomimic's 84 x 84 images): one observation step (the
        # image encoder is most of a step's cost on a CPU), a ResNet-18 with group norm trained from
        # scratch, 32 spatial-softmax keypoints, random 90 % crops
        "cpu-small-image": dict(n_obs_steps=1, horizon=16, n_action_steps=8, down_dims=(64, 128, 256),
                                diffusion_step_embed_dim=64, noise_scheduler_type="DDIM", num_train_timesteps=100,
                                num_inference_steps=10, drop_n_last_frames=8, vision_backbone="resnet18",
                                pretrained_backbone_weights=None, use_group_norm=True, spatial_softmax_num_keypoints=32,
                                crop_fraction=0.9),
        # cpu-small's network with the paper's horizons (32 predicted, 16 executed): what the action
        # horizon does, at a size a CPU trains
        "cpu-small-h32": dict(n_obs_steps=2, horizon=32, n_action_steps=16, down_dims=(64, 128, 256),
                              diffusion_step_embed_dim=64, noise_scheduler_type="DDIM", num_train_timesteps=100,
                              num_inference_steps=10, drop_n_last_frames=15),
        # the paper's simulation setting: prediction horizon 32, action horizon 16
        "paper": dict(n_obs_steps=2, horizon=32, n_action_steps=16, drop_n_last_frames=15),
    },
    "act": {
        "cpu-small": dict(n_obs_steps=1, chunk_size=16, n_action_steps=8, dim_model=128, dim_feedforward=512,
                          n_heads=4, n_encoder_layers=2, n_decoder_layers=1, latent_dim=16, pretrained_backbone_weights=None),
        "cpu-small-image": dict(n_obs_steps=1, chunk_size=16, n_action_steps=8, dim_model=128, dim_feedforward=512,
                                n_heads=4, n_encoder_layers=2, n_decoder_layers=1, latent_dim=16,
                                vision_backbone="resnet18", pretrained_backbone_weights=None),
        "paper": dict(n_obs_steps=1, chunk_size=32, n_action_steps=16, pretrained_backbone_weights=None),
    },
}


RACE_KEYS = ("crop_fraction",)  # preset keys race applies itself (not lerobot config fields)


def preset(policy: str, name: str) -> dict:
    if policy not in PRESETS:
        raise UnknownNameError("policy type", policy, POLICIES)
    if name not in PRESETS[policy]:
        raise UnknownNameError("preset", name, PRESETS[policy])
    return dict(PRESETS[policy][name])
