"""One config object per command: the CLI's options, the pipeline stage's table and the library
take their defaults from it; invalid values name the option."""

import dataclasses

import pytest
import typer

from racecli.cli import app
from racecli.config import flag_of, stage_defaults
from racecli.errors import InputError, UnknownNameError
from racecli.pipeline.stages import STAGE_TYPES


def _command(path):
    cmd = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def _cli_defaults(path) -> dict:
    return {p.name: p.default for p in _command(path).params if p.param_type_name == "option"}


CONFIGS = [("racecli.sim.config", "EvalConfig", ("eval", "sim"), "eval_sim"),
           ("racecli.logs.config", "RetimeLogConfig", ("retime-log",), "retime_log"),
           ("racecli.learn.config", "FinetuneConfig", ("finetune",), "finetune"),
           ("racecli.logs.config", "EvalLogConfig", ("eval", "log"), "eval_log"),
           ("racecli.datasets.config", "RelabelConfig", ("relabel",), "relabel"),
           ("racecli.datasets.config", "ConvertConfig", ("convert",), "convert"),
           ("racecli.sim.demos_config", "DemosConfig", ("demos", "generate"), "demos"),
           ("racecli.report.config", "ReportConfig", ("report",), "report")]


@pytest.mark.parametrize("module,name,path,stage", CONFIGS)
def test_cli_pipeline_and_library_defaults_come_from_the_config(module, name, path, stage):
    import importlib

    cls = getattr(importlib.import_module(module), name)
    cli = _cli_defaults(path)
    for f in dataclasses.fields(cls):
        meta = f.metadata["race"]
        if meta["cli"]:
            want = ",".join(f.default) if isinstance(f.default, tuple) else f.default
            assert cli[f.name] == want, (f.name, cli[f.name], want)
            assert flag_of(f) in {o for p in _command(path).params if p.name == f.name for o in p.opts}
    assert STAGE_TYPES[stage].options == stage_defaults(cls)
    assert STAGE_TYPES[stage].config is cls


def test_eval_config_names_the_bad_option():
    from racecli.sim.config import EvalConfig

    with pytest.raises(InputError, match=r"--n-candidates must be an integer in \[1, 1024\]; found 0"):
        EvalConfig(policy="p", n_candidates=0)
    with pytest.raises(InputError, match=r"--horizon must be a number in \(0, 3600\]"):
        EvalConfig(policy="p", horizon=float("nan"))
    with pytest.raises(UnknownNameError, match="unknown objective 'fastest'.*smoothness"):
        EvalConfig(policy="p", tts_objective="fastest")
    with pytest.raises(InputError, match="--command-policy"):
        EvalConfig(policy="p", methods=("action-ff@1",))
    cfg = EvalConfig(policy="p", methods=["race"])
    assert cfg.methods == ("race",) and hash(cfg)  # frozen, hashable, tuples
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.episodes = 3


def test_retime_defaults_come_from_its_config():
    from racecli.robots.config import RetimeConfig

    cli = _cli_defaults(("retime",))
    for f in dataclasses.fields(RetimeConfig):
        assert cli[f.name] == f.default, f.name
