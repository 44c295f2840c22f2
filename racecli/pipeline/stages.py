"""The stage types a pipeline can name: each maps (inputs, output, options) to a library call."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

from racecli.config import stage_defaults
from racecli.datasets.config import ConvertConfig, RelabelConfig
from racecli.learn.config import FinetuneConfig
from racecli.logs.config import EvalLogConfig, RetimeLogConfig
from racecli.report.config import ReportConfig
from racecli.sim.config import EvalConfig
from racecli.sim.demos_config import DemosConfig


@dataclass(frozen=True)
class StageType:
    """A stage a pipeline can name: its inputs, the command config its table holds, and what runs."""

    name: str
    inputs: tuple[str, ...]  # required input keys
    config: type  # the command's config class: the stage table is exactly its options (same names, defaults)
    run: Callable  # run(inputs, out, config, resume) -> summary dict
    optional: tuple[str, ...] = ()  # optional input keys
    many: tuple[str, ...] = ()  # input keys that take a list of paths
    resumable: bool = False  # an interrupted run keeps its work (episodes, checkpoints) and resume=True goes on from it

    @property
    def options(self) -> dict:
        """option -> default, as a TOML table writes them."""
        return stage_defaults(self.config)


def _demos(inp, out, cfg, resume=False):
    from racecli.sim.demos import generate_demos

    return generate_demos(out, cfg, overwrite=True).as_dict()


def _relabel(inp, out, cfg, resume=False):
    from racecli.datasets.relabel import relabel

    return relabel(inp["dataset"], out, cfg, overwrite=True)


def _convert(inp, out, cfg, resume=False):
    from racecli.datasets.lerobot_io import convert

    return convert(inp["dataset"], out, cfg, overwrite=True)


def _write_log_doc(out, log, cfg, body: dict) -> dict:
    """A log stage's JSON: provenance (the log, the config) and ``body``, strict JSON, atomically."""
    from racecli.cli._common import json_safe, provenance
    from racecli.config import as_dict
    from racecli.io.atomic import write_text_atomic

    doc = {**provenance({"log": str(log)}, as_dict(cfg)), **body}
    write_text_atomic(out, json.dumps(json_safe(doc), indent=1, allow_nan=False, default=float), overwrite=True, inputs=[log])
    return doc


def _retime_log(inp, out, cfg, resume=False):
    from racecli.logs.retime_log import retime_log

    doc = _write_log_doc(out, inp["log"], cfg, retime_log(inp["log"], cfg).as_dict(detail=True))
    return {s["setting"]: s["total_speedup"] for s in doc["settings"]}


def _eval_log(inp, out, cfg, resume=False):
    from racecli.logs.eval_log import eval_log

    m = eval_log(inp["log"], cfg)
    _write_log_doc(out, inp["log"], cfg, {"metrics": m.as_dict()})
    return {"joint_error": m.joint_error, "success_rate": m.success_rate}


def _report(inp, out, cfg, resume=False):
    from racecli.io.atomic import write_text_atomic
    from racecli.report.build import build_html, key_rows
    from racecli.report.inputs import collect

    inputs = collect(inp["results"] if isinstance(inp["results"], list) else [inp["results"]])
    write_text_atomic(out, build_html(inputs, cfg.title), overwrite=True, inputs=inp["results"])
    return {"rows": len(key_rows(inputs))}


def _finetune(inp, out, cfg, resume=False):
    from racecli.learn.finetune import CKPT_DIR, finetune

    # an interrupted stage goes on from its latest checkpoint (resume: the same inputs and options)
    resume = resume and any((out / CKPT_DIR).glob("step_*"))
    rep = finetune(inp["dataset"], out, cfg, from_ckpt=inp.get("from"), resume=resume, overwrite=True)
    return rep.as_dict()


def config_of(stage_type: StageType, inputs: dict, options: dict):
    """The command config a stage runs with: its table's options and its named inputs."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(stage_type.config)}
    return stage_type.config(**options, **{k: v for k, v in inputs.items() if k in fields})


def _eval_sim(inp, out, cfg, resume=False):
    from racecli.sim.evaluate import evaluate

    # an interrupted stage keeps its finished episodes (evaluate checks run.json: settings and input digests)
    doc = evaluate(cfg, out, resume=resume and (out / "run.json").is_file(), overwrite=True)
    return {p["method"] + "@" + str(p["rate"]): p["sr"] for p in doc["points"]}


STAGE_TYPES: dict[str, StageType] = {
    "demos": StageType("demos", (), DemosConfig, _demos),
    "relabel": StageType("relabel", ("dataset",), RelabelConfig, _relabel),
    "convert": StageType("convert", ("dataset",), ConvertConfig, _convert),
    "retime_log": StageType("retime_log", ("log",), RetimeLogConfig, _retime_log),
    "eval_log": StageType("eval_log", ("log",), EvalLogConfig, _eval_log),
    "report": StageType("report", ("results",), ReportConfig, _report, many=("results",)),
    "finetune": StageType("finetune", ("dataset",), FinetuneConfig, _finetune, optional=("from",), resumable=True),
    "eval_sim": StageType("eval_sim", (), EvalConfig, _eval_sim, optional=("dataset", "policy", "command_policy"), resumable=True),
}
