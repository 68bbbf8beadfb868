"""``robot-app demo``: the method on real captures, with the paper's baselines beside it.

A plane seen from another distance is a deviation (the paper's definition). The demo fits
each method on every other capture within +-12.5 mm of one distance, keeps the rest of
that band as held-out planar frames, and scores every capture of the sweep.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from drivers.errors import ConfigError

BANDS_M = ((0.0125, 0.02), (0.02, 0.05), (0.05, 1.0))
MIN_FIT = 4  # frames: every fold model (and its inner folds) needs two to fit


def _check_save_path(path: Path) -> None:
    """Refuse a ``--save-model`` path that cannot be written, before the run, not after."""
    if path.is_dir():
        raise ConfigError(f"--save-model {path}: is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=path.name + ".", suffix=".tmp"):
            pass
    except OSError as err:
        raise ConfigError(
            f"--save-model {path}: cannot write there ({err.strerror or err})"
        ) from err


def _check_data_path(path: Path) -> None:
    if not path.is_file():
        what = "no such file" if not path.exists() else "not a regular file"
        raise ConfigError(f"--data {path}: {what}")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="fit on real captures at one distance and score the others",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--distance", type=float, default=0.20, help="fit distance in m (0.20)")
    p.add_argument("--band", type=float, default=0.0125, help="half-width of the fit band in m")
    p.add_argument("--data", type=Path, default=None, help="a lab JSON capture file")
    p.add_argument("--save-model", type=Path, default=None, help="save the SurfaceModel here")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.save_model is not None:
        _check_save_path(args.save_model)
    # the detectors import scikit-learn: only once the command runs, not for --help
    from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
    from robot_app.evaluation.datasets import band_split, load_plane_sweep
    from robot_app.evaluation.metrics import auroc

    if args.data is not None:
        _check_data_path(args.data)
    sweep = load_plane_sweep(args.data)
    fit_i, held_i = band_split(sweep.dist_to_plane_m, args.distance, args.band)
    if len(fit_i) < MIN_FIT or len(held_i) < 1:
        raise ConfigError(
            f"--distance {args.distance} m with --band {args.band} m selects {len(fit_i)} "
            f"fit and {len(held_i)} held-out captures of {sweep.source}; need {MIN_FIT} "
            "and 1 (widen --band)"
        )
    print(f"data: {sweep.source} ({len(sweep.dist_to_plane_m)} captures)")
    print(
        f"fit on {len(fit_i)} captures within {args.band * 1000:.1f} mm of "
        f"{args.distance:.3f} m; {len(held_i)} held out as planar"
    )
    surface = SurfaceModel()
    methods = {
        "histograms (ours)": (surface, sweep.histograms),
        "histogram peaks": (PeakModel(), sweep.histograms),
        "on-sensor distances": (DistanceModel(), sweep.distances_mm),
    }
    off = np.abs(sweep.dist_to_plane_m - args.distance)
    table = {}
    for name, (model, x) in methods.items():
        model.fit(x[fit_i])
        score = -model.log_likelihood(x)  # larger = more deviation
        table[name] = [
            auroc(score[held_i], score[(off >= lo - 1e-9) & (off < hi)]) for lo, hi in BANDS_M
        ]
    surface_score = surface.score(sweep.histograms)
    heads = [
        f"{lo * 100:.2g}-{hi * 100:.2g} cm off" if hi < 1.0 else f">{lo * 100:.2g} cm off"
        for lo, hi in BANDS_M
    ]
    print("\nAUROC, held-out planar captures vs planes at another distance")
    print(f"{'method':<22}" + "".join(f"{h:>16}" for h in heads))
    for name, row in table.items():
        print(f"{name:<22}" + "".join(f"{v:>16.3f}" for v in row))
    tried = surface.components_tried_.tolist()
    print(
        f"\nSurfaceModel: {surface.n_components_} components (least {surface.selection.upper()} "
        f"of {tried}); fingerprint {surface.fingerprint()[:16]}"
    )
    n_ref = len(surface.calibration_log_likelihood_)
    print(
        "P(deviation) is 1 - the cross-conformal p-value: a frame's log-likelihood under each "
        f"fold model ranked\namong that fold's own frames, so it takes only {n_ref + 1} values "
        "here; the robot calibrates on 30+ frames per sensor."
    )
    print(f"{'distance m':>10} {'log-lik':>12} {'P(deviation)':>13}  role")
    roles = {int(i): "fit" for i in fit_i} | {int(i): "held out" for i in held_i}
    step = max(1, len(off) // 20)
    for i in sorted(set(range(0, len(off), step)) | set(roles)):
        print(
            f"{sweep.dist_to_plane_m[i]:>10.4f} {surface_score['log_likelihood'][i]:>12.1f} "
            f"{surface_score['deviation_probability'][i]:>13.3f}  {roles.get(i, '')}"
        )
    if args.save_model:
        try:
            surface.save(args.save_model)
        except OSError as err:
            raise ConfigError(f"--save-model {args.save_model}: {err.strerror or err}") from err
        print(f"\nsaved SurfaceModel to {args.save_model}")
    return 0
