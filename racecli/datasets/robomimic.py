"""robomimic-format HDF5: streaming writer and a validating reader.

Layout: ``data`` (attrs ``total``, ``env_args`` JSON) with groups ``demo_K`` (attrs ``num_samples``,
``model_file``) holding ``actions``, ``states``, ``rewards``, ``dones``, ``obs/*``, ``next_obs/*``;
``mask/train`` and ``mask/valid`` list demo names.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, InputError

_DEMO = re.compile(r"^demo_(\d+)$")


def demo_sort_key(name: str) -> int:
    m = _DEMO.match(name)
    return int(m.group(1)) if m else 10**9


def open_robomimic(path: str | Path):
    """Open for reading, with clear errors for missing/truncated/non-robomimic files."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"dataset not found: {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FileFormatError(f"{path} is not a readable HDF5 file (truncated or damaged?): {str(exc).splitlines()[0]}") from None
    try:
        kind = f.get("data", getclass=True)
        keys = ", ".join(f.keys()) or "none"
        if kind is h5py.Group:
            list(f["data"].keys())
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        f.close()
        raise FileFormatError(f"{path} is a damaged HDF5 file: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    if kind is not h5py.Group:
        f.close()
        raise FileFormatError(f"{path} has no 'data' group (not a robomimic dataset); top-level keys: {keys}")
    return f


def demo_names(f) -> list[str]:
    return sorted((k for k in f["data"].keys() if _DEMO.match(k)), key=demo_sort_key)


class RobomimicWriter:
    """Append demos one at a time (nothing accumulates in memory)."""

    def __init__(self, h5file, env_args: dict | None):
        self.f = h5file
        self.data = self.f.create_group("data")
        if env_args is not None:
            self.data.attrs["env_args"] = json.dumps(env_args)
        self.total = 0
        self.names: list[str] = []

    def add_demo(self, actions, states, rewards, dones, obs: dict, next_obs: dict, model_file: str = "", attrs=None) -> str:
        name = f"demo_{len(self.names)}"
        g = self.data.create_group(name)
        n = len(actions)
        g.attrs["num_samples"] = n
        g.attrs["model_file"] = model_file
        for k, v in (attrs or {}).items():
            g.attrs[k] = v
        g.create_dataset("actions", data=np.asarray(actions, dtype=np.float64))
        g.create_dataset("states", data=np.asarray(states, dtype=np.float64))
        g.create_dataset("rewards", data=np.asarray(rewards, dtype=np.float64))
        g.create_dataset("dones", data=np.asarray(dones, dtype=np.int64))
        for grp, d in (("obs", obs), ("next_obs", next_obs)):
            og = g.create_group(grp)
            for k, v in d.items():
                v = np.asarray(v)
                if v.ndim == 4:  # camera frames (T, H, W, 3): one compressed chunk per frame
                    og.create_dataset(k, data=v, chunks=(1, *v.shape[1:]), compression="gzip", compression_opts=4)
                else:
                    og.create_dataset(k, data=v)
        self.names.append(name)
        self.total += n
        return name

    def finish(self, valid_fraction: float = 0.1, seed: int = 0):
        self.data.attrs["total"] = self.total
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(self.names))
        n_valid = int(round(valid_fraction * len(self.names)))
        valid = sorted((self.names[i] for i in order[:n_valid]), key=demo_sort_key)
        train = sorted((self.names[i] for i in order[n_valid:]), key=demo_sort_key)
        mask = self.f.create_group("mask")
        mask.create_dataset("train", data=np.array(train, dtype="S"))
        mask.create_dataset("valid", data=np.array(valid, dtype="S"))
