"""``report.md``: the tables (ours beside the paper's), the plots, and where they disagree."""

from __future__ import annotations

from robot_app.evaluation import paper, tables

GAP = 0.05  # AUROC differences larger than this are called out as disagreements

TITLES = {
    "forward": "Forward-facing obstacle detection (Table I-III, Fig. 7-9)",
    "topdown": "Top-down obstacle detection (Fig. 7)",
    "cliff": "Cliff detection (Sec. V-D)",
}


def _md(t) -> str:
    return tables.markdown(t) + "\n"


def section_md(kind: str, sec: dict, plots: dict[str, str]) -> str:
    compare = kind == "forward"
    out = [f"## {TITLES.get(kind, f'Dataset {kind}')}\n"]
    meta = sec.get("meta", {})
    out.append(
        f"{sec['n_frames']} frames from `{sec['source']}` (kind `{kind}`"
        + (
            f", seed {meta['seed']}, {meta['rays_per_zone']} rays per zone"
            if "seed" in meta
            else ""
        )
        + f"): {sec['n_fit']} planar frames fit each model, {sec['n_test_planar']} held-out "
        f"planar and {sec['n_test_deviation']} deviation frames test it.\n"
    )
    out.append(
        "### AUROC, overall and per object" + (" (Table I: ours (paper))" if compare else "")
    )
    out.append(_md(tables.table1(sec, compare=compare)))
    if kind == "topdown":
        out.append(f"Paper: {paper.TOPDOWN_NOTE}.\n")
    out.append("Components chosen by AIC:\n")
    out.append(_md(tables.components_table(sec["n_components"], kind)))
    out.append(f"![ROC curves]({plots['roc']})\n")
    if "detection_vs_distance" in sec:
        out.append("### Detection rate against distance (Fig. 8)")
        out.append(
            "At each method's threshold that keeps the test false-positive rate under 5%. "
            "The paper gives this as a plot only (ours higher than both baselines at every "
            "distance).\n"
        )
        out.append(_md(tables.distance_table(sec["detection_vs_distance"])))
        out.append(f"![detection vs distance]({plots['detection_vs_distance']})\n")
    if "per_surface" in sec:
        out.append("### By training surfaces (Table II: ours (paper))")
        out.append(_md(tables.table2(sec["per_surface"])))
    if "ablation" in sec:
        out.append("### Ablation" + (" (Table III)" if compare else ""))
        out.append(_md(tables.table3(sec["ablation"], compare=compare)))
    if "fit_samples" in sec:
        out.append(
            "### AUROC against the number of fitting frames" + (" (Fig. 9)" if compare else "")
        )
        out.append(_md(tables.fit_samples_table(sec["fit_samples"], compare=compare)))
        out.append(f"![fitting samples]({plots['fit_samples']})\n")
    if "cliff" in sec:
        out.append("### Cliff range (threshold: no false positive on the held-out table top)")
        out.append(_md(tables.cliff_table(sec["cliff"])))
        out.append(_md(tables.cliff_rate_table(sec["cliff"])))
        out.append(f"![cliff detection]({plots['cliff']})\n")
    out.append("### Beyond the paper: the calibrated threshold")
    out.append(
        "`is_deviation` flags a frame whose conformal p-value (its log-likelihood ranked "
        "among reference scores of the calibration frames; `robot_app.detection.detector`) "
        "is at most `target_fpr`. What it achieves on the held-out planar frames (few "
        "frames: a coarse estimate):\n"
    )
    out.append(_md(tables.calibrated_table(sec["calibrated"])))
    few = {c["n_calibration"] for c in sec["calibrated"].values()}
    for n in sorted(few):
        target = next(iter(sec["calibrated"].values()))["target_fpr"]
        if 1.0 / (n + 1) > target:
            out.append(
                f"With {n} calibration frames the smallest p-value is 1/{n + 1} = "
                f"{1 / (n + 1):.3f} > {target:g}: `is_deviation` cannot fire at all (the "
                "robot calibrates on 30+ frames per sensor; the paper's 15 are too few for "
                "this threshold).\n"
            )
    if "localisation" in sec:
        out.append("### Beyond the paper: which column holds the object")
        out.append(
            "The column (left / centre / right looking out, from the one zone table at the "
            f"mount's roll {meta.get('roll_deg', 0.0):g} deg) of the zone with the highest "
            "per-zone deviation probability, against the column of the object's bearing. "
            "Walls and chairs span every column and are left out.\n"
        )
        out.append(_md(tables.localisation_table(sec["localisation"])))
    return "\n".join(out)


