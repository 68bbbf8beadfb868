"""``robot-app eval``: the paper's experiments on a dataset, with its figures beside ours.

DATASET is a directory written by ``robot-app dataset`` or ``robot-app record``, or a lab
JSON capture file (``dist_to_plane`` captures: planes within ``--band`` of
``--planar-distance`` are planar, the others deviations). Writes ``report.md``,
``metrics.json`` and PNG plots to ``--out``.

``--all`` regenerates the committed report: the three simulated datasets (seed
``--seed``) into a temporary directory, each evaluated, one report; the forward study's
time (dataset and eval) is measured and written into it. With ``--seeds N`` it does that
for seeds ``--seed`` .. ``--seed + N - 1``: the tables and plots are the first seed's, the
"where they disagree" sentences quote the seeds' means, and a section gives every
headline figure's mean, spread and per-seed values and how many seeds each of the paper's
conclusions holds on (also in ``seeds.json``). ``--baseline FILE`` adds one earlier run's
``metrics.json`` (e.g. another emulator's) as a column.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import robot_app
from drivers.errors import ConfigError
from robot_app.commands import common
from robot_app.commands.dataset import check_flags
from robot_app.evaluation.datasets import load_dataset
from robot_app.evaluation.pool import n_workers
from robot_app.evaluation.progress import ProgressBar
from robot_app.evaluation.simdata import KINDS, emulator_commit, git_commit

FORWARD_BUDGET_S = 180.0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="run the paper's experiments on a dataset; write report.md, metrics.json, plots",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", type=Path, nargs="?", help="dataset directory or lab JSON file")
    p.add_argument("--out", type=Path, required=True, help="report directory")
    p.add_argument("--all", action="store_true", help="generate and evaluate all three datasets")
    p.add_argument("--seed", type=int, default=0, help="--all: dataset seed (0)")
    p.add_argument(
        "--seeds", type=int, default=1, help="--all: how many dataset seeds, from --seed (1)"
    )
    p.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="--all: an earlier run's metrics.json, shown beside the seeds' figures",
    )
    p.add_argument("--rays", type=int, default=256, help="--all: emulator rays per zone (256)")
    p.add_argument(
        "--repeats", type=int, default=100, help="fitting-samples repeats (100; 0: skip)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (default: every core when the machine is idle, else 1)",
    )
    p.add_argument("--planar-distance", type=float, default=0.20, help="lab JSON: planar m")
    p.add_argument("--band", type=float, default=0.0125, help="lab JSON: planar half-width m")
    p.set_defaults(run=run)


def _clean(x):
    """NaN -> None, so metrics.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def _write(out: Path, metrics: dict, header: str, seeds: dict | None = None, **extra) -> None:
    """``metrics.json``, the plots, ``report.md`` (``extra``: ``report_md``'s keywords)
    and, given ``seeds`` (``evaluation.seeds.record``), ``seeds.json``."""
    from robot_app.evaluation.plots import write_plots  # matplotlib: only here
    from robot_app.evaluation.report import report_md

    out.mkdir(parents=True, exist_ok=True)
    plots = {kind: write_plots(kind, sec, out) for kind, sec in metrics.items()}
    (out / "metrics.json").write_text(json.dumps(_clean(metrics), indent=1) + "\n")
    if seeds is not None:
        (out / "seeds.json").write_text(json.dumps(_clean(seeds), indent=1) + "\n")
    (out / "report.md").write_text(report_md(metrics, plots, header, **extra))


def _header(title: str, lines: list[str]) -> str:
    return f"# {title}\n\n" + "\n".join(f"- {x}" for x in lines) + "\n"


def run(args: argparse.Namespace) -> int:
    if args.all == (args.dataset is not None):
        raise ConfigError("give either a DATASET or --all")
    check_flags(args)
    common.check_min("--repeats", args.repeats, 0)
    common.check_min("--seeds", args.seeds, 1)
    if not args.all and (args.seeds != 1 or args.baseline is not None):
        raise ConfigError("--seeds and --baseline go with --all")
    baseline = _load_baseline(args.baseline) if args.baseline is not None else None
    if args.verbose == 0:
        # the study fits small models on purpose (15 frames, the fitting-samples curve);
        # their "is_deviation can never fire" warnings would bury the progress bar
        logging.getLogger("robot_app.detection").setLevel(logging.ERROR)
    bar = ProgressBar(sys.stderr)
    if not args.all:
        ds = load_dataset(args.dataset, planar_m=args.planar_distance, band_m=args.band)
        from robot_app.evaluation.run import evaluate  # the detectors (scikit-learn)

        t0 = time.perf_counter()
        sec = evaluate(ds, repeats=args.repeats, workers=args.workers, progress=bar)
        dt = time.perf_counter() - t0
        kind = ds.kind
        header = _header(
            f"Evaluation of {args.dataset}",
            [
                f"`robot-app eval {args.dataset} --out {args.out} --repeats {args.repeats}`",
                f"{datetime.date.today()}; eval {dt:.1f} s",
            ],
        )
        _write(args.out, {kind: sec}, header)
        _summary(args.out, {kind: sec})
        return 0
    return _run_all(args, bar, baseline)


