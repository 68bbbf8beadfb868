"""Every single-bit flip of a small model file: refused with ModelFileError, or harmless?

Run from the repository root: ``python tests/benchmarks/bench_model_file_flips.py``
(about 6 minutes). Prints how many flips raised ``ModelFileError``, loaded a model that
scores a probe batch identically, raised anything else, or loaded a model that scores
differently (the last two must be zero). The test suite checks random flips
(``tests/detection/test_persistence.py``); this is the whole file.
"""

from __future__ import annotations

import collections
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's code

from drivers.errors import ModelFileError
from robot_app.detection import SurfaceModel
from tests.conftest import synthetic_frames


def main() -> None:
    logging.basicConfig(level=logging.ERROR)
    rng = np.random.default_rng(5)
    m = SurfaceModel(trim=(25, 35), components=[1, 2], n_folds=3).fit(synthetic_frames(12, rng))
    probe = synthetic_frames(6, rng, bump_zone=2, bump_counts=3e4)
    expect = m.score(probe)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.npz"
        m.save(path)
        raw = path.read_bytes()
        out = Path(d) / "flipped.npz"
        result: collections.Counter = collections.Counter()
        t0 = time.perf_counter()
        for bit in range(8 * len(raw)):
            damaged = bytearray(raw)
            damaged[bit // 8] ^= 1 << (bit % 8)
            out.write_bytes(bytes(damaged))
            try:
                back = SurfaceModel.load(out)
            except ModelFileError:
                result["ModelFileError"] += 1
                continue
            except Exception as err:  # counting what escapes is the point
                result[f"other: {type(err).__name__}"] += 1
                continue
            got = back.score(probe)
            same = all(np.array_equal(got[k], v) for k, v in expect.items())
            result["identical" if same else "scores differently"] += 1
    print(f"{len(raw)} bytes, {8 * len(raw)} single-bit flips, {time.perf_counter() - t0:.0f} s")
    for k, v in sorted(result.items()):
        print(f"  {k:<22}{v:>8}")


if __name__ == "__main__":
    main()
