"""How much of an emulated frame's variation is ray sampling: its variance against shot noise.

``variance_ratio(emulator, poses, draws)`` renders the noise-free histograms of the same
poses ``draws`` times (each draw a fresh ray sample) and returns, per bin with signal,
the sampling variance over the Poisson variance of that bin (its mean count). Issue 20
asks for at most 0.1 in every bin with signal: then the frame-to-frame variation of a
static scene is shot noise, as on the real sensor, and not the emulator's sampling.

A bin has signal when its mean is at least ``SIGNAL_COUNTS`` above the zone's ambient and
crosstalk (the returns of surfaces and objects, not the flat ambient floor).
"""

from __future__ import annotations

import numpy as np

from sim.emulator import Pose, TMF8820Emulator

SIGNAL_COUNTS = 1.0


def variance_ratio(emulator: TMF8820Emulator, poses: list[Pose], draws: int = 24) -> np.ndarray:
    """Sampling variance / Poisson variance ``(k,)`` of every bin with signal of the
    sensors at ``poses``, from ``draws`` fresh samples of the emulator's rays."""
    if draws < 3:
        raise ValueError(f"draws must be >= 3, got {draws}")
    lam = np.stack([emulator.expected(poses)[0] for _ in range(draws)])
    _, amb = emulator.expected(poses)
    mean = lam.mean(axis=0)
    var = lam.var(axis=0, ddof=1)
    base = amb[..., None] + emulator._crosstalk
    signal = mean - base >= SIGNAL_COUNTS
    return var[signal] / mean[signal]


def summary(ratios: np.ndarray) -> dict[str, float]:
    """``median``, ``p99`` and ``max`` of ``variance_ratio``'s values, and ``bins``."""
    return {
        "median": float(np.median(ratios)),
        "p99": float(np.percentile(ratios, 99)),
        "max": float(ratios.max()),
        "bins": float(ratios.size),
    }
