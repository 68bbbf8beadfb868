"""The runner waits for frames until the first staleness deadline (not a fixed short
poll), and still stops the robot when a sensor goes quiet."""

from __future__ import annotations

import math

import numpy as np

from drivers.base import NullBase
from drivers.clock import ManualClock
from drivers.errors import BaseSensorsSilent
from drivers.tmf8820.frame import N_BINS, N_ZONES, Frame
from robot_app.config import config_from_dict
from robot_app.core import Core
from robot_app.runner import TICK_SLACK_S, FrameSource, Runner
from robot_app.session import build_policy, mounts_for

NAMES = ("right", "centre", "left")


def _core(timeout_s=0.6):
    cfg = config_from_dict(
        {
            "sensors": [
                {"name": n, "position_m": [0.15, y, 0.1], "yaw_deg": yaw}
                for n, y, yaw in zip(NAMES, (-0.08, 0, 0.08), (-30, 0, 30))
            ],
            "base": {"type": "null"},
            "timeouts": {"sensor_timeout_s": timeout_s},
        }
    )
    policy, _ = build_policy(
        cfg,
        mounts_for(list(cfg.sensors)),
        frame_period_s=cfg.policy.frame_period_s,
        decel_mps2=cfg.base.max_decel_mps2,
    )
    return Core(cfg, policy, list(NAMES), {s.name: s.range_m for s in cfg.sensors})


def _frame(name, t_s, seed=0):
    rng = np.random.default_rng(seed)
    return Frame(
        sensor=name,
        t_s=t_s,
        histograms=rng.integers(0, 1000, (N_ZONES, N_BINS)),
        reference=rng.integers(0, 1000, N_BINS),
        distances_mm=np.zeros(N_ZONES, np.uint16),
        confidences=np.zeros(N_ZONES, np.uint8),
    )


class ScriptedSource(FrameSource):
    """Hands out ``frames`` (each at its ``t_s`` on a manual clock), then nothing: a
    wait without a frame moves the clock by the whole timeout, as a real wait would."""

    def __init__(self, clock, frames):
        self.clock, self.frames, self.waits = clock, list(frames), []

    def next(self, timeout_s):
        self.waits.append(timeout_s)
        if self.frames and self.frames[0].t_s <= self.clock.now() + timeout_s:
            f = self.frames.pop(0)
            self.clock.set(max(self.clock.now(), f.t_s))
            return f
        self.clock.advance(timeout_s)
        return None


def test_next_tick_is_the_first_staleness_deadline():
    core = _core(timeout_s=0.6)
    assert core.next_tick_s() is None  # before the first frame: nothing to judge
    core.on_frame(_frame("right", 10.0))
    assert core.next_tick_s() == 10.6  # centre and left count from the first frame
    core.on_frame(_frame("centre", 10.2))
    core.on_frame(_frame("left", 10.3))
    core.on_frame(_frame("right", 10.4))
    assert math.isclose(core.next_tick_s(), 10.8)  # centre goes stale first
    core.sensor_down("left", 10.5, "unplugged")
    assert core.next_tick_s() == -math.inf  # tick at once
    assert core.tick(10.5) is not None and core.state == "stopped"
    assert core.next_tick_s() is None  # stopped: a frame, not a tick, changes that


class Events:
    def __init__(self):
        self.events = []

    def event(self, ev):
        self.events.append(ev)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


def test_the_runner_sleeps_until_the_deadline_and_then_stops_the_robot():
    clock = ManualClock(0.0)
    frames = [_frame(n, 1.0 + 0.05 * k, k) for k, n in enumerate(NAMES)]
    source = ScriptedSource(clock, frames)
    base = NullBase()
    core = _core(timeout_s=0.6)
    sink = Events()
    runner = Runner(core, source, base, clock, [sink], duration_s=3.0, poll_s=1.0)
    result = runner.run()
    assert result.reason == "duration" and core.state == "stopped"
    # no frame yet: the poll limit; with the frames in, until right goes stale
    assert source.waits[0] == 1.0
    assert math.isclose(source.waits[3], 1.0 + 0.6 + TICK_SLACK_S - 1.1, abs_tol=1e-9)
    stops = [e for e in sink.events if e.kind == "state" and e.data.get("new") == "stopped"]
    assert len(stops) == 1 and math.isclose(stops[0].t_s, 1.6 + TICK_SLACK_S, abs_tol=1e-9)
    assert "no frame for 0.6 s" in stops[0].message
    # stopped: the poll limit until the duration ends (a 50 ms poll: ~60 wakeups)
    assert len(source.waits) == 6 and source.waits[4] == 1.0
    assert math.isclose(source.waits[5], 3.0 - 1.6 - TICK_SLACK_S - 1.0, abs_tol=1e-9)
    assert base.commands[-1] == (0.0, 0.0)


class SilentThenBumped(NullBase):
    """A base whose sensor stream is silent until ``back_s`` on the clock, and back then
    with the left bumper pressed (pressed while nothing was seen)."""

    def __init__(self, clock, back_s):
        super().__init__()
        self.clock, self.back_s = clock, back_s

    def check(self):
        if self.clock.now() < self.back_s:
            raise BaseSensorsSilent("test base: no sensor stream frame")

    def hazards(self):
        return ("bump left",) if self.clock.now() >= self.back_s else ()


def test_a_stream_back_with_a_bump_seen_at_a_wakeup_says_so_before_the_fault():
    """The CI run of 2026-12-24 failed here once, in the pty version of this test: when
    the first look at the returned stream was a wakeup without a frame (not a frame's
    command), the bump's fault came without the ``reconnect`` event. No frames at all
    here, so every look is a wakeup."""
    clock = ManualClock(0.0)
    source = ScriptedSource(clock, [])
    base = SilentThenBumped(clock, back_s=2.0)
    sink = Events()
    runner = Runner(core := _core(), source, base, clock, [sink], duration_s=10.0, poll_s=0.5)
    result = runner.run()
    assert result.reason == "fault" and core.state == "fault", result
    kinds = [(e.kind, e.data.get("device")) for e in sink.events if e.kind != "state"]
    assert kinds[:2] == [("stale", "base"), ("reconnect", "base")], kinds
    back = next(e for e in sink.events if e.kind == "reconnect")
    assert "bump left" in back.message and "driving on" not in back.message
    assert any("bump left" in f for f in result.faults), result.faults
    assert base.commands and all(c == (0.0, 0.0) for c in base.commands)
    # first seen silent at the first wakeup (0.5 s), back at 2.0 s
    (gap,) = runner.base_silences
    assert gap["resumed"] and math.isclose(gap["from_s"], 0.5, abs_tol=1e-9)
    assert math.isclose(gap["for_s"], 1.5, abs_tol=1e-9)
