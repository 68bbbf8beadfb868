"""Shared fixtures: the real plane sweep and synthetic planar frames of known truth."""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.evaluation.datasets import load_plane_sweep


@pytest.fixture(scope="session")
def sweep():
    return load_plane_sweep()


def synthetic_frames(
    n: int,
    rng: np.random.Generator,
    *,
    peak_bin: float = 30.0,
    albedo_sd: float = 0.1,
    ambient: float = 150.0,
    counts: float = 4e5,
    bump_zone: int | None = None,
    bump_bin: int = 50,
    bump_counts: float = 0.0,
) -> np.ndarray:
    """Poisson histograms ``(n, 9, 128)`` of a plane: a fixed pulse per zone, random albedo.

    ``bump_*`` adds a second return (an object) in one zone.
    """
    bins = np.arange(128)
    zone_peak = peak_bin + np.linspace(-2, 2, 9)
    shape = np.exp(-0.5 * ((bins - zone_peak[:, None]) / 2.0) ** 2)
    shape += (
        0.05
        * np.exp(-np.clip(bins - zone_peak[:, None], 0, None) / 15.0)
        * (bins > zone_peak[:, None])
    )
    shape /= shape.sum(axis=1, keepdims=True)
    albedo = np.exp(rng.normal(0.0, albedo_sd, size=(n, 1, 1)))
    lam = ambient + counts * albedo * shape
    if bump_zone is not None:
        bump = np.exp(-0.5 * ((bins - bump_bin) / 2.0) ** 2)
        lam[:, bump_zone] += bump_counts * bump / bump.sum()
    return rng.poisson(lam).astype(np.uint32)
