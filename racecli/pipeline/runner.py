"""Parse, validate and run a pipeline TOML."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

from racecli.config import check_value_type, flag_of, stage_types
from racecli.errors import FileFormatError, InputError, RaceError, UnknownNameError
from racecli.io.toml_file import read_toml
from racecli.pipeline.stages import STAGE_TYPES, config_of

STAMP_DIR = ".race-stages"
STAGE_KEYS = {"name", "type", "out", "in"}


@dataclass
class Stage:
    name: str
    type: str
    inputs: dict  # key -> path or list of paths (resolved)
    out: Path
    options: dict  # the table's options with the defaults (what the skip check hashes)
    config: object  # the command config they make, with the stage's inputs (what runs)


@dataclass
class Pipeline:
    path: Path
    name: str
    out_dir: Path
    stages: list = field(default_factory=list)


STAGE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]{0,63}$")


def _type_name(v) -> str:
    return {str: "a string", bool: "true/false", int: "an integer", float: "a number", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _relative_inside(where: str, key: str, value, base: Path) -> Path:
    """``base / value`` for a relative path that stays inside ``base`` (symlinks resolved)."""
    if not isinstance(value, str) or not value.strip():
        raise FileFormatError(f"{where}: {key} must be a non-empty relative path string; found {_type_name(value)} {value!r}")
    if Path(value).is_absolute():
        raise FileFormatError(f"{where}: {key} must be a path relative to {base}; found the absolute path {value!r}")
    p = base / value
    rb, rp = base.resolve(), p.resolve()
    if rp == rb or rb not in rp.parents:
        raise FileFormatError(f"{where}: {key} {value!r} resolves outside {base}; outputs stay inside it")
    return p


def _resolve(value, produced: dict, root: Path, where: str, many: bool):
    if isinstance(value, list):
        if not many:
            raise FileFormatError(f"{where}: this input takes one path or '@stage'; found a list {value!r}")
        if not value:
            raise FileFormatError(f"{where}: the list of inputs is empty")
        return [_resolve(v, produced, root, where, False) for v in value]
    if not isinstance(value, str) or not value:
        raise FileFormatError(f"{where}: inputs must be paths or '@stage' references; found {_type_name(value)} {value!r}")
    if value.startswith("@"):
        ref = value[1:]
        if ref not in produced:
            raise FileFormatError(f"{where}: '{value}' names no earlier stage; earlier stages: {', '.join(produced) or 'none'}")
        return produced[ref]
    p = (root / value) if not Path(value).is_absolute() else Path(value)
    if not p.exists():
        raise InputError(f"{where}: input {value} does not exist")
    return p


def _paths(v) -> list[Path]:
    return [Path(x) for x in (v if isinstance(v, list) else [v])]


def load_pipeline(path: str | Path, root: str | Path | None = None) -> Pipeline:
    path = Path(path)
    root = Path(root) if root is not None else Path.cwd()
    doc = read_toml(path, "pipeline file")
    unknown_top = [k for k in doc if k not in ("pipeline", "stage")]
    if unknown_top:
        raise FileFormatError(f"{path}: unknown top-level keys {unknown_top}; expected [pipeline] and [[stage]]")
    meta = doc.get("pipeline", {})
    if not isinstance(meta, dict):
        raise FileFormatError(f"{path}: 'pipeline' must be a table ([pipeline]); found {_type_name(meta)}")
    bad_meta = [k for k in meta if k not in ("name", "out_dir")]
    if bad_meta:
        raise FileFormatError(f"{path}: unknown [pipeline] keys {bad_meta}; valid: name, out_dir")
    name = meta.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise FileFormatError(f"{path}: [pipeline] name must be a non-empty string; found {_type_name(name)} {name!r}")
    out_dir = _relative_inside(f"{path}: [pipeline]", "out_dir", meta.get("out_dir", f"out/{path.stem}"), root)
    pipe = Pipeline(path, name, out_dir)
    produced: dict[str, Path] = {}
    stages = doc.get("stage", [])
    if not isinstance(stages, list) or not all(isinstance(st, dict) for st in stages):
        raise FileFormatError(f"{path}: stages must be [[stage]] tables; found {_type_name(stages)}")
    if not stages:
        raise FileFormatError(f"{path}: no [[stage]] entries; a pipeline needs at least one stage")
    file_inputs: list[tuple[str, Path]] = []
    for k, st in enumerate(stages):
        where = f"{path}: stage {k + 1}"
        if "type" not in st or "name" not in st or "out" not in st:
            raise FileFormatError(f"{where}: every stage needs name, type and out; found {', '.join(st) or 'nothing'}")
        name, typ = st["name"], st["type"]
        if not isinstance(name, str) or not STAGE_NAME.match(name):
            raise FileFormatError(f"{where}: name must be an identifier (letters, digits, _ and -, not starting with a digit); "
                                  f"found {name!r}")
        where = f"{path}: stage {name!r}"
        if name in produced:
            raise FileFormatError(f"{where}: duplicate stage name")
        if not isinstance(typ, str) or typ not in STAGE_TYPES:
            raise UnknownNameError("stage type", str(typ), STAGE_TYPES)
        spec = STAGE_TYPES[typ]
        ins = st.get("in", {})
        if not isinstance(ins, dict):
            raise FileFormatError(f"{where}: 'in' must be a table of named inputs ({', '.join(spec.inputs) or 'none'})")
        missing = [i for i in spec.inputs if i not in ins]
        extra = [i for i in ins if i not in spec.inputs and i not in spec.optional]
        if missing or extra:
            raise FileFormatError(f"{where}: inputs must be {list(spec.inputs)} (optional {list(spec.optional)}); missing {missing}, unknown {extra}")
        opts = {k: v for k, v in st.items() if k not in STAGE_KEYS}
        defaults = spec.options
        unknown = [k for k in opts if k not in defaults]
        if unknown:
            raise FileFormatError(f"{where}: unknown keys {unknown}; valid keys: {', '.join(sorted(STAGE_KEYS | set(defaults)))}")
        inputs = {key: _resolve(v, produced, root, f"{where}: input {key!r}", key in spec.many) for key, v in ins.items()}
        try:
            types = stage_types(spec.config)
            opts = {k: check_value_type(where, k, v, types[k]) for k, v in opts.items()}
            options = {**defaults, **opts}
            config = config_of(spec, inputs, options)  # every value checked by the command's own config
        except RaceError as exc:
            msg = str(exc)
            for f in sorted(dataclasses.fields(spec.config), key=lambda f: -len(flag_of(f))):
                msg = msg.replace(flag_of(f), f.name)  # a stage table names its keys, not the command's --flags
            raise FileFormatError(msg if msg.startswith(str(path)) else f"{where}: {msg}") from None
        for key, v in ins.items():
            for raw, p in zip(v if isinstance(v, list) else [v], _paths(inputs[key])):
                if isinstance(raw, str) and not raw.startswith("@"):
                    file_inputs.append((f"{where}: input {key!r}", p))
        out = _relative_inside(where, "out", st["out"], pipe.out_dir)
        if (out.resolve() / "x").is_relative_to((pipe.out_dir / STAMP_DIR).resolve()):
            raise FileFormatError(f"{where}: out {st['out']!r} lies in race's stage records ({STAMP_DIR}/)")
        for other, o in produced.items():
            a, b = out.resolve(), o.resolve()
            if a == b or a in b.parents or b in a.parents:
                raise FileFormatError(f"{where}: out {st['out']!r} collides with the output of stage {other!r} ({o}); "
                                      "every stage writes its own output")
        pipe.stages.append(Stage(name, typ, inputs, out, options, config))
        produced[name] = out
    from racecli.io.atomic import check_not_input

    for where, p in file_inputs:
        check_not_input(pipe.out_dir, [p], what=f"{where}: pipeline out_dir")
    return pipe


def _hash_path(p: Path, h) -> None:
    if p.is_dir():
        for f in sorted(x for x in p.rglob("*") if x.is_file()):
            h.update(f.relative_to(p).as_posix().encode())
            h.update(hashlib.sha256(f.read_bytes()).digest())
    elif p.exists():
        from racecli.io.atomic import sha256_file

        h.update(sha256_file(p).encode())


def stage_key(stage: Stage) -> str:
    from racecli import __version__

    h = hashlib.sha256()
    h.update(json.dumps({"type": stage.type, "options": stage.options, "race": __version__}, sort_keys=True).encode())
    for key in sorted(stage.inputs):
        paths = stage.inputs[key] if isinstance(stage.inputs[key], list) else [stage.inputs[key]]
        for p in paths:
            h.update(key.encode())
            _hash_path(Path(p), h)
    return h.hexdigest()


def _stamp_path(pipe: Pipeline, stage: Stage) -> Path:
    return pipe.out_dir / STAMP_DIR / f"{stage.name}.json"


def output_key(p: Path) -> str | None:
    """A digest of a stage's output as it lies on disk (None when it is missing)."""
    if not (p.exists() or p.is_symlink()):
        return None
    h = hashlib.sha256()
    _hash_path(p, h)
    return h.hexdigest()


