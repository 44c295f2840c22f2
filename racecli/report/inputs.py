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


NUM, OPT_NUM, STR, LIST, DICT = "a number", "a number or null", "a string", "a list", "an object"
# what the report reads of each kind: list field -> {key: type} of its items; top-level fields
SHAPES = {
    "eval_sim": ({"demo_duration": OPT_NUM}, "points",
                 {"method": STR, "rate": NUM, "sr": NUM, "sr_se": OPT_NUM, "sod": OPT_NUM, "delay": OPT_NUM,
                  "joint_error": OPT_NUM, "fallback_rate": OPT_NUM, "episodes": OPT_NUM}),
    "retime_log": ({}, "settings",
                   {"setting": STR, "chunks": NUM, "ok": NUM, "fallback": NUM, "nominal_total_s": NUM,
                    "retimed_total_s": NUM, "total_speedup": OPT_NUM, "fallback_reasons": DICT}),
    "eval_log": ({"metrics": DICT}, None, {}),
}


def _is(v, kind) -> bool:
    num = isinstance(v, (int, float)) and not isinstance(v, bool)
    return {NUM: num, OPT_NUM: v is None or num, STR: isinstance(v, str), LIST: isinstance(v, list),
            DICT: isinstance(v, dict)}[kind]


def check_shape(path: Path, kind: str, doc: dict) -> None:
    """The fields the report reads have the types it expects (a clear error instead of a crash)."""
    top, list_key, item = SHAPES[kind]
    for key, want in top.items():
        if (key in doc or want != OPT_NUM) and not _is(doc.get(key), want):
            raise FileFormatError(f"{path}: {key} must be {want}; found {json.dumps(doc.get(key))[:40]}")
    if list_key is None:
        return
    items = doc.get(list_key)
    if not isinstance(items, list):
        raise FileFormatError(f"{path}: {list_key} must be a list; found {json.dumps(items)[:40]}")
    for k, it in enumerate(items):
        if not isinstance(it, dict):
            raise FileFormatError(f"{path}: {list_key}[{k}] must be an object; found {json.dumps(it)[:40]}")
        for key, want in item.items():
            if (key in it or want not in (OPT_NUM,)) and not _is(it.get(key), want):
                raise FileFormatError(f"{path}: {list_key}[{k}].{key} must be {want}; found {json.dumps(it.get(key))[:40]}")


def _load(path: Path, inputs: ReportInputs, explicit: bool) -> None:
    if path.is_dir():
        raise InputError(f"report input {path} is a folder named like a JSON file; give the file or its run folder")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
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
    check_shape(path, kind, doc)
    getattr(inputs, kind).append((path, doc))


def collect(paths) -> ReportInputs:
    inputs = ReportInputs()
    for p in paths:
        p = Path(p)
        if p.is_dir() and p.suffix != ".json":
            files = sorted(f for f in p.glob("*.json") if f.is_file())
            for f in files:
                _load(f, inputs, explicit=f.name == "results.json")
        elif p.exists():
            _load(p, inputs, explicit=True)  # (a folder named *.json is refused there)
        else:
            raise InputError(f"report input not found: {p}")
    if inputs.empty():
        raise InputError(
            f"no race results in {', '.join(str(p) for p in paths)}: expected results.json (race eval sim), "
            "or JSON saved from `race retime-log --json` / `race eval log --json`"
        )
    return inputs
