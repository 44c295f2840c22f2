"""Assemble the report: its sections (tables, figures embedded as base64 PNG) rendered by a Jinja2
template into one self-contained HTML page; the key table rows; the Markdown summary."""

from __future__ import annotations

import base64
import datetime as _dt
import json
from collections import defaultdict
from dataclasses import dataclass

from racecli.report import figures
from racecli.report.inputs import ReportInputs


def plain(v, digits=3) -> str:
    """A value for the terminal and Markdown tables (no HTML escaping)."""
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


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
                         "sr_ci": p.get("sr_wilson95"), "sod_ci": p.get("sod_bootstrap95"), "sod_paired": p.get("sod_paired"),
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


def _key_cells(r, fmt=None):
    """(an eval sim point since the statistics were added: SR with its Wilson 95 % interval, SOD
    with its bootstrap 95 % interval and, after "paired", over the episodes every method solved)"""
    fmt = fmt or plain
    if r["sr"] is None:
        sr = "n/a"
    elif r.get("sr_ci"):
        sr = f"{r['sr']:.2f} [{r['sr_ci'][0]:.2f}, {r['sr_ci'][1]:.2f}]"
    else:
        sr = f"{r['sr']:.2f} ± {r['sr_se'] or 0:.2f}"
    sod = fmt(r["sod"])
    if r.get("sod_ci") and r["sod"] is not None:
        sod += f" [{r['sod_ci'][0]:.3g}, {r['sod_ci'][1]:.3g}]"
    if r.get("sod_paired") is not None:
        sod += f"; paired {r['sod_paired']:.3g}"
    return [fmt(r["source"]), fmt(r["method"]), fmt(r["delay"]), fmt(r["episodes"]), sr, sod,
            fmt(r["joint_error"]), fmt(r["fallback_rate"])]


def _md_cell(v) -> str:
    return plain(v).replace("|", "\\|")


def markdown(inputs: ReportInputs, title: str) -> str:
    """The Markdown summary: the key table, then each run's inputs and settings as its file records them."""
    rows = key_rows(inputs)
    lines = [f"# {title}", "", "| " + " | ".join(KEY_HEADERS) + " |", "|" + "---|" * len(KEY_HEADERS)]
    lines += ["| " + " | ".join(_md_cell(c) for c in _key_cells(r, plain)) + " |" for r in rows]
    for path, doc in inputs.eval_sim:
        lines += ["", f"## {path.parent.name or path.name}: `race eval sim`, {doc.get('task', '?')}", "",
                  "| input or setting | value |", "|---|---|"]
        recorded = {**{k: v for k, v in (doc.get("inputs") or {}).items() if v is not None},
                    **{k: v for k, v in (doc.get("config") or {}).items() if v is not None}}
        if doc.get("demo_duration") is not None:
            # (runs since 2026-12-18 measure each demo to its first success; older ones whole)
            to = " to first success" if doc.get("demo_duration_to") == "first success" else ""
            recorded[f"demo mean duration{to} (s)"] = doc["demo_duration"]
        if doc.get("race_version"):
            recorded["race version"] = doc["race_version"]
        if doc.get("commit"):
            recorded["commit"] = doc["commit"]
        lines += [f"| {k} | {_md_cell(', '.join(map(str, v)) if isinstance(v, list) else v)} |" for k, v in recorded.items()]
    return "\n".join(lines) + "\n"


