"""``robot-app calibrate-then-drive`` and ``robot-app calibrate``: the real robot."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robot_app.commands import common

DRIVE_DOC = """\
the robot (three TMF8820s and a Create 2, or a null base) starts in a clear area, drives
forward slowly collecting frames (weaving up to calibration.weave_deg, 30 deg, either
side after a straight start, so about 1.3 m ahead and 0.5 m either side of the start
must be clear), fits one surface model per sensor, then drives and
avoids whatever the models call a deviation, until Ctrl-C. --models DIR reuses saved
models (a session's models/ folder) and skips calibration.
"""

CALIBRATE_DOC = """\
only the calibration: the robot drives forward slowly collecting frames (weaving, as
calibrate-then-drive does: keep about 1.3 m ahead and 0.5 m either side clear) and fits
one surface model per sensor; the models (with their calibration frames) are saved in the
session log, and with --append DIR this floor's frames are added to the models in DIR
and the models refitted there: one model per sensor for several floors (the paper's
"All" model). Without it a change of floor is a deviation (the paper's Table II). The
saved folder is written whole or not at all. To drive with these models, give their
folder to calibrate-then-drive (its option for saved models).
"""


def _common(p) -> None:
    p.add_argument(
        "--config",
        type=Path,
        default=Path("configs/robot.yaml"),
        help="config file (configs/robot.yaml)",
    )
    p.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="where the session folder goes (default: the config's)",
    )
    common.add_rerun_flag(p)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate-then-drive",
        help="on the robot: calibrate on the floor ahead, then drive and avoid",
        description=DRIVE_DOC,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(p)
    p.add_argument(
        "--models",
        type=Path,
        default=None,
        help="reuse the models in DIR (a session's models/ folder)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )
    p.set_defaults(run=run_drive)
    c = sub.add_parser(
        "calibrate",
        help="on the robot: calibrate only, and save the models",
        description=CALIBRATE_DOC,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(c)
    c.add_argument(
        "--append",
        type=Path,
        default=None,
        metavar="DIR",
        help="add this floor's frames to the models in DIR and refit them there",
    )
    c.set_defaults(run=run_calibrate)


def _run(args, **kw) -> int:
    from robot_app.config import load_config

    cfg = load_config(args.config)
    from robot_app.robot_run import run_robot  # the detectors: only for a good config

    sinks = common.rerun_sinks(args)
    progress = common.Progress("robot", None)
    sinks.append(progress)
    summary = run_robot(cfg, log_dir=args.log_dir, sinks=sinks, progress=progress, **kw)
    common.print_summary(summary, sys.stdout)
    return common.exit_code(int(summary.get("exit_code", 0)), sinks)


def run_drive(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise common.UsageError("--duration must be > 0 seconds")
    return _run(args, models=args.models, duration_s=args.duration)


def run_calibrate(args: argparse.Namespace) -> int:
    if args.append is not None:  # a save there that died mid-way: its old set, or its new
        from robot_app.model_set import recover_model_set

        recover_model_set(args.append)
    return _run(args, calibrate_only=True, append=args.append)
