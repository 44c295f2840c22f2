"""Copy a lerobot checkpoint folder with its weights stored as float16 (half the size; lerobot's
``from_pretrained`` loads them into its float32 model). Usage: export_policy_fp16.py SRC DST"""

import json
import shutil
import sys
from pathlib import Path


def main(src: str, dst: str) -> None:
    from safetensors.torch import load_file, save_file

    src_p, dst_p = Path(src), Path(dst)
    tmp = dst_p.with_name(f".{dst_p.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in src_p.iterdir():
        if f.name == "model.safetensors":
            w = load_file(f)
            save_file({k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in w.items()},
                      tmp / f.name, metadata={"format": "pt"})
        elif f.name == "config.json":  # where its weights came from is the training machine's path
            cfg = json.loads(f.read_text())
            cfg["pretrained_path"] = None
            (tmp / f.name).write_text(json.dumps(cfg, indent=4))
        elif f.name != "train_config.json":  # (paths of the training machine)
            shutil.copy2(f, tmp / f.name)
    train = json.loads((src_p / "train_config.json").read_text())
    (tmp / "race_train.json").write_text(json.dumps(
        {"steps": train.get("steps"), "batch_size": train.get("batch_size"), "seed": train.get("seed"),
         "dataset": "race relabel of race demos so101 --n 100 --seed 1 --camera-height 48",
         "recipe": "scripts/train_so101_policy.sh: 6000 steps from scratch at lr 1e-5, 4000 more at lr 5e-5, then these 8000 at lr 1e-4",
         "weights": "float16 copy of the float32 checkpoint"}, indent=2))
    if dst_p.exists():
        shutil.rmtree(dst_p)
    tmp.rename(dst_p)
    print(dst_p, sum(f.stat().st_size for f in dst_p.iterdir()) // 1024, "KiB")


if __name__ == "__main__":
    main(*sys.argv[1:3])
