"""Model files read with bounded memory, and refused at load when they cannot take the
sensor's frames (issue 21). Memory is measured with tracemalloc (numpy and zlib buffers
are traced), never time."""

from __future__ import annotations

import io
import struct
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import ModelFileError
from robot_app.detection import SurfaceModel
from robot_app.detection.persistence import MAX_INFLATED_BYTES
from tests.conftest import synthetic_frames

MB = 2**20


def _npy_header(n: int) -> bytes:
    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        hdr, {"descr": "|u1", "fortran_order": False, "shape": (n,)}
    )
    return hdr.getvalue()


def _bomb(path: Path, inflated: int, *, declare: int | None = None) -> int:
    """A zip whose one member ``metadata.npy`` inflates to ``inflated`` bytes (zeros:
    about 1000:1); ``declare``: the size its headers claim instead (a lying header)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("metadata.npy", "w") as f:
            f.write(_npy_header(inflated - 128))
            zeros = bytes(MB)
            left = inflated - 128
            while left > 0:
                f.write(zeros[: min(MB, left)])
                left -= MB
    if declare is not None:
        raw = bytearray(path.read_bytes())
        # the uncompressed size: offset 22 of the local header, 24 of the central one
        assert raw[:4] == b"PK\x03\x04" and struct.unpack_from("<I", raw, 22)[0] == inflated
        struct.pack_into("<I", raw, 22, declare)
        central = raw.rindex(b"PK\x01\x02")
        assert struct.unpack_from("<I", raw, central + 24)[0] == inflated
        struct.pack_into("<I", raw, central + 24, declare)
        path.write_bytes(bytes(raw))
    return path.stat().st_size


def _peak_reading(path: Path) -> tuple[BaseException | None, int]:
    tracemalloc.start()
    err = None
    try:
        SurfaceModel.load(path)
    except ModelFileError as e:
        err = e
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return err, peak


def test_a_member_declaring_a_huge_size_is_refused_before_inflating(tmp_path):
    path = tmp_path / "bomb.npz"
    size = _bomb(path, 40 * MB)  # < the old 256 MB bound: it was inflated (~80 MB peak)
    assert size < 100_000
    err, peak = _peak_reading(path)
    assert err is not None and "refused before inflating" in str(err) and str(path) in str(err)
    assert peak < 2 * MB, peak


def test_a_member_whose_header_lies_about_its_size_costs_only_what_it_declares(tmp_path):
    path = tmp_path / "liar.npz"
    _bomb(path, 40 * MB, declare=1000)
    err, peak = _peak_reading(path)
    assert err is not None and str(path) in str(err)
    assert peak < 4 * MB, peak


def test_a_real_model_is_far_below_the_bound(tmp_path):
    rng = np.random.default_rng(1)
    m = SurfaceModel(trim=(13, 73), norm_range="trim", components=(1, 2)).fit(synthetic_frames(40, rng))
    m.save(tmp_path / "m.npz")
    with zipfile.ZipFile(tmp_path / "m.npz") as z:
        assert sum(i.file_size for i in z.infolist()) < MAX_INFLATED_BYTES / 20
    assert SurfaceModel.load(tmp_path / "m.npz").fingerprint() == m.fingerprint()


@pytest.mark.parametrize("zones", [4, 8])
def test_a_model_for_another_zone_count_is_refused_at_load_naming_the_file(tmp_path, zones):
    from robot_app.calibration import load_models, save_models
    from robot_app.sensor_models import SensorDetector

    rng = np.random.default_rng(zones)
    h = synthetic_frames(30, rng)[:, :zones, :]
    model = SurfaceModel(trim=(13, 60), norm_range="trim", components=(1, 2)).fit(h)
    d = tmp_path / "models"
    save_models(d, {"centre": SensorDetector("centre", "histogram", 0.5, model)}, {})
    with pytest.raises(ModelFileError) as err:
        load_models(d, ["centre"], kind="histogram", ranges_m={"centre": 0.5})
    msg = str(err.value)
    assert str(d / "centre.npz") in msg and f"{zones} zones" in msg and "9 zones" in msg


def test_a_model_for_nine_zones_loads(tmp_path):
    from robot_app.calibration import load_models, save_models
    from robot_app.sensor_models import SensorDetector

    model = SurfaceModel(trim=(13, 60), norm_range="trim", components=(1, 2)).fit(
        synthetic_frames(30, np.random.default_rng(3))
    )
    d = tmp_path / "models"
    save_models(d, {"centre": SensorDetector("centre", "histogram", 0.5, model)}, {})
    got = load_models(d, ["centre"], kind="histogram", ranges_m={"centre": 0.5})
    assert got["centre"].hash == SensorDetector("centre", "histogram", 0.5, model).hash
