"""``robot-app calibrate-emulator FILE``: fit the simulator's TMF8820 optics to real captures.

FILE is a lab JSON capture of a plane square to the sensor at known distances, such as the
vendored ``robot_app/data/tmf8820-plane-sweep.json.gz``. The fitted constants are written
as JSON to ``--out`` (default: the shipped ``sim/optics_tmf8820.json``, which the
emulator loads; ``--dry-run`` only prints them). Then the plane-sweep table and, when the
lab's posed pyramid captures are beside the repository (``../shared/data/lcspc-pyramid``
or ``$ROBOT_APP_SHARED/data/lcspc-pyramid``), the posed-capture table are printed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from drivers.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate-emulator",
        help="fit the simulator's sensor model to real captures of a plane",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, help="lab JSON capture (.json or .json.gz)")
    p.add_argument("--out", type=Path, default=None, help="optics JSON to write")
    p.add_argument("--dry-run", action="store_true", help="print the constants, write nothing")
    p.add_argument("--no-posed", action="store_true", help="skip the posed-capture table")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot_app.emulator_fit import plane, posed
    from robot_app.emulator_fit.fit import calibrate
    from robot_app.evaluation.datasets import load_plane_sweep
    from sim.optics import default_path

    if not args.file.is_file():
        raise ConfigError(f"{args.file}: no such capture file")
    out = args.out if args.out is not None else default_path()
    print(f"fitting the emulator to {args.file} ...")
    optics = calibrate(str(args.file), report=lambda s: print("  " + s))
    print(json.dumps(optics.to_dict(), indent=1))
    print("plane sweep, emulated vs real:")
    print(plane.table(plane.compare(load_plane_sweep(args.file), optics=optics)))
    if not args.no_posed:
        try:
            caps = posed.load_pyramid()
        except ConfigError as err:
            print(f"posed captures not compared: {err}")
        else:
            print("posed captures (pyramid), emulated vs real:")
            print(posed.table(posed.compare_all(caps, optics), caps))
    if args.dry_run:
        print("(dry run: nothing written)")
    else:
        optics.save(out)
        print(f"wrote {out}")
    return 0
