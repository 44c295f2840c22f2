"""`DemosConfig`: the settings of `race demos generate` and of the `demos` pipeline stage."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import at_least, option, validate


@dataclass(frozen=True)
class DemosConfig:
    """Scripted closed-loop demonstrations in robosuite (Panda, OSC_POSE deltas at 20 Hz)."""

    task: str = option("Lift", "Task with a scripted demonstrator: Lift|Stack.", choices="racecli.sim.scripted:SCRIPTS",
                       kind="task with a scripted demonstrator")
    n: int = option(50, "Successful demonstrations to keep.", check=at_least(1, 100_000))
    seed: int = option(0, "Seed of the first attempt's initial state.")

    def __post_init__(self):
        validate(self)
