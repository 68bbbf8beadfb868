import dataclasses

import numpy as np
import pytest

from robot_app.evaluation.datasets import EMPTY
from robot_app.evaluation.simdata import (
    FORWARD_OBJECTS,
    SURFACES,
    _object_at,
    forward_captures,
    generate,
    place,
    topdown_captures,
)


def test_forward_follows_the_papers_procedure():
    caps = forward_captures(0)
    assert len(caps) == 550
    for s in SURFACES:
        mine = [c for c in caps if c.labels["surface"] == s]
        empty = [c for c in mine if c.labels["obj"] == EMPTY]
        assert len(empty) == 30 and sum(c.labels["split"] == "fit" for c in empty) == 15
        for k in FORWARD_OBJECTS:
            objs = [c for c in mine if c.labels["obj"] == k]
            assert len(objs) == 10
            d = np.array([p["distance_m"] for c in objs for p in c.candidates])
            assert ((d >= 0.10) & (d <= 0.80)).all()
            assert all(c.labels["split"] == "test" for c in objs)
        # the sensor moves between captures: no two poses alike
        assert len({c.position[:2] for c in mine}) == len(mine)
    assert all(abs(c.position[2] - 0.10) < 1e-12 for c in caps)
    # the object sits where its label says, relative to the sensor
    c = next(c for c in caps if c.labels["obj"] == "tennis_ball")
    world, labels = place(c, 16)
    ox, oy = world["obstacles"][0]["at"][:2]
    dx, dy = ox - c.position[0], oy - c.position[1]
    assert np.hypot(dx, dy) == pytest.approx(labels["distance_m"], abs=1e-4)
    bearing = np.degrees(np.arctan2(dy, dx) - c.yaw_rad)
    bearing = (bearing + 180) % 360 - 180
    assert bearing == pytest.approx(labels["azimuth_deg"], abs=0.01)


def test_objects_out_of_view_are_placed_again():
    # an SD card 11 cm ahead lies below the field of view (the floor is seen from ~15 cm):
    # the next placement is used, as the paper checked every capture with a depth camera
    c = next(c for c in forward_captures(0) if c.labels["obj"] == "sd_card")
    x, y, _ = c.position

    def at(d):
        ox, oy = x + d * np.cos(c.yaw_rad), y + d * np.sin(c.yaw_rad)
        return {"obstacle": _object_at("sd_card", ox, oy, 0.0), "distance_m": d, "azimuth_deg": 0.0}

    hidden_first = dataclasses.replace(c, candidates=(at(0.11), at(0.40)))
    assert place(hidden_first, 64)[1]["distance_m"] == 0.40
    seen_first = dataclasses.replace(c, candidates=(at(0.30), at(0.40)))
    assert place(seen_first, 64)[1]["distance_m"] == 0.30


def test_topdown_looks_straight_down_from_28_cm():
    caps = topdown_captures(0)
    assert len(caps) == 90
    assert all(c.position[2] == 0.28 and c.pitch_down_rad == pytest.approx(np.pi / 2) for c in caps)
    assert {c.labels["surface"] for c in caps} == {"solid_carpet"}


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 7])
def test_the_same_seed_gives_the_same_frames(seed):
    a, la, _ = generate("topdown", seed, rays_per_zone=16, workers=1)
    b, lb, _ = generate("topdown", seed, rays_per_zone=16, workers=2)  # order-independent
    assert la == lb
    assert all(np.array_equal(x.histograms, y.histograms) for x, y in zip(a, b))
    c, _, _ = generate("topdown", seed + 1, rays_per_zone=16, workers=1)
    assert not np.array_equal(a[0].histograms, c[0].histograms)


@pytest.mark.slow
def test_objects_change_what_the_sensor_sees():
    frames, labels, _ = generate("topdown", 1, rays_per_zone=64, workers=1)
    h = np.stack([f.histograms for f in frames]).astype(float)
    obj = np.array([r["object"] for r in labels])
    # a tennis ball 28 cm below brings the return several bins closer in some zone
    empty_peak = np.argmax(h[obj == EMPTY][:, 4, 13:73], axis=1).mean()
    ball_peak = np.argmax(h[obj == "tennis_ball"][:, :, 13:73], axis=2).min(axis=1).mean()
    assert ball_peak < empty_peak - 2
