"""The paper's experiments over several dataset seeds: headline figures, their mean and
spread, and which of the paper's conclusions hold on how many seeds.

Each seed is one ``metrics`` dict as ``eval --all`` writes it (``{"forward": ...,
"topdown": ..., "cliff": ...}``). ``headline`` flattens one into named figures beside the
paper's; ``mean_metrics`` averages the seeds leaf by leaf (what ``report.disagreements``
reads, so its sentences quote the means); ``conclusions`` counts the seeds on which each
of the paper's claims holds. Pure, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from robot_app.evaluation import paper

METHODS = ("histogram", "peaks", "distances")
_NAMES = {"histogram": "histograms", "peaks": "peaks", "distances": "distances"}


def _get(m: dict, *path):
    for k in path:
        if not isinstance(m, dict) or k not in m:
            return None
        m = m[k]
    return None if m is None else float(m)


def _lead(auroc: dict | None) -> float | None:
    if not auroc or any(auroc.get(k) is None for k in METHODS):
        return None
    return float(auroc["histogram"] - max(auroc["peaks"], auroc["distances"]))


def _fit5(fw: dict) -> float | None:
    fs = fw.get("fit_samples") if fw else None
    if not fs or 5 not in fs.get("per_surface", []):
        return None
    return float(fs["mean"][fs["per_surface"].index(5)])


def _rows() -> list[tuple[str, float | None, Callable[[dict], float | None], int]]:
    """(figure, the paper's value or None, getter on one seed's metrics, digits)."""
    rows: list = []
    for m in METHODS:
        rows.append(
            (
                f"Table I overall AUROC, {_NAMES[m]}",
                paper.TABLE1[m]["overall"],
                lambda x, m=m: _get(x, "forward", "auroc", m),
                2,
            )
        )
    rows.append(
        (
            "Table I lead of histograms over the better baseline",
            paper.TABLE1["histogram"]["overall"]
            - max(paper.TABLE1["peaks"]["overall"], paper.TABLE1["distances"]["overall"]),
            lambda x: _lead((x.get("forward") or {}).get("auroc")),
            2,
        )
    )
    for o in sorted(k for k in paper.TABLE1["histogram"] if k != "overall"):
        rows.append(
            (
                f"Table I histograms, {o}",
                paper.TABLE1["histogram"][o],
                lambda x, o=o: _get(x, "forward", "per_object", "histogram", o),
                2,
            )
        )
    for k, name in (("all", "all"), ("test_only", "test only"), ("all_but_test", "all but test")):
        rows.append(
            (
                f"Table II average, {name}",
                paper.TABLE2["average"][k],
                lambda x, k=k: _get(x, "forward", "per_surface", "average", k),
                2,
            )
        )
    for k in paper.TABLE3:
        rows.append(
            (
                f"Table III {paper.ABLATION_NAMES[k]}",
                paper.TABLE3[k],
                lambda x, k=k: _get(x, "forward", "ablation", k, "auroc"),
                2,
            )
        )
    rows.append(
        (
            "Fig. 9 mean AUROC, 5 frames per surface",
            paper.FIT_SAMPLES[5],
            lambda x: _fit5(x.get("forward")),
            2,
        )
    )
    rows.append(
        (
            "Components by AIC, forward histograms",
            paper.N_COMPONENTS["forward"],
            lambda x: _get(x, "forward", "n_components", "histogram"),
            1,
        )
    )
    for m in METHODS:
        rows.append(
            (
                f"Cliff range, {_NAMES[m]} (m)",
                paper.CLIFF_RANGE_M[m],
                lambda x, m=m: _get(x, "cliff", "cliff", m, "range_m"),
                2,
            )
        )
    for m in METHODS:
        rows.append(
            (
                f"Top-down AUROC, {_NAMES[m]}",
                None,
                lambda x, m=m: _get(x, "topdown", "auroc", m),
                2,
            )
        )
    return rows


def headline(metrics: dict) -> dict[str, float | None]:
    """One seed's named figures (``None`` where its metrics lack one)."""
    return {name: get(metrics) for name, _, get, _ in _rows()}


def _stats(values: list[float | None]) -> dict:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"n": 0, "mean": None, "sd": None, "min": None, "max": None}
    mean = sum(v) / len(v)
    sd = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return {"n": len(v), "mean": mean, "sd": sd, "min": min(v), "max": max(v)}


def summary(per_seed: list[dict]) -> dict[str, dict]:
    """Per figure: the paper's value, the seeds' values, and their mean, sample standard
    deviation, min and max (seeds lacking the figure left out)."""
    out = {}
    for name, ref, get, digits in _rows():
        values = [get(m) for m in per_seed]
        out[name] = {"paper": ref, "values": values, "digits": digits, **_stats(values)}
    return out


def record(per_seed: list[dict], seeds: list[int]) -> dict:
    """What ``seeds.json`` holds: the seeds, each one's headline figures, their summary
    and the claims' tally."""
    return {
        "seeds": list(seeds),
        "per_seed": [headline(m) for m in per_seed],
        "summary": summary(per_seed),
        "conclusions": conclusions(per_seed),
    }


