"""Contract tests every backend of ``RangeSensor`` and ``DriveBase`` must pass.

Reuse them for a new backend by subclassing (the subclass's name starts with ``Test`` so
pytest collects it; these bases do not, so they never run on their own)::

    from tests.drivers.contract import DriveBaseContract, SensorContract

    class TestSimSensorContract(SensorContract):
        @pytest.fixture
        def make(self):
            env = SimEnv(...)
            yield lambda: SimRangeSensor(env, "centre")   # a fresh, open sensor each call
            env.close()

    class TestSimBaseContract(DriveBaseContract):
        @pytest.fixture
        def make(self):
            yield lambda: SimDriveBase(SimEnv(...))

        def wheels_stopped(self, base):                    # optional
            return base.env.commanded == (0.0, 0.0)

What a sensor backend must provide (``make()`` returns it open):
- at least 4 frames without waiting more than ``timeout_s`` (default 2 s) for each;
  every frame is a ``Frame`` named ``sensor.name`` with 9x128 histograms and a finite
  ``t_s`` that never goes back;
- ``stats`` a ``SensorStats`` whose ``frames`` counts what was read;
- ``reconnect()`` on an open sensor that works (frames keep coming), unless the class
  sets ``can_reconnect = False`` (then it must raise ``DriverError``);
- the base class's behaviour after ``close()``: ``read_frame`` -> ``SensorDisconnected``,
  ``reconnect`` -> ``DriverError`` (not ``SensorDisconnected``, which would invite a
  retry), ``close`` again -> nothing; leaving a ``with`` block closes it.

What a drive-base backend must provide (``make()`` returns it open):
- ``drive`` accepts finite velocities and refuses NaN/inf with ``DriverError``;
- ``hazards()`` a tuple of names from ``drivers.base.HAZARDS`` in that order;
- ``odometry()`` None or three finite floats ``(x_m, y_m, yaw_rad)``;
- ``close()`` stops the wheels (``wheels_stopped`` says whether the backend's motors are
  at zero; override it where that can be observed), is idempotent, and afterwards
  ``drive`` raises ``DriverError`` while ``stop``, ``hazards`` and ``odometry`` do not
  raise; leaving a ``with`` block by an exception closes and stops it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import HAZARDS, DriveBase
from drivers.errors import DriverError, SensorDisconnected
from drivers.sensor import RangeSensor, SensorStats
from drivers.tmf8820.frame import Frame


class SensorContract:
    """Subclass, override the ``make`` fixture (a zero-argument factory of open sensors;
    tear down what it made after the ``yield``)."""

    can_reconnect = True
    timeout_s = 2.0

    @pytest.fixture
    def make(self):
        raise NotImplementedError("a SensorContract subclass overrides the make fixture")

    @pytest.fixture
    def sensor(self, make):
        s = make()
        yield s
        s.close()

    def _check(self, sensor: RangeSensor, frame: Frame) -> None:
        assert isinstance(frame, Frame)
        assert frame.sensor == sensor.name
        assert frame.histograms.shape == (9, 128) and frame.histograms.dtype == np.uint32
        assert math.isfinite(frame.t_s)

    def test_frames_are_named_shaped_and_in_time_order(self, sensor):
        assert isinstance(sensor, RangeSensor) and not sensor.closed
        frames = [sensor.read_frame(timeout_s=self.timeout_s) for _ in range(4)]
        for f in frames:
            self._check(sensor, f)
        assert all(b.t_s >= a.t_s for a, b in zip(frames, frames[1:]))
        st = sensor.stats
        assert isinstance(st, SensorStats) and st.frames >= 4

    def test_bad_timeouts_are_driver_errors(self, sensor):
        for bad in (math.nan, -1.0, math.inf):
            with pytest.raises(DriverError, match="timeout_s"):
                sensor.read_frame(timeout_s=bad)

    def test_reconnect_on_an_open_sensor(self, sensor):
        self._check(sensor, sensor.read_frame(timeout_s=self.timeout_s))
        if not self.can_reconnect:
            with pytest.raises(DriverError):
                sensor.reconnect()
            return
        sensor.reconnect()
        self._check(sensor, sensor.read_frame(timeout_s=self.timeout_s))

    def test_after_close(self, sensor):
        sensor.read_frame(timeout_s=self.timeout_s)
        sensor.close()
        assert sensor.closed
        with pytest.raises(SensorDisconnected):
            sensor.read_frame(timeout_s=self.timeout_s)
        with pytest.raises(DriverError) as info:
            sensor.reconnect()
        assert not isinstance(info.value, SensorDisconnected)
        sensor.close()  # idempotent
        with pytest.raises(SensorDisconnected):
            sensor.read_frame()

    def test_with_block_closes(self, make):
        with make() as s:
            s.read_frame(timeout_s=self.timeout_s)
        assert s.closed


class DriveBaseContract:
    """Subclass, override the ``make`` fixture (a zero-argument factory of open bases)
    and, where the motors can be observed, ``wheels_stopped``."""

    @pytest.fixture
    def make(self):
        raise NotImplementedError("a DriveBaseContract subclass overrides the make fixture")

    @pytest.fixture
    def base(self, make):
        b = make()
        yield b
        b.close()

    def wheels_stopped(self, base: DriveBase) -> bool | None:
        """True if the backend's motors are at zero now (None: cannot be observed)."""
        return None

    def _assert_stopped(self, base: DriveBase) -> None:
        stopped = self.wheels_stopped(base)
        assert stopped is None or stopped

    def test_drive_and_stop(self, base):
        assert isinstance(base, DriveBase) and not base.closed
        base.drive(0.1, 0.3)
        base.drive(-0.05, 0.0)
        base.stop()
        self._assert_stopped(base)

    def test_non_finite_commands_are_driver_errors(self, base):
        for v, omega in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0)):
            with pytest.raises(DriverError):
                base.drive(v, omega)

    def test_hazards_and_odometry_shapes(self, base):
        h = base.hazards()
        assert isinstance(h, tuple) and all(isinstance(x, str) for x in h)
        assert list(h) == [x for x in HAZARDS if x in h]
        odo = base.odometry()
        assert odo is None or (len(odo) == 3 and all(math.isfinite(float(v)) for v in odo))

    def test_after_close(self, base):
        base.drive(0.1, 0.0)
        base.close()
        assert base.closed
        self._assert_stopped(base)
        with pytest.raises(DriverError):
            base.drive(0.1, 0.0)
        base.stop()
        base.close()
        base.hazards()
        base.odometry()

    def test_an_exception_in_a_with_block_stops_and_closes(self, make):
        with pytest.raises(RuntimeError), make() as b:
            b.drive(0.2, 0.0)
            raise RuntimeError("controller crashed")
        assert b.closed
        self._assert_stopped(b)
