"""``robot-app replay LOGDIR``: run a recorded session again, and check it.

The session's frames go through calibration, detection and the policy in their recorded
order and times. With the session's own config every decision must come out equal to the
recorded one (``--check`` makes that the exit code: 0 equal, 1 not). With another
``--config`` (a shorter range, another detector) it shows what would have happened. The
2D path is reconstructed (true pose for simulated sessions; odometry or the integrated
commands for robot sessions), and with ``--world`` checked against that world's obstacles.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robot_app.commands import common


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="run a recorded session's frames through detection and policy again",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logdir", type=Path, help="a session folder under logs/")
    p.add_argument(
        "--config", type=Path, default=None, help="another config to try (default: as recorded)"
    )
    p.add_argument(
        "--check", action="store_true", help="exit 0 only if every decision equals the recorded one"
    )
    p.add_argument("--world", type=Path, default=None, help="a world to reconstruct the path in")
    p.add_argument(
        "--log-dir", type=Path, default=None, help="where the replay's session folder goes"
    )
    p.add_argument("--realtime", action="store_true", help="keep the recorded pace")
    common.add_rerun_flag(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot_app.logbook import check_session_dir

    check_session_dir(args.logdir)  # before the detectors' imports
    from robot_app.replay_run import run_replay

    sinks = common.rerun_sinks(args, headless=not args.realtime)
    progress = common.Progress(f"replay {args.logdir.name}", None)
    sinks.append(progress)
    summary = run_replay(
        args.logdir,
        config=args.config,
        world=args.world,
        log_dir=args.log_dir,
        realtime=args.realtime,
        sinks=sinks,
        progress=progress,
    )
    common.print_summary(summary, sys.stdout)
    print(
        f"  path from {summary['path_from']}: {summary['distance_m']:.2f} m"
        + (f", {len(summary['path_contacts'])} contacts with --world" if args.world else "")
    )
    if args.check:
        verdict = "PASS" if summary["check"] else "DIFFERENT"
        print(f"  check: {verdict}: {summary['check_message']}")
    else:  # another config shows what would have happened: a difference is no failure
        same = "the same as recorded" if summary["check"] else "not as recorded"
        print(f"  decisions: {same}: {summary['check_message']}")
    return common.exit_code(1 if args.check and not summary["check"] else 0, sinks)
