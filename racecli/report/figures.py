"""The report's figures (matplotlib, Agg, deterministic bytes): PNG data for embedding."""

from __future__ import annotations

import io

import numpy as np

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 100, "font.size": 9, "svg.hashsalt": "race"})
    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight", metadata={"Software": None})
    _plt().close(fig)
    return buf.getvalue()


def pareto_front(points):
    """Indices of points not dominated in (sod, sr) (both higher is better), sorted by sod."""
    idx = []
    for i, (x, y) in enumerate(points):
        if not any((x2 >= x and y2 >= y) and (x2 > x or y2 > y) for j, (x2, y2) in enumerate(points) if j != i):
            idx.append(i)
    return sorted(idx, key=lambda i: points[i][0])


def label(p) -> str:
    rate = p.get("rate")
    name = p["method"] if rate is None or p["method"].startswith("race") else f"{p['method']}@{rate:g}x"
    name += f" [{p['variant']}]" if p.get("variant") else ""
    return name + (f" ({p['delay']:g} s delay)" if p.get("delay") else "")


FAMILIES = ("action-ff", "action-ff-async", "action-ff-inpaint", "state-ff", "race", "race-async", "state-ff-async", "sail")
FAMILY_COLORS = dict(zip(FAMILIES, ["#7f7f7f", "#bcbd22", "#8c564b", "#1f77b4", "#d62728", "#ff7f0e", "#17becf", "#9467bd"]))
RATE_MARKERS = {1.0: "o", 2.0: "s", 4.0: "^"}
VARIANT_MARKERS = ["*", "P", "X", "D", "h", "p", "v", "<", ">", "d"]  # race settings (smoothing, look-ahead, ...)


def _style(points) -> dict:
    """label -> (colour, marker): colour per method family, marker per rate (baselines) or per
    race setting, so that one legend serves every panel."""
    styles: dict = {}
    variants = sorted({p.get("variant", "") for p in points if p["method"].startswith("race")})
    for p in points:
        name = label({**p, "delay": None})
        if name in styles:
            continue
        colour = FAMILY_COLORS.get(p["method"], PALETTE[len(styles) % len(PALETTE)])
        if p["method"].startswith("race"):
            marker = VARIANT_MARKERS[variants.index(p.get("variant", "")) % len(VARIANT_MARKERS)]
        else:
            marker = RATE_MARKERS.get(float(p.get("rate") or 1.0), "o")
        styles[name] = (colour, marker)
    return styles


def speed_vs_success_figure(groups: dict):
    """The paper's Fig. 4: one panel per task (row; ``groups``: title -> points, e.g. the tasks and
    their average) and per delay setting (column); colour per method family, marker per rate or
    race setting, standard-error bars, the Pareto front dashed, one legend (no text on the plots)."""
    plt = _plt()
    allpts = [p for pts in groups.values() for p in pts if p.get("sod") is not None and p.get("sr") is not None]
    delays = sorted({float(p.get("delay") or 0.0) for p in allpts}) or [0.0]
    rows = list(groups) or ["(no points)"]
    fig, axes = plt.subplots(len(rows), len(delays), figsize=(4.6 * len(delays) + 3.2, 3.6 * len(rows)),
                             squeeze=False, sharey=True)
    styles = _style(allpts)
    for r, title in enumerate(rows):
        for c, delay in enumerate(delays):
            ax = axes[r][c]
            pts = [p for p in groups.get(title, []) if p.get("sod") is not None and p.get("sr") is not None
                   and float(p.get("delay") or 0.0) == delay]
            for p in pts:
                colour, marker = styles[label({**p, "delay": None})]
                ax.errorbar(p["sod"], p["sr"], yerr=p.get("sr_se") or 0, fmt=marker, color=colour, ms=7, capsize=3,
                            mec="black", mew=0.4)
            front = pareto_front([(p["sod"], p["sr"]) for p in pts])
            if len(front) > 1:
                ax.plot([pts[i]["sod"] for i in front], [pts[i]["sr"] for i in front], "--", color="#555", lw=1)
            ax.set_title(f"{title}, {'no delay' if delay == 0 else f'{delay:g} s inference delay'}", fontsize=9)
            ax.set_xlabel("speedup over demonstration (SOD) →")
            if c == 0:
                ax.set_ylabel("success rate →")
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], ls="none", marker=m, color=col, mec="black", mew=0.4, ms=7, label=name)
               for name, (col, m) in styles.items()]
    handles.append(plt.Line2D([], [], ls="--", color="#555", lw=1, label="Pareto front"))
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False,
               ncol=1 if len(handles) <= 24 else 2)
    fig.tight_layout()
    return fig


def speed_vs_success(groups: dict) -> bytes:
    return _png(speed_vs_success_figure(groups))


def _bar_height(n: int) -> float:
    return max(2.4, 0.22 * n + 1.0)


