"""`EvalConfig`: every setting of `race eval sim`, the `eval_sim` pipeline stage and its jobs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from racecli.config import at_least, in_range, non_negative, option, optional, validate

TASKS = "racecli.sim.robosuite_env:TASKS"
OBJECTIVES = "racecli.core.search:OBJECTIVES"
BACKENDS = "racecli.parallel:BACKENDS"


def _methods(v) -> str | None:
    if not v:
        return "at least one method, e.g. state-ff@1,race"
    if len(set(v)) != len(v):
        return f"a list of methods without repeats (a method is listed twice: {', '.join(v)})"
    from racecli.runtime.executors import parse_method

    for m in v:
        parse_method(m)  # names the bad method and the valid ones
    return None


@dataclass(frozen=True)
class EvalConfig:
    """Simulated rollouts of RACE and the baselines from the same seeded initial states."""

    policy: Path | None = option(None, "State-target policy (race finetune --target state).", stage=False)
    command_policy: Path | None = option(None, "Command-target policy, for action-ff methods.", stage=False)
    dataset: Path | None = option(None, "Demonstrations (HDF5) for SOD; default: the policy's training data.", stage=False)
    demo_duration: float | None = option(None, "The demonstrations' mean duration to their first success, for SOD, "
                                         "instead of measuring it on --dataset (a results README gives it).", unit="s",
                                         check=optional(in_range(0.0, 3600.0, lo_open=True)))
    task: str = option("Lift", "robosuite task.", choices=TASKS, kind="task")
    methods: tuple[str, ...] = option(("state-ff@1", "state-ff@2", "race"),
                                      "Comma-separated: action-ff@k, state-ff@k, action-ff-async@k, action-ff-inpaint@k, state-ff-async@k, "
                                      "sail@k, race, race-async.", check=_methods)
    episodes: int = option(50, "Episodes per method.", check=at_least(1))
    delay: float = option(0.0, "Inference delay.", unit="s of simulation", check=in_range(0.0, 10.0))
    seed: int = option(0, "Seed of the initial states (episode k uses seed*100003 + k).")
    workers: int = option(1, "Episodes run at once (processes or Ray tasks).", check=at_least(1))
    n_candidates: int = option(8, "Best-of-N samples for the race methods.", check=at_least(1, 1024))
    tts: bool = option(True, "Test-time search (Best-of-N); --no-tts: the ablation without it.")
    topp: bool = option(True, "Retiming; --no-topp: the ablation at the nominal rate.")
    horizon: float = option(10.0, "Episode time limit.", unit="s", check=in_range(0.0, 3600.0, lo_open=True))
    margin: float | None = option(None, "Safety margin of the planner's limits (default 0.9).",
                                  check=optional(in_range(0.0, 1.0, lo_open=True)))
    limits: Path | None = option(None, "Limits TOML overriding the robosuite_panda profile's.")
    tts_objective: str = option("smoothness", "Best-of-N ranking: smoothness (eq. 2), controllability (K0 size), "
                                "duration (retimed).", choices=OBJECTIVES, kind="objective")
    lookahead: int = option(0, "race: also retime the next M predicted states of the policy's horizon and hand over "
                            "at the chunk's last waypoint (0: the paper's per-chunk plan).", unit="waypoints",
                            check=at_least(0))
    smoothing: float = option(0.0, "race: denoise each sampled chunk with this strength before ranking and "
                              "retiming (0: off, the paper; 1-3 typical).", check=non_negative)
    backend: str = option("local", "Where episodes run: local (process pool) or ray.", choices=BACKENDS, kind="backend")
    address: str | None = option(None, "Ray cluster: auto or HOST:PORT (default: start a local Ray).")
    logs: bool = option(True, "Write an MCAP log per episode (--no-logs: none).")
    video: int = option(0, "Record the first K episodes of each method (WebM under videos/; MuJoCo offscreen, "
                        "EGL when headless); the report shows them side by side.", check=at_least(0))
    robot: str = option("robosuite_panda", "The planner's robot profile (the simulated Panda).", cli=False)

    def __post_init__(self):
        object.__setattr__(self, "methods", tuple(self.methods))
        for name in ("policy", "command_policy", "dataset", "limits"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, Path):
                object.__setattr__(self, name, Path(v))
        validate(self)
        from racecli.errors import InputError

        if self.address is not None and self.backend != "ray":
            raise InputError("--address is for --backend ray")
        if self.video > self.episodes:
            raise InputError(f"--video {self.video} records more episodes than --episodes {self.episodes} runs")
        if any(m.startswith("action-ff") for m in self.methods) and self.command_policy is None:
            raise InputError("action-ff methods need --command-policy (a policy trained with --target command)")
        if any(not m.startswith("action-ff") for m in self.methods) and self.policy is None:
            raise InputError("state-ff and race methods need --policy (a policy trained with --target state)")

    @property
    def pool(self):
        """Where the jobs run (``parallel.WorkerPool``)."""
        from racecli.parallel import WorkerPool

        return WorkerPool(self.backend, self.workers, self.address)

    def recorded(self) -> dict:
        """The settings as results.json and run.json record them (their names since schema 1)."""
        return {"methods": list(self.methods), "episodes": self.episodes, "delay": self.delay, "seed": self.seed,
                "n_candidates": self.n_candidates, "horizon_s": self.horizon, "use_tts": self.tts,
                "use_topp": self.topp, "tts_objective": self.tts_objective, "lookahead": self.lookahead,
                "smoothing": self.smoothing, "robot": self.robot, "margin": self.margin,
                "limits": str(self.limits) if self.limits else None, "video": self.video}
