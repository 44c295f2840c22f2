"""Parse, validate and run a pipeline TOML."""

from __future__ import annotations

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from racecli.errors import FileFormatError, InputError, UnknownNameError
from racecli.pipeline.stages import STAGE_TYPES

STAMP_DIR = ".race-stages"
STAGE_KEYS = {"name", "type", "out", "in"}


@dataclass
class Stage:
    name: str
    type: str
    inputs: dict  # key -> path or list of paths (resolved)
    out: Path
    options: dict


@dataclass
class Pipeline:
    path: Path
    name: str
    out_dir: Path
    stages: list = field(default_factory=list)


def _resolve(value, produced: dict, root: Path, where: str):
    if isinstance(value, list):
        return [_resolve(v, produced, root, where) for v in value]
    if not isinstance(value, str):
        raise FileFormatError(f"{where}: inputs must be paths or '@stage' references; found {value!r}")
    if value.startswith("@"):
        ref = value[1:]
        if ref not in produced:
            raise FileFormatError(f"{where}: '{value}' names no earlier stage; earlier stages: {', '.join(produced) or 'none'}")
        return produced[ref]
    p = (root / value) if not Path(value).is_absolute() else Path(value)
    if not p.exists():
        raise InputError(f"{where}: input {value} does not exist")
    return p


def load_pipeline(path: str | Path, root: str | Path | None = None) -> Pipeline:
    path = Path(path)
    root = Path(root) if root is not None else Path.cwd()
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"pipeline file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{path} is not valid TOML: {exc}") from None
    unknown_top = [k for k in doc if k not in ("pipeline", "stage")]
    if unknown_top:
        raise FileFormatError(f"{path}: unknown top-level keys {unknown_top}; expected [pipeline] and [[stage]]")
    meta = doc.get("pipeline", {})
    bad_meta = [k for k in meta if k not in ("name", "out_dir")]
    if bad_meta:
        raise FileFormatError(f"{path}: unknown [pipeline] keys {bad_meta}; valid: name, out_dir")
    pipe = Pipeline(path, meta.get("name", path.stem), root / meta.get("out_dir", f"out/{path.stem}"))
    produced: dict[str, Path] = {}
    stages = doc.get("stage", [])
    if not stages:
        raise FileFormatError(f"{path}: no [[stage]] entries")
    for k, st in enumerate(stages):
        where = f"{path}: stage {k + 1}"
        if "type" not in st or "name" not in st or "out" not in st:
            raise FileFormatError(f"{where}: every stage needs name, type and out; found {', '.join(st) or 'nothing'}")
        name, typ = st["name"], st["type"]
        where = f"{path}: stage {name!r}"
        if name in produced:
            raise FileFormatError(f"{where}: duplicate stage name")
        if typ not in STAGE_TYPES:
            raise UnknownNameError("stage type", typ, STAGE_TYPES)
        spec = STAGE_TYPES[typ]
        ins = st.get("in", {})
        if not isinstance(ins, dict):
            raise FileFormatError(f"{where}: 'in' must be a table of named inputs ({', '.join(spec.inputs) or 'none'})")
        missing = [i for i in spec.inputs if i not in ins]
        extra = [i for i in ins if i not in spec.inputs and i not in spec.optional]
        if missing or extra:
            raise FileFormatError(f"{where}: inputs must be {list(spec.inputs)} (optional {list(spec.optional)}); missing {missing}, unknown {extra}")
        opts = {k: v for k, v in st.items() if k not in STAGE_KEYS}
        unknown = [k for k in opts if k not in spec.options]
        if unknown:
            raise FileFormatError(f"{where}: unknown keys {unknown}; valid keys: {', '.join(sorted(STAGE_KEYS | set(spec.options)))}")
        options = {**spec.options, **opts}
        inputs = {key: _resolve(v, produced, root, where) for key, v in ins.items()}
        out = pipe.out_dir / st["out"]
        pipe.stages.append(Stage(name, typ, inputs, out, options))
        produced[name] = out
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


def plan(pipe: Pipeline, force: set[str]) -> list[tuple[Stage, str]]:
    """(stage, 'run' | 'skip' | 'run (forced)' | 'run (inputs from an earlier stage that reruns)')."""
    out, rerun = [], set()
    for st in pipe.stages:
        stamp = _stamp_path(pipe, st)
        depends = any(
            Path(p) in {s.out for s in pipe.stages if s.name in rerun}
            for v in st.inputs.values() for p in (v if isinstance(v, list) else [v])
        )
        if st.name in force:
            why = "run (forced)"
        elif depends:
            why = "run (an input is rebuilt first)"
        elif stamp.is_file() and st.out.exists() and all(Path(p).exists() for v in st.inputs.values() for p in (v if isinstance(v, list) else [v])) \
                and json.loads(stamp.read_text()).get("key") == stage_key(st):
            why = "skip"
        else:
            why = "run"
        if why != "skip":
            rerun.add(st.name)
        out.append((st, why))
    return out


def run_pipeline(pipe: Pipeline, force: set[str] | None = None, on_stage=None) -> list[dict]:
    force = set(force or ())
    unknown = force - {s.name for s in pipe.stages}
    if unknown:
        raise UnknownNameError("stage", sorted(unknown)[0], [s.name for s in pipe.stages])
    pipe.out_dir.mkdir(parents=True, exist_ok=True)
    (pipe.out_dir / STAMP_DIR).mkdir(exist_ok=True)
    results = []
    for st, why in plan(pipe, force):
        if on_stage:
            on_stage(st, why)
        if why == "skip":
            results.append({"stage": st.name, "status": "skipped", "out": str(st.out)})
            continue
        t0 = time.perf_counter()
        summary = STAGE_TYPES[st.type].run(st.inputs, st.out, st.options)
        el = time.perf_counter() - t0
        from racecli.io.atomic import write_text_atomic

        write_text_atomic(_stamp_path(pipe, st), json.dumps({"key": stage_key(st), "seconds": el, "summary": summary},
                                                           default=str, indent=1), overwrite=True)
        results.append({"stage": st.name, "status": "ran", "seconds": round(el, 2), "out": str(st.out)})
    return results
