import json

import numpy as np
import pytest

from drivers.errors import FrameLogError
from robot_app.evaluation.datasets import (
    EMPTY,
    LABELS_FILE,
    band_split,
    label_row,
    load_dataset,
    plane_sweep_path,
    save_dataset,
)
from robot_app.evaluation.simdata import generate


@pytest.fixture(scope="module")
def cliff_small():
    return generate("cliff", seed=3, rays_per_zone=16, workers=1)


def test_a_saved_dataset_loads_back_with_its_labels(tmp_path, cliff_small):
    frames, labels, meta = cliff_small
    save_dataset(tmp_path / "d", frames, labels, meta)
    ds = load_dataset(tmp_path / "d")
    assert len(ds) == len(frames) == 90 and ds.kind == "cliff" and ds.roll_deg == 0.0
    assert np.array_equal(ds.histograms[5], frames[5].histograms)
    assert ds.meta["seed"] == 3 and ds.meta["rays_per_zone"] == 16
    assert ((ds.split == "fit") & ds.planar).sum() == 15
    assert ((ds.split == "test") & ds.planar).sum() == 15
    cliff = ds.object == "cliff"
    assert cliff.sum() == 60 and np.isnan(ds.distance_m[ds.planar]).all()
    assert sorted(set(np.round(ds.distance_m[cliff], 2))) == [
        round(0.05 * k, 2) for k in range(1, 16)
    ]
    # never overwritten
    with pytest.raises(FrameLogError, match="exists"):
        save_dataset(tmp_path / "d", frames, labels, meta)


def test_bad_labels_are_clear_errors(tmp_path, cliff_small):
    frames, labels, meta = cliff_small
    d = save_dataset(tmp_path / "d", frames[:3], labels[:3], meta)
    lines = (d / LABELS_FILE).read_text().splitlines()
    (d / LABELS_FILE).write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(FrameLogError, match="3 frames but 2 label rows"):
        load_dataset(d)
    bad = json.loads(lines[2]) | {"split": "train"}
    (d / LABELS_FILE).write_text("\n".join([*lines[:2], json.dumps(bad)]) + "\n")
    with pytest.raises(FrameLogError, match=r"labels.jsonl:3: split must be one of"):
        load_dataset(d)
    (d / LABELS_FILE).write_text("\n".join([*lines[:2], "{not json"]) + "\n")
    with pytest.raises(FrameLogError, match=r":3: not JSON"):
        load_dataset(d)
    with pytest.raises(FrameLogError, match="no such dataset"):
        load_dataset(tmp_path / "missing")
    with pytest.raises(ValueError, match="split"):
        label_row(0, "tile", EMPTY, None, "train")


def test_the_lab_plane_sweep_loads_as_a_dataset():
    ds = load_dataset(plane_sweep_path(), planar_m=0.20, band_m=0.0125)
    fit_i, held_i = band_split(ds.distance_m, 0.20, 0.0125)
    assert ds.kind == "lab_plane" and len(ds) == 159
    assert np.flatnonzero((ds.split == "fit") & ds.planar).tolist() == fit_i.tolist()
    assert np.flatnonzero((ds.split == "test") & ds.planar).tolist() == held_i.tolist()
    dev = ~ds.planar
    assert (ds.object[dev] == "plane_offset").all()
    assert (np.abs(ds.distance_m[dev] - 0.20) > 0.0125).all()
    assert ds.roll_deg == -90.0  # the lab's boards
