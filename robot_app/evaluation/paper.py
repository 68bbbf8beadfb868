"""The paper's reported figures (Sifferman et al., Sec. V), to print beside ours.

``None`` where the paper gives only a plot. Keys match ``robot_app.evaluation.study``.
"""

from __future__ import annotations

METHOD_NAMES = {
    "histogram": "Ours (histograms)",
    "peaks": "Histogram peaks",
    "distances": "Proprietary (on-sensor) distances",
}

TABLE1 = {  # forward-facing AUROC: overall, then per object
    "histogram": {
        "overall": 0.84,
        "bottle_cap": 0.83,
        "cable": 0.87,
        "chair": 0.80,
        "fork": 0.84,
        "glove": 0.87,
        "sd_card": 0.76,
        "tennis_ball": 0.86,
        "wall": 0.89,
    },
    "peaks": {
        "overall": 0.63,
        "bottle_cap": 0.61,
        "cable": 0.65,
        "chair": 0.61,
        "fork": 0.63,
        "glove": 0.66,
        "sd_card": 0.57,
        "tennis_ball": 0.71,
        "wall": 0.62,
    },
    "distances": {
        "overall": 0.60,
        "bottle_cap": 0.58,
        "cable": 0.55,
        "chair": 0.59,
        "fork": 0.54,
        "glove": 0.63,
        "sd_card": 0.70,
        "tennis_ball": 0.52,
        "wall": 0.68,
    },
}

# histogram method, AUROC by training surfaces: all (75), test only (15), all but test (60)
TABLE2 = {
    "white_paper": {"all": 0.85, "test_only": 0.99, "all_but_test": 0.60},
    "patterned_carpet": {"all": 0.83, "test_only": 0.65, "all_but_test": 0.70},
    "solid_carpet": {"all": 0.84, "test_only": 0.92, "all_but_test": 0.79},
    "tile": {"all": 0.84, "test_only": 0.97, "all_but_test": 0.48},
    "wood": {"all": 0.83, "test_only": 0.91, "all_but_test": 0.62},
    "average": {"all": 0.84, "test_only": 0.89, "all_but_test": 0.71},
}

TABLE3 = {  # ablation, forward-facing AUROC
    "base": 0.84,
    "no_ambient": 0.82,
    "no_normalisation": 0.78,
    "no_norm_no_ambient": 0.76,
    "one_component": 0.63,
    "none_of_them": 0.53,
}

ABLATION_NAMES = {
    "base": "Base",
    "no_ambient": "No ambient light correction (a_i = 0)",
    "no_normalisation": "No normalisation",
    "no_norm_no_ambient": "No normalisation or ambient light correction",
    "one_component": "One Gaussian component (c = 1)",
    "none_of_them": "No norm., no ALC and one component",
}

N_COMPONENTS = {"forward": 10, "topdown": 4}  # chosen by AIC in the paper
FIT_SAMPLES = {5: 0.80}  # per surface -> mean AUROC quoted in the text
CLIFF_RANGE_M = {"histogram": 0.35, "peaks": 0.25, "distances": 0.10}
CLIFF_NONE_FROM_M = {"histogram": 0.45}  # "cliffs 45 cm away or further are not detected"
TOPDOWN_NOTE = (
    "the paper plots the top-down ROC curves only; its text says the histogram method "
    "performs about as well as the forward set fitted on solid carpet alone (0.92)"
)
