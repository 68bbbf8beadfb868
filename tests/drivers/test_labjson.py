import gzip
import json

import pytest

from drivers.errors import FrameLogError
from drivers.labjson import read_lab_json
from robot_app.evaluation.datasets import plane_sweep_path


def test_vendored_copy_matches_the_shared_data_when_present():
    import pathlib

    shared = (
        pathlib.Path(__file__).resolve().parents[3]
        / "shared/data/tmf8820-plane-sweep/distance_data.json"
    )
    if not shared.is_file():
        pytest.skip("../shared is not beside this checkout")
    with gzip.open(plane_sweep_path(), "rb") as f:
        assert f.read() == shared.read_bytes()


def test_import_reads_ground_truth(real_frames):
    caps = read_lab_json(plane_sweep_path())
    assert len(caps) == 159 and caps[0].dist_to_plane_m == 0.005 and caps[0].pose.shape == (4, 4)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda c: c.pop("hists"), "missing key 'hists'"),
        (lambda c: c.update(hists=[[1.5] * 128] * 9), "hists must hold integers"),
        (lambda c: c.update(hists=[[1] * 100] * 9), "shape"),
        (lambda c: c["distances"][0].pop("tick"), "missing key 'tick'"),
        (lambda c: c.update(dist_to_plane="far"), "dist_to_plane"),
    ],
)
def test_malformed_capture_names_file_capture_and_key(tmp_path, mutate, message):
    with gzip.open(plane_sweep_path(), "rt") as f:
        data = json.load(f)[:3]
    mutate(data[2])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(FrameLogError, match=message) as info:
        read_lab_json(p)
    assert "bad.json: capture 2" in str(info.value)


def test_not_json(tmp_path):
    (tmp_path / "x.json").write_text("{nope")
    with pytest.raises(FrameLogError, match="cannot read lab JSON"):
        read_lab_json(tmp_path / "x.json")
