"""A stuck sensor that repeats one frame with a count or two of jitter is refused at
calibration (issue 21: 30 copies of a frame with +-1 count passed, and the model then
called every real floor frame a deviation). Real, emulated and synthetic frames still
pass, over several seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection.checks import (
    SHOT_NOISE_MIN_RATIO,
    check_calibration_frames,
    shot_noise_ratio,
)
from tests.conftest import synthetic_frames

SHARED_SWEEP = Path("/work/shared/data/tmf8820-plane-sweep/distance_data.json")


def _jittered(frame: np.ndarray, n: int, rng: np.random.Generator, jitter: int) -> np.ndarray:
    noise = rng.integers(-jitter, jitter + 1, size=(n, *frame.shape))
    return np.clip(frame[None].astype(np.int64) + noise, 0, None).astype(np.float64)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("jitter", [1, 3])
def test_copies_of_one_real_frame_with_jitter_are_a_stuck_sensor(sweep, seed, jitter):
    rng = np.random.default_rng(seed)
    frame = sweep.histograms[int(rng.integers(0, len(sweep.histograms)))]
    h = _jittered(frame, 30, rng, jitter)
    with pytest.raises(ModelError) as err:
        check_calibration_frames(h, name="centre", trim=None)
    msg = str(err.value)
    assert msg.startswith("centre: calibration frames") and "zone" in msg
    assert "shot noise" in msg and "stuck sensor" in msg


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_stuck_zone_among_live_ones_is_named(seed):
    rng = np.random.default_rng(seed)
    h = synthetic_frames(30, rng).astype(np.float64)
    h[:, 4] = _jittered(h[0, 4], 30, rng, 1)
    with pytest.raises(ModelError, match=r"zone\(s\) \[4\]"):
        check_calibration_frames(h, name="left", trim=None)


def _windows(h: np.ndarray, n: int = 30, step: int = 10):
    return [h[i : i + n] for i in range(0, len(h) - n + 1, step)]


def test_the_real_plane_sweep_shows_shot_noise(sweep):
    for w in _windows(sweep.histograms.astype(np.float64)):
        ratio = shot_noise_ratio(w)
        assert np.nanmin(ratio) > 2 * SHOT_NOISE_MIN_RATIO, ratio


@pytest.mark.skipif(not SHARED_SWEEP.exists(), reason="the shared data folder is not here")
def test_the_shared_plane_sweep_shows_shot_noise():
    from robot_app.evaluation.datasets import load_plane_sweep

    sweep = load_plane_sweep(SHARED_SWEEP)
    for w in _windows(sweep.histograms.astype(np.float64), n=10, step=7):
        assert np.nanmin(shot_noise_ratio(w)) > 2 * SHOT_NOISE_MIN_RATIO


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_synthetic_poisson_frames_pass(seed):
    h = synthetic_frames(30, np.random.default_rng(seed))
    check_calibration_frames(h, name="c", trim=None)
    assert np.nanmin(shot_noise_ratio(h.astype(np.float64))) > 2 * SHOT_NOISE_MIN_RATIO


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_emulated_floor_frames_pass(seed):
    from tests.detection.sim_frames import floor_frames

    h = floor_frames(30, seed, rays_per_zone=16)
    check_calibration_frames(h, name="centre", trim=None)
    assert np.nanmin(shot_noise_ratio(h.astype(np.float64))) > 2 * SHOT_NOISE_MIN_RATIO


def test_few_frames_are_not_judged():
    rng = np.random.default_rng(0)
    h = synthetic_frames(2, rng).astype(np.float64)
    h[1] = h[0] + 1  # two frames: no variance to speak of, refused only if identical
    check_calibration_frames(h, name="c", trim=None)
