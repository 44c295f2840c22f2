"""Copy a trained policy's inference files (weights, config, processors, race's records) into a
folder to ship, e.g. sample_data/lift_policy: no optimizer state, no intermediate checkpoints, no
training dataset copy. ``--float16``: the weights stored as float16 (half the size; lerobot loads
them into its float32 model; on Lift SR and SOD did not change, docs/results/lift).

    python scripts/ship_policy.py SRC DST [--float16]"""

import shutil
import sys
from pathlib import Path

args = [a for a in sys.argv[1:] if a != "--float16"]
src, dst = Path(args[0]), Path(args[1])
KEEP = ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json",
        "race_config.json", "race_train.json", "train_log.csv")
if dst.exists():
    raise SystemExit(f"{dst} exists; remove it first")
dst.mkdir(parents=True)
root = str(Path.cwd().resolve()) + "/"
for f in sorted(src.iterdir()):
    if f.name in KEEP or (f.name.startswith("policy_") and f.suffix == ".safetensors"):
        if f.suffix == ".json":  # the records name the training files relative to the repository
            (dst / f.name).write_text(f.read_text().replace(root, ""))
        else:
            shutil.copy2(f, dst / f.name)
        print(f"{f.name}: {f.stat().st_size} bytes")
if "--float16" in sys.argv[1:]:
    from racecli.learn.finetune import half_weights

    half_weights(dst / "model.safetensors")
    print(f"model.safetensors as float16: {(dst / 'model.safetensors').stat().st_size} bytes")
