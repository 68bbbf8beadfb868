"""CPU time of ``robot-app --help`` and of a config error, in a fresh interpreter each.

Baseline (same run): the same ``--help`` after importing what every command used to
import eagerly (scikit-learn via the detectors, the simulator, matplotlib). Target: the
cheap paths under 0.5 s of CPU (issue 21).

    .venv/bin/python tests/benchmarks/bench_cli_imports.py
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
from pathlib import Path

EAGER = "import robot_app.detection, robot_app.evaluation.plots, sim.world, robot_app.sim_run\n"
CALL = "from robot_app import cli\ntry:\n    cli.main({argv!r})\nexcept SystemExit:\n    pass\n"


def cpu_s(code: str, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-c", code], capture_output=True, check=False)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        used = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best = min(best, used)
    return best


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        bad = Path(tmp) / "bad.yaml"
        bad.write_text("detector: {kind: magic}\n")
        rows = [
            ("python -c pass (interpreter only)", "pass\n"),
            ("--help, eager imports (baseline)", EAGER + CALL.format(argv=["--help"])),
            ("--help", CALL.format(argv=["--help"])),
            ("sim --config bad.yaml", CALL.format(argv=["sim", "--config", str(bad)])),
            ("calibrate --help", CALL.format(argv=["calibrate", "--help"])),
        ]
        for label, code in rows:
            print(f"{label:40s} {cpu_s(code):6.2f} s CPU (best of 3)")


if __name__ == "__main__":
    main()
