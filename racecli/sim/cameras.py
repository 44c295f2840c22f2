"""Camera observations of a robosuite scene: RGB frames rendered offscreen (MuJoCo; EGL when
headless), the same way for the demonstrations race records and for the policies it evaluates
(naming and layout: :mod:`racecli.datasets.images`).

- what is drawn is the scene's visual geometry (robosuite's collision meshes are hidden, as in its
  own camera observations), without reflections, with the model's lights and shadows.
"""

from __future__ import annotations

import atexit
import weakref

import numpy as np

from racecli.datasets.images import CameraSpec
from racecli.errors import UnknownNameError


def scene_cameras(model) -> tuple[str, ...]:
    import mujoco

    return tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))


def check_cameras(model, cameras: tuple[str, ...]) -> None:
    have = scene_cameras(model)
    for c in cameras:
        if c not in have:
            raise UnknownNameError("camera", c, have)


def gl_context_class():
    """MuJoCo's own GL context class for ``MUJOCO_GL`` (unset: EGL on a Linux machine without a
    display, GLFW otherwise). Called with (max_width, max_height)."""
    import os
    import sys

    gl = os.environ.get("MUJOCO_GL", "").lower().strip()
    if not gl:
        gl = "egl" if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") else "glfw"
    if gl == "egl":
        from mujoco.egl import GLContext
    elif gl == "osmesa":
        from mujoco.osmesa import GLContext
    elif sys.platform == "darwin":
        from mujoco.cgl import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext


LOOKS = ("observation", "video")


class CameraRig:
    """Renders the cameras of ``spec`` for one MuJoCo model in a GL context of its own.

    ``render(data)`` -> {camera: (H, W, 3) uint8}; ``render_state(state)`` renders a state vector
    (``sim.get_state().flatten()``) in a scratch ``MjData``, leaving the simulation untouched.
    ``look``: ``observation`` (a policy's frames: no reflections, an offscreen buffer of the
    frame's size without multisampling) or ``video`` (the model's reflections, buffer and
    multisampling). Both hide robosuite's collision meshes."""

    def __init__(self, model, spec: CameraSpec, look: str = "observation"):
        import mujoco

        if look not in LOOKS:
            raise UnknownNameError("camera look", look, LOOKS)
        check_cameras(model, spec.names)
        self.model, self.spec = model, spec
        self.ctx = gl_context_class()(spec.width, spec.height)
        self.ctx.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=10000)
        self.option, self.perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.option.geomgroup[0] = 0  # robosuite's collision meshes (green), drawn over the visual ones
        self.cams = []
        for name in spec.names:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            self.cams.append(cam)
        if look == "video":
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        else:
            self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            # an offscreen buffer of the frame's size, without multisampling (the model's own is 640 x 480, 4x)
            vis = model.vis
            saved = (vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples)
            vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = spec.width, spec.height, 0
            try:
                self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
            finally:
                vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        _release(self.ctx)
        self._scratch = None
        # freed by close(), or when the rig is collected, or at exit: registered after the GL
        # module's own exit hook (eglTerminate), so it runs before it
        self._free = weakref.finalize(self, _free_gl, self.ctx, self.con)
        self._free.atexit = False
        atexit.register(self._free)

    def render(self, data) -> dict[str, np.ndarray]:
        import mujoco

        self.ctx.make_current()
        try:
            viewport = mujoco.MjrRect(0, 0, self.spec.width, self.spec.height)
            out = {}
            for name, cam in zip(self.spec.names, self.cams):
                mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, cam, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
                mujoco.mjr_render(viewport, self.scene, self.con)
                rgb = np.empty((self.spec.height, self.spec.width, 3), dtype=np.uint8)
                mujoco.mjr_readPixels(rgb, None, viewport, self.con)
                out[name] = rgb[::-1].copy()  # OpenGL's rows are bottom-up
        finally:
            _release(self.ctx)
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
        self._free()
        atexit.unregister(self._free)


def _release(ctx) -> None:
    """Make no context current in this thread, so that another thread may render with ``ctx`` or
    free it next (an EGL context is current in one thread at a time: a lerobot robot's frames are
    read in its client's control thread and the robot is disconnected from the main one)."""
    import sys

    egl = sys.modules.get("mujoco.egl")  # (imported only where the context is EGL's)
    if egl is not None and isinstance(ctx, egl.GLContext):
        E = egl.EGL
        E.eglMakeCurrent(egl.EGL_DISPLAY, E.EGL_NO_SURFACE, E.EGL_NO_SURFACE, E.EGL_NO_CONTEXT)


def _free_gl(ctx, con) -> None:
    """Free a rig's buffers in their own context, then the context (once: ``weakref.finalize``)."""
    ctx.make_current()
    con.free()
    ctx.free()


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
