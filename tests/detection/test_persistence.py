import io
import json
import pickle
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import ModelFileError
from robot_app.detection import (
    DistanceModel,
    PeakModel,
    SurfaceModel,
    zone_trims_for_range,
)
from robot_app.detection.persistence import _plain
from tests.conftest import synthetic_frames


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    return SurfaceModel(trim=(13, 60), norm_range="trim").fit(synthetic_frames(30, rng)), rng


def _same_params(a, b):
    plain = lambda m: {k: _plain(v, k) for k, v in m.get_params().items()}  # noqa: E731
    return plain(a) == plain(b)


def test_round_trip_is_exact(fitted, tmp_path):
    m, rng = fitted
    path = tmp_path / "model.npz"
    m.save(path)
    back = SurfaceModel.load(path)
    h = synthetic_frames(10, rng, bump_zone=1, bump_counts=3e4)
    for name in ("log_likelihood", "deviation_probability", "is_deviation", "zone_log_likelihood"):
        np.testing.assert_array_equal(getattr(back, name)(h), getattr(m, name)(h))
    for key, value in m.score(h).items():
        np.testing.assert_array_equal(back.score(h)[key], value)
    assert _same_params(back, m)
    assert back.n_components_ == m.n_components_ and back.trim_ == m.trim_
    assert back.fingerprint() == m.fingerprint()
    with np.load(path, allow_pickle=False) as z:
        assert json.loads(z["metadata"].tobytes())["sha256"] == m.fingerprint()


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
        ("garbage", lambda p: p.write_bytes(b"\x00garbage" * 100), "not a zip archive"),
        ("empty", lambda p: p.write_bytes(b""), "not a zip archive"),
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
        "params": (lambda meta: meta["params"].update(evil=1), "checksum"),
        # the checksum covers the parameters: an edited target_fpr or sigma is refused
        "target_fpr": (lambda meta: meta["params"].update(target_fpr=0.9), "checksum"),
        "sigma": (lambda meta: meta["params"].update(sigma="abc"), "checksum"),
        "learned": (lambda meta: meta["learned"].update(n_frames_=3), "checksum"),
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


def test_a_consistent_file_with_bad_parameters_is_still_refused(fitted, tmp_path):
    # Whoever rewrites the checksum too still meets the parameter checks.
    from robot_app.detection import persistence

    m, _ = fitted
    m.save(tmp_path / "m.npz")

    def change(items):
        meta = _meta(items)
        meta["params"]["sigma"] = "abc"
        header = {k: meta[k] for k in ("class", "params", "learned")}
        meta["sha256"] = persistence._digest(header, items)
        _set_meta(items, meta)

    _rewrite(tmp_path / "m.npz", tmp_path / "s.npz", change)
    with pytest.raises(ModelFileError, match="sigma"):
        SurfaceModel.load(tmp_path / "s.npz")


def test_other_files_get_a_plain_message(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(5))
    (tmp_path / "a.npy").rename(tmp_path / "a.npz")
    (tmp_path / "j.npz").write_text(json.dumps({"weights": [1.0]}))
    with zipfile.ZipFile(tmp_path / "p.npz", "w") as z:
        z.writestr("weights.npy", pickle.dumps({"a": 1}))
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(tmp_path / "o.npz", "w") as z:
        z.writestr("weights.npy", buf.getvalue())
    expect = {
        "a.npz": "single .npy array",
        "j.npz": "not a zip archive",
        "p.npz": "not a readable model file",
        "o.npz": "holds Python objects",
    }
    for name, message in expect.items():
        with pytest.raises(ModelFileError, match=message) as info:
            SurfaceModel.load(tmp_path / name)
        assert "allow_pickle" not in str(info.value), name


def test_numpy_integer_seed_and_per_zone_trims_round_trip(tmp_path):
    h = synthetic_frames(20, np.random.default_rng(3))
    m = SurfaceModel(
        trim=zone_trims_for_range(0.45),
        norm_range="trim",
        random_state=np.int64(3),
        components=[1, 2],
    ).fit(h)
    m.save(tmp_path / "z.npz")
    back = SurfaceModel.load(tmp_path / "z.npz")
    assert back.trim_ == m.trim_ and back.random_state == 3
    np.testing.assert_array_equal(back.score(h)["p_value"], m.score(h)["p_value"])
    assert back.fingerprint() == m.fingerprint()


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    """A small model (few bins, few components) so that flips cover much of its file."""
    rng = np.random.default_rng(5)
    m = SurfaceModel(trim=(25, 35), components=[1, 2], n_folds=3).fit(synthetic_frames(12, rng))
    path = tmp_path_factory.mktemp("model") / "small.npz"
    m.save(path)
    probe = synthetic_frames(6, rng, bump_zone=2, bump_counts=3e4)
    return path.read_bytes(), m.score(probe), probe


def _loads_identically_or_refuses(data, tmp_path, expect, probe):
    path = tmp_path / "damaged.npz"
    path.write_bytes(data)
    try:
        back = SurfaceModel.load(path)
    except ModelFileError:
        return
    got = back.score(probe)
    for key, value in expect.items():
        np.testing.assert_array_equal(got[key], value)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_single_bit_flip_is_refused_or_harmless(small_file, tmp_path, data):
    raw, expect, probe = small_file
    bit = data.draw(st.integers(0, 8 * len(raw) - 1))
    damaged = bytearray(raw)
    damaged[bit // 8] ^= 1 << (bit % 8)
    _loads_identically_or_refuses(bytes(damaged), tmp_path, expect, probe)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_byte_damage_is_refused_or_harmless(small_file, tmp_path, data):
    raw, expect, probe = small_file
    damaged = bytearray(raw)
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["set", "cut", "insert"]))
        at = data.draw(st.integers(0, max(0, len(damaged) - 1)))
        if kind == "set" and damaged:
            damaged[at] = data.draw(st.integers(0, 255))
        elif kind == "cut":
            del damaged[at : at + data.draw(st.integers(1, 64))]
        else:
            damaged[at:at] = data.draw(st.binary(min_size=1, max_size=16))
    _loads_identically_or_refuses(bytes(damaged), tmp_path, expect, probe)


@pytest.mark.slow
def test_every_bit_of_the_zip_directory_flipped(small_file, tmp_path):
    # The zip's central directory and end record (the last bytes) hold the member names,
    # sizes, offsets and methods: flip every ninth of their bits (9 and 8 are coprime, so
    # every bit position within a byte is hit), about 800 files.
    raw, expect, probe = small_file
    start = raw.rfind(b"PK\x01\x02", 0, len(raw))
    first = raw.find(b"PK\x01\x02")
    assert 0 < first <= start
    for bit in range(8 * first, 8 * len(raw), 9):
        damaged = bytearray(raw)
        damaged[bit // 8] ^= 1 << (bit % 8)
        _loads_identically_or_refuses(bytes(damaged), tmp_path, expect, probe)
