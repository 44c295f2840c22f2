"""Camera observations of a robosuite scene: RGB frames rendered offscreen (MuJoCo; EGL when
headless), the same way for the demonstrations race records and for the policies it evaluates
(naming and layout: :mod:`racecli.datasets.images`).

- what is drawn is the scene's visual geometry (robosuite's collision meshes are hidden, as in its
  own camera observations), without reflections, with the model's lights and shadows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecli.datasets.images import DEFAULT_SIZE, IMAGE_PREFIX, camera_of, feature_of, parse_cameras
from racecli.errors import InputError, UnknownNameError

MAX_SIZE = 1024


def scene_cameras(model) -> tuple[str, ...]:
    import mujoco

    return tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))


def check_cameras(model, cameras: tuple[str, ...]) -> None:
    have = scene_cameras(model)
    for c in cameras:
        if c not in have:
            raise UnknownNameError("camera", c, have)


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

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(feature_of(c) for c in self.names)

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


class CameraRig:
    """Renders the cameras of ``spec`` for one MuJoCo model in a GL context of its own.

    ``render(data)`` -> {camera: (H, W, 3) uint8}; ``render_state(state)`` renders a state vector
    (``sim.get_state().flatten()``) in a scratch ``MjData``, leaving the simulation untouched."""

    def __init__(self, model, spec: CameraSpec):
        import mujoco

        from racecli.io.video import gl_context_class

        check_cameras(model, spec.names)
        self.model, self.spec = model, spec
        self.ctx = gl_context_class()(max_width=spec.width, max_height=spec.height, device_id=-1)
        self.ctx.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=10000)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.option, self.perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.option.geomgroup[0] = 0  # collision meshes
        self.cams = []
        for name in spec.names:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            self.cams.append(cam)
        # an offscreen buffer of the frame's size, without multisampling (the model's own is 640 x 480, 4x)
        vis = model.vis
        saved = (vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples)
        vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = max(spec.width, 8), max(spec.height, 8), 0
        try:
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self._scratch = None

    def render(self, data) -> dict[str, np.ndarray]:
        import mujoco

        self.ctx.make_current()
        viewport = mujoco.MjrRect(0, 0, self.spec.width, self.spec.height)
        out = {}
        for name, cam in zip(self.spec.names, self.cams):
            mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, cam, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
            mujoco.mjr_render(viewport, self.scene, self.con)
            rgb = np.empty((self.spec.height, self.spec.width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(rgb, None, viewport, self.con)
            out[name] = rgb[::-1].copy()  # OpenGL's rows are bottom-up
        return out

    def render_state(self, state: np.ndarray, mocap: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Frames of the scene in ``state`` (time, qpos, qvel[, act]) as robosuite's
        ``MjSimState.flatten()`` writes it; ``mocap``: (mocap_pos, mocap_quat) if the scene has mocap bodies."""
        import mujoco

        m = self.model
        if self._scratch is None:
            self._scratch = mujoco.MjData(m)
        d = self._scratch
        state = np.asarray(state, dtype=np.float64)
        d.time = state[0]
        d.qpos[:] = state[1: 1 + m.nq]
        d.qvel[:] = state[1 + m.nq: 1 + m.nq + m.nv]
        if m.na and len(state) >= 1 + m.nq + m.nv + m.na:
            d.act[:] = state[1 + m.nq + m.nv: 1 + m.nq + m.nv + m.na]
        if mocap is not None and m.nmocap:
            d.mocap_pos[:], d.mocap_quat[:] = mocap
        mujoco.mj_forward(m, d)
        return self.render(d)

    def close(self) -> None:
        self.ctx.make_current()  # the buffers are freed in their own context
        self.con.free()
        self.ctx.free()


class SceneCameras:
    """A :class:`CameraRig` that follows an environment across hard resets (robosuite builds a
    new model at each): ``frames_of(env, state)`` renders a recorded state of the current model."""

    def __init__(self, spec: CameraSpec):
        self.spec = spec
        self._rig: CameraRig | None = None

    def _rig_for(self, env) -> CameraRig:
        model = env.sim.model._model
        if self._rig is None or self._rig.model is not model:
            self.close()
            self._rig = CameraRig(model, self.spec)
        return self._rig

    def frames_of(self, env, state: np.ndarray) -> dict[str, np.ndarray]:
        return self._rig_for(env).render_state(state)

    def close(self) -> None:
        if self._rig is not None:
            self._rig.close()
            self._rig = None
