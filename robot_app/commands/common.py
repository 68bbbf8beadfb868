"""What the application's commands share: config loading, the --rerun flag, progress
on stderr, the end-of-run summary."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, TextIO

from drivers.errors import ConfigError
from robot_app.config import AppConfig, SimConfig, load_config


class UsageError(ConfigError):
    """A command-line value is wrong (exit code 2)."""


def check_min(flag: str, value: float | None, low: float, *, strict: bool = False) -> None:
    """A numeric flag's value: refused (``UsageError``, exit 2) below ``low`` (or at it,
    ``strict``); None (not given) passes."""
    if value is None:
        return
    if not (value > low if strict else value >= low):  # also refuses NaN
        raise UsageError(f"{flag} {value:g}: must be {'>' if strict else '>='} {low:g}")


def check_rays(flag: str, value: int | None) -> None:
    """``--rays``: the rule of a config's ``sim.rays_per_zone``."""
    from robot_app.config import rays_problem

    if value is not None and (why := rays_problem(value)) is not None:
        raise UsageError(f"{flag} {value}: {why}")


def resolve(path: str | Path, config_path: Path | None) -> Path:
    """A path from a config file: as given if it exists, else relative to the config."""
    p = Path(path)
    if p.is_absolute() or p.exists() or config_path is None:
        return p
    q = Path(config_path).parent / p
    if q.exists():
        return q
    r = Path(config_path).parent.parent / p  # configs/sim.yaml naming configs/worlds/...
    return r if r.exists() else p


CHECKOUT = Path(__file__).resolve().parents[2]  # the project folder of an editable install


def shipped(path: str | Path) -> Path:
    """A default path such as ``configs/worlds/default.yaml``: as given if it exists here,
    else the one in the project folder this package runs from (``robot-app sim`` run from
    another folder), else as given (the caller's error then names it)."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    q = CHECKOUT / p
    return q if q.exists() else p


def load_sim_config(path: Path) -> AppConfig:
    """The simulator's config; the shipped default may be missing (a bare checkout of the
    package), then the built-in defaults are used."""
    if Path(path) == Path("configs/sim.yaml"):
        path = shipped(path)
        if not path.exists():
            return AppConfig(sim=SimConfig(), source="<built-in defaults>")
    cfg = load_config(path)
    return cfg if cfg.sim is not None else cfg.replace(sim=SimConfig())


def add_rerun_flag(p) -> None:
    p.add_argument(
        "--rerun",
        metavar="SPEC",
        default=None,
        help="live view in rerun: spawn | connect | connect=URL | save=PATH "
        "(nothing of rerun is loaded without it)",
    )


def rerun_sinks(args, *, headless: bool = False) -> list[Any]:
    """The rerun view if ``--rerun`` was given. ``headless`` (a simulation or replay not
    paced to the wall clock): the loop waits for the view rather than dropping what it
    cannot draw in time, since nothing real is waiting on the loop."""
    spec = getattr(args, "rerun", None)
    if spec is None:  # an empty --rerun "" is refused by the parser, not ignored
        return []
    from robot_app import viz  # imported only when asked for: rerun is large

    return [viz.RerunSink(viz.parse_rerun_spec(spec), when_full="wait" if headless else "drop")]


RECORDING_INCOMPLETE = 4


def exit_code(code: int, sinks: list[Any]) -> int:
    """A run's exit code, or ``RECORDING_INCOMPLETE`` (4) when it ended well (0) but a
    recording asked for with ``--rerun save=`` could not be written whole (a full disk):
    a script must not take a broken ``.rrd`` for a good one. The session log is its own
    matter: a failure to write it is a fault of the run."""
    gaps = [g for g in (getattr(s, "incomplete", None) for s in sinks) if isinstance(g, str)]
    for why in gaps:
        print(f"robot-app: error: --rerun: {why}", file=sys.stderr)
    return RECORDING_INCOMPLETE if code == 0 and gaps else code


class Progress:
    """Progress on stderr: events as they happen, and a line every ``every_s`` of run
    time. Also a sink (``decision``) so it sees the run's clock."""

    def __init__(
        self,
        label: str,
        total_s: float | None,
        *,
        every_s: float = 10.0,
        stream: TextIO | None = None,
    ) -> None:
        self.label, self.total_s, self.every_s = label, total_s, every_s
        self.stream = stream or sys.stderr
        self._next = every_s
        self._wall0 = time.monotonic()
        self._t0: float | None = None

    def __call__(self, message: str) -> None:
        print(f"{self.label}: {message}", file=self.stream, flush=True)

    def decision(self, dec) -> None:
        if self._t0 is None:
            self._t0 = dec.t_s
        t = dec.t_s - self._t0
        if t >= self._next:
            self._next += self.every_s
            total = f"/{self.total_s:g}" if self.total_s else ""
            wall = time.monotonic() - self._wall0
            self(
                f"{t:6.1f}{total} s ({wall:.1f} s wall) "
                f"state {dec.command.state}: {dec.command.reason}"
            )

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


def print_summary(summary: dict[str, Any], out: TextIO) -> None:
    """A short human summary of a run."""
    lines = [f"run ended: {summary.get('reason')}"]
    if "world" in summary:
        lines.append(
            f"  world {summary['world']}, seed {summary.get('seed')}, "
            f"detector {summary.get('detector')}"
        )
    lines.append(
        f"  {summary.get('duration_s', 0):.1f} s, {summary.get('distance_m', 0):.2f} m driven"
        + (f" at up to {summary['cruise_mps']:.2f} m/s" if "cruise_mps" in summary else "")
    )
    if "net_displacement_m" in summary:
        from robot_app.progress import format_progress

        lines.append("  " + format_progress(summary))
    frames = summary.get("frames", {})
    dropped = summary.get("frames_dropped", {})
    lines.append(
        "  frames: "
        + ", ".join(f"{k} {v} ({dropped.get(k, 0)} dropped)" for k, v in frames.items())
    )
    if summary.get("torn_tail"):
        lines.append(f"  {summary.get('frame_log') or 'the frame log is torn'}")
    if "avoidance_entries" in summary:
        lines.append(
            f"  avoidance manoeuvres: {summary['avoidance_entries']}, "
            f"stops: {summary.get('stops', 0)}"
            + (f", new floors learned: {summary['floors_learned']}"
               if summary.get("floors_learned") else "")
        )
    if summary.get("cruise_model"):
        lines.append(f"  model of the floor at cruise speed: {summary['cruise_model']}")
    told = set()
    for kind in ("collisions", "falls"):
        for inc in summary.get(kind, []):
            lines.append(f"  {inc.get('message')} (a fault)")
            told.add(inc.get("message"))
    if "collisions" in summary and not summary["collisions"] and not summary.get("falls"):
        lines.append("  incidents: none")
    for f in summary.get("faults", []):
        if f not in told:
            lines.append(f"  fault: {f}")
    if "latency_ms" in summary:
        lat = summary["latency_ms"]
        lines.append(f"  frame -> command: median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms")
    if summary.get("log_dir"):
        lines.append(f"  log: {summary['log_dir']}")
    out.write("\n".join(lines) + "\n")
