"""Copy a trained policy's inference files (weights, config, processors, race's records) into a
folder to ship, e.g. sample_data/lift_policy: no optimizer state, no intermediate checkpoints, no
training dataset copy."""

import shutil
import sys
from pathlib import Path

src, dst = Path(sys.argv[1]), Path(sys.argv[2])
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
