"""`FinetuneConfig`: the settings of `race finetune` and of the `finetune` pipeline stage (the
dataset, the starting checkpoint and the output are its inputs, given beside it)."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import at_least, in_range, option, optional, validate


def _kinds(v) -> str | None:
    from racecli.learn.dataset_view import OBSERVATION_KINDS

    if len(set(v)) != len(v) or any(k not in OBSERVATION_KINDS for k in v):
        return f"a list of distinct observation kinds among {', '.join(OBSERVATION_KINDS)}"
    if v and "state" not in v:
        return "a list that includes state (the robot's joints: race's executors need them)"
    return None


@dataclass(frozen=True)
class FinetuneConfig:
    """Train or fine-tune a lerobot policy on desired-state (or command) targets."""

    policy: str = option("diffusion", "Policy type: diffusion|act.", choices="racecli.learn.presets:POLICIES",
                         kind="policy type")
    target: str = option("state", "state: relabeled desired states; command: the original actions.",
                         choices="racecli.learn.dataset_view:TARGETS", kind="target")
    steps: int = option(1000, "Training steps (with --resume: the total to reach).", check=at_least(1))
    batch_size: int = option(32, "Samples per step.", check=at_least(1))
    preset: str = option("cpu-small", "Policy size and horizons: cpu-small|cpu-small-h32|cpu-small-image|paper.")
    seed: int = option(0, "Seed of the initial weights and of the sampling order.")
    save_every: int = option(0, "Checkpoint every K steps (0: only at the end).", check=at_least(0))
    observations: tuple[str, ...] = option((), "Observation kinds the policy sees, comma-separated: state, environment "
                                           "(object state), images (every camera). Default: state and images for a "
                                           "dataset with cameras, else state and environment.", check=_kinds)
    ema: bool = option(False, "Average the weights as the original Diffusion Policy does (EMA, decay 1 - (1 + step)^-0.75, at "
                             "most 0.9999); the saved policy is the average.")
    weights: str = option("float32", "Precision of the saved policy's weights: float32|float16 (half the size; "
                          "loaded as float32). Checkpoints stay float32.", choices=("float32", "float16"), kind="precision")
    lr: float | None = option(None, "Learning rate (default: the policy's preset).", check=optional(in_range(0.0, 1.0, lo_open=True)),
                              cli=False)

    def __post_init__(self):
        object.__setattr__(self, "observations", tuple(self.observations))
        validate(self)
        from racecli.learn.presets import preset

        preset(self.policy, self.preset)  # an unknown preset names the valid ones
