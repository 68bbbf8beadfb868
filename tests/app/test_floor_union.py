"""A sensor's learned floors: a frame is planar when any floor's model calls it so, the
union is saved one file per floor, and a folder whose files do not match is refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drivers.errors import ModelFileError
from robot_app.calibration import load_models, save_models
from robot_app.config import DetectorConfig
from robot_app.floor_union import FloorUnion
from robot_app.sensor_models import SensorDetector
from tests.app.test_validation_stretch import _frames
from tests.detection.sim_frames import floor_frames


def _floor(material: str, seed: int) -> SensorDetector:
    fit = _frames(floor_frames(30, seed, material=material, rays_per_zone=64))
    return SensorDetector.fit("centre", "histogram", DetectorConfig(), 0.5, fit)


@pytest.fixture(scope="module", params=[0, 1, 2])
def floors(request):
    seed = request.param
    return seed, _floor("white_paper", seed), _floor("patterned_carpet", seed + 50)


def test_the_union_takes_the_floor_with_the_largest_p_value(floors):
    seed, paper, carpet = floors
    union = FloorUnion([paper, carpet])
    for material, own in (("white_paper", paper), ("patterned_carpet", carpet)):
        frames = _frames(floor_frames(12, seed + 100, material=material, rays_per_zone=64))
        for i, f in enumerate(frames):
            got = union.detect(f, i)
            lp = [m.detect(f, i).log_p_value for m in union.members]
            # the union's p-value is the larger of its floors' (exactly: it is that floor's)
            assert got.log_p_value == pytest.approx(max(lp), abs=1e-12)
            assert got.model_hash == union.hash != paper.hash
            # and the model it reports (for views) is the floor that gave it
            assert union.model is union.members[int(np.argmax(lp))].model
        # and the union flags no more of them than the floor's own model does
        own_flags = sum(own.detect(f, i).is_deviation for i, f in enumerate(frames))
        union_flags = sum(union.detect(f, i).is_deviation for i, f in enumerate(frames))
        assert union_flags <= own_flags


def test_a_wall_is_a_deviation_to_every_floor_and_so_to_the_union(floors):
    seed, paper, carpet = floors
    union = FloorUnion([paper, carpet])
    wall = _frames(
        floor_frames(10, seed + 200, kind="wall", material="white_paper", ahead_m=(0.15, 0.3))
    )
    flagged = sum(union.detect(f, i).is_deviation for i, f in enumerate(wall))
    assert flagged >= 8, flagged


def test_a_union_saves_one_file_per_floor_and_loads_back_the_same(tmp_path, floors):
    seed, paper, carpet = floors
    union = FloorUnion([paper, carpet])
    save_models(tmp_path / "m", {"centre": union}, {"centre": []})
    index = json.loads((tmp_path / "m" / "models.json").read_text())
    assert index["centre"]["floors"] == [paper.hash, carpet.hash]
    assert (tmp_path / "m" / "centre.floor1.npz").is_file()
    back = load_models(tmp_path / "m", ["centre"], kind="histogram", ranges_m={"centre": 0.5})
    got = back["centre"]
    assert isinstance(got, FloorUnion) and got.hash == union.hash
    assert [m.sensor for m in got.members] == ["centre", "centre"]
    f = _frames(floor_frames(1, seed + 300, material="patterned_carpet"))[0]
    assert got.detect(f, 0).log_p_value == pytest.approx(union.detect(f, 0).log_p_value, abs=1e-9)


def test_a_floor_file_swapped_for_another_is_refused_naming_it(tmp_path, floors):
    _, paper, carpet = floors
    save_models(tmp_path / "m", {"centre": FloorUnion([paper, carpet])}, {"centre": []})
    d = tmp_path / "m"
    (d / "centre.floor1.npz").write_bytes((d / "centre.npz").read_bytes())
    with pytest.raises(ModelFileError, match=r"centre\.floor1\.npz"):
        load_models(d, ["centre"], kind="histogram", ranges_m={"centre": 0.5})


def test_an_index_that_lists_floors_wrongly_is_refused(tmp_path, floors):
    _, paper, carpet = floors
    save_models(tmp_path / "m", {"centre": FloorUnion([paper, carpet])}, {"centre": []})
    path = tmp_path / "m" / "models.json"
    index = json.loads(path.read_text())
    index["centre"]["floors"] = "two"
    path.write_text(json.dumps(index))
    with pytest.raises(ModelFileError, match="floors must list"):
        load_models(tmp_path / "m", ["centre"], kind="histogram", ranges_m={"centre": 0.5})


def test_floors_of_another_range_are_not_a_union(floors):
    _, paper, carpet = floors
    other = SensorDetector("centre", "histogram", 0.3, carpet.model)
    with pytest.raises(ValueError, match="share sensor, kind and range"):
        FloorUnion([paper, other])
    assert np.isfinite(FloorUnion.of(paper).members[0].range_m)