def disagreements(metrics: dict) -> list[str]:
    """Sentences naming where our figures and the paper's differ, with likely reasons."""
    notes = []
    fw = metrics.get("forward")
    if fw:
        ours, ref = fw["auroc"], {m: paper.TABLE1[m]["overall"] for m in paper.TABLE1}
        gap_ours = ours["histogram"] - max(ours["peaks"], ours["distances"])
        gap_ref = ref["histogram"] - max(ref["peaks"], ref["distances"])
        notes.append(
            f"**Table I.** Overall AUROC: histograms {ours['histogram']:.2f} (paper "
            f"{ref['histogram']:.2f}), peaks {ours['peaks']:.2f} ({ref['peaks']:.2f}), "
            f"distances {ours['distances']:.2f} ({ref['distances']:.2f}); the method's lead "
            f"over the better baseline is {gap_ours:+.2f} (paper {gap_ref:+.2f})."
        )
        if ours["peaks"] - ref["peaks"] > GAP or ours["distances"] - ref["distances"] > GAP:
            notes.append(
                "The distance-only baselines do much better in simulation. Likely reasons: "
                "the emulated floor is exactly planar and the mount exactly repeatable (no "
                "tilt or height error between captures, no robot vibration), so a zone's "
                "distance varies only with texture and shot noise and a small object's "
                "shift stands out; the emulated on-sensor peak finder is a model of the "
                "proprietary one, fitted to a white plane square to the sensor only."
            )
        hard = [
            o
            for o, v in fw["per_object"]["histogram"].items()
            if v < paper.TABLE1["histogram"].get(o, 0) - GAP
        ]
        easy = [
            o
            for o, v in fw["per_object"]["histogram"].items()
            if v > paper.TABLE1["histogram"].get(o, 1) + GAP
        ]
        if easy:
            notes.append(
                f"Per object, the simulation finds {', '.join(easy)} easier than the paper "
                "did: in the emulator a solid on an exactly flat floor, seen from an exactly "
                "repeated mount, changes the returns of the rays it blocks cleanly, without "
                "the real captures' clutter, mount jitter and placement uncertainty."
            )
        if hard:
            notes.append(
                f"It finds {', '.join(hard)} harder: thin, low-lying or dark objects (a 3.5 "
                "mm rubber cable, a 2 mm SD card) change few rays' returns, and at 60-73 "
                "deg incidence a 2-3 mm step moves a return by a fraction of a bin; the "
                "emulated materials may also lack the real objects' contrast in the "
                "infrared (the rubber cable is dark, 0.08 albedo)."
            )
        dvd = fw.get("detection_vs_distance")
        if dvd:
            e = dvd["histogram"]["edges_m"]
            behind = [
                f"{100 * e[i]:.0f}-{100 * e[i + 1]:.0f} cm"
                for i, r in enumerate(dvd["histogram"]["rate"])
                if any(dvd[m]["rate"][i] >= r for m in ("peaks", "distances") if m in dvd)
            ]
            if behind:
                notes.append(
                    "**Fig. 8.** The paper's method leads at every distance; here a baseline "
                    f"matches or beats it at {', '.join(behind)}: far objects fill a small "
                    "part of a zone, and in the emulator their peak shifts the distance "
                    "estimates as cleanly as it changes the histogram."
                )
        ps = fw.get("per_surface", {}).get("average")
        if ps:
            r = paper.TABLE2["average"]
            notes.append(
                f"**Table II.** Averages: All {ps['all']:.2f} ({r['all']:.2f}), Test only "
                f"{ps['test_only']:.2f} ({r['test_only']:.2f}), All but test "
                f"{ps['all_but_test']:.2f} ({r['all_but_test']:.2f})."
            )
            if ps["all_but_test"] - r["all_but_test"] > GAP:
                notes.append(
                    "Models generalise to an unseen surface far better in simulation. The "
                    "emulated materials differ mainly in mean albedo, which the L1 "
                    "normalisation removes, and in a texture that is a smooth random field; "
                    "real floors also differ in their angular reflectance (BRDF) and "
                    "sub-surface scattering, which change the *shape* of the return at a "
                    "grazing 60-73 deg incidence. Here the floors' reflectance against "
                    "incidence comes from literature values, not from these floors: Wolff's "
                    "Fresnel factor with Oren-Nayar roughness for paper, tile and wood, "
                    "Lambert's cosine for the carpets (`sim/materials.py`); only the tile "
                    "has a specular lobe."
                )
            if ps["test_only"] - ps["all"] < r["test_only"] - r["all"] - GAP:
                notes.append(
                    "Fitting on the test surface alone helps less than in the paper, for "
                    "the same reason: the five emulated surfaces, once normalised, look "
                    "alike, so one surface's model is hardly tighter than all five's."
                )
        ab = fw.get("ablation")
        if ab:
            d1 = ab["base"]["auroc"] - ab["one_component"]["auroc"]
            p1 = paper.TABLE3["base"] - paper.TABLE3["one_component"]
            notes.append(
                f"**Table III.** One component costs {d1:+.2f} AUROC here vs {p1:+.2f} in the "
                "paper."
            )
            if d1 < p1 - GAP:
                notes.append(
                    "The paper explains its large drop by multi-modal bin values across "
                    "surfaces; the emulated surfaces' normalised histograms are nearly "
                    "unimodal (see Table II), so one component fits them almost as well."
                )
        fs = fw.get("fit_samples")
        if fs and 5 in fs["per_surface"]:
            v = fs["mean"][fs["per_surface"].index(5)]
            notes.append(
                f"**Fig. 9.** With 5 frames per surface the mean AUROC is {v:.2f} (paper "
                f"0.80); the curve is flatter than the paper's for the reason above."
            )
        nc = fw["n_components"]["histogram"]
        if nc != paper.N_COMPONENTS["forward"]:
            notes.append(
                f"AIC chose {nc:g} components on the forward set (paper: "
                f"{paper.N_COMPONENTS['forward']})."
            )
    cl = metrics.get("cliff", {}).get("cliff")
    if cl:
        parts = [
            f"{m} {tables.cm(c['range_m'])} ({tables.cm(paper.CLIFF_RANGE_M[m])})"
            for m, c in cl.items()
        ]
        notes.append("**Cliff.** Every cliff detected up to: " + ", ".join(parts) + ".")
        if cl["histogram"]["range_m"] > paper.CLIFF_RANGE_M["histogram"] + 0.05:
            notes.append(
                "The emulated table edge is a perfect step with nothing below it within "
                "the trimmed range (the floor, 75 cm down, returns after the 80 cm trim), "
                "so the missing far part of the floor return is clean; the real table's "
                "edge, its grain and the room behind it blur that."
            )
            notes.append(
                "The mount matters more: the paper gives it both as a 60 deg angle of "
                "incidence and as the top of the field of view parallel to the floor. These "
                "datasets take the second (as sensor-facts.md asks), so the top zones see "
                "the floor from about 0.5 m out and lose it at an edge that far. Read as the "
                "first (the axis 30 deg down, the top of the emitter's wider field of "
                "illumination parallel to the floor), the zones see no floor beyond about "
                "0.42 m; `python -m robot_app.emulator_fit.cliff_range` measures the range "
                "under both readings."
            )
        further = [
            m
            for m in ("peaks", "distances")
            if m in cl and cl[m]["range_m"] > paper.CLIFF_RANGE_M[m] + 0.025
        ]
        if further:
            notes.append(
                f"The {' and '.join(further)} baseline(s) also see cliffs further than in the "
                "paper: the emulated on-sensor peak finder and spline peaks follow the "
                "floor's far return cleanly until it leaves the field of view."
            )
        elif cl["histogram"]["range_m"] < paper.CLIFF_RANGE_M["histogram"] - 0.05:
            notes.append(
                "The cliff is seen through the top rows of zones at a grazing angle, whose "
                "returns are weak; with 15 fitting frames of a textured wood top the "
                "model's planar spread there hides a missing far return."
            )
    td = metrics.get("topdown")
    if td:
        notes.append(
            f"**Top-down.** AUROC histograms {td['auroc']['histogram']:.2f}, peaks "
            f"{td['auroc']['peaks']:.2f}, distances {td['auroc']['distances']:.2f}; the "
            f"paper gives curves only. AIC chose {td['n_components']['histogram']:g} "
            f"components (paper {paper.N_COMPONENTS['topdown']})."
        )
        if td["auroc"]["histogram"] > 0.92 + GAP:
            notes.append(
                "Top-down is easier here than the paper's text suggests (about 0.92): the "
                "emulated sensor looks square onto an exactly flat carpet from exactly 28 "
                "cm, so the bare-floor histograms vary only by texture and shot noise (AIC "
                "then needs few components), while every object stands well inside the "
                "field of view; real captures moved the sensor by hand between shots."
            )
    return notes


