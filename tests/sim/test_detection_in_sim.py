"""The pieces together: the paper's method on simulated frames beats distance-only baselines.

The centre sensor looks at clear solid carpet (30 frames at random places) to fit, then
at clear carpet (held out) and at one of the paper's objects 0.25-0.6 m ahead. This is a
smoke test of the whole chain (world -> rays -> histograms -> surface model), not the
paper's evaluation; the seeds are fixed, so it is deterministic.
"""

import numpy as np
import pytest

from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from robot_app.evaluation.metrics import auroc
from sim.env import SimEnv
from sim.world import load_world_dict

FLOOR = [{"material": "solid_carpet", "rect": [-2, -2, 6, 2]}]


def _centre_frames(n, seed, kind=None):
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        x, y = rng.uniform(-1, 1), rng.uniform(-1, 1)
        obstacles = []
        if kind is not None:
            ahead = rng.uniform(0.25, 0.6)
            at = [x + 0.16 + ahead, y + rng.uniform(-0.05, 0.05), rng.uniform(0, 180)]
            obstacles = [{"type": "object", "kind": kind, "at": at}]
        w = load_world_dict(
            {"seed": 3, "surface": FLOOR, "obstacles": obstacles, "robot": {"start": [x, y, 0]}}
        )
        env = SimEnv(w, rays_per_zone=64, seed=seed * 1000 + i)
        centre = next(m for m in w.sensors if m.name == "centre")
        frames.append(env.emulator.render([env.sensor_pose(centre)], names=["centre"])[0])
    return frames


@pytest.fixture(scope="module")
def clear():
    return _centre_frames(30, 1), _centre_frames(60, 2)


@pytest.mark.parametrize(
    ("kind", "min_auroc"),
    [("tennis_ball", 0.95), ("glove", 0.95), ("bottle_cap", 0.9), ("wall", 0.9), ("sd_card", 0.6)],
)
def test_histograms_beat_distance_only_baselines(clear, kind, min_auroc):
    fit, held = clear
    obj = _centre_frames(30, 7, kind)
    hist = lambda fs: np.stack([f.histograms for f in fs])  # noqa: E731
    dist = lambda fs: np.stack([f.distances_mm for f in fs])  # noqa: E731
    scores = {}
    for name, model, x in (
        ("ours", SurfaceModel(), hist),
        ("peaks", PeakModel(), hist),
        ("distances", DistanceModel(), dist),
    ):
        model.fit(x(fit))
        scores[name] = auroc(-model.log_likelihood(x(held)), -model.log_likelihood(x(obj)))
    assert scores["ours"] >= min_auroc, scores
    assert scores["ours"] > max(scores["peaks"], scores["distances"]), scores
