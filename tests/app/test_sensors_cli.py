"""``robot-app sensors``: the roll check as a pure function, and the command end to end on
the real TMF8820 driver reading the fake firmware on a pty."""

from __future__ import annotations

import argparse
import threading
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.tmf8820 import zones
from drivers.tmf8820.fake import FakeTMF8820
from drivers.tmf8820.frame import Frame
from robot_app.commands import sensors as cmd
from tests.conftest import synthetic_frames


def covered(h: np.ndarray, zs, rng) -> np.ndarray:
    """Histograms with zones ``zs`` covered 2 cm in front: the floor return gone, a strong
    near return at bins 12-15 instead, ambient light partly blocked."""
    out = h.copy()
    bins = np.arange(h.shape[-1])
    near = 5e4 * np.exp(-0.5 * ((bins - 13.5) / 1.2) ** 2)
    for z in zs:
        out[..., z, :] = rng.poisson(60.0 + near, size=out[..., z, :].shape)
    return out


@pytest.mark.parametrize("roll", [0.0, 90.0, 180.0, -90.0])
def test_sides_follow_the_zone_table(roll):
    left, right = cmd.side_zones(roll)
    grid = zones.zone_grid(roll)
    assert set(left) == set(grid[:, 0]) and set(right) == set(grid[:, 2])


def test_sides_for_a_roll_between_quarter_turns():
    left, right = cmd.side_zones(45.0)
    assert len(left) == len(right) == 3 and not set(left) & set(right)
    az = zones.zone_centres_deg(45.0)[:, 0]
    assert (az[list(left)] > 0).all() and (az[list(right)] < 0).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_floor_return_drop_finds_the_covered_zones(seed):
    rng = np.random.default_rng(seed)
    before = synthetic_frames(8, rng)
    zs = [2, 5, 8]
    after = covered(synthetic_frames(8, rng), zs, rng)
    drop = cmd.floor_return_drop(before, after)
    assert (drop[zs] > 0.9).all()
    others = [z for z in range(9) if z not in zs]
    assert (drop[others] < 0.2).all()


def test_a_zone_without_a_floor_return_is_unknown():
    rng = np.random.default_rng(0)
    before = synthetic_frames(6, rng)
    before[:, 4] = rng.poisson(150.0, size=before[:, 4].shape)  # zone 4 sees nothing
    drop = cmd.floor_return_drop(before, before.copy())
    assert np.isnan(drop[4]) and np.nanmax(drop) < 0.2


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("true_roll", [0.0, 90.0, 180.0, -90.0])
def test_check_roll_passes_the_right_roll_and_names_it_when_wrong(seed, true_roll):
    rng = np.random.default_rng(seed)
    before = synthetic_frames(8, rng)
    left, _ = cmd.side_zones(true_roll)
    after = covered(synthetic_frames(8, rng), left, rng)
    ok = cmd.check_roll(before, after, true_roll, sensor="s")
    assert ok.passed and ok.matching_rolls == (true_roll,) and ok.message.startswith("PASS")
    wrong = (true_roll + 90.0 + 180.0) % 360.0 - 180.0
    bad = cmd.check_roll(before, after, wrong, sensor="s")
    assert not bad.passed and bad.matching_rolls == (true_roll,)
    assert f"roll_deg should be {true_roll:g}" in bad.message


def test_check_roll_fails_when_nothing_or_everything_is_covered():
    rng = np.random.default_rng(5)
    before = synthetic_frames(8, rng)
    nothing = cmd.check_roll(before, synthetic_frames(8, rng), 0.0)
    assert not nothing.passed and not nothing.dropped and "was the left half" in nothing.message
    everything = cmd.check_roll(before, covered(synthetic_frames(8, rng), range(9), rng), 0.0)
    assert not everything.passed and everything.matching_rolls == ()
    assert "no quarter-turn roll" in everything.message


def test_check_roll_refuses_mismatched_inputs():
    with pytest.raises(ValueError, match="two stacks"):
        cmd.floor_return_drop(np.zeros((3, 9, 128)), np.zeros((3, 9, 64)))


def test_zone_layout_is_as_the_zones_look():
    rows = cmd.zone_layout(list(range(9)), -90.0, width=2)
    assert rows == [" 0 3 6", " 1 4 7", " 2 5 8"]  # the lab boards' layout


# -- the command on the real driver and the fake firmware -----------------------------
@dataclass(frozen=True)
class StandInSensor:  # the interface robot_app.config.SensorConfig will have
    name: str
    port: str
    roll_deg: float
    yaw_deg: float = 0.0
    pitch_deg: float = 17.1
    position_m: tuple = (0.16, 0.0, 0.1)
    range_m: float = 0.6


@dataclass(frozen=True)
class StandInConfig:
    sensors: tuple


