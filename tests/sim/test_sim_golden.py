"""The simulator gives the same results as the reference: bit for bit, for the same seed.

``tests/sim/data/sim_golden.npz`` was written by ``python -m tests.sim.golden_sim`` on
commit 2875316 (before the emulator and ray caster were sped up, branch ``simspeed``):
with embreex installed, and for the mesh world (pyramid) once more without it (the numpy
mesh path; ``trimesh.ray.ray_pyembree`` blocked), since the two differ in the last bits.
The eval report's numbers depend on these streams: a change of any frame, pose or the
random generator's final state is a change of results, not noise. Regenerate the file
only for a change that is meant to change results, and say so in its commit.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.sim.golden_sim import DATA, FULL, LARGE, SEEDS, WORLDS, _digest, prefix, record


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_the_simulator_reproduces_the_reference(reference, world, seed):
    rec = record(world, seed)
    head = f"{prefix(world)}/{seed}/"  # a mesh world: the reference of the backend in use
    ref = {k.split("/", 2)[2]: v for k, v in reference.items() if k.startswith(head)}
    assert ref, f"no reference for {head}"
    full = (world, seed) in FULL
    for key, value in rec.items():
        if key in LARGE:
            if full:  # first the arrays, to say where they differ
                np.testing.assert_array_equal(value, ref[key], err_msg=f"{world}/{seed}/{key}")
            assert _digest(value) == str(ref[f"{key}_digest"]), f"{world}/{seed}/{key}"
        elif key == "expected_zone_sums":
            np.testing.assert_allclose(value, ref[key], rtol=1e-12, err_msg=key)
        else:
            np.testing.assert_array_equal(value, ref[key], err_msg=f"{world}/{seed}/{key}")
    # the drive renders frames: the comparison is not of empty arrays
    assert rec["histograms"].shape[0] >= 12 and rec["histograms"].sum() > 0
