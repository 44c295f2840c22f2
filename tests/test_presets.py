"""Every policy preset makes a valid lerobot config, with horizons that fit together."""

import pytest

from racecli.learn.presets import PRESETS, RACE_KEYS, preset


@pytest.mark.parametrize("name", sorted(PRESETS["diffusion"]))
def test_diffusion_presets_are_valid_configs(name):
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    kw = {k: v for k, v in preset("diffusion", name).items() if k not in RACE_KEYS}
    cfg = DiffusionConfig(**kw)  # lerobot's own checks (horizon divisible by the U-Net's downsampling)
    # the executed steps follow the last observation inside the predicted horizon, and the frames
    # dropped at an episode's end are those a full horizon cannot follow
    assert cfg.n_obs_steps - 1 + cfg.n_action_steps <= cfg.horizon
    assert cfg.drop_n_last_frames == cfg.horizon - cfg.n_action_steps - cfg.n_obs_steps + 1


def test_the_h32_preset_is_cpu_small_with_the_papers_horizons():
    small, h32, paper = preset("diffusion", "cpu-small"), preset("diffusion", "cpu-small-h32"), preset("diffusion", "paper")
    assert (h32["horizon"], h32["n_action_steps"]) == (paper["horizon"], paper["n_action_steps"]) == (32, 16)
    differ = {k for k in small.keys() | h32.keys() if small.get(k) != h32.get(k)}
    assert differ == {"horizon", "n_action_steps", "drop_n_last_frames"}