class Room:
    """Fake sensors whose frames show the floor, or the floor with the left half of the
    view (as the mount's TRUE roll lays it out) covered once the user is asked to."""

    def __init__(self, true_rolls: dict[str, float], seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.covered: dict[str, bool] = dict.fromkeys(true_rolls, False)
        self.true_rolls = true_rolls
        self.lock = threading.Lock()
        self.fakes = {n: FakeTMF8820(self._source(n), fps=40.0).start() for n in true_rolls}

    def _source(self, name):
        def frame(i: int) -> Frame:
            with self.lock:
                h = synthetic_frames(1, self.rng)
                if self.covered[name]:
                    h = covered(h, cmd.side_zones(self.true_rolls[name])[0], self.rng)
            d = np.full(9, 300, np.uint16)
            return Frame(name, 0.0, h[0], np.zeros(128, np.uint32), d, np.full(9, 200, np.uint8))

        return frame

    def ask(self, prompt: str) -> str:
        self.prompts.append(prompt)
        name = prompt[1 : prompt.index("]")]
        with self.lock:
            self.covered[name] = "cover the LEFT half" in prompt
        return ""

    prompts: list

    def stop(self):
        for f in self.fakes.values():
            f.stop()


@pytest.fixture
def room():
    r = Room({"left": 0.0, "front": -90.0})
    r.prompts = []
    yield r
    r.stop()


def args(**kw):
    base = dict(config="robot.yaml", rerun=None, sensor=None, frames=4, settle=0.3, no_check=False)
    base.update(kw)
    return argparse.Namespace(**base)


def config_for(room, rolls):
    return StandInConfig(
        tuple(StandInSensor(n, room.fakes[n].port, rolls[n]) for n in room.true_rolls)
    )


def test_the_check_passes_right_rolls_and_fails_a_wrong_one(room, capsys):
    cfg = config_for(room, {"left": 0.0, "front": 0.0})  # "front" is really mounted at -90
    rc = cmd.run(args(), load_config=lambda p: cfg, ask=room.ask)
    out = capsys.readouterr().out
    assert rc == 1
    assert "left      PASS" in out and "front     FAIL" in out
    assert "[front] FAIL: zones {0, 1, 2} dropped" in out
    assert "roll_deg should be -90" in out
    assert "live zones" in out and "300" in out
    assert sum("cover the LEFT half" in p for p in room.prompts) == 2


def patient_sink(spec):
    """``viz.RerunSink`` as a headless run makes it: nothing dropped, the view process
    at a share of its own, and no time limit that load could exceed. The command's own
    sink drops frames to keep up and draws only on idle CPU (right for a live view), so
    what reaches the recording under load was a matter of timing; this test checks what
    the command sends, and that the recording holds it."""
    from robot_app.viz.sink import RerunSink

    sink = RerunSink(spec, when_full="wait", stall_timeout_s=600.0)
    close = sink.close
    sink.close = lambda timeout_s=10.0: close(timeout_s=600.0)
    return sink


def test_all_right_is_exit_0_and_the_view_gets_the_frames(room, tmp_path, capsys, monkeypatch):
    from robot_app import viz

    monkeypatch.setattr(viz, "RerunSink", patient_sink)
    cfg = config_for(room, {"left": 0.0, "front": -90.0})
    path = tmp_path / "setup.rrd"
    rc = cmd.run(args(rerun=f"save={path}"), load_config=lambda p: cfg, ask=room.ask)
    assert rc == 0, capsys.readouterr().out
    from rerun.chunk import RrdReader

    entities = {}
    for ch in RrdReader(str(path)).stream():
        b = ch.to_record_batch()
        entities.setdefault(ch.entity_path, []).extend(
            b.column(n).to_pylist() for n in b.schema.names if n.endswith(":text")
        )
    assert "/sensors/left/labels" in entities and "/sensors/front/labels" in entities
    assert "/map/robot/zones/front" in entities
    texts = [t for cols in entities.get("/log", []) for row in cols for t in row]
    assert any(t.startswith("[info] roll check left: PASS") for t in texts)
    assert any(t.startswith("[info] roll check front: PASS") for t in texts)


def test_no_check_lists_and_shows_zones_only(room, capsys):
    cfg = config_for(room, {"left": 0.0, "front": -90.0})
    rc = cmd.run(args(no_check=True), load_config=lambda p: cfg, ask=room.ask)
    out = capsys.readouterr().out
    assert rc == 0 and room.prompts == []
    assert "2 sensor(s)" in out and room.fakes["front"].port in out


def test_bad_choices_are_clear_errors(room, capsys):
    cfg = config_for(room, {"left": 0.0, "front": -90.0})
    assert cmd.run(args(sensor=["rear"]), load_config=lambda p: cfg, ask=room.ask) == 2
    assert "no sensor rear; configured: left, front" in capsys.readouterr().err
    assert cmd.run(args(rerun="bogus"), load_config=lambda p: cfg, ask=room.ask) == 2
    assert "--rerun" in capsys.readouterr().err
    assert cmd.run(args(frames=1), load_config=lambda p: cfg, ask=room.ask) == 2


def test_a_sensor_that_cannot_be_opened_is_exit_3(capsys, tmp_path):
    cfg = StandInConfig((StandInSensor("ghost", str(tmp_path / "no-such-port"), 0.0),))
    rc = cmd.run(args(), load_config=lambda p: cfg, ask=lambda p: "")
    assert rc == 3 and "sensor ghost" in capsys.readouterr().err


def test_the_command_is_registered():
    from robot_app.cli import build_parser

    ns = build_parser().parse_args(["sensors", "--no-check", "--frames", "3"])
    assert ns.run is cmd.run and ns.no_check and ns.frames == 3
