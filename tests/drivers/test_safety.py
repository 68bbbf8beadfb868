"""Issue 12's safety probes: bad deadlines, non-finite commands and timeouts, unbounded
reads. Every one is the project's error, raised before anything is sent."""

import gzip
import math
import time

import numpy as np
import pytest

from drivers.base import NullBase
from drivers.create2 import protocol as oi
from drivers.create2.device import Create2
from drivers.create2.fake import FakeCreate2
from drivers.errors import DriverError, FrameLogError
from drivers.labjson import read_lab_json
from drivers.tmf8820.device import TMF8820
from robot_app.evaluation.datasets import plane_sweep_path


@pytest.mark.parametrize("deadline", [math.nan, None, 0, 0.0, -0.3, math.inf, 1e9, 0.001, "0.3"])
def test_bad_deadlines_are_refused_before_the_port_opens(deadline):
    with pytest.raises(DriverError, match="deadline_s must be"):
        Create2("/dev/does-not-exist", deadline_s=deadline)


@pytest.mark.parametrize("pause", [math.nan, None, -0.1, math.inf, 60.0])
def test_bad_mode_pauses_are_refused(pause):
    with pytest.raises(DriverError, match="mode_pause_s must be"):
        Create2("/dev/does-not-exist", mode_pause_s=pause)


@pytest.mark.parametrize("wheel_base", [math.nan, 0, -0.2, None])
def test_bad_wheel_bases_are_refused(wheel_base):
    with pytest.raises(DriverError, match="wheel_base_m must be"):
        Create2("/dev/does-not-exist", wheel_base_m=wheel_base)


def test_sane_deadlines_at_both_ends_are_accepted():
    with FakeCreate2() as fake:
        for deadline in (0.05, 2.0, np.float64(0.3)):
            Create2(fake.port, deadline_s=deadline, mode_pause_s=0).close()


@pytest.mark.parametrize(
    ("v", "omega"), [(math.nan, 0.0), (0.1, math.nan), (math.inf, 0.0), (0.0, -math.inf), (None, 0)]
)
def test_non_finite_commands_raise_driver_error_and_send_nothing(v, omega):
    with FakeCreate2() as fake, Create2(fake.port, mode_pause_s=0.0) as base:
        base.drive(0.1, 0.0)
        assert fake.wait_for(lambda s: s.left_mmps == 100)
        with pytest.raises(DriverError, match="must be a finite number"):
            base.drive(v, omega)
        base.drive(0.05, 0.0)  # a marker: once it arrives, anything sent before it has too
        assert fake.wait_for(lambda s: s.left_mmps == 50)
        drives = [h[2] for h in fake.state.history if h[1] == oi.DRIVE_DIRECT]
        assert drives == [(100, 100), (50, 50)]


def test_null_base_refuses_non_finite_commands_too():
    b = NullBase()
    with pytest.raises(DriverError):
        b.drive(math.nan, 0.0)
    assert b.commands == []


@pytest.mark.parametrize("timeout", [math.nan, -1.0, math.inf, None, "1"])
def test_read_frame_with_a_bad_timeout_is_a_clear_error(timeout):
    with TMF8820("loop://", name="left") as dev:
        t = time.monotonic()
        with pytest.raises(DriverError, match="left: read_frame timeout_s must be"):
            dev.read_frame(timeout_s=timeout)
        assert time.monotonic() - t < 0.5  # refused, not waited on


def test_lab_json_from_dev_zero_fails_fast_naming_the_file():
    t = time.monotonic()
    with pytest.raises(FrameLogError, match="/dev/zero: "):
        read_lab_json("/dev/zero")
    assert time.monotonic() - t < 2.0  # the first chunk decides; before: an endless read


def test_lab_json_binary_and_oversized_files_are_refused(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "blob.json"
    p.write_bytes(rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes())
    with pytest.raises(FrameLogError, match=r"blob\.json: "):
        read_lab_json(p)
    p.write_bytes(b"[" + bytes(10))
    with pytest.raises(FrameLogError, match=r"blob\.json: binary data .*at byte 1"):
        read_lab_json(p)
    z = tmp_path / "zeros.json.gz"
    with gzip.open(z, "wb") as f:
        f.write(b"[" + bytes(5_000_000))
    with pytest.raises(FrameLogError, match=r"zeros\.json\.gz: binary data"):
        read_lab_json(z)
    with pytest.raises(FrameLogError, match="larger than 1000 bytes"):
        read_lab_json(plane_sweep_path(), max_bytes=1000)
    (tmp_path / "e.json").write_bytes(b"")
    with pytest.raises(FrameLogError, match="cannot read lab JSON"):
        read_lab_json(tmp_path / "e.json")
