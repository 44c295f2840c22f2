"""`ReportConfig`: the settings of `race report` and of the `report` pipeline stage."""

from __future__ import annotations

from dataclasses import dataclass

from racecli.config import option, validate


@dataclass(frozen=True)
class ReportConfig:
    """A self-contained HTML report with the paper's figures."""

    title: str = option("race report", "The report's title.")

    def __post_init__(self):
        validate(self)
