"""CHUNK.json: ``{"q0": [...], "qd0": [...], "dt": 0.05, "waypoints": [[...], ...]}``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecli.errors import FileFormatError, ShapeError, check_finite
from racecli.io.text_file import read_text

KEYS = ("q0", "qd0", "dt", "waypoints")
DT_RANGE = (1e-4, 10.0)  # seconds between waypoints: 10 kHz to 0.1 Hz


@dataclass(frozen=True)
class RetimeProblem:
    q0: np.ndarray
    qd0: np.ndarray
    dt: float
    waypoints: np.ndarray


def read_chunk_json(path: str | Path) -> RetimeProblem:
    path = Path(path)
    text = read_text(path, "chunk file", "a CHUNK.json file")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise FileFormatError(f"{path}: expected a JSON object with keys {', '.join(KEYS)}; found {type(doc).__name__}")
    missing = [k for k in KEYS if k not in doc]
    if missing:
        raise FileFormatError(f"{path}: missing keys {missing}; expected {', '.join(KEYS)}; found {', '.join(doc) or 'none'}")
    dt = doc["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (DT_RANGE[0] <= dt <= DT_RANGE[1]):
        raise FileFormatError(f"{path}: dt must be a number of seconds in [{DT_RANGE[0]:g}, {DT_RANGE[1]:g}]; found {dt!r}")
    arrays = {}
    for key in ("q0", "qd0", "waypoints"):
        try:
            arrays[key] = np.asarray(doc[key], dtype=float)
        except (TypeError, ValueError):
            what = "a list of equal-length lists of numbers" if key == "waypoints" else "a list of numbers"
            raise FileFormatError(f"{path}: {key} must be {what}; found {str(doc[key])[:60]}") from None
        check_finite(f"{path}: {key}", arrays[key])
    q0, qd0, w = arrays["q0"], arrays["qd0"], arrays["waypoints"]
    if q0.ndim != 1 or qd0.ndim != 1:
        raise ShapeError(f"{path}: q0 and qd0 must be flat lists; found shapes {q0.shape} and {qd0.shape}")
    if w.ndim != 2 or w.shape[0] == 0:
        raise ShapeError(f"{path}: waypoints must be a non-empty list of joint vectors; found shape {w.shape}")
    return RetimeProblem(q0=q0, qd0=qd0, dt=float(dt), waypoints=w)
