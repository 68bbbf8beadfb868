"""PNG plots of the experiments (matplotlib's object API: no pyplot, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from robot_app.evaluation.paper import METHOD_NAMES

COLOURS = {"histogram": "tab:blue", "peaks": "tab:orange", "distances": "tab:green"}


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def roc(section: dict, path: Path, title: str) -> Path:
    fig = Figure(figsize=(4.6, 4.2))
    ax = fig.add_subplot()
    for m, c in section["roc"].items():
        label = f"{METHOD_NAMES.get(m, m)} (AUROC {section['auroc'][m]:.2f})"
        ax.plot(c["fpr"], c["tpr"], color=COLOURS.get(m), label=label)
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax.set(xlabel="False positive rate", ylabel="True positive rate", title=title)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.legend(loc="lower right", fontsize=7)
    return _save(fig, path)


def fit_samples(curve: dict, path: Path, title: str, paper_points: dict | None = None) -> Path:
    fig = Figure(figsize=(4.8, 3.6))
    ax = fig.add_subplot()
    x = np.array(curve["total"])
    ax.fill_between(x, curve["min"], curve["max"], alpha=0.25, color="tab:blue", label="min-max")
    ax.plot(x, curve["mean"], color="tab:blue", marker="o", ms=3, label="mean (ours)")
    n_surf = x[0] // curve["per_surface"][0] if curve["per_surface"] else 1
    for per, v in (paper_points or {}).items():
        ax.plot([per * n_surf], [v], "k*", ms=9, label="paper (mean)")
    ax.set(
        xlabel="Fitting frames (evenly per surface)",
        ylabel="AUROC",
        title=f"{title} ({curve['repeats']} repeats)",
    )
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def detection_vs_distance(dvd: dict, path: Path, title: str) -> Path:
    fig = Figure(figsize=(5.2, 3.6))
    ax = fig.add_subplot()
    methods = list(dvd)
    edges = np.array(dvd[methods[0]]["edges_m"]) * 100
    centres = (edges[:-1] + edges[1:]) / 2
    w = (edges[1] - edges[0]) / (len(methods) + 1)
    for i, m in enumerate(methods):
        ax.bar(
            centres + (i - (len(methods) - 1) / 2) * w,
            dvd[m]["rate"],
            width=w,
            color=COLOURS.get(m),
            label=METHOD_NAMES.get(m, m),
        )
    ax.set(xlabel="Distance to the object (cm)", ylabel="Detection rate at < 5% FPR", title=title)
    ax.set_ylim(0, 1.05)
    ax.set_xticks(edges)
    ax.legend(fontsize=7)
    return _save(fig, path)


def cliff(section: dict, path: Path, title: str, paper_range_m: dict | None = None) -> Path:
    """Detection rate by distance; dotted lines: the paper's ranges (``paper_range_m``)."""
    fig = Figure(figsize=(5.2, 3.6))
    ax = fig.add_subplot()
    for m, c in section.items():
        d = np.array(c["distances_m"]) * 100
        ax.plot(d, c["rate"], marker="o", ms=3, color=COLOURS.get(m), label=METHOD_NAMES.get(m, m))
        if paper_range_m and m in paper_range_m:
            ax.axvline(100 * paper_range_m[m], color=COLOURS.get(m), ls=":", lw=1.2)
    ax.set(
        xlabel="Distance to the edge (cm)",
        ylabel="Cliffs detected (no false positive)",
        title=title + (" (dotted: the paper's ranges)" if paper_range_m else ""),
    )
    ax.set_ylim(-0.02, 1.05)
    ax.legend(fontsize=7)
    return _save(fig, path)


def write_plots(kind: str, section: dict, out_dir: Path) -> dict[str, str]:
    """Every plot the section allows, into ``out_dir``; returns ``{name: file name}``."""
    from robot_app.evaluation.paper import CLIFF_RANGE_M, FIT_SAMPLES

    out_dir.mkdir(parents=True, exist_ok=True)
    made = {}
    made["roc"] = roc(section, out_dir / f"{kind}_roc.png", f"{kind}: ROC").name
    if "fit_samples" in section:
        pts = FIT_SAMPLES if kind == "forward" else None
        p = fit_samples(section["fit_samples"], out_dir / f"{kind}_fit_samples.png", kind, pts)
        made["fit_samples"] = p.name
    if "detection_vs_distance" in section:
        p = detection_vs_distance(
            section["detection_vs_distance"], out_dir / f"{kind}_detection_vs_distance.png", kind
        )
        made["detection_vs_distance"] = p.name
    if "cliff" in section:
        ref = CLIFF_RANGE_M if kind == "cliff" else None
        made["cliff"] = cliff(section["cliff"], out_dir / f"{kind}_cliff.png", kind, ref).name
    return made
