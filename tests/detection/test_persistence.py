import json
import zipfile

import numpy as np
import pytest

from drivers.errors import ModelFileError
from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from tests.conftest import synthetic_frames


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    return SurfaceModel(trim=(13, 60), norm_range="trim").fit(synthetic_frames(30, rng)), rng


def test_round_trip_is_exact(fitted, tmp_path):
    m, rng = fitted
    path = tmp_path / "model.npz"
    m.save(path)
    back = SurfaceModel.load(path)
    h = synthetic_frames(10, rng, bump_zone=1, bump_counts=3e4)
    for name in ("log_likelihood", "deviation_probability", "is_deviation", "zone_log_likelihood"):
        np.testing.assert_array_equal(getattr(back, name)(h), getattr(m, name)(h))
    assert back.get_params() == m.get_params()
    assert back.n_components_ == m.n_components_


def test_baselines_round_trip(tmp_path, sweep):
    d = DistanceModel().fit(sweep.distances_mm[60:90])
    d.save(tmp_path / "d.npz")
    np.testing.assert_array_equal(
        DistanceModel.load(tmp_path / "d.npz").log_likelihood(sweep.distances_mm),
        d.log_likelihood(sweep.distances_mm),
    )
    p = PeakModel().fit(sweep.histograms[60:90])
    p.save(tmp_path / "p.npz")
    np.testing.assert_array_equal(
        PeakModel.load(tmp_path / "p.npz").log_likelihood(sweep.histograms),
        p.log_likelihood(sweep.histograms),
    )


def test_save_writes_exactly_the_given_path(fitted, tmp_path):
    m, _ = fitted
    m.save(tmp_path / "no_suffix")
    assert (tmp_path / "no_suffix").is_file()
    assert not list(tmp_path.glob("*.tmp"))


def _rewrite(src, dst, change):
    with np.load(src, allow_pickle=False) as z:
        items = {k: z[k] for k in z.files}
    change(items)
    with open(dst, "wb") as f:
        np.savez(f, **items)


def _meta(items):
    return json.loads(items["metadata"].tobytes())


def _set_meta(items, meta):
    items["metadata"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


@pytest.mark.parametrize(
    ("name", "damage", "message"),
    [
        (
            "truncated",
            lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),
            "not a readable",
        ),
        ("garbage", lambda p: p.write_bytes(b"\x00garbage" * 100), "not a readable"),
        ("empty", lambda p: p.write_bytes(b""), "not a readable"),
    ],
)
def test_damaged_files_are_refused(fitted, tmp_path, name, damage, message):
    m, _ = fitted
    path = tmp_path / f"{name}.npz"
    m.save(path)
    damage(path)
    with pytest.raises(ModelFileError, match=message):
        SurfaceModel.load(path)


def test_tampered_arrays_fail_the_checksum(fitted, tmp_path):
    m, _ = fitted
    m.save(tmp_path / "m.npz")

    def nudge(items):
        items["means"] = items["means"] * 1.001

    _rewrite(tmp_path / "m.npz", tmp_path / "t.npz", nudge)
    with pytest.raises(ModelFileError, match="checksum"):
        SurfaceModel.load(tmp_path / "t.npz")


def test_wrong_version_class_and_params(fitted, tmp_path):
    m, _ = fitted
    m.save(tmp_path / "m.npz")
    cases = {
        "version": (lambda meta: meta.update(format_version=99), "version 99"),
        "format": (lambda meta: meta.update(format="something.else"), "not a robot_app model"),
        "params": (lambda meta: meta["params"].update(evil=1), "parameters"),
    }
    for name, (edit, message) in cases.items():

        def change(items, edit=edit):
            meta = _meta(items)
            edit(meta)
            _set_meta(items, meta)

        _rewrite(tmp_path / "m.npz", tmp_path / f"{name}.npz", change)
        with pytest.raises(ModelFileError, match=message):
            SurfaceModel.load(tmp_path / f"{name}.npz")
    with pytest.raises(ModelFileError, match="holds a SurfaceModel"):
        DistanceModel.load(tmp_path / "m.npz")


def test_pickled_content_is_never_executed(fitted, tmp_path):
    m, _ = fitted
    m.save(tmp_path / "m.npz")
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    def inject(items):
        items["means"] = np.array([Evil()], dtype=object)

    with np.load(tmp_path / "m.npz", allow_pickle=False) as z:
        items = {k: z[k] for k in z.files}
    inject(items)
    with open(tmp_path / "evil.npz", "wb") as f:
        np.savez(f, **items)  # numpy pickles the object array
    with pytest.raises(ModelFileError):
        SurfaceModel.load(tmp_path / "evil.npz")
    assert not marker.exists()


def test_missing_file_and_not_a_zip(tmp_path):
    with pytest.raises(ModelFileError, match="no such model file"):
        SurfaceModel.load(tmp_path / "absent.npz")
    with zipfile.ZipFile(tmp_path / "other.npz", "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ModelFileError):
        SurfaceModel.load(tmp_path / "other.npz")