def _claims() -> list[tuple[str, Callable[[dict], bool | None]]]:
    def fw(x, *p):
        return _get(x, "forward", *p)

    def beats_both(x, kind):
        a = [_get(x, kind, "auroc", m) for m in METHODS]
        return None if None in a else a[0] > max(a[1], a[2])

    def every_band(x):
        dvd = (x.get("forward") or {}).get("detection_vs_distance")
        if not dvd or "histogram" not in dvd:
            return None
        h = dvd["histogram"]["rate"]
        others = [dvd[m]["rate"] for m in ("peaks", "distances") if m in dvd]
        return all(r > max(o[i] for o in others) for i, r in enumerate(h))

    def cliff_furthest(x):
        r = [_get(x, "cliff", "cliff", m, "range_m") for m in METHODS]
        return None if None in r else r[0] >= max(r[1], r[2])

    def less(a, b):
        return None if a is None or b is None else a < b

    return [
        (
            "forward: histograms beat both baselines overall (Table I)",
            lambda x: beats_both(x, "forward"),
        ),
        (
            "forward: histograms lead by at least half the paper's margin (+0.105)",
            lambda x: (
                None
                if _lead((x.get("forward") or {}).get("auroc")) is None
                else _lead(x["forward"]["auroc"]) >= 0.105
            ),
        ),
        (
            "forward: peaks beat on-sensor distances overall (Table I)",
            lambda x: less(fw(x, "auroc", "distances"), fw(x, "auroc", "peaks")),
        ),
        (
            "forward: histograms detect more than both baselines in every distance band (Fig. 8)",
            every_band,
        ),
        (
            "forward: an unseen floor costs AUROC, all but test < test only (Table II)",
            lambda x: less(
                fw(x, "per_surface", "average", "all_but_test"),
                fw(x, "per_surface", "average", "test_only"),
            ),
        ),
        (
            "forward: one component costs AUROC (Table III)",
            lambda x: less(
                fw(x, "ablation", "one_component", "auroc"), fw(x, "ablation", "base", "auroc")
            ),
        ),
        (
            "forward: L1 normalisation helps (Table III)",
            lambda x: less(
                fw(x, "ablation", "no_normalisation", "auroc"), fw(x, "ablation", "base", "auroc")
            ),
        ),
        (
            "forward: ambient removal helps (Table III)",
            lambda x: less(
                fw(x, "ablation", "no_ambient", "auroc"), fw(x, "ablation", "base", "auroc")
            ),
        ),
        ("cliff: histograms see a cliff at least as far as both baselines", cliff_furthest),
        ("top-down: histograms beat both baselines", lambda x: beats_both(x, "topdown")),
    ]


def conclusions(per_seed: list[dict]) -> list[dict]:
    """Per claim of the paper: on how many seeds it holds, of how many that measure it."""
    out = []
    for claim, test in _claims():
        verdicts = [test(m) for m in per_seed]
        known = [v for v in verdicts if v is not None]
        out.append({"claim": claim, "holds": sum(bool(v) for v in known), "of": len(known)})
    return out


def mean_metrics(per_seed: list[dict]):
    """The seeds' metrics averaged leaf by leaf: numbers (and equal-length lists of them)
    by their mean over the seeds that have them; anything else (strings, lists that differ
    in length, such as ROC curves) from the first seed."""
    first = per_seed[0]
    if isinstance(first, dict):
        keys = [k for k in first if all(isinstance(m, dict) and k in m for m in per_seed)]
        out = {k: mean_metrics([m[k] for m in per_seed]) for k in keys}
        return out | {k: v for k, v in first.items() if k not in out}
    if isinstance(first, bool) or not all(_numeric(m) for m in per_seed):
        if isinstance(first, list) and all(
            isinstance(m, list) and len(m) == len(first) for m in per_seed
        ):
            return [mean_metrics([m[i] for m in per_seed]) for i in range(len(first))]
        return first
    v = [float(m) for m in per_seed if m is not None and math.isfinite(float(m))]
    return sum(v) / len(v) if v else None


def _numeric(x) -> bool:
    return x is None or (isinstance(x, int | float) and not isinstance(x, bool))


def seeds_md(per_seed: list[dict], seeds: list[int], baseline: dict | None = None) -> str:
    """The section of ``report.md``: the headline figures over the seeds (mean, standard
    deviation, range, each seed), beside the paper's, and the claims' tally. ``baseline``:
    another run's metrics (one seed), shown in its own column."""
    s = summary(per_seed)
    base = headline(baseline) if baseline is not None else None
    head = ["Figure", "Paper", f"Mean of {len(seeds)}", "SD", "Min-max", "Per seed"]
    if base is not None:
        head.insert(2, "Baseline run")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for name, r in s.items():
        d = r["digits"]

        def f(x, d=d):
            return "-" if x is None else f"{x:.{d}f}"

        cells = [
            name,
            f(r["paper"]),
            f(r["mean"]),
            f(r["sd"]),
            "-" if r["min"] is None else f"{f(r['min'])}-{f(r['max'])}",
            " ".join(f(v) for v in r["values"]),
        ]
        if base is not None:
            cells.insert(2, f(base[name]))
        lines.append("| " + " | ".join(cells) + " |")
    out = [
        f"## Over {len(seeds)} dataset seeds ({', '.join(map(str, seeds))})\n",
        "Each seed is a fresh draw of the three datasets (object placements, textures, "
        "noise) and of the study's random splits. SD is the sample standard deviation over "
        "the seeds."
        + (" The baseline column is one earlier run (see the header)." if base is not None else "")
        + "\n",
        "\n".join(lines) + "\n",
        "Which of the paper's conclusions hold, seed by seed:\n",
        "| Claim | Seeds where it holds |",
        "|---|---|",
    ]
    out += [f"| {c['claim']} | {c['holds']} of {c['of']} |" for c in conclusions(per_seed)]
    return "\n".join(out) + "\n"
