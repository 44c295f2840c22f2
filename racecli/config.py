"""Typed, validated command configurations: one frozen dataclass per command is the single home of
each option's type, default, unit, help text and check.

A field is declared with :func:`option`; ``validate(cfg)`` (called from ``__post_init__``) checks
every field and raises an :class:`~racecli.errors.InputError` naming the option; the `race`
command's options (:func:`cli_parameters`), the pipeline stage tables (:func:`stage_defaults`) and
the parallel jobs (which carry the config itself) are all built from it.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Callable
from typing import Any

from racecli.errors import InputError, UnknownNameError

_META = "race"


META_KEYS = {"flag": None, "unit": None, "check": None, "choices": None, "kind": None, "cli": True, "stage": True}


def option(default: Any, help: str, **meta: Any) -> Any:
    """A config field with its help text and, optionally: ``flag`` (default ``--field-name``; a
    tuple for aliases), ``unit``, ``check`` (``check(value)`` returns what was expected, a phrase,
    when the value is bad), ``choices`` (the valid values, or a "module:NAME" reference) named in
    errors as ``kind``, and ``cli`` / ``stage`` (whether the `race` command / a pipeline stage
    table sets it; both by default)."""
    unknown = set(meta) - set(META_KEYS)
    if unknown:
        raise TypeError(f"option() got unknown keys {sorted(unknown)}; valid: {', '.join(META_KEYS)}")
    meta = {**META_KEYS, **meta, "help": help}
    if isinstance(default, (list, dict, set)):
        raise TypeError("config defaults must be immutable (use a tuple)")
    return dataclasses.field(default=default, metadata={_META: meta})


def meta(f: dataclasses.Field) -> dict:
    return f.metadata.get(_META, {})


def choices_of(f: dataclasses.Field):
    """The field's valid values; a "module:NAME" reference is imported when first needed (so that
    building the CLI imports no numeric package)."""
    c = meta(f).get("choices")
    if isinstance(c, str):
        import importlib

        module, _, name = c.partition(":")
        c = getattr(importlib.import_module(module), name)
    return c


def flags_of(f: dataclasses.Field) -> tuple[str, ...]:
    flag = meta(f).get("flag") or "--" + f.name.replace("_", "-")
    return tuple(flag) if isinstance(flag, tuple) else (flag,)


def flag_of(f: dataclasses.Field) -> str:
    return flags_of(f)[0]


# ------------------------------------------------------------------------------ field checks
def positive(v) -> str | None:
    return None if _num(v) and v > 0 and math.isfinite(v) else "a positive finite number"


def non_negative(v) -> str | None:
    return None if _num(v) and v >= 0 and math.isfinite(v) else "a finite number >= 0"


def in_range(lo: float, hi: float, lo_open: bool = False) -> Callable:
    def check(v):
        ok = _num(v) and math.isfinite(v) and (lo < v if lo_open else lo <= v) and v <= hi
        return None if ok else f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]"

    return check


def at_least(lo: int, hi: int | None = None) -> Callable:
    def check(v):
        ok = isinstance(v, int) and not isinstance(v, bool) and v >= lo and (hi is None or v <= hi)
        return None if ok else (f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]")

    return check


def optional(check: Callable) -> Callable:
    def opt(v):
        return None if v is None else check(v)

    return opt


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def validate(cfg) -> None:
    """Check every field of ``cfg`` (its ``choices`` and ``check``); the error names the option."""
    for f in dataclasses.fields(cfg):
        m = meta(f)
        v = getattr(cfg, f.name)
        choices = choices_of(f)
        if choices is not None and v not in choices:
            raise UnknownNameError(m.get("kind") or f.name.replace("_", " "), v, choices)
        check = m.get("check")
        want = check(v) if check is not None else None
        if want:
            raise InputError(f"{flag_of(f)} must be {want}; found {v!r}")


def defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def stage_defaults(cls) -> dict:
    """The options a pipeline stage table may set, with their defaults (tuples as lists: TOML)."""
    out = {}
    for f in dataclasses.fields(cls):
        if meta(f).get("stage", True):
            out[f.name] = list(f.default) if isinstance(f.default, tuple) else f.default
    return out


def stage_types(cls) -> dict:
    """field name -> its resolved type (for checking a stage table's values)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if meta(f).get("stage", True)}


def check_value_type(where: str, key: str, value, tp):
    """A TOML value against a field type: str, int, float, bool, tuple[str, ...], X | None."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        tp = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple:
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        want = "a list of strings"
        if ok and len(set(value)) != len(value):
            raise InputError(f"{where}: {key} lists a value twice: {value}")
        value = tuple(value) if ok else value
    elif tp is bool:
        ok, want = isinstance(value, bool), "true or false"
    elif tp is float:
        ok, want = _num(value), "a number"
        if ok and not math.isfinite(value):
            raise InputError(f"{where}: {key} must be a finite number; found {value!r}")
        value = float(value) if ok else value
    elif tp is int:
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    else:
        ok, want = isinstance(value, str), "a string"
        value = str(value) if ok else value
    if not ok:
        raise InputError(f"{where}: {key} must be {want}; found {type(value).__name__} {value!r}")
    return value


# ------------------------------------------------------------------------------- the CLI side
def cli_parameters(cls) -> list[inspect.Parameter]:
    """typer parameters (keyword-only) for the CLI fields of ``cls``: one ``--flag`` each with the
    field's default and help; booleans get ``--x/--no-x``; tuples of strings are comma-separated."""
    import typer

    hints = typing.get_type_hints(cls)
    params = []
    for f in dataclasses.fields(cls):
        m = meta(f)
        if not m["cli"]:
            continue
        tp = hints[f.name]
        default = f.default
        help_text = m["help"] if not m.get("unit") else m["help"].rstrip(".") + f" (in {m['unit']})."
        if m.get("choices") and not isinstance(m["choices"], str):
            help_text += f" ({'|'.join(map(str, m['choices']))})"
        flag = flag_of(f)
        if typing.get_origin(tp) is tuple:
            tp, default = str, ",".join(default)
        decls = [f"{flag}/--no-{flag[2:]}"] if tp is bool else list(flags_of(f))
        params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, annotation=tp,
                                        default=typer.Option(default, *decls, help=help_text)))
    return params


def from_cli(cls, values: dict):
    """Build ``cls`` from the CLI's values (comma-separated tuples split)."""
    hints = typing.get_type_hints(cls)
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name in values:
            v = values[f.name]
            if typing.get_origin(hints[f.name]) is tuple and isinstance(v, str):
                v = tuple(x.strip() for x in v.split(",") if x.strip())
            kw[f.name] = v
    return cls(**kw)


def with_signature(fn: Callable, params: list[inspect.Parameter]) -> Callable:
    """``fn`` (taking ``**kwargs``) presented to typer with ``params`` as its signature."""
    fn.__signature__ = inspect.Signature(params)
    fn.__annotations__ = {p.name: p.annotation for p in params}
    return fn


def as_dict(cfg) -> dict:
    """The config as JSON-ready data (tuples as lists, paths as strings)."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else (str(v) if hasattr(v, "__fspath__") else v)
    return out
