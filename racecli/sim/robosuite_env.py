"""Making robosuite environments the way robomimic's PH data were made (Panda, OSC_POSE, 20 Hz)."""

from __future__ import annotations

import copy
import os

from racecli.errors import DependencyError, UnknownNameError

TASKS = {"Lift": "Lift", "Stack": "Stack", "Can": "PickPlaceCan", "Square": "NutAssemblySquare"}
CONTROL_FREQ = 20
ROBOMIMIC_ROBOSUITE_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE


def _robosuite():
    os.environ.setdefault("MUJOCO_GL", "disable")
    try:
        import contextlib
        import logging

        # robosuite prints set-up advice (private macro file, optional models) to stderr on import
        with open(os.devnull, "w") as devnull, contextlib.redirect_stderr(devnull):
            import robosuite

        logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
        for name in list(logging.root.manager.loggerDict):
            if name.startswith("robosuite"):
                logging.getLogger(name).setLevel(logging.ERROR)
        return robosuite
    except ImportError:
        raise DependencyError("robosuite", "sim") from None


def check_task(task: str) -> None:
    if task not in TASKS:
        raise UnknownNameError("task", task, TASKS)


def env_kwargs(task: str, controller: str = "OSC_POSE", horizon: int = 500) -> dict:
    check_task(task)
    suite = _robosuite()
    from robosuite.controllers import load_composite_controller_config

    cfg = load_composite_controller_config(controller="BASIC")
    if controller != "OSC_POSE":
        from robosuite.controllers import load_part_controller_config

        cfg["body_parts"]["right"] = load_part_controller_config(default_controller=controller)
        cfg["body_parts"]["right"]["gripper"] = {"type": "GRIP"}
    del suite
    return {
        "robots": ["Panda"],
        "controller_configs": cfg,
        "has_renderer": False,
        "has_offscreen_renderer": False,
        "use_camera_obs": False,
        "use_object_obs": True,
        "reward_shaping": False,
        "control_freq": CONTROL_FREQ,
        "horizon": horizon,
        "ignore_done": True,
    }


def make_env(task: str, kwargs: dict | None = None):
    suite = _robosuite()
    kw = copy.deepcopy(kwargs) if kwargs is not None else env_kwargs(task)
    return suite.make(TASKS[task], **kw)


def reset_env(env, seed: int):
    """Reset with a reproducible initial state (robosuite 1.5.1's placement samplers draw from the
    global numpy generator)."""
    import numpy as np

    np.random.seed(int(seed) % (2**32))
    return env.reset()


def env_args(task: str, kwargs: dict) -> dict:
    """robomimic's ``data.attrs['env_args']``."""
    return {"env_name": TASKS[task], "type": ROBOMIMIC_ROBOSUITE_TYPE, "env_kwargs": kwargs}
