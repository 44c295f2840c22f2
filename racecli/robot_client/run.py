"""`run_robot_client`: build the robot, the server link, the profile and the log from a
``RobotClientConfig`` and run a ``ClientRun``."""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
from pathlib import Path

from racecli.errors import FileFormatError, InputError, UnknownNameError
from racecli.io.toml_file import read_toml


def make_robot(robot_type: str, config_toml: Path | None = None):
    """A lerobot robot of ``robot_type`` (lerobot's own or a plugin's), its config's fields from TOML."""
    try:
        from lerobot.robots import RobotConfig, make_robot_from_config
        from lerobot.utils.import_utils import register_third_party_plugins
    except ImportError:
        from racecli.errors import DependencyError

        raise DependencyError("lerobot", "learn") from None
    register_third_party_plugins()
    _import_lerobot_robots()
    try:
        cls = RobotConfig.get_choice_class(robot_type)
    except (KeyError, ValueError):
        raise UnknownNameError("robot type", robot_type, sorted(RobotConfig.get_known_choices())) from None
    fields = read_toml(config_toml, "--robot-config file") if config_toml is not None else {}
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in fields if k not in names]
    if unknown:
        raise FileFormatError(f"--robot-config: {robot_type} has no field {', '.join(unknown)}; its fields: {', '.join(names)}")
    if isinstance(fields.get("cameras"), dict):
        fields["cameras"] = _cameras(fields["cameras"])
    try:
        return make_robot_from_config(cls(**fields))
    except TypeError as exc:
        raise FileFormatError(f"--robot-config: {exc}") from None
    except ModuleNotFoundError as exc:  # the robot's hardware SDK, one of lerobot's extras
        hint = {"scservo_sdk": "lerobot[feetech]", "dynamixel_sdk": "lerobot[dynamixel]"}.get(exc.name or "", "its SDK")
        raise InputError(f"robot type {robot_type} needs the Python module {exc.name} (pip install '{hint}')") from None


def _import_lerobot_robots() -> None:
    """Import lerobot's own robot packages so that their configs register (as lerobot-record does);
    one whose hardware SDK is missing is left out."""
    import importlib
    import pkgutil

    import lerobot.robots as pkg

    for m in pkgutil.iter_modules(pkg.__path__):
        if m.ispkg:
            try:
                importlib.import_module(f"lerobot.robots.{m.name}")
            except Exception:  # an optional SDK (e.g. a vendor's) is not installed: that type is not offered
                continue


def _cameras(tables: dict) -> dict:
    """``[cameras.NAME]`` tables (``type = "opencv"``, then that camera config's fields) -> lerobot
    camera configs."""
    from lerobot.cameras import CameraConfig

    out = {}
    for name, t in tables.items():
        if not isinstance(t, dict) or "type" not in t:
            raise FileFormatError(f"--robot-config: [cameras.{name}] needs a type (one of {', '.join(sorted(CameraConfig.get_known_choices()))})")
        t = dict(t)
        kind = t.pop("type")
        try:
            cls = CameraConfig.get_choice_class(kind)
        except (KeyError, ValueError):
            raise UnknownNameError("camera type", kind, sorted(CameraConfig.get_known_choices())) from None
        try:
            out[name] = cls(**t)
        except (TypeError, ValueError) as exc:
            raise FileFormatError(f"--robot-config: [cameras.{name}]: {exc}") from None
    return out


def policy_info(policy: Path) -> dict:
    """The checkpoint's config.json (its ``type`` and ``n_action_steps``), checked."""
    cfg = Path(policy) / "config.json"
    if not cfg.is_file():
        raise InputError(f"--policy {policy} is not a lerobot checkpoint (no config.json)")
    try:
        doc = json.loads(cfg.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise FileFormatError(f"--policy {policy}: config.json is not JSON") from None
    from lerobot.async_inference.constants import SUPPORTED_POLICIES

    if doc.get("type") not in SUPPORTED_POLICIES:
        raise InputError(f"--policy {policy}: type {doc.get('type')!r}; lerobot's PolicyServer serves {', '.join(SUPPORTED_POLICIES)}")
    return doc


def run_robot_client(cfg, *, robot=None, until=None, log_path: Path | None = None, overwrite: bool = False,
                     stop_on_sigint: bool = False):
    """Run ``cfg`` (``RobotClientConfig``); ``robot``: an already connected lerobot robot (else made
    from ``cfg.robot``); ``until()``: an extra stop condition. Returns (ClientReport, profile).

    ``stop_on_sigint`` (the command line's): Ctrl-C stops the loop at its next tick instead of
    interrupting it, the arm holds, the log is closed, and then KeyboardInterrupt is raised."""
    from lerobot.async_inference.helpers import map_robot_keys_to_lerobot_features

    from racecli.io.race_log import RaceLogWriter
    from racecli.robot_client.loop import ClientRun
    from racecli.robot_client.server import PolicyServerLink
    from racecli.robots import Robot
    from racecli.robots.calibration import Calibration

    if cfg.policy is None:
        raise InputError("--policy is required: the checkpoint folder the server loads")
    info = policy_info(cfg.policy)
    profile = Robot.load(cfg.profile, margin=cfg.margin, limits_toml=cfg.limits)
    cal = (Calibration.from_toml(cfg.calibration, profile.joint_names) if cfg.calibration
           else Calibration.identity(profile.joint_names))
    own = robot is None
    if own:
        robot = make_robot(cfg.robot, cfg.robot_config)
    cal.check(profile.joint_names, list(robot.action_features))
    n_act = cfg.actions_per_chunk or int(info.get("n_action_steps") or info.get("chunk_size") or 8)
    if cfg.lookahead and cfg.lookahead >= n_act:
        raise InputError(f"--lookahead {cfg.lookahead} leaves nothing to execute of a {n_act}-action chunk")
    log = None
    link = PolicyServerLink(cfg.server, cfg.server_timeout)
    try:
        if own:
            robot.connect()
        link.start(info["type"], str(Path(cfg.policy).resolve()), map_robot_keys_to_lerobot_features(robot), n_act)
        if log_path is not None:
            log = RaceLogWriter(log_path, profile.name, profile.joint_names, overwrite=overwrite, handle_sigint=False,
                                extra_metadata={"client": "race robot-client", "method": cfg.method, "server": cfg.server,
                                                "policy": str(cfg.policy), "robot_type": cfg.robot, "fps": cfg.fps,
                                                "control_hz": cfg.control_hz, "margin": cfg.margin})
        run = ClientRun(cfg, robot, link, profile, cal, log, until=until)
        interrupted = []
        previous = None
        if stop_on_sigint and threading.current_thread() is threading.main_thread():
            def on_sigint(signum, frame):
                interrupted.append(signum)
                run.stop()

            previous = signal.signal(signal.SIGINT, on_sigint)
        try:
            report = run.run()
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            if log is not None:
                log.close()
        if interrupted:
            raise KeyboardInterrupt
    finally:
        link.close()
        if own and robot.is_connected:
            robot.disconnect()
    return report, profile