def _started_path(pipe: Pipeline, stage: Stage) -> Path:
    """Written when a stage starts and removed when it finishes: its key says what an interrupted run
    was doing, so that a resumable stage goes on only with the same inputs and options."""
    return pipe.out_dir / STAMP_DIR / f"{stage.name}.started.json"


def _stamp(pipe: Pipeline, stage: Stage, started: bool = False) -> dict:
    f = _started_path(pipe, stage) if started else _stamp_path(pipe, stage)
    try:
        doc = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return doc if isinstance(doc, dict) else {}


RESUMES = "run (resumes where it was interrupted)"


def plan(pipe: Pipeline, force: set[str]) -> list[tuple[Stage, str]]:
    """(stage, 'run' | 'skip' | 'run (forced)' | 'run (...)'): a stage is skipped only when its
    inputs, options and race version are those it last ran with and its output is still the one it
    wrote (a damaged, replaced or deleted output runs the stage again). A resumable stage that was
    interrupted with the inputs and options it has now goes on from its kept work (RESUMES)."""
    return [(st, why) for st, why, _ in _plan(pipe, force)]


def _plan(pipe: Pipeline, force: set[str]) -> list[tuple[Stage, str, str | None]]:
    """``plan`` with each stage's key where it was computed (its inputs hashed; None where a stage
    run before it rebuilds one of them, or nothing needed it)."""
    out, rerun = [], set()
    for st in pipe.stages:
        depends = any(p in {s.out for s in pipe.stages if s.name in rerun} for v in st.inputs.values() for p in _paths(v))
        stamp = _stamp(pipe, st)
        have_inputs = all(p.exists() for v in st.inputs.values() for p in _paths(v))
        started = _stamp(pipe, st, started=True) if STAGE_TYPES[st.type].resumable else {}
        key = stage_key(st) if have_inputs and not depends and (stamp or started) else None
        if st.name in force:
            why = "run (forced)"
        elif depends:
            why = "run (an input is rebuilt first)"
        elif key is not None and started.get("key") == key:
            why = RESUMES
        elif not stamp:
            why = "run"
        elif not have_inputs or stamp.get("key") != key:
            why = "run (inputs or options changed)"
        elif stamp.get("output") is None or stamp.get("output") != output_key(st.out):
            why = "run (output missing or changed)"
        else:
            why = "skip"
        if why != "skip":
            rerun.add(st.name)
        out.append((st, why, key))
    return out


