"""Relabel throughput on a 200-demo robomimic file against a plain h5py copy of the same file,
in the same run. The 200-demo file is built here by replicating the shipped Lift demos.

    .venv/bin/python benchmarks/bench_relabel.py [--demos 200] [--reps 3]
"""

import argparse
import tempfile
import time
from pathlib import Path

import h5py

from racecli.datasets.relabel import relabel_robomimic

ROOT = Path(__file__).resolve().parents[1]


def build(src: Path, dst: Path, n: int):
    with h5py.File(src) as a, h5py.File(dst, "w") as b:
        names = sorted(a["data"].keys(), key=lambda s: int(s.split("_")[1]))
        data = b.create_group("data")
        for k, v in a["data"].attrs.items():
            data.attrs[k] = v
        total = 0
        for i in range(n):
            g = a["data"][names[i % len(names)]]
            a.copy(g, data, name=f"demo_{i}")
            total += g.attrs["num_samples"]
        data.attrs["total"] = total
        m = b.create_group("mask")
        m.create_dataset("train", data=[f"demo_{i}".encode() for i in range(n)])


def plain_copy(src: Path, dst: Path):
    """HDF5's native object copy of the whole tree (H5Ocopy: no data passes through Python)."""
    with h5py.File(src) as a, h5py.File(dst, "w") as b:
        for k in a.keys():
            a.copy(a[k], b, name=k)


def dataset_copy(src: Path, dst: Path):
    """A plain h5py script: every group, attribute and dataset read and written again."""
    with h5py.File(src) as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                b.create_dataset(name, data=obj[()])
            else:
                g = b.require_group(name)
                for k, v in obj.attrs.items():
                    g.attrs[k] = v

        a.visititems(visit)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        big = d / "big.hdf5"
        build(ROOT / "sample_data" / "lift_ph.hdf5", big, a.demos)
        t_copy, t_rel, t_ds = [], [], []
        for r in range(a.reps):
            t = time.perf_counter()
            plain_copy(big, d / f"copy{r}.hdf5")
            t_copy.append(time.perf_counter() - t)
            t = time.perf_counter()
            dataset_copy(big, d / f"dscopy{r}.hdf5")
            t_ds.append(time.perf_counter() - t)
            t = time.perf_counter()
            relabel_robomimic(big, d / f"rel{r}.hdf5")
            t_rel.append(time.perf_counter() - t)
        c, rl, ds = min(t_copy), min(t_rel), min(t_ds)
        print(f"{a.demos} demos, {big.stat().st_size / 1e6:.1f} MB (best of {a.reps})")
        print(f"h5py native tree copy (H5Ocopy): {c:.3f} s   ratio relabel/that = {rl / c:.2f}")
        print(f"h5py dataset-by-dataset copy:    {ds:.3f} s   ratio relabel/that = {rl / ds:.2f}")
        print(f"race relabel:                    {rl:.3f} s")


if __name__ == "__main__":
    main()
