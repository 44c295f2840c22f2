"""Sampled trajectories as .npz (arrays t, q, qd, qdd, plus provenance as a JSON string)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from racecli.io.atomic import atomic_path


def write_trajectory_npz(path: str | Path, t, q, qd, qdd, meta: dict, overwrite: bool = False) -> Path:
    with atomic_path(path, overwrite, suffix=".tmp.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, t=t, q=q, qd=qd, qdd=qdd, meta=np.array(json.dumps(meta)))
    return Path(path)
