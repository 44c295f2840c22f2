"""`RobotClientConfig`: the settings of `race robot-client`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from racecli.config import at_least, in_range, option, optional, positive, validate


def _address(v) -> str | None:
    host, sep, port = str(v).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "HOST:PORT (e.g. 127.0.0.1:8080)"
    return None


def _method(v) -> str | None:
    from racecli.runtime import METHODS, parse_method

    try:
        name, _ = parse_method(v)
    except Exception:
        return f"one of {', '.join(METHODS)} (baselines as NAME@k)"
    if name in ("action-ff-async", "action-ff-inpaint", "state-ff-async", "sail"):
        return "race, race-async, state-ff@k or action-ff@k"
    return None


@dataclass(frozen=True)
class RobotClientConfig:
    """race's executors on a lerobot robot, chunks from lerobot's PolicyServer."""

    robot: str = option("race_sim_so101", "lerobot robot type (lerobot's own or a plugin's, e.g. so101_follower).")
    robot_config: Path | None = option(None, "TOML of the robot config's fields (e.g. port, id, seed).")
    server: str = option("127.0.0.1:8080", "Address of lerobot's PolicyServer.", check=_address)
    policy: Path | None = option(None, "The policy checkpoint the server loads (a lerobot pretrained_model folder).")
    method: str = option("race-async", "Executor: race-async, race, state-ff@k or action-ff@k.", check=_method)
    duration: float = option(30.0, "Seconds to run, then hold position.", unit="s", check=positive)
    profile: str = option("so101", "Robot profile the chunks are planned and checked with (see `race robots`).")
    limits: Path | None = option(None, "Limits TOML overriding the profile's (velocity, acceleration, effort, lower, upper).")
    margin: float = option(0.9, "Planner limits = the profile's limits x margin.", check=in_range(0.0, 1.0, lo_open=True))
    calibration: Path | None = option(None, "Calibration TOML (features to the profile's joints); default: identity.")
    servo_kp: float = option(0.0, "Stiffness of the robot's position servos (N m/rad): goals carry gravity, velocity and acceleration feed-forward so the arm tracks the plan (0: goals are the plan's positions).",
                             check=in_range(0.0, 1e6))
    servo_kv: float = option(0.0, "Damping of the robot's position servos (N m s/rad), with --servo-kp.", check=in_range(0.0, 1e6))
    torque_guard: bool = option(True, "With --servo-kp: hold each goal so close to the measured position that the servo's torque, kp (goal - q) - kv qd, stays within the profile's effort limit over the next control period (a certified plan the arm lags behind cannot make the servo push harder).")
    control_hz: float = option(100.0, "Rate of the control loop (setpoints sent to the robot).", unit="Hz",
                               check=in_range(1.0, 1000.0))
    fps: float = option(30.0, "The policy's rate (its dataset's fps): waypoints are 1/fps apart.", unit="Hz",
                        check=in_range(1.0, 500.0))
    n_samples: int = option(1, "Best-of-N: chunks asked of the server per observation (race methods).",
                            check=at_least(1, 64))
    smoothing: float = option(0.0, "Denoising strength applied to each chunk before it is retimed (race methods).",
                              check=in_range(0.0, 1e6))
    lookahead: int = option(0, "Predicted states after the executed part that race plans through.", check=at_least(0, 256))
    actions_per_chunk: int = option(0, "Actions the server returns per chunk (0: the policy's n_action_steps; the last --lookahead of them are planned through, not executed).",
                                    check=at_least(0, 1024))
    end_at_rest: bool = option(False, "race methods: every plan ends at rest at its last (look-ahead) waypoint, so an arm whose next chunk does not come stops within its limits instead of holding from full speed.")
    spare_waypoints: int | None = option(None, "race-async: ask for the next chunk once the running one has the largest recent inference latency plus this many waypoints to go (the paper's real-world scheduling); unset: as soon as the last chunk arrived.",
                                         check=optional(at_least(0, 256)))
    task: str = option("", "Task text sent with each observation (language-conditioned policies).")
    realtime_priority: int = option(0, "Run the control loop's thread under Linux SCHED_FIFO at this priority (1-99) so that a busy machine does not make it miss ticks; needs root, CAP_SYS_NICE or an rtprio limit (0: the normal scheduler).",
                                    check=at_least(0, 99))
    server_timeout: float = option(10.0, "Seconds to wait for the server before it counts as lost.", unit="s",
                                   check=positive)

    def __post_init__(self):
        validate(self)
