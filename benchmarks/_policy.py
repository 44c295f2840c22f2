"""Shared by the simulation benchmarks: the policy to run (given, or a tiny one trained here)."""

import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def policy_or_tiny(policy, dataset, workdir) -> Path:
    """``policy`` if given; else a 5-step diffusion state policy on ``dataset`` (same planning work
    per chunk as a trained one, other motions)."""
    if policy is not None:
        return Path(policy)
    from racecli.datasets.relabel import relabel_robomimic
    from racecli.learn.config import FinetuneConfig
    from racecli.learn.finetune import finetune

    workdir = Path(workdir)
    relabel_robomimic(dataset, workdir / "states.hdf5")
    finetune(str(workdir / "states.hdf5"), workdir / "policy", FinetuneConfig(steps=5, batch_size=8))
    return workdir / "policy"
