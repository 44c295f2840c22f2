"""The shape of the library's interfaces: no function outside the typer layer and the compiled
kernels takes more than 8 parameters (settings travel as frozen config objects instead)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "racecli"
MAX_PARAMETERS = 8
EXEMPT = ("cli",)  # the typer layer: one parameter per option, built from the configs
KERNELS = {"rnea.py", "topp.py", "certify.py"}  # numba-compiled: scalars and arrays only


def _parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]
    return names + (["*" + a.vararg.arg] if a.vararg else []) + (["**" + a.kwarg.arg] if a.kwarg else [])


def test_no_function_takes_more_than_eight_parameters():
    too_many = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] in EXEMPT or (rel.parts[:2] == ("core", "fast") and rel.name in KERNELS):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and len(_parameters(node)) > MAX_PARAMETERS:
                too_many.append(f"{rel}:{node.lineno} {node.name}({', '.join(_parameters(node))})")
    assert not too_many, too_many


def test_the_public_api_is_explicit():
    """``racecli.__all__`` names real objects, the runtime and log writer included; no lazy ``__getattr__``."""
    import racecli

    assert not hasattr(racecli, "__getattr__")
    missing = [n for n in racecli.__all__ if getattr(racecli, n, None) is None]
    assert not missing
    for name in ("retime_chunk", "RetimeSettings", "best_of_n", "make_executor", "PolicyChunk", "RaceLogWriter",
                 "RetimeResult", "SearchResult", "VerifyReport", "smoothness", "METHODS"):
        assert name in racecli.__all__
    assert "smoothness_score" not in racecli.__all__  # one smoothness, one scale