def joint_errors_figure(points):
    """Joint error per method (one bar per point, labelled on the y axis) and the chunk-level
    error by index within a chunk (paper Fig. 9a)."""
    plt = _plt()
    pts = [p for p in points if p.get("joint_error") is not None]
    names = [label(p) for p in pts]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, _bar_height(len(pts))), gridspec_kw={"width_ratios": [1, 1]})
    colours = [FAMILY_COLORS.get(p["method"], PALETTE[i % len(PALETTE)]) for i, p in enumerate(pts)]
    a1.barh(range(len(pts)), [p["joint_error"] for p in pts], color=colours)
    a1.set_yticks(range(len(pts)), names, fontsize=7)
    a1.invert_yaxis()
    a1.set_xlabel("joint error (rad) ↓")
    a1.set_title("joint error per method")
    a1.grid(alpha=0.3, axis="x")
    for i, p in enumerate(pts):
        ce = [np.nan if v is None else v for v in (p.get("chunk_error") or [])]
        if ce:
            a2.plot(range(len(ce)), ce, "-o", ms=3, color=colours[i], label=names[i])
    a2.set_xlabel("index within chunk")
    a2.set_ylabel("error (rad) ↓")
    a2.set_title("chunk-level error by index")
    a2.grid(alpha=0.3)
    if any(p.get("chunk_error") for p in pts):
        a2.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    fig.tight_layout()
    return fig


def joint_errors(points) -> bytes:
    return _png(joint_errors_figure(points))


METRIC_DIRECTIONS = {"smoothness": "higher is better ↑", "controllability": "higher is better ↑", "consistency": "higher is better ↑"}


def quality_metrics_figure(points):
    """Smoothness, controllability and consistency per method (paper Fig. 9b): one bar per point,
    the methods named once, on the left."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, _bar_height(len(points))), sharey=True)
    names = [label(p) for p in points]
    colours = [FAMILY_COLORS.get(p["method"], PALETTE[i % len(PALETTE)]) for i, p in enumerate(points)]
    for k, (ax, (key, direction)) in enumerate(zip(axes, METRIC_DIRECTIONS.items())):
        vals = [np.nan if p.get(key) is None else p[key] for p in points]
        ax.barh(range(len(points)), vals, color=colours)
        if k == 0:
            ax.set_yticks(range(len(points)), names, fontsize=7)
            ax.invert_yaxis()
        ax.set_title(f"{key} ({direction})", fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def quality_metrics(points) -> bytes:
    return _png(quality_metrics_figure(points))


def text_overlaps(fig) -> list[tuple[str, str]]:
    """Pairs of drawn, non-empty texts of ``fig`` whose rendered extents overlap (a readability
    check): titles, axis labels, legend entries, and the tick labels inside each axis' view."""
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    tick_labels, drawn_ticks = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                tick_labels.update((id(tick.label1), id(tick.label2)))
                if lo - 1e-9 <= tick.get_loc() <= hi + 1e-9:
                    drawn_ticks += [t for t in (tick.label1, tick.label2) if t.get_visible()]
    texts = [t for t in fig.findobj(Text) if id(t) not in tick_labels and t.get_visible()] + drawn_ticks
    boxes = []
    for t in texts:
        if t.get_text().strip():
            bb = t.get_window_extent(renderer)
            if bb.width > 0 and bb.height > 0:
                boxes.append((t.get_text(), bb.expanded(0.98, 0.9)))  # touching is not overlapping
    return [(a, b) for i, (a, ba) in enumerate(boxes) for b, bb in boxes[i + 1:] if ba.overlaps(bb)]


def retime_log_figures(doc) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    chunks = doc.get("chunks") or []
    settings = [s["setting"] for s in doc["settings"]]
    for k, name in enumerate(settings):
        rows = [r for r in chunks if r["setting"] == name]
        if rows:
            axes[0].plot([r["nominal_duration"] for r in rows], "-", color="#999", lw=1, label="nominal" if k == 0 else None)
            axes[0].plot([r["duration"] for r in rows], "-", color=PALETTE[k % len(PALETTE)], lw=1, label=f"retimed {name}")
            axes[1].hist([r["speedup"] for r in rows], bins=20, alpha=0.6, color=PALETTE[k % len(PALETTE)], label=name)
    axes[0].set_xlabel("chunk")
    axes[0].set_ylabel("duration (s)")
    axes[0].set_title("nominal vs retimed duration per chunk")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("speedup")
    axes[1].set_title("speedup per chunk")
    if chunks:
        axes[1].legend(fontsize=7)
    all_reasons = sorted({r for s in doc["settings"] for r in s["fallback_reasons"]})
    left = np.zeros(len(settings))
    for k, reason in enumerate(all_reasons):
        vals = np.array([s["fallback_reasons"].get(reason, 0) for s in doc["settings"]], dtype=float)
        axes[2].barh(range(len(settings)), vals, left=left, color=PALETTE[(k + 1) % len(PALETTE)], label=reason)
        left += vals
    axes[2].set_yticks(range(len(settings)), settings, fontsize=7)
    axes[2].set_xlabel("chunks")
    axes[2].set_title("fallbacks by reason")
    if all_reasons:
        axes[2].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    if not chunks:
        axes[0].text(0.5, 0.5, "run retime-log with --detail\nfor per-chunk rows", ha="center", va="center", transform=axes[0].transAxes)
        axes[1].text(0.5, 0.5, "no per-chunk rows", ha="center", va="center", transform=axes[1].transAxes)
    return _png(fig)
