"""``robot-app calibrate-emulator FILE``: fit the simulator's TMF8820 optics to real captures.

FILE is a lab JSON capture of a plane square to the sensor at known distances, such as the
vendored ``robot_app/data/tmf8820-plane-sweep.json.gz``: it gives the pulse, the time-to-bin
map, the gains, the near-field overlap, pile-up and ambient. What a plane cannot show -
the zones' soft edges and the optical spread between them - comes from the lab's posed
pyramid captures when they are beside the repository (``../shared/data/lcspc-pyramid``,
or ``$ROBOT_APP_SHARED/data/lcspc-pyramid``) and ``--posed`` is given (about two minutes);
otherwise the shipped values are kept. The fitted optics are written as JSON to ``--out``
(default: the shipped ``sim/optics_tmf8820.json``, which the emulator loads), the posed
fit (the pyramid unit and setup) to ``robot_app/data/lcspc-pyramid-fit.json``;
``--dry-run`` writes nothing. Then the plane-sweep table and the posed-capture table
are printed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from drivers.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate-emulator",
        help="fit the simulator's sensor model to real captures of a plane (and posed ones)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, help="lab JSON capture (.json or .json.gz)")
    p.add_argument("--out", type=Path, default=None, help="optics JSON to write")
    p.add_argument("--posed", action="store_true", help="also fit the zones' angular response")
    p.add_argument("--dry-run", action="store_true", help="print the constants, write nothing")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot_app.emulator_fit import plane, posed, posed_fit
    from robot_app.emulator_fit.fit import calibrate
    from robot_app.evaluation.datasets import load_plane_sweep
    from sim.optics import default_path

    if not args.file.is_file():
        raise ConfigError(f"{args.file}: no such capture file")
    out = args.out if args.out is not None else default_path()
    report = lambda s: print("  " + s)  # noqa: E731
    print(f"fitting the emulator to {args.file} ...")
    optics = calibrate(str(args.file), report=report)
    try:
        caps = posed.load_pyramid()
    except ConfigError as err:
        caps = None
        print(f"posed captures not used: {err}")
    fitted = None
    if caps is not None and args.posed:
        print("fitting the zones' angular response to the posed captures ...")
        physics, _ = posed_fit.fit_posed(caps, optics, report=report)
        print("refitting the plane with it ...")
        optics = calibrate(str(args.file), base=physics, report=report)
        setup = posed_fit.fit_setup(posed.subset(caps, ~caps.held_out), optics, posed.Setup())
        unit = posed_fit.fit_unit(posed.subset(caps, ~caps.held_out), optics, setup)
        setup = posed_fit.fit_setup(
            posed.subset(caps, ~caps.held_out), optics.with_unit(unit), setup, iterations=1
        )
        fitted = posed_fit.PosedFit(unit, setup)
    print(json.dumps(optics.to_dict(), indent=1))
    print("plane sweep, emulated vs real:")
    print(plane.table(plane.compare(load_plane_sweep(args.file), optics=optics)))
    if caps is not None:
        if fitted is None:
            try:
                fitted = posed_fit.PosedFit.load()
            except ConfigError as err:
                print(f"no posed fit to compare with: {err}")
        if fitted is not None:
            print("posed captures (pyramid), emulated vs real, with its unit and setup:")
            c = posed.compare_all(caps, optics.with_unit(fitted.unit), fitted.setup)
            print(posed.table(c, caps))
    if args.dry_run:
        print("(dry run: nothing written)")
        return 0
    optics.save(out)
    print(f"wrote {out}")
    if fitted is not None and args.posed:
        fitted.save(posed_fit.FIT_FILE)
        print(f"wrote {posed_fit.FIT_FILE}")
    return 0
