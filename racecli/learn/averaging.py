"""Weight averaging for `race finetune --ema`: an exponential moving average of the parameters,
on the schedule the original Diffusion Policy trains with (diffusers' ``EMAModel``: decay
``1 - (1 + step) ** -power``, power 0.75, at most 0.9999). lerobot 0.4.4 trains its Diffusion
policy without one. The saved policy holds the average; the raw weights, which training goes on
from, are kept in the checkpoint's training state."""

from __future__ import annotations

from contextlib import contextmanager

EMA_POWER = 0.75
EMA_MAX_DECAY = 0.9999


def ema_decay(step: int, power: float = EMA_POWER, max_decay: float = EMA_MAX_DECAY) -> float:
    """The decay applied at update ``step`` (1, 2, ...)."""
    return min(max_decay, 1.0 - (1.0 + step) ** -power)


class WeightAverage:
    """The running average of ``module``'s floating-point parameters and buffers."""

    def __init__(self, module, power: float = EMA_POWER, max_decay: float = EMA_MAX_DECAY):
        self.module = module
        self.power, self.max_decay = power, max_decay
        self.updates = 0
        self.shadow = {k: v.detach().clone() for k, v in module.state_dict().items() if v.is_floating_point()}

    def update(self) -> None:
        import torch

        self.updates += 1
        d = ema_decay(self.updates, self.power, self.max_decay)
        with torch.no_grad():
            for k, v in self.module.state_dict().items():
                s = self.shadow.get(k)
                if s is not None:
                    s.mul_(d).add_(v.detach(), alpha=1.0 - d)

    @contextmanager
    def swapped(self):
        """The module holds the average inside the block, its own weights again after it."""
        import torch

        raw = {k: v.detach().clone() for k, v in self.module.state_dict().items() if k in self.shadow}
        with torch.no_grad():
            self.module.load_state_dict(self.shadow, strict=False)
        try:
            yield self.module
        finally:
            with torch.no_grad():
                self.module.load_state_dict(raw, strict=False)

    def state_dict(self) -> dict:
        """What a resumed run needs: the average, its update count and the raw weights."""
        return {"updates": self.updates, "shadow": self.shadow,
                "raw": {k: v.detach().clone() for k, v in self.module.state_dict().items()}}

    def load_state_dict(self, state: dict) -> None:
        """Continue from ``state_dict()``: the module gets its raw weights back (a checkpoint's
        model file holds the average)."""
        import torch

        with torch.no_grad():
            self.module.load_state_dict(state["raw"])
        self.updates = int(state["updates"])
        self.shadow = {k: v.detach().clone() for k, v in state["shadow"].items()}
