"""Training step time: race's loop (racecli.learn.finetune.train_step) against lerobot's own
``update_policy`` (lerobot.scripts.lerobot_train, with accelerate on the CPU), same policy config
(diffusion cpu-small), same prefetched batches, same run; medians over --steps.

    .venv/bin/python benchmarks/bench_finetune.py --dataset out/lift_quick/lift_ph_states.hdf5
"""

import argparse
import copy
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TQDM_DISABLE", "1")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="out/lift_quick/lift_ph_states.hdf5")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=32)
    a = ap.parse_args()
    import torch
    from accelerate import Accelerator
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors
    from lerobot.scripts.lerobot_train import update_policy
    from lerobot.utils.logging_utils import AverageMeter, MetricsTracker

    from racecli.learn.dataset_view import training_dataset
    from racecli.learn.finetune import train_step
    from racecli.learn.presets import preset

    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as d:
        root = training_dataset(a.dataset, "state", Path(d))
        meta = LeRobotDatasetMetadata("race/bench", root=root)
        cfg = make_policy_config("diffusion", device="cpu", push_to_hub=False, **preset("diffusion", "cpu-small"))
        ds = LeRobotDataset("race/bench", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
        loader = torch.utils.data.DataLoader(ds, batch_size=a.batch_size, shuffle=True, generator=torch.Generator().manual_seed(0))
        pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        batches = []
        for b in loader:
            batches.append(pre(b))
            if len(batches) >= a.steps + 3:
                break
        torch.manual_seed(0)
        p1 = make_policy(cfg, ds_meta=meta)
        p2 = copy.deepcopy(p1)
        o1 = cfg.get_optimizer_preset().build(p1.parameters())
        o2 = cfg.get_optimizer_preset().build(p2.parameters())
        clip = cfg.get_optimizer_preset().grad_clip_norm
        acc = Accelerator(cpu=True)
        p2, o2 = acc.prepare(p2, o2)
        tracker = MetricsTracker(a.batch_size, len(ds), meta.total_episodes,
                                 {k: AverageMeter(k, ":.3f") for k in ("loss", "grad_norm", "lr", "update_s", "dataloading_s")},
                                 initial_step=0, accelerator=acc)
        ours, theirs = [], []
        for i, b in enumerate(batches):
            # interleave so both see the same machine load
            t = time.perf_counter()
            train_step(p1, b, o1, None, clip)
            dt1 = time.perf_counter() - t
            t = time.perf_counter()
            update_policy(tracker, p2, b, o2, clip, accelerator=acc)
            dt2 = time.perf_counter() - t
            if i >= 3:  # warm-up
                ours.append(dt1)
                theirs.append(dt2)
        m1, m2 = statistics.median(ours), statistics.median(theirs)
        print(f"diffusion cpu-small, batch {a.batch_size}, {len(ours)} steps")
        print(f"race train_step: {m1 * 1e3:.1f} ms   lerobot update_policy: {m2 * 1e3:.1f} ms   ratio {m1 / m2:.3f}")


if __name__ == "__main__":
    main()
