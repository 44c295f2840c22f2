"""Assemble the report: HTML (figures embedded as base64 PNG), key table rows, Markdown."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
from collections import defaultdict

from racecli.report import figures
from racecli.report.inputs import ReportInputs


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _fmt(v, digits=3):
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def plain(v, digits=3) -> str:
    """A value for the terminal and Markdown tables (no HTML escaping)."""
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def _table(headers, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def race_variant(config: dict) -> str:
    """The race settings of an eval run that differ from the paper's defaults, e.g. 'smoothing 3, look-ahead 7'."""
    parts = []
    if config.get("use_tts") is False:
        parts.append("w/o TTS")
    if config.get("use_topp") is False:
        parts.append("w/o TOPP")
    if config.get("smoothing"):
        parts.append(f"smoothing {config['smoothing']:g}")
    if config.get("lookahead"):
        parts.append(f"look-ahead {config['lookahead']}")
    if config.get("n_candidates", 8) != 8:
        parts.append(f"N={config['n_candidates']}")
    if config.get("tts_objective", "smoothness") != "smoothness":
        parts.append(str(config["tts_objective"]))
    return ", ".join(parts)


def points(doc: dict) -> list[dict]:
    """An eval run's points, race points tagged with the run's non-default race settings."""
    variant = race_variant(doc.get("config", {}))
    return [{**p, "variant": variant} if (variant and p["method"].startswith("race")) else p for p in doc["points"]]


def key_rows(inputs: ReportInputs) -> list[dict]:
    rows = []
    for path, doc in inputs.eval_sim:
        for p in points(doc):
            rows.append({"source": doc.get("task", str(path)), "method": figures.label(p), "delay": p.get("delay"),
                         "episodes": p.get("episodes"), "sr": p.get("sr"), "sr_se": p.get("sr_se"), "sod": p.get("sod"),
                         "joint_error": p.get("joint_error"), "fallback_rate": p.get("fallback_rate")})
    for path, doc in inputs.retime_log:
        for s in doc["settings"]:
            rows.append({"source": path.stem, "method": s["setting"], "delay": None, "episodes": None,
                         "sr": None, "sr_se": None, "sod": s.get("total_speedup"), "joint_error": None,
                         "fallback_rate": s["fallback"] / s["chunks"] if s["chunks"] else None})
    for path, doc in inputs.eval_log:
        m = doc["metrics"]
        rows.append({"source": path.stem, "method": "logged run", "delay": None, "episodes": m.get("episodes"),
                     "sr": m.get("success_rate"), "sr_se": m.get("success_stderr"), "sod": m.get("sod"),
                     "joint_error": m.get("joint_error"), "fallback_rate": m.get("fallback_rate")})
    return rows


KEY_HEADERS = ["source", "method", "delay s", "episodes", "SR", "SOD / speedup", "joint error", "fallback rate"]


def _key_cells(r, fmt=_fmt):
    sr = "n/a" if r["sr"] is None else f"{r['sr']:.2f} ± {r['sr_se'] or 0:.2f}"
    return [fmt(r["source"]), fmt(r["method"]), fmt(r["delay"]), fmt(r["episodes"]), sr, fmt(r["sod"]),
            fmt(r["joint_error"]), fmt(r["fallback_rate"])]


