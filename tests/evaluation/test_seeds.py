"""The report over several dataset seeds: figures, their spread, the claims' tally."""

import math

import pytest

from robot_app.evaluation import seeds
from robot_app.evaluation.report import disagreements, report_md


def _metrics(h, p, d, *, cliff=(0.5, 0.25, 0.1), one_comp=0.8, bands=(0.9, 0.8), roc=3):
    return {
        "forward": {
            "auroc": {"histogram": h, "peaks": p, "distances": d},
            "per_object": {"histogram": {"wall": 1.0, "cable": h - 0.2}},
            "n_components": {"histogram": 12, "peaks": 3, "distances": 2},
            "roc": {"histogram": {"fpr": [0.0] * roc, "tpr": [1.0] * roc}},
            "ablation": {
                "base": {"auroc": h},
                "one_component": {"auroc": one_comp},
                "no_ambient": {"auroc": h - 0.01},
                "no_normalisation": {"auroc": h + 0.01},
            },
            "detection_vs_distance": {
                "histogram": {"rate": list(bands), "edges_m": [0.1, 0.2, 0.3]},
                "peaks": {"rate": [0.7, 0.75], "edges_m": [0.1, 0.2, 0.3]},
            },
            "source": "seed",
        },
        "cliff": {
            "auroc": {"histogram": 0.9, "peaks": 0.6, "distances": 0.6},
            "cliff": {m: {"range_m": r} for m, r in zip(seeds.METHODS, cliff, strict=True)},
        },
    }


def test_summary_gives_mean_sample_sd_and_range_beside_the_paper():
    per = [_metrics(0.9, 0.7, 0.6), _metrics(0.8, 0.75, 0.6), _metrics(0.85, 0.6, 0.65)]
    s = seeds.summary(per)
    h = s["Table I overall AUROC, histograms"]
    assert h["paper"] == pytest.approx(0.84)
    assert h["values"] == pytest.approx([0.9, 0.8, 0.85], abs=1e-12)
    assert h["mean"] == pytest.approx(0.85, abs=1e-12)
    assert h["sd"] == pytest.approx(0.05, abs=1e-12)  # sample SD (n - 1)
    assert (h["min"], h["max"]) == pytest.approx((0.8, 0.9), abs=1e-12)
    lead = s["Table I lead of histograms over the better baseline"]
    assert lead["values"] == pytest.approx([0.2, 0.05, 0.2], abs=1e-12)
    assert lead["paper"] == pytest.approx(0.21, abs=1e-12)
    # a figure no seed measured (no top-down here, no Table II) is empty, not zero
    assert s["Top-down AUROC, histograms"]["n"] == 0
    assert s["Table II average, all"]["mean"] is None


def test_conclusions_count_the_seeds_each_claim_holds_on():
    per = [
        _metrics(0.9, 0.7, 0.6),  # all hold
        _metrics(0.7, 0.75, 0.6, cliff=(0.2, 0.25, 0.1), one_comp=0.9, bands=(0.9, 0.8)),
        _metrics(0.85, 0.6, 0.65, bands=(0.9, 0.75)),  # a tie in a band is not a lead
    ]
    c = {x["claim"]: (x["holds"], x["of"]) for x in seeds.conclusions(per)}
    assert c["forward: histograms beat both baselines overall (Table I)"] == (2, 3)
    assert c["forward: peaks beat on-sensor distances overall (Table I)"] == (2, 3)
    assert c["forward: one component costs AUROC (Table III)"] == (2, 3)
    assert c["cliff: histograms see a cliff at least as far as both baselines"] == (2, 3)
    key = "forward: histograms detect more than both baselines in every distance band (Fig. 8)"
    assert c[key] == (2, 3)
    assert c["forward: L1 normalisation helps (Table III)"] == (0, 3)
    assert c["forward: ambient removal helps (Table III)"] == (3, 3)
    # claims no seed can judge are "of 0", never counted as holding
    assert c["top-down: histograms beat both baselines"] == (0, 0)


def test_mean_metrics_averages_numbers_and_keeps_the_rest_from_the_first_seed():
    a, b = _metrics(0.9, 0.7, 0.6, roc=3), _metrics(0.8, 0.5, 0.6, roc=5)
    b["cliff"]["cliff"]["distances"]["range_m"] = None  # never detected on that seed
    b["forward"]["per_object"]["histogram"]["cable"] = math.nan
    m = seeds.mean_metrics([a, b])
    assert m["forward"]["auroc"]["histogram"] == pytest.approx(0.85, abs=1e-12)
    assert m["forward"]["detection_vs_distance"]["histogram"]["rate"] == pytest.approx(
        [0.9, 0.8], abs=1e-12
    )
    assert len(m["forward"]["roc"]["histogram"]["fpr"]) == 3  # lengths differ: the first's
    assert m["forward"]["source"] == "seed"
    assert m["cliff"]["cliff"]["distances"]["range_m"] == pytest.approx(0.1, abs=1e-12)
    assert m["forward"]["per_object"]["histogram"]["cable"] == pytest.approx(0.7, abs=1e-12)
    # what the report's sentences read, they read as means
    notes = disagreements(m)
    assert "histograms 0.85 (paper 0.84)" in notes[0] and "peaks 0.60" in notes[0]


def test_the_seeds_section_lands_in_the_report_with_a_baseline_column():
    per = [_metrics(0.9, 0.7, 0.6), _metrics(0.8, 0.85, 0.6)]
    sec = seeds.seeds_md(per, [3, 4], baseline=_metrics(0.7, 0.7, 0.7))
    assert "## Over 2 dataset seeds (3, 4)" in sec
    row = next(x for x in sec.splitlines() if x.startswith("| Table I overall AUROC, hist"))
    assert row.split(" | ")[1:6] == ["0.84", "0.70", "0.85", "0.07", "0.80-0.90"]
    assert "| forward: histograms beat both baselines overall (Table I) | 1 of 2 |" in sec
    md = report_md(
        {},  # no dataset sections: just the notes and this one
        {},
        "# r\n",
        notes_metrics=seeds.mean_metrics(per),
        notes_label="means over 2 seeds",
        seeds_section=sec,
    )
    assert md.index("disagree") < md.index("## Over 2 dataset seeds")
    assert "histograms 0.85 (paper 0.84)" in md  # the sentences: the means
    assert "The figures in this list are means over 2 seeds" in md
