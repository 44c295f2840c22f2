"""CHUNK.json: ``{"q0": [...], "qd0": [...], "dt": 0.05, "waypoints": [[...], ...]}``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, InputError, ShapeError

KEYS = ("q0", "qd0", "dt", "waypoints")


@dataclass(frozen=True)
class Chunk:
    q0: np.ndarray
    qd0: np.ndarray
    dt: float
    waypoints: np.ndarray


def read_chunk_json(path: str | Path) -> Chunk:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"chunk file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise FileFormatError(f"{path}: expected a JSON object with keys {', '.join(KEYS)}; found {type(doc).__name__}")
    missing = [k for k in KEYS if k not in doc]
    if missing:
        raise FileFormatError(f"{path}: missing keys {missing}; expected {', '.join(KEYS)}; found {', '.join(doc) or 'none'}")
    try:
        q0 = np.asarray(doc["q0"], dtype=float)
        qd0 = np.asarray(doc["qd0"], dtype=float)
        w = np.asarray(doc["waypoints"], dtype=float)
        dt = float(doc["dt"])
    except (TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: q0, qd0, waypoints must be numbers (waypoints a list of equal-length lists), dt a number: {exc}") from None
    if q0.ndim != 1 or qd0.ndim != 1:
        raise ShapeError(f"{path}: q0 and qd0 must be flat lists; found shapes {q0.shape} and {qd0.shape}")
    return Chunk(q0=q0, qd0=qd0, dt=dt, waypoints=w)