def markdown(inputs: ReportInputs, title: str) -> str:
    rows = key_rows(inputs)
    lines = [f"# {title}", "", "| " + " | ".join(KEY_HEADERS) + " |", "|" + "---|" * len(KEY_HEADERS)]
    lines += ["| " + " | ".join(_key_cells(r, plain)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _average_over_tasks(inputs):
    acc = defaultdict(list)
    for _, doc in inputs.eval_sim:
        for p in points(doc):
            acc[(p["method"], p.get("rate"), p.get("delay"), p.get("variant", ""))].append(p)
    out = []
    for (m, rate, delay, variant), ps in sorted(acc.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0, kv[0][2] or 0, kv[0][3])):
        srs = [p["sr"] for p in ps if p.get("sr") is not None]
        sods = [p["sod"] for p in ps if p.get("sod") is not None]
        ses = [p.get("sr_se") or 0 for p in ps]
        out.append({"method": m, "rate": rate, "delay": delay, "variant": variant, "sr": sum(srs) / len(srs) if srs else None,
                    "sod": sum(sods) / len(sods) if sods else None,
                    "sr_se": (sum(s * s for s in ses) ** 0.5) / len(ses) if ses else None})
    return out


CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1280px;color:#222}
h1{font-size:22px}h2{font-size:17px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:28px}
table{border-collapse:collapse;font-size:12px;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%;display:block;margin:6px 0}
.note{color:#666;font-size:12px}code{background:#f5f5f5;padding:1px 3px}
"""


def build_html(inputs: ReportInputs, title: str, now: _dt.datetime | None = None) -> str:
    from racecli import __version__

    now = now or _dt.datetime.now(_dt.UTC)
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>",
             f"<p class='note' id='generated'>generated {now.strftime('%Y-%m-%d %H:%M UTC')} by race {__version__}</p>"]
    rows = key_rows(inputs)
    parts.append("<h2 id='summary'>Summary</h2>" + _table(KEY_HEADERS, [_key_cells(r) for r in rows]))
    if inputs.eval_sim:
        groups: dict = defaultdict(list)  # runs of one task (e.g. with and without delay) share a panel
        for path, doc in inputs.eval_sim:
            groups[doc.get("task", str(path))].extend(points(doc))
        groups = dict(groups)
        if len(groups) > 1:
            groups["average over tasks"] = _average_over_tasks(inputs)
        parts.append("<h2 id='speed-vs-success'>Speed vs success (paper Fig. 4)</h2>"
                     "<p class='note'>One marker per method and rate; bars: standard error of the success rate; dashed: Pareto front.</p>"
                     + _img(figures.speed_vs_success(groups), "success rate against speedup over demonstration"))
        multi = len({doc.get("task") for _, doc in inputs.eval_sim}) > 1
        allpts = [{**p, "method": f"{doc.get('task', '?')}: {p['method']}"} if multi else p
                  for _, doc in inputs.eval_sim for p in points(doc)]
        parts.append("<h2 id='joint-error'>Tracking: joint error and chunk-level error (Fig. 9a)</h2>"
                     + _img(figures.joint_errors(allpts), "joint error per method and by index within a chunk"))
        parts.append("<h2 id='quality'>Smoothness, controllability, consistency (Fig. 9b)</h2>"
                     + _img(figures.quality_metrics(allpts), "smoothness, controllability and consistency per method"))
        variants = defaultdict(dict)  # task -> variant -> point (from runs with --no-tts / --no-topp)
        for _, doc in inputs.eval_sim:
            cfg = doc.get("config", {})
            tts, topp = cfg.get("use_tts", True), cfg.get("use_topp", True)
            name = "RACE" if tts and topp else "w/o TTS" if topp else "w/o TOPP" if tts else "w/o TOPP, TTS"
            for p in doc["points"]:
                if p["method"] == "race-async":
                    variants[doc.get("task", "")][name] = p
        for task, vs in variants.items():
            if len(vs) > 1:
                order = [v for v in ("RACE", "w/o TTS", "w/o TOPP", "w/o TOPP, TTS") if v in vs]
                parts.append(f"<h2 id='ablation'>Ablation ({html.escape(task)}, Table 2)</h2>"
                             + _table(["variant", "SR", "SOD"], [[v, f"{vs[v]['sr']:.2f} ± {vs[v].get('sr_se') or 0:.2f}", _fmt(vs[v].get("sod"))] for v in order]))
        for _path, doc in inputs.eval_sim:
            if doc.get("ablation"):
                ab = doc["ablation"]
                parts.append(f"<h2 id='ablation'>Ablation ({html.escape(doc.get('task', ''))}, Table 2)</h2>"
                             + _table(["variant", "SR", "SOD"], [[_fmt(a["variant"]), _fmt(a.get("sr")), _fmt(a.get("sod"))] for a in ab]))
    for path, doc in inputs.retime_log:
        srows = [[_fmt(s["setting"]), _fmt(s["chunks"]), _fmt(s["ok"]), _fmt(s["fallback"]), _fmt(s["nominal_total_s"]),
                  _fmt(s["retimed_total_s"]), _fmt(s.get("total_speedup")),
                  f"{s['speedup_p10']:.2f} / {s['speedup_p50']:.2f} / {s['speedup_p90']:.2f}", _fmt(s.get("k0_size_median"))]
                 for s in doc["settings"]]
        parts.append(f"<h2 id='retime-log'>Offline retiming of {html.escape(str(doc.get('input', path)))}</h2>"
                     + _table(["setting", "chunks", "ok", "fallback", "nominal s", "retimed s", "speedup", "p10 / p50 / p90", "K0 median"], srows)
                     + _img(figures.retime_log_figures(doc), "nominal vs retimed durations, speedup histogram, fallback reasons"))
    for path, doc in inputs.eval_log:
        m = doc["metrics"]
        parts.append(f"<h2 id='eval-log'>Metrics of the logged run {html.escape(path.name)}</h2>"
                     + _table(["metric", "value"], [[html.escape(k), _fmt(v) if not isinstance(v, list) else ", ".join(_fmt(x) for x in v)]
                                                      for k, v in m.items()]))
    prov = []
    for kind in ("eval_sim", "retime_log", "eval_log"):
        for path, doc in getattr(inputs, kind):
            prov.append([html.escape(str(path)), kind, _fmt(doc.get("race_version")),
                         f"<code>{html.escape(json.dumps(doc.get('inputs', {}), sort_keys=True))}</code>",
                         f"<code>{html.escape(json.dumps(doc.get('config', {}), sort_keys=True))}</code>"])
    parts.append("<h2 id='provenance'>Provenance</h2>" + _table(["file", "kind", "race version", "inputs", "config"], prov))
    parts.append("</body></html>")
    return "\n".join(parts)
