"""Find and check the report's inputs: eval results.json, retime-log and eval-log JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from racecli.errors import FileFormatError, InputError

SUPPORTED_SCHEMA = 1
KINDS = ("eval_sim", "retime_log", "eval_log")


@dataclass
class ReportInputs:
    eval_sim: list = field(default_factory=list)  # (path, doc)
    retime_log: list = field(default_factory=list)
    eval_log: list = field(default_factory=list)

    def empty(self) -> bool:
        return not (self.eval_sim or self.retime_log or self.eval_log)

    def paths(self) -> list[str]:
        return [str(p) for k in KINDS for p, _ in getattr(self, k)]


def classify(doc: dict) -> str | None:
    if not isinstance(doc, dict):
        return None
    if "points" in doc and doc.get("kind", "race.eval.sim") == "race.eval.sim":
        return "eval_sim"
    if "settings" in doc and "log_kind" in doc:
        return "retime_log"
    if "metrics" in doc and isinstance(doc["metrics"], dict) and "joint_error" in doc["metrics"]:
        return "eval_log"
    return None


def _load(path: Path, inputs: ReportInputs, explicit: bool) -> None:
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"report input not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        if explicit:
            raise FileFormatError(f"{path} is not valid JSON: {exc}") from None
        return
    kind = classify(doc)
    if kind is None:
        if explicit:
            raise FileFormatError(f"{path}: not a race results file (expected eval results.json, retime-log or eval-log JSON)")
        return
    sv = doc.get("schema_version")
    if sv != SUPPORTED_SCHEMA:
        raise FileFormatError(f"{path}: schema_version {sv!r} is not supported (this race reads schema_version {SUPPORTED_SCHEMA})")
    getattr(inputs, kind).append((path, doc))


def collect(paths) -> ReportInputs:
    inputs = ReportInputs()
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files = sorted(p.glob("*.json"))
            for f in files:
                _load(f, inputs, explicit=f.name == "results.json")
        elif p.exists():
            _load(p, inputs, explicit=True)
        else:
            raise InputError(f"report input not found: {p}")
    if inputs.empty():
        raise InputError(
            f"no race results in {', '.join(str(p) for p in paths)}: expected results.json (race eval sim), "
            "or JSON saved from `race retime-log --json` / `race eval log --json`"
        )
    return inputs
