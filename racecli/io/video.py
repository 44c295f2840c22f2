"""Episode videos: frames rendered offscreen (MuJoCo, EGL when headless), captioned with the
method, the elapsed simulation time and the moment of success, encoded as WebM (VP9, which every
browser plays) with PyAV; read back; and put side by side for the report.

Frames are taken at ``FPS`` in *simulation* time, so videos of methods with different control
rates stay in step: frame k of every video shows the scene at k / FPS seconds.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from racecli.errors import DependencyError, FileFormatError

FPS = 20
WIDTH, HEIGHT = 320, 240
CAMERA = "sideview"  # the arm and the height of what it lifts
GAP = 4  # pixels between side-by-side tiles
SUCCESS_GREEN = (40, 170, 60)


def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:  # pillow comes with matplotlib, a core dependency
        raise DependencyError("pillow", "core") from None
    return Image, ImageDraw, ImageFont


def _av():
    try:
        import av
    except ImportError:
        raise DependencyError("av", "learn") from None
    return av


def caption(frame: np.ndarray, title: str, t: float, success_t: float | None) -> np.ndarray:
    """The frame with ``title`` at the top, the elapsed time at the bottom and, from the moment of
    success on, a green border and "success at T s"."""
    Image, ImageDraw, ImageFont = _pil()
    img = Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    w, h = img.size
    draw.rectangle((0, 0, w, 14), fill=(0, 0, 0))
    draw.text((4, 2), title, fill=(255, 255, 255), font=font)
    draw.rectangle((0, h - 14, w, h), fill=(0, 0, 0))
    draw.text((4, h - 12), f"t = {t:5.2f} s", fill=(255, 255, 255), font=font)
    if success_t is not None and t + 1e-9 >= success_t:
        draw.rectangle((0, 0, w - 1, h - 1), outline=SUCCESS_GREEN, width=4)
        draw.text((w - 120, h - 12), f"success at {success_t:.2f} s", fill=(120, 255, 140), font=font)
    return np.asarray(img)


@dataclass
class FrameRecorder:
    """Collects one episode's frames: ``capture(env, t)`` after every simulation step keeps a
    frame whenever another 1 / FPS s of simulation time has passed."""

    title: str
    fps: int = FPS
    width: int = WIDTH
    height: int = HEIGHT
    camera: str = CAMERA
    frames: list = field(default_factory=list)
    times: list = field(default_factory=list)
    _renderer: Any = field(default=None, repr=False)  # a sim.cameras.CameraRig, made at the first frame

    def capture(self, env, t: float, last: bool = False) -> None:
        """Keep a frame at ``t`` if 1 / FPS s passed since the last one, or ``last`` (the episode's end)."""
        if self.times and t + 1e-9 < len(self.times) / self.fps and not (last and t > self.times[-1]):
            return
        self.frames.append(self._render(env))
        self.times.append(float(t))

    def _render(self, env) -> np.ndarray:
        # The recorder's own renderer (its own GL context, made current for every frame), not
        # robosuite's: an environment's offscreen context is replaced at every hard reset, and the
        # replaced one, freed by the garbage collector while another context is current, deletes
        # that context's buffers (the frames turn to noise).
        from racecli.datasets.images import CameraSpec
        from racecli.sim.cameras import CameraRig

        model, data = env.sim.model._model, env.sim.data._data
        if self._renderer is None or self._renderer.model is not model:
            self.close()
            self._renderer = CameraRig(model, CameraSpec((self.camera,), self.height, self.width), look="video")
        return self._renderer.render(data)[self.camera]

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def finish(self, success_time: float | None) -> list[np.ndarray]:
        """The captioned frames (the success mark needs the episode's end); frees the renderer."""
        self.close()
        return [caption(f, self.title, t, success_time) for f, t in zip(self.frames, self.times)]


def encode_webm(frames: list[np.ndarray], fps: int = FPS) -> bytes:
    """VP9 WebM of RGB frames (H, W, 3) uint8 (even sizes)."""
    if not frames:
        raise FileFormatError("a video needs at least one frame")
    av = _av()
    buf = io.BytesIO()
    with av.open(buf, mode="w", format="webm") as out:
        stream = out.add_stream("libvpx-vp9", rate=fps)
        h, w = frames[0].shape[:2]
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = {"deadline": "realtime", "cpu-used": "8", "crf": "34", "b": "0"}
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f, dtype=np.uint8), format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return buf.getvalue()


def decode(data: bytes | str | Path) -> list[np.ndarray]:
    """The RGB frames of a video (bytes or a file)."""
    av = _av()
    src = io.BytesIO(data) if isinstance(data, bytes) else str(data)
    try:
        with av.open(src) as container:
            return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (av.error.InvalidDataError, av.error.FileNotFoundError, ValueError) as exc:
        raise FileFormatError(f"not a readable video ({type(exc).__name__}: {exc})") from None


def recorded_episodes(run_dir: str | Path, doc: dict) -> list[tuple[int, list[dict], list[list[np.ndarray]]]]:
    """(episode, its video entries, their decoded frames) per recorded episode of an eval run
    (``doc``: its results.json), in episode order and the run's method order."""
    by_episode: dict[int, list[dict]] = {}
    for v in doc.get("videos") or []:
        by_episode.setdefault(v["episode"], []).append(v)
    return [(e, vids, [decode(Path(run_dir) / v["path"]) for v in vids]) for e, vids in sorted(by_episode.items())]


def side_by_side(tiles: list[list[np.ndarray]]) -> list[np.ndarray]:
    """One video of several of the same size, left to right, starting together; a shorter one
    holds its last frame until the longest ends."""
    n = max(len(t) for t in tiles)
    h, w = tiles[0][0].shape[:2]
    out = []
    for k in range(n):
        row = np.full((h, len(tiles) * w + (len(tiles) - 1) * GAP, 3), 255, dtype=np.uint8)
        for i, t in enumerate(tiles):
            row[:, i * (w + GAP): i * (w + GAP) + w] = t[min(k, len(t) - 1)]
        out.append(row)
    return out
