"""The simulator gives the same results as the reference, within stated tolerances.

``tests/sim/data/sim_golden.npz`` is written by ``python -m tests.sim.golden_sim``; the
eval report's numbers depend on these streams, so a change of the frames, poses or the
random generator's final state is a change of results, not noise. Regenerate the file
only for a change that is meant to change results, and say so in its commit. Last
regenerated for issue 20 (branch ``sim-physics``): fresh ray sampling per sensor, each
ray's return spread over its cell, motion during the frame, the mount's motion.

Values are compared, not digests of float bits (issue 21: another x86 machine, AVX2
without AVX-512, differs in the last bits of the noise-free histograms and failed every
digest). Tolerances:

- integers the generator's stream decides (counts, the reference channel, result
  order, resets, the generator's final state): equal, except that a count may differ
  by 1 in at most 0.1% of the bins (a Poisson draw whose mean sits on a boundary in
  its last bits) and an on-sensor distance by 1 mm, a confidence by 1;
- the robot's poses and the frames' times: within 1e-9 (relative) + 1e-12;
- the noise-free histograms and ambient levels (stored float32): within 1e-5
  relative + 1e-6 counts, and their per-zone sums within 1e-9 relative.

Embree (the optional ``embreex``) and the numpy mesh path hit meshes at ranges that
differ beyond these tolerances, so the mesh world (pyramid) has a reference per backend.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.sim.golden_sim import DATA, SEEDS, WORLDS, prefix, record

EXACT = ("sensor", "resets", "rng_state", "reference")
WITHIN_ONE = ("distances_mm", "confidences", "distances2_mm", "confidences2")


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def assert_counts_match(got: np.ndarray, want: np.ndarray, what: str) -> None:
    assert got.shape == want.shape, what
    diff = np.abs(got.astype(np.int64) - want.astype(np.int64))
    assert diff.max(initial=0) <= 1, f"{what}: a count differs by {diff.max()}"
    assert (diff > 0).mean() <= 1e-3, f"{what}: {(diff > 0).mean():.4%} of the bins differ"


@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_the_simulator_reproduces_the_reference(reference, world, seed):
    rec = record(world, seed)
    head = f"{prefix(world)}/{seed}/"  # a mesh world: the reference of the backend in use
    ref = {k.split("/", 2)[2]: v for k, v in reference.items() if k.startswith(head)}
    assert ref, f"no reference for {head}"
    assert sorted(rec) == sorted(ref), f"{world}/{seed}: recorded keys differ"
    for key, value in rec.items():
        what = f"{world}/{seed}/{key}"
        if key in EXACT:
            np.testing.assert_array_equal(value, ref[key], err_msg=what)
        elif key == "histograms":
            assert_counts_match(value, ref[key], what)
        elif key in WITHIN_ONE:
            assert value.shape == ref[key].shape, what
            diff = np.abs(value.astype(np.int64) - ref[key].astype(np.int64))
            assert diff.max(initial=0) <= 1, what
        elif key in ("poses", "t_s"):
            np.testing.assert_allclose(value, ref[key], rtol=1e-9, atol=1e-12, err_msg=what)
        elif key in ("expected", "ambient"):
            np.testing.assert_allclose(value, ref[key], rtol=1e-5, atol=1e-6, err_msg=what)
        elif key == "expected_zone_sums":
            np.testing.assert_allclose(value, ref[key], rtol=1e-9, err_msg=what)
        else:
            raise AssertionError(f"{what}: no rule to compare it by")
    # the drive renders frames: the comparison is not of empty arrays
    assert rec["histograms"].shape[0] >= 12 and rec["histograms"].sum() > 0


def test_the_count_rule_catches_a_changed_frame():
    """The tolerance is not so loose that a changed stream passes."""
    rng = np.random.default_rng(0)
    want = rng.poisson(200.0, (20, 9, 128)).astype(np.uint32)
    got = want.copy()
    got[0, 0, 0] += 1  # one bin off by one: allowed
    assert_counts_match(got, want, "one")
    with pytest.raises(AssertionError):
        assert_counts_match(want + 2 * (rng.random(want.shape) < 0.01), want, "two")
    with pytest.raises(AssertionError):  # another draw of the same means
        assert_counts_match(rng.poisson(200.0, want.shape).astype(np.uint32), want, "redrawn")