def run_pipeline(pipe: Pipeline, force: set[str] | None = None, on_stage=None) -> list[dict]:
    from racecli import interrupts
    from racecli.io.atomic import write_text_atomic

    force = set(force or ())
    unknown = force - {s.name for s in pipe.stages}
    if unknown:
        raise UnknownNameError("stage", sorted(unknown)[0], [s.name for s in pipe.stages])
    if pipe.out_dir.exists() and not pipe.out_dir.is_dir():
        raise InputError(f"pipeline out_dir {pipe.out_dir} is a file; expected a folder")
    pipe.out_dir.mkdir(parents=True, exist_ok=True)
    (pipe.out_dir / STAMP_DIR).mkdir(exist_ok=True)
    results = []
    for st, why, planned_key in _plan(pipe, force):
        interrupts.check()
        if on_stage:
            on_stage(st, why)
        if why == "skip":
            results.append({"stage": st.name, "status": "skipped", "out": str(st.out)})
            continue
        t0 = time.perf_counter()
        key = planned_key if planned_key is not None else stage_key(st)  # (inputs hashed once: a policy, a dataset)
        _stamp_path(pipe, st).unlink(missing_ok=True)  # (no record of a finished run while this one is under way)
        write_text_atomic(_started_path(pipe, st), json.dumps({"key": key}), overwrite=True)
        summary = STAGE_TYPES[st.type].run(st.inputs, st.out, st.config, resume=why == RESUMES)
        el = time.perf_counter() - t0
        write_text_atomic(_stamp_path(pipe, st), json.dumps({"key": key, "output": output_key(st.out), "seconds": el,
                                                            "summary": summary}, default=str, indent=1), overwrite=True)
        _started_path(pipe, st).unlink(missing_ok=True)
        results.append({"stage": st.name, "status": "ran", "seconds": round(el, 2), "out": str(st.out)})
    return results
