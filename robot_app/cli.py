"""``robot-app``: the command line. The only module that prints."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from drivers.errors import ConfigError, DriverError, FrameLogError, ModelError, RobotError
from robot_app import __version__

EPILOG = """\
examples:
  robot-app sim                               calibrate, then drive, in the simulator (60 s)
  robot-app sim --world configs/worlds/table.yaml --duration 180 --rerun save=run.rrd
  robot-app replay logs/<session> --check     the same decisions again, or exit 1
  robot-app sensors                           set a robot up: ports, zones, the mounts' roll
  robot-app calibrate-then-drive              on the robot (configs/robot.yaml)
  robot-app dataset forward --out data/forward && robot-app eval data/forward --out report
  robot-app demo                              the detector on real captures of a plane

exit codes: 0 done; 1 replay --check found a different decision, the session log could
  not be written (a full disk), or an internal error;
  2 usage or config error; 3 hardware error or a fault; 4 the run ended well but its
  --rerun save= recording could not be written whole; 130 after Ctrl-C, 143 after
  SIGTERM. The motors are always stopped first.
"""


# One module per subcommand in robot_app/commands/, each with ``add_parser(sub)`` that sets
# ``run(args) -> int``. Imported lazily so that a command's heavy imports cost nothing to
# the others.
DRIVING = ("sim", "calibrate-then-drive", "calibrate")  # the commands with motors to stop

COMMANDS = (
    "sim",
    "replay",
    "robot",
    "demo",
    "calibrate_emulator",
    "sensors",
    "dataset",
    "eval",
    "record",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robot-app",
        description=(
            "Obstacle and cliff detection from raw TMF8820 transient histograms "
            "(Sifferman et al., 'Using a Distance Sensor to Detect Deviations in a Planar "
            "Surface')."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"robot-app {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    import importlib

    for name in COMMANDS:
        importlib.import_module(f"robot_app.commands.{name}").add_parser(sub)
    return parser


def internal_error(command: str, err: BaseException) -> str:
    """The one line for an error nobody raised on purpose; the motors are named only for
    the commands that have them (``DRIVING``)."""
    stopped = "the motors were stopped; " if command in DRIVING else ""
    return (
        f"robot-app: internal error: {type(err).__name__}: {err} "
        f"({stopped}run with -v for the traceback)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return 2
    if threading.current_thread() is threading.main_thread():
        # started in the background by a script, the process inherits SIGINT ignored:
        # Ctrl-C (or kill -INT) must still stop the motors, like SIGTERM
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return int(args.run(args) or 0)
    except (ConfigError, ModelError, FrameLogError) as err:
        print(f"robot-app: error: {err}", file=sys.stderr)
        return 2
    except DriverError as err:
        print(f"robot-app: hardware error: {err}", file=sys.stderr)
        return 3
    except RobotError as err:
        print(f"robot-app: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        stopped = " (motors stopped)" if args.command in DRIVING else ""
        print(f"robot-app: interrupted{stopped}", file=sys.stderr)
        return 130
    except OSError as err:
        where = f" ({err.filename})" if getattr(err, "filename", None) else ""
        print(f"robot-app: error: {err.strerror or err}{where}", file=sys.stderr)
        return 1
    except Exception as err:
        if args.verbose:
            raise
        print(internal_error(args.command, err), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
