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


def speed_vs_success(groups: dict) -> bytes:
    """groups: title -> list of points (method, rate, sr, sr_se, sod)."""
    plt = _plt()
    n = len(groups)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 4.2), squeeze=False)
    methods = sorted({p["method"] for pts in groups.values() for p in pts})
    color = {m: PALETTE[i % len(PALETTE)] for i, m in enumerate(methods)}
    for ax, (title, pts) in zip(axes[0], groups.items()):
        pts = [p for p in pts if p.get("sod") is not None and p.get("sr") is not None]
        for p in pts:
            ax.errorbar(p["sod"], p["sr"], yerr=p.get("sr_se") or 0, fmt="o", color=color[p["method"]], capsize=3)
            ax.annotate(label(p), (p["sod"], p["sr"]), textcoords="offset points", xytext=(4, 4), fontsize=7)
        front = pareto_front([(p["sod"], p["sr"]) for p in pts])
        if len(front) > 1:
            ax.plot([pts[i]["sod"] for i in front], [pts[i]["sr"] for i in front], "--", color="#555", lw=1, label="Pareto front")
        ax.set_title(title)
        ax.set_xlabel("speedup over demonstration (SOD) →")
        ax.set_ylabel("success rate →")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        for m in methods:
            ax.plot([], [], "o", color=color[m], label=m)
        ax.legend(fontsize=7, loc="lower left")
    return _png(fig)


def joint_errors(points) -> bytes:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 3.8))
    pts = [p for p in points if p.get("joint_error") is not None]
    names = [label(p) for p in pts]
    a1.bar(range(len(pts)), [p["joint_error"] for p in pts], color=[PALETTE[i % len(PALETTE)] for i in range(len(pts))])
    a1.set_xticks(range(len(pts)), names, rotation=45, ha="right", fontsize=7)
    a1.set_ylabel("joint error (rad) ↓")
    a1.set_title("joint error per method")
    for i, p in enumerate(pts):
        ce = [np.nan if v is None else v for v in (p.get("chunk_error") or [])]
        if ce:
            a2.plot(range(len(ce)), ce, "-o", ms=3, color=PALETTE[i % len(PALETTE)], label=names[i])
    a2.set_xlabel("index within chunk")
    a2.set_ylabel("error (rad) ↓")
    a2.set_title("chunk-level error by index")
    a2.grid(alpha=0.3)
    if pts:
        a2.legend(fontsize=7)
    return _png(fig)


METRIC_DIRECTIONS = {"smoothness": "higher is better ↑", "controllability": "higher is better ↑", "consistency": "higher is better ↑"}


def quality_metrics(points) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    names = [label(p) for p in points]
    for ax, (key, direction) in zip(axes, METRIC_DIRECTIONS.items()):
        vals = [np.nan if p.get(key) is None else p[key] for p in points]
        ax.bar(range(len(points)), vals, color=[PALETTE[i % len(PALETTE)] for i in range(len(points))])
        ax.set_xticks(range(len(points)), names, rotation=45, ha="right", fontsize=7)
        ax.set_title(f"{key} ({direction})")
        ax.grid(alpha=0.3, axis="y")
    return _png(fig)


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
