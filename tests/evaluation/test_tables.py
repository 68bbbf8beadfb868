import math

from robot_app.evaluation import paper, tables
from robot_app.evaluation.report import disagreements, report_md


def _forward_section():
    return {
        "auroc": {"histogram": 0.9, "peaks": 0.7, "distances": 0.5},
        "per_object": {
            "histogram": {"wall": 1.0, "sd_card": 0.6},
            "peaks": {"wall": 0.8, "sd_card": 0.5},
            "distances": {"wall": 0.7, "sd_card": float("nan")},
        },
        "n_components": {"histogram": 3, "peaks": 2, "distances": 1},
    }


def test_table1_puts_the_papers_figure_beside_ours():
    header, rows = tables.table1(_forward_section())
    assert header == ["Method", "Overall", "sd_card", "wall"]
    assert rows[0] == ["Ours (histograms)", "0.90 (0.84)", "0.60 (0.76)", "1.00 (0.89)"]
    assert rows[2][0] == paper.METHOD_NAMES["distances"]
    assert rows[2][2] == "- (0.70)"  # our NaN shows as "-"
    # without the comparison (another kind of dataset): ours only
    assert tables.table1(_forward_section(), compare=False)[1][0][1] == "0.90"


def test_table2_and_table3_rows():
    per = {
        "tile": {"all": 0.91, "test_only": 0.95, "all_but_test": 0.5},
        "average": {"all": 0.9, "test_only": 0.9, "all_but_test": 0.6},
    }
    header, rows = tables.table2(per)
    assert header == ["Test surface", "All", "Test only", "All but test"]
    assert rows == [
        ["tile", "0.91 (0.84)", "0.95 (0.97)", "0.50 (0.48)"],
        ["(average)", "0.90 (0.84)", "0.90 (0.89)", "0.60 (0.71)"],
    ]
    header, rows = tables.table3({"base": {"auroc": 0.88}, "one_component": {"auroc": 0.7}})
    assert rows == [["Base", "0.88", "0.84"], ["One Gaussian component (c = 1)", "0.70", "0.63"]]


def test_cliff_and_markdown():
    cliff = {
        "histogram": {"range_m": 0.40, "beyond_m": math.nan, "distances_m": [0.05], "rate": [1.0]},
        "peaks": {"range_m": 0.0, "beyond_m": 0.05, "distances_m": [0.05], "rate": [0.0]},
    }
    _, rows = tables.cliff_table(cliff)
    assert rows[0] == ["Ours (histograms)", "40 cm", "35 cm", "-", "45 cm"]
    assert rows[1] == ["Histogram peaks", "0 cm", "25 cm", "5 cm", "-"]
    md = tables.markdown((["a", "b"], [["1", "2"]])).splitlines()
    assert md == ["| a | b |", "|---|---|", "| 1 | 2 |"]


def test_report_names_the_disagreements_it_sees():
    sec = _forward_section()
    notes = disagreements({"forward": sec})
    assert "histograms 0.90 (paper 0.84)" in notes[0]
    assert any("baselines do much better" in n for n in notes)  # peaks 0.70 vs 0.63
    # a section that agrees with the paper raises no baseline note
    agree = dict(sec, auroc={"histogram": 0.84, "peaks": 0.63, "distances": 0.60})
    assert not any("baselines do much better" in n for n in disagreements({"forward": agree}))
    md = report_md(
        {
            "forward": {
                **sec,
                "n_frames": 3,
                "n_fit": 1,
                "n_test_planar": 1,
                "n_test_deviation": 1,
                "source": "x",
                "meta": {},
                "calibrated": {},
            }
        },
        {"forward": {"roc": "forward_roc.png"}},
        "# title\n",
    )
    assert md.startswith("# title") and "0.90 (0.84)" in md and "forward_roc.png" in md