def report_md(
    metrics: dict,
    plots: dict[str, dict[str, str]],
    header: str,
    *,
    notes_metrics: dict | None = None,
    notes_label: str | None = None,
    seeds_section: str | None = None,
) -> str:
    """The report: ``header``, where it disagrees with the paper (from ``notes_metrics``,
    e.g. the means over seeds, else ``metrics``; ``notes_label`` says which), the
    ``seeds_section`` if given, then one section per dataset of ``metrics``."""
    parts = [header]
    notes = disagreements(notes_metrics if notes_metrics is not None else metrics)
    if notes:
        parts.append("## Where the simulation and the paper disagree, and why it may be\n")
        parts.append(
            "Suggested reasons, not established ones. The emulator is calibrated on real "
            "captures of a white plane square to the sensor (never on the paper's tables); "
            "the floors, objects and grazing views here are extrapolations of it."
            + (
                f" The figures in this list are {notes_label}; their spread is in the next "
                "section, the tables after it are the first seed's."
                if notes_label
                else ""
            )
            + "\n"
        )
        parts += [f"- {n}" for n in notes]
        parts.append("")
    if seeds_section:
        parts.append(seeds_section)
    for kind, sec in metrics.items():
        parts.append(section_md(kind, sec, plots.get(kind, {})))
    return "\n".join(parts).rstrip() + "\n"
