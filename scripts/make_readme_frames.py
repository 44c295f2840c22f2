"""Write docs/rollout_lift.png: the first recorded episode of each method of an eval run (by
default the demo's, out/demo/rollouts) side by side, at the moment the fastest one succeeds (its
last frame)."""

import json
import sys
from pathlib import Path

from PIL import Image

from racecli.io.video import recorded_episodes, side_by_side

run = Path(sys.argv[1] if len(sys.argv) > 1 else "out/demo/rollouts")
out = Path(sys.argv[2] if len(sys.argv) > 2 else "docs/rollout_lift.png")
_, first, tiles = recorded_episodes(run, json.loads((run / "results.json").read_text()))[0]
done = [len(t) - 1 for v, t in zip(first, tiles) if v["success"]]
k = min(done) if done else len(tiles[0]) // 2
Image.fromarray(side_by_side(tiles)[k]).save(out, optimize=True)
print(f"wrote {out} (frame {k})")