def _average_over_tasks(inputs):
    """The mean SR and SOD of each point over the tasks (each task's runs of it averaged first),
    for the points that every task has: a point run on some tasks only would be averaged over
    other tasks than the rest."""
    per_task: dict = defaultdict(lambda: defaultdict(list))  # point -> task -> its points
    tasks = set()
    for path, doc in inputs.eval_sim:
        task = doc.get("task", str(path))
        tasks.add(task)
        for p in points(doc):
            per_task[(p["method"], p.get("rate"), p.get("delay"), p.get("variant", ""))][task].append(p)

    def mean(values):
        values = [v for v in values if v is not None]
        return sum(values) / len(values) if values else None

    out = []
    for key in sorted((k for k, by_task in per_task.items() if set(by_task) == tasks),
                      key=lambda k: (k[0], k[1] or 0, k[2] or 0, k[3])):
        m, rate, delay, variant = key
        by_task = per_task[key].values()
        ses = [mean([p.get("sr_se") or 0 for p in ps]) or 0.0 for ps in by_task]
        out.append({"method": m, "rate": rate, "delay": delay, "variant": variant,
                    "sr": mean([mean([p.get("sr") for p in ps]) for ps in by_task]),
                    "sod": mean([mean([p.get("sod") for p in ps]) for ps in by_task]),
                    "sr_se": (sum(s * s for s in ses) ** 0.5) / len(ses)})
    return out


CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1280px;color:#222}
h1{font-size:22px}h2{font-size:17px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:28px}
table{border-collapse:collapse;font-size:12px;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%;display:block;margin:6px 0}
.note{color:#666;font-size:12px}code{background:#f5f5f5;padding:1px 3px}
"""


@dataclass(frozen=True)
class HtmlTable:
    headers: list
    rows: list  # of lists of plain strings (the template escapes them)
    code_columns: tuple = ()


@dataclass(frozen=True)
class Image:
    alt: str
    data: str  # base64
    mime: str = "image/png"


@dataclass(frozen=True)
class Video:
    caption: str
    data: str  # base64
    frames: int
    mime: str = "video/webm"


@dataclass(frozen=True)
class Section:
    id: str
    heading: str
    tables: tuple = ()
    images: tuple = ()
    note: str = ""
    videos: tuple = ()


def _png(png: bytes, alt: str) -> Image:
    return Image(alt, base64.b64encode(png).decode())


def sections(inputs: ReportInputs) -> list[Section]:
    """The report's sections, in order: the summary, the paper's figures, the tables of each run, provenance."""
    out = [Section("summary", "Summary", (HtmlTable(KEY_HEADERS, [_key_cells(r, plain) for r in key_rows(inputs)]),))]
    if inputs.eval_sim:
        groups: dict = defaultdict(list)  # runs of one task (e.g. with and without delay) share a panel
        for path, doc in inputs.eval_sim:
            groups[doc.get("task", str(path))].extend(points(doc))
        groups = dict(groups)
        if len(groups) > 1:
            groups["average over tasks"] = _average_over_tasks(inputs)
        out.append(Section("speed-vs-success", "Speed vs success (paper Fig. 4)",
                           images=(_png(figures.speed_vs_success(groups), "success rate against speedup over demonstration"),),
                           note="One marker per method and rate; bars: standard error of the success rate; dashed: Pareto front."))
        multi = len({doc.get("task") for _, doc in inputs.eval_sim}) > 1
        allpts = [{**p, "method": f"{doc.get('task', '?')}: {p['method']}"} if multi else p
                  for _, doc in inputs.eval_sim for p in points(doc)]
        out.append(Section("joint-error", "Tracking: joint error and chunk-level error (Fig. 9a)",
                           images=(_png(figures.joint_errors(allpts), "joint error per method and by index within a chunk"),)))
        out.append(Section("quality", "Smoothness, controllability, consistency (Fig. 9b)",
                           images=(_png(figures.quality_metrics(allpts), "smoothness, controllability and consistency per method"),)))
        out += _ablations(inputs)
        out += _rollout_videos(inputs)
    for path, doc in inputs.retime_log:
        srows = [[plain(s["setting"]), plain(s["chunks"]), plain(s["ok"]), plain(s["fallback"]), plain(s["nominal_total_s"]),
                  plain(s["retimed_total_s"]), plain(s.get("total_speedup")),
                  f"{s['speedup_p10']:.2f} / {s['speedup_p50']:.2f} / {s['speedup_p90']:.2f}", plain(s.get("k0_size_median"))]
                 for s in doc["settings"]]
        out.append(Section("retime-log", f"Offline retiming of {doc.get('input', path)}",
                           (HtmlTable(["setting", "chunks", "ok", "fallback", "nominal s", "retimed s", "speedup",
                                       "p10 / p50 / p90", "K0 median"], srows),),
                           (_png(figures.retime_log_figures(doc), "nominal vs retimed durations, speedup histogram, fallback reasons"),)))
    for path, doc in inputs.eval_log:
        m = doc["metrics"]
        rows = [[k, plain(v) if not isinstance(v, list) else ", ".join(plain(x) for x in v)] for k, v in m.items()]
        out.append(Section("eval-log", f"Metrics of the logged run {path.name}", (HtmlTable(["metric", "value"], rows),)))
    prov = [[str(path), kind, plain(doc.get("race_version")), json.dumps(doc.get("inputs", {}), sort_keys=True),
             json.dumps(doc.get("config", {}), sort_keys=True)]
            for kind in ("eval_sim", "retime_log", "eval_log") for path, doc in getattr(inputs, kind)]
    out.append(Section("provenance", "Provenance",
                       (HtmlTable(["file", "kind", "race version", "inputs", "config"], prov, code_columns=(3, 4)),)))
    return out


def rollout_videos(path, doc) -> list[Video]:
    """Per recorded episode of an eval run: every method's video side by side, starting together."""
    from racecli.io.video import encode_webm, recorded_episodes, side_by_side

    out = []
    for episode, vids, tiles in recorded_episodes(path.parent, doc):
        frames = side_by_side(tiles)
        outcome = ", ".join(f"{v['method']}: " + (f"success at {v['duration']:.2f} s" if v["success"] else "no success")
                            for v in vids)
        out.append(Video(f"{doc.get('task', '')}, episode {episode} (seed {vids[0]['seed']}): {outcome}",
                         base64.b64encode(encode_webm(frames, vids[0].get("fps", 20))).decode(), len(frames)))
    return out


def _rollout_videos(inputs: ReportInputs) -> list[Section]:
    videos = [v for path, doc in inputs.eval_sim for v in rollout_videos(path, doc)]
    if not videos:
        return []
    return [Section("rollouts", "Rollouts side by side", videos=tuple(videos),
                    note="The same initial state for every method, starting together; elapsed simulation time on each "
                         "frame, a green border from the moment of success (`race eval sim --video K`).")]


def _ablations(inputs: ReportInputs) -> list[Section]:
    """Paper Table 2: race-async with and without TTS / TOPP, from runs of one task with --no-tts / --no-topp."""
    out = []
    variants: dict = defaultdict(dict)  # task -> variant -> point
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
            rows = [[v, f"{vs[v]['sr']:.2f} ± {vs[v].get('sr_se') or 0:.2f}", plain(vs[v].get("sod"))] for v in order]
            out.append(Section("ablation", f"Ablation ({task}, Table 2)", (HtmlTable(["variant", "SR", "SOD"], rows),)))
    for _path, doc in inputs.eval_sim:
        if doc.get("ablation"):
            rows = [[plain(a["variant"]), plain(a.get("sr")), plain(a.get("sod"))] for a in doc["ablation"]]
            out.append(Section("ablation", f"Ablation ({doc.get('task', '')}, Table 2)", (HtmlTable(["variant", "SR", "SOD"], rows),)))
    return out


def build_html(inputs: ReportInputs, title: str, now: _dt.datetime | None = None) -> str:
    """The self-contained page (templates/report.html.j2; every value escaped by the template)."""
    import jinja2

    from racecli import __version__

    env = jinja2.Environment(loader=jinja2.PackageLoader("racecli.report", "templates"), autoescape=True,
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    now = now or _dt.datetime.now(_dt.UTC)
    return env.get_template("report.html.j2").render(
        title=title, css=CSS, version=__version__, generated=now.strftime("%Y-%m-%d %H:%M UTC"), sections=sections(inputs))
