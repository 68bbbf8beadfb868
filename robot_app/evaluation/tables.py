"""Table builders: our results beside the paper's, as ``(header, rows)`` of strings.

Each builder takes one section of ``metrics.json`` (see ``robot_app.evaluation.run``) and
returns plain rows; ``markdown`` renders them. A cell "0.88 (0.84)" is ours, then the
paper's; "-" where the paper has no figure.
"""

from __future__ import annotations

import math

from robot_app.evaluation import paper

Table = tuple[list[str], list[list[str]]]


def fmt(x: float | None, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def pair(ours: float | None, theirs: float | None) -> str:
    """ "ours (paper)"; just ours when the paper has no figure."""
    return fmt(ours) if theirs is None else f"{fmt(ours)} ({fmt(theirs)})"


def cm(x_m: float | None) -> str:
    if x_m is None or (isinstance(x_m, float) and math.isnan(x_m)):
        return "-"
    return f"{100 * x_m:.0f} cm"


def markdown(table: Table) -> str:
    header, rows = table
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table1(sec: dict, compare: bool = True) -> Table:
    """Overall and per-object AUROC per method (Table I)."""
    methods = list(sec["auroc"])
    objects = sorted({o for m in methods for o in sec["per_object"][m]})
    header = ["Method", "Overall", *objects]
    rows = []
    for m in methods:
        ref = paper.TABLE1.get(m, {}) if compare else {}
        cells = [pair(sec["auroc"][m], ref.get("overall"))]
        cells += [pair(sec["per_object"][m].get(o), ref.get(o)) for o in objects]
        rows.append([paper.METHOD_NAMES.get(m, m), *cells])
    return header, rows


def table2(per_surface: dict) -> Table:
    """Histogram-method AUROC per test surface by training surfaces (Table II)."""
    header = ["Test surface", "All", "Test only", "All but test"]
    rows = []
    keys = ("all", "test_only", "all_but_test")
    for s, row in per_surface.items():
        ref = paper.TABLE2.get(s, {})
        name = "(average)" if s == "average" else s
        rows.append([name, *(pair(row[k], ref.get(k)) for k in keys)])
    return header, rows


def table3(ablation: dict, compare: bool = True) -> Table:
    """The ablation (Table III): ours and (``compare``) the paper's AUROC side by side."""
    header = ["Variant", "AUROC (ours)", *(["AUROC (paper)"] if compare else [])]
    rows = [
        [
            paper.ABLATION_NAMES.get(k, k),
            fmt(v["auroc"]),
            *([fmt(paper.TABLE3.get(k))] if compare else []),
        ]
        for k, v in ablation.items()
    ]
    return header, rows


def fit_samples_table(curve: dict, compare: bool = True) -> Table:
    header = ["Per surface", "Total", "Mean AUROC", "Min", "Max"]
    header += ["Paper (mean)"] if compare else []
    rows = []
    for i, n in enumerate(curve["per_surface"]):
        row = [
            str(n),
            str(curve["total"][i]),
            fmt(curve["mean"][i]),
            fmt(curve["min"][i]),
            fmt(curve["max"][i]),
        ]
        rows.append(row + ([fmt(paper.FIT_SAMPLES.get(n))] if compare else []))
    return header, rows


def distance_table(dvd: dict) -> Table:
    """Detection rate per distance bin at < 5% false positives (Fig. 8)."""
    methods = list(dvd)
    edges = dvd[methods[0]]["edges_m"]
    header = ["Distance", "n", *(paper.METHOD_NAMES.get(m, m) for m in methods)]
    rows = []
    for i in range(len(edges) - 1):
        row = [f"{100 * edges[i]:.0f}-{100 * edges[i + 1]:.0f} cm", str(dvd[methods[0]]["n"][i])]
        row += [fmt(dvd[m]["rate"][i]) for m in methods]
        rows.append(row)
    rows.append(["threshold's test FPR", "", *(fmt(dvd[m]["fpr"], 3) for m in methods)])
    return header, rows


def cliff_table(cliff: dict) -> Table:
    header = [
        "Method",
        "Every cliff detected up to (ours)",
        "(paper)",
        "None detected from (ours)",
        "(paper)",
    ]
    rows = [
        [
            paper.METHOD_NAMES.get(m, m),
            cm(c["range_m"]),
            cm(paper.CLIFF_RANGE_M.get(m)),
            cm(c["beyond_m"]),
            cm(paper.CLIFF_NONE_FROM_M.get(m)),
        ]
        for m, c in cliff.items()
    ]
    return header, rows


def cliff_rate_table(cliff: dict) -> Table:
    methods = list(cliff)
    dists = cliff[methods[0]]["distances_m"]
    header = ["Distance to the edge", *(paper.METHOD_NAMES.get(m, m) for m in methods)]
    rows = [[cm(d), *(fmt(cliff[m]["rate"][i]) for m in methods)] for i, d in enumerate(dists)]
    return header, rows


def calibrated_table(cal: dict) -> Table:
    header = [
        "Method",
        "Calibration frames",
        "Target FPR",
        "Achieved FPR",
        "Planar test frames",
        "Detection rate",
    ]
    rows = [
        [
            paper.METHOD_NAMES.get(m, m),
            str(c["n_calibration"]),
            fmt(c["target_fpr"], 3),
            fmt(c["fpr"], 3),
            str(c["n_planar"]),
            fmt(c["tpr"]),
        ]
        for m, c in cal.items()
    ]
    return header, rows


def localisation_table(loc: dict) -> Table:
    header = [
        "Method",
        "Column right (all object frames)",
        "n",
        "Majority-column baseline",
        "Column right (flagged frames)",
        "n flagged",
    ]
    rows = []
    for m, r in loc.items():
        fl = r.get("flagged") or {}
        rows.append(
            [
                paper.METHOD_NAMES.get(m, m),
                fmt(r["accuracy"]),
                str(r["n"]),
                fmt(r["majority_baseline"]),
                fmt(fl.get("accuracy")),
                str(fl.get("n", 0)),
            ]
        )
    return header, rows


def components_table(n_components: dict, kind: str) -> Table:
    ref = paper.N_COMPONENTS.get(kind)
    header = ["Method", "Components (AIC)", "Paper"]
    rows = [
        [paper.METHOD_NAMES.get(m, m), str(c), str(ref) if m == "histogram" and ref else "-"]
        for m, c in n_components.items()
    ]
    return header, rows
