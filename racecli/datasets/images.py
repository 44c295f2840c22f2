"""Camera images in race's datasets and policies: one home for the conventions.

- a camera ``NAME`` is stored in robomimic HDF5 as ``obs/NAME_image`` (T, H, W, 3) uint8 and in
  LeRobot as the video feature ``observation.images.NAME`` (lerobot's own naming);
- frames are upright: row 0 is the top of the image (robosuite's own camera observations come in
  OpenGL's bottom-up rows);
- a policy sees a frame as (3, H, W) float32 in [0, 1], as lerobot's datasets give it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.errors import InputError

IMAGE_PREFIX = "observation.images."
HDF5_SUFFIX = "_image"
DEFAULT_SIZE = 84  # robomimic's image datasets
MAX_SIZE = 1024


def feature_of(camera: str) -> str:
    """The LeRobot / lerobot policy feature of ``camera``."""
    return IMAGE_PREFIX + camera


def camera_of(feature: str) -> str:
    """The camera of a feature ``observation.images.NAME``."""
    if not feature.startswith(IMAGE_PREFIX):
        raise InputError(f"{feature!r} is not a camera feature (expected {IMAGE_PREFIX}NAME)")
    return feature[len(IMAGE_PREFIX):]


def hdf5_key(camera: str) -> str:
    return camera + HDF5_SUFFIX


def parse_cameras(text: str | tuple | list | None) -> tuple[str, ...]:
    """``"agentview,robot0_eye_in_hand"`` -> the names, in order, without repeats."""
    if text is None:
        return ()
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    if len(set(names)) != len(names):
        raise InputError(f"--cameras lists a camera twice: {', '.join(names)}")
    return tuple(names)


@dataclass(frozen=True)
class CameraSpec:
    """Which cameras, at which size (every camera the same size, as lerobot's policies need)."""

    names: tuple[str, ...]
    height: int = DEFAULT_SIZE
    width: int = DEFAULT_SIZE

    def __post_init__(self):
        object.__setattr__(self, "names", parse_cameras(self.names))
        for k in ("height", "width"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or not 8 <= v <= MAX_SIZE:
                raise InputError(f"camera {k} must be a whole number of pixels in [8, {MAX_SIZE}]; found {v!r}")

    @classmethod
    def of_policy(cls, input_features: dict) -> CameraSpec:
        """The cameras a lerobot policy's ``input_features`` ask for (``observation.images.NAME``
        with shape (3, H, W)); none for a state-only policy."""
        names, shapes = [], set()
        for key, feat in input_features.items():
            if key.startswith(IMAGE_PREFIX):
                shape = tuple(getattr(feat, "shape", None) or feat["shape"])
                if len(shape) != 3 or shape[0] != 3:
                    raise InputError(f"policy input {key} has shape {shape}; expected (3, H, W) RGB")
                names.append(camera_of(key))
                shapes.add(shape[1:])
        if len(shapes) > 1:
            raise InputError(f"the policy's cameras have different sizes {sorted(shapes)}; race renders one size")
        h, w = shapes.pop() if shapes else (DEFAULT_SIZE, DEFAULT_SIZE)
        return cls(tuple(names), int(h), int(w))


def hdf5_cameras(obs) -> dict[str, str]:
    """{camera: obs key} of the camera frames in a robomimic demo's ``obs`` group (``NAME_image``,
    (T, H, W, 3))."""
    return {k[: -len(HDF5_SUFFIX)]: k for k in sorted(obs.keys())
            if k.endswith(HDF5_SUFFIX) and getattr(obs[k], "ndim", 0) == 4}


def to_policy_image(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1], as lerobot's datasets give images to policies."""
    return np.ascontiguousarray(np.moveaxis(np.asarray(frame), -1, 0), dtype=np.float32) / 255.0
