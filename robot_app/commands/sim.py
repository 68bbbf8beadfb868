"""``robot-app sim``: calibrate, then drive, in the simulator.

The robot starts in the world's clear area, drives forward slowly collecting frames
(weaving up to calibration.weave_deg either side after a straight start; a wall or an
object in the wider view stops the weave), fits one surface model per sensor, then
drives and avoids whatever the models call a deviation.
Headless and as fast as it can unless --realtime. Ends with a short summary; the whole
session (config, models, frames, decisions, events, summary) is in the log folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robot_app.commands import common


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="calibrate, then drive, in the simulator (the main job)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config",
        type=Path,
        default=Path("configs/sim.yaml"),
        help="config file (configs/sim.yaml)",
    )
    p.add_argument(
        "--world",
        type=Path,
        default=None,
        help="world file (default: the config's, configs/worlds/default.yaml)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="random seed of the run (default: the config's, 0)"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds to run (default 60)",
    )
    p.add_argument(
        "--log-dir", type=Path, default=None, help="where the session folder goes (default: logs/)"
    )
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument(
        "--serial",
        action="store_true",
        help="run the real TMF8820 and Create 2 drivers against pty fakes fed by the simulator",
    )
    p.add_argument(
        "--detector",
        choices=("histogram", "peaks", "distances"),
        default=None,
        help="histogram: the paper's model on the raw histograms (default); peaks: the "
        "baseline on each zone's histogram peak distance; distances: the baseline on the "
        "sensor's own reported distances",
    )
    p.add_argument(
        "--rays", type=int, default=None, help="rays per zone (a square number; default 256)"
    )
    common.add_rerun_flag(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    cfg = common.load_sim_config(args.config)
    sim = cfg.sim
    if args.world is not None:  # configs/worlds/... from another folder: the project's
        world = common.shipped(args.world)
        if world != args.world:
            print(f"sim: --world {args.world}: not here; using {world}", file=sys.stderr)
    else:
        world = common.shipped(
            common.resolve(sim.world if sim else "configs/worlds/default.yaml", args.config)
        )
    if Path(world).is_dir():
        raise common.UsageError(f"{world}: is a directory, not a world file")
    if not Path(world).is_file():  # before a view opens a recording for a run that cannot start
        raise common.UsageError(
            f"{world}: no such world file"
            + ("" if args.world else " (give --world, or run from the project folder)")
        )
    common.check_min("--seed", args.seed, 0)
    common.check_rays("--rays", args.rays)
    seed = args.seed if args.seed is not None else (sim.seed if sim else 0)
    duration = args.duration if args.duration is not None else (sim.duration_s if sim else 60.0)
    if not 0 < duration <= 86400:  # the config's sim.duration_s bounds; NaN and inf too
        raise common.UsageError(
            f"--duration {duration:g}: must be > 0 and <= 86400 simulated seconds"
        )
    sinks = common.rerun_sinks(args, headless=not (args.realtime or args.serial))
    progress = common.Progress(f"sim {Path(world).name} seed {seed}", duration)
    sinks.append(progress)
    run = dict(
        world_path=world,
        seed=seed,
        duration_s=duration,
        log_dir=args.log_dir,
        detector=args.detector,
        rays_per_zone=args.rays,
        sinks=sinks,
        progress=progress,
    )
    # the simulator and the detectors (pymunk, scikit-learn) are imported once the flags
    # and the config are known good: an error costs no heavy import
    if args.serial:
        from robot_app.serial_sim import run_sim_serial

        summary = run_sim_serial(cfg, **run)  # real time by nature
    else:
        from robot_app.sim_run import run_sim

        summary = run_sim(cfg, realtime=args.realtime, **run)
    common.print_summary(summary, sys.stdout)
    return common.exit_code(int(summary.get("exit_code", 0)), sinks)
