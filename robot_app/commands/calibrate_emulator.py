"""``robot-app calibrate-emulator FILE``: fit the simulator's TMF8820 optics to real captures.

FILE is a lab JSON capture of a plane square to the sensor at known distances, such as the
vendored ``robot_app/data/tmf8820-plane-sweep.json.gz``. The fitted constants replace the
marked block of ``sim/zones.py`` (use ``--dry-run`` to only print them); then run
``pytest tests/sim/test_emulator.py -s`` to see the emulator against the same captures.
"""

from __future__ import annotations

import argparse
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
    p.add_argument("--dry-run", action="store_true", help="print the constants, write nothing")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from sim.calibrate import ZONES_PY, calibrate

    if not args.file.is_file():
        raise ConfigError(f"{args.file}: no such capture file")
    print(f"fitting the emulator to {args.file} ...")
    block = calibrate(str(args.file), write=not args.dry_run, report=lambda s: print("  " + s))
    print(block)
    print("(dry run: nothing written)" if args.dry_run else f"wrote {ZONES_PY}")
    return 0