def _load_baseline(path: Path) -> dict:
    """An earlier run's ``metrics.json``: a dict of dataset kinds, each with its AUROCs."""
    try:
        m = json.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"--baseline {path}: cannot read it ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"--baseline {path}: not JSON ({e})") from None
    if not isinstance(m, dict) or not any(
        isinstance(v, dict) and isinstance(v.get("auroc"), dict) for v in m.values()
    ):
        raise ConfigError(
            f"--baseline {path}: not an eval metrics.json (no dataset with an 'auroc')"
        )
    return m


def _run_all(args: argparse.Namespace, bar: ProgressBar, baseline: dict | None = None) -> int:
    from robot_app.commands.dataset import make
    from robot_app.evaluation import seeds as over_seeds
    from robot_app.evaluation.run import evaluate

    per_seed, timing = [], {}
    seeds = list(range(args.seed, args.seed + args.seeds))
    load = os.getloadavg()
    # before anything is written: the report's own files must not mark the checkout modified
    checkout = git_commit(Path(robot_app.__file__).resolve().parent.parent)
    args.workers = n_workers(args.workers)
    with tempfile.TemporaryDirectory(prefix="robot-app-eval-") as tmp:
        for i, seed in enumerate(seeds, 1):
            if len(seeds) > 1:
                print(f"seed {seed} ({i} of {len(seeds)})", file=sys.stderr)
            m = {}
            for kind in KINDS:
                path = Path(tmp) / f"{kind}-{seed}"
                _, t_data = make(kind, path, seed, args.rays, args.workers)
                t0 = time.perf_counter()
                ds = load_dataset(path)
                m[kind] = evaluate(ds, repeats=args.repeats, workers=args.workers, progress=bar)
                m[kind]["source"] = f"robot-app dataset {kind} --seed {seed} --rays {args.rays}"
                if seed == seeds[0]:
                    timing[kind] = (t_data, time.perf_counter() - t0)
            per_seed.append(m)
    metrics = per_seed[0]
    fw_data, fw_eval = timing["forward"]
    total = fw_data + fw_eval
    verdict = "within" if total < FORWARD_BUDGET_S else "OVER"
    header = _header(
        "Reproducing the paper's experiments in simulation",
        [
            f"Regenerate: `python -m robot_app.cli eval --all --out {args.out} --seed "
            f"{args.seed} --seeds {args.seeds} --rays {args.rays} --repeats {args.repeats}"
            + (f" --baseline {args.baseline}" if baseline is not None else "")
            + f"` (about {len(seeds) * sum(a + b for a, b in timing.values()) / 60:.0f} min "
            "on this machine).",
            f"Emulator: commit `{emulator_commit()}` of `sim/`; the checkout: "
            f"`{checkout}`; generated "
            f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC on "
            f"{platform.python_implementation()} {platform.python_version()}.",
            f"Forward-facing study (seed {seeds[0]}): dataset {fw_data:.1f} s + eval "
            f"{fw_eval:.1f} s = "
            f"{total:.1f} s ({verdict} the {FORWARD_BUDGET_S:.0f} s budget), with "
            f"{args.workers} worker process(es) on {os.cpu_count()} cores shared "
            f"with other jobs (load average {load[0]:.1f} before, {os.getloadavg()[0]:.1f} "
            "after).",
            "Top-down: dataset {:.1f} s + eval {:.1f} s; cliff: {:.1f} s + {:.1f} s.".format(
                *timing["topdown"], *timing["cliff"]
            ),
            "Models: the paper's settings (`SurfaceModel`, `PeakModel`, `DistanceModel` "
            "defaults; components by AIC), fitted on the fit split (half of the empty "
            "captures). Scores are negative log-likelihoods.",
            "Each cell reads `ours (paper)`.",
        ],
    )
    if baseline is not None:
        header += f"- Baseline column: `{args.baseline}`, {_baseline_source(baseline)}.\n"
    for kind, (a, b) in timing.items():
        metrics[kind]["timing_s"]["dataset"] = a
        metrics[kind]["timing_s"]["eval"] = b
    if len(seeds) > 1 or baseline is not None:
        _write(
            args.out,
            metrics,
            header,
            seeds=over_seeds.record(per_seed, seeds),
            notes_metrics=over_seeds.mean_metrics(per_seed),
            notes_label=f"means over {len(seeds)} seeds" if len(seeds) > 1 else None,
            seeds_section=over_seeds.seeds_md(per_seed, seeds, baseline),
        )
    else:
        _write(args.out, metrics, header)
    _summary(args.out, metrics)
    print(f"forward study: {total:.1f} s (dataset {fw_data:.1f} s, eval {fw_eval:.1f} s)")
    return 0


def _baseline_source(m: dict) -> str:
    meta = next((v.get("meta", {}) for v in m.values() if isinstance(v, dict)), {})
    parts = [f"seed {meta['seed']}" if "seed" in meta else None]
    if meta.get("emulator_commit"):
        parts.append(f"emulator `{meta['emulator_commit']}`")
    return ", ".join(p for p in parts if p) or "no provenance recorded"


def _summary(out: Path, metrics: dict) -> None:
    for kind, sec in metrics.items():
        a = sec["auroc"]
        print(
            f"{kind}: AUROC histogram {a['histogram']:.3f}, peaks {a['peaks']:.3f}, "
            f"distances {a['distances']:.3f}"
        )
    print(f"wrote {out / 'report.md'}, {out / 'metrics.json'} and plots")
