"""The cruise stretch (``robot_app.cruise_stretch``): after the slow calibration, frames
of the same floor at cruise speed are collected and a model of them is added to each
sensor's (a union: a frame deviates when neither model accepts it).

Simulated drives run over three seeds; the frames of one drive are correlated, so a
seed is one sample: the per-sensor flag rates are asserted per run against a bound with
room for that (the cross-conformal guarantee is at most twice the target), and the
comparison with the stretch off is over the three runs together.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from drivers.errors import ConfigError
from drivers.framelog import FrameLogReader
from drivers.tmf8820.frame import Frame
from robot_app.calibration import CALIBRATION_FRAMES
from robot_app.commands.common import load_sim_config
from robot_app.config import config_from_dict
from robot_app.cruise_stretch import CRUISE_VALIDATION, NEIGHBOURS, CruiseStretch
from robot_app.detection.locate import OBJECT
from robot_app.logbook import read_events
from robot_app.sim_run import run_sim
from tests.app.fit_stops import assert_fits_start_near_rest

ROOT = Path(__file__).resolve().parents[2]
SEEDS = [0, 1, 2]


def _frame(sensor: str, t: float) -> Frame:
    return Frame(sensor, t, np.zeros((9, 128)), np.zeros(128), np.zeros(9), np.zeros(9))


def test_a_frame_is_kept_only_with_qualifying_neighbours():
    st = CruiseStretch(["a"], CRUISE_VALIDATION + 5, 0.2)
    ok = [True] * 20
    ok[10] = False  # one frame that is not the floor (or not at cruise speed)
    for i, q in enumerate(ok):
        st.offer(_frame("a", float(i)), q)
    kept = [f.t_s for f in st.frames["a"]]
    # frame i is kept once i + NEIGHBOURS is known: frames 2..17 are candidates, and
    # none within NEIGHBOURS of frame 10
    assert kept == [float(i) for i in range(NEIGHBOURS, 20 - NEIGHBOURS) if abs(i - 10) > NEIGHBOURS]
    assert not st.ready()
    for i in range(20, 40):
        st.offer(_frame("a", float(i)), True)
    assert st.ready() and len(st.frames["a"]) == st.needed  # no more than needed
    assert len(st.fit_part("a")) == st.needed - CRUISE_VALIDATION
    assert st.held_part("a") == st.frames["a"][-CRUISE_VALIDATION:]
    st.offer(_frame("b", 0.0), True)  # a sensor it does not collect for: ignored
    with pytest.raises(ValueError, match="exceed"):
        CruiseStretch(["a"], CRUISE_VALIDATION, 0.2)


@pytest.mark.parametrize("value", [12, -1, "30", 1.5])
def test_a_bad_cruise_frames_names_the_file_and_key(value):
    with pytest.raises(ConfigError) as e:
        config_from_dict({"calibration": {"cruise_frames": value}}, where="robot.yaml")
    assert "robot.yaml" in str(e.value) and "calibration.cruise_frames" in str(e.value)
    assert config_from_dict({"calibration": {"cruise_frames": 0}}).calibration.cruise_frames == 0


def _config(cruise_frames: int | None = None):
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    if cruise_frames is None:
        return cfg
    return cfg.replace(
        calibration=dataclasses.replace(cfg.calibration, cruise_frames=cruise_frames)
    )


def _drive(tmp_path: Path, world: Path, seed: int, seconds: float, cruise_frames=None):
    s = run_sim(
        _config(cruise_frames),
        world_path=world,
        seed=seed,
        duration_s=seconds,
        log_dir=str(tmp_path / f"logs{seed}_{cruise_frames}"),
        rays_per_zone=64,
        keep_decisions=True,
    )
    return s, read_events(Path(s["log_dir"]))


def _refits(events) -> list:
    return [e for e in events if e.kind == "calibration" and "refit" in e.data]


def test_a_model_of_cruise_frames_is_added_and_the_frames_are_kept(tmp_path):
    """The shipped config: one model of cruise frames after the calibration for all three
    sensors (two models each, both saved), and the models folder keeps every frame they
    were fitted on (the calibration's 45 and the stretch's 40 per sensor)."""
    cfg = _config()
    n = cfg.calibration.cruise_frames
    assert n == 40
    world = ROOT / "configs/worlds/bench/open_solid_carpet.yaml"
    s, events = _drive(tmp_path, world, 0, 40.0)
    refits = _refits(events)
    assert len(refits) == 1 and refits[0].data["refit"] == 3, [e.message for e in events]
    assert s["cruise_model"] == "fitted for right, centre, left"
    assert assert_fits_start_near_rest(s["_decisions"]) == 2  # the calibration's, the stretch's
    models = Path(s["log_dir"]) / "models"
    index = yaml.safe_load((models / "models.json").read_text())
    per_sensor = cfg.calibration.frames + cfg.calibration.validation_frames + n
    assert {name: v["frames"] for name, v in index.items()} == dict.fromkeys(index, per_sensor)
    assert all(len(v["floors"]) == 2 for v in index.values()), index
    saved = list(FrameLogReader(models / CALIBRATION_FRAMES))
    assert len(saved) == 3 * per_sensor
    # the cruise frames were taken at cruise speed: after the calibration's last frame
    t_cal = min(e.t_s for e in events if e.kind == "state" and e.data.get("new") == "fitting")
    for name in index:
        ts = sorted(f.t_s for f in saved if f.sensor == name)
        assert all(t > t_cal for t in ts[-n:])


def test_with_cruise_frames_0_nothing_is_refitted(tmp_path):
    world = ROOT / "configs/worlds/bench/open_solid_carpet.yaml"
    s, events = _drive(tmp_path, world, 0, 30.0, cruise_frames=0)
    assert not _refits(events)
    assert s["cruise_model"] == "not made: calibration.cruise_frames is 0"


def test_the_summary_says_how_far_the_cruise_stretch_came(tmp_path):
    """Ended before the stretch has its frames (the shipped config, 14 s): the summary
    says it was collecting, with each sensor's count."""
    world = ROOT / "configs/worlds/bench/open_solid_carpet.yaml"
    s, _ = _drive(tmp_path, world, 0, 14.0)
    text = s["cruise_model"]
    assert text.startswith("collecting frames at 0.20 m/s ("), text
    counts = [int(c.split("/")[0].split()[-1]) for c in text[text.index("(") + 1 : -1].split(", ")]
    assert len(counts) == 3 and all(0 <= c < 40 for c in counts), text


def _cruise_flag_rates(summary) -> dict[str, float]:
    """Per sensor: the share of frames at cruise speed after the last fit with p <= the
    target (0.05)."""
    decisions = summary["_decisions"]
    t_fit = max(d.t_s for d in decisions if d.command.state == "fitting")
    flags: dict[str, list[bool]] = {}
    for d in decisions:
        det = d.detections.get(d.sensor)
        if d.t_s <= t_fit or det is None or d.command.v_mps < 0.15:
            continue
        flags.setdefault(d.sensor, []).append(det.log_p_value <= np.log(0.05))
    return {k: float(np.mean(v)) for k, v in flags.items()}


def _learned(events) -> list:
    return [e for e in events if e.kind == "floor" and e.data.get("learned")]


@pytest.mark.slow
@pytest.mark.parametrize("material", ["patterned_carpet", "wood"])
def test_with_the_cruise_model_the_flag_rate_at_cruise_holds_its_bound(tmp_path, material):
    """Patterned carpet and wood (the floors whose cruise frames the slow calibration
    flagged most): with the model of cruise frames every sensor flags at most 10 % of
    its cruise frames (the target is 5 %; cross-conformal p-values keep at most twice
    it), in each seed where it was fitted; and the worst sensor, over the three seeds,
    flags less than with the stretch off, or no more than the target. (With the straight
    calibration drive the slow models flagged 8-18 % of wood's cruise frames and the
    stretch cut that; since the drive weaves, ``calibration.weave_deg``, they flag 1-2 %
    on wood without the stretch, and the stretch's runs, another path, 2-3 %: both within
    the target, which is what is asked of it then.) A seed where a floor was learned first (the
    slow models' false block on the same floor, taken for a new floor: wood) has no
    cruise model (``robot_app.cruise_stretch``); at least one seed of each has one."""
    world = ROOT / "configs/worlds/bench" / f"open_{material}.yaml"
    worst_on, worst_off, fitted = [], [], 0
    for seed in SEEDS:
        s, events = _drive(tmp_path, world, seed, 100.0)
        rates = _cruise_flag_rates(s)
        if _refits(events):
            fitted += 1
            assert max(rates.values()) <= 0.10, (seed, rates)
        else:
            assert _learned(events), [e.message for e in events]
        worst_on.append(max(rates.values()))
        off, _ = _drive(tmp_path, world, seed, 100.0, cruise_frames=0)
        worst_off.append(max(_cruise_flag_rates(off).values()))
    assert fitted >= 1
    target = _config(None).detector.target_fpr
    assert np.mean(worst_on) < max(np.mean(worst_off), target), (worst_on, worst_off)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_no_frame_of_an_object_goes_into_the_refit(tmp_path, seed):
    """A tennis ball 1.2 m past the calibration's end, in the path: the robot still
    avoids it, and no frame kept for the refit lies within NEIGHBOURS frames (0.5 s) of a
    frame of the same sensor that located an object."""
    doc = {
        "name": "ball_ahead",
        "seed": 0,
        "surface": [{"material": "solid_carpet", "rect": [-1.0, -3.0, 6.0, 3.0]}],
        "obstacles": [{"type": "object", "kind": "tennis_ball", "at": [1.8, 0.0, 0]}],
        "robot": {"start": [-0.5, 0.0, 0]},
    }
    world = tmp_path / "ball_ahead.yaml"
    world.write_text(yaml.safe_dump(doc))
    s, _ = _drive(tmp_path, world, seed, 60.0)
    assert not s.get("collisions"), s.get("collisions")
    seen = {}
    for d in s["_decisions"]:
        det = d.detections.get(d.sensor)
        if det is not None and det.seq == d.seq and any(g.kind == OBJECT for g in det.located):
            seen.setdefault(d.sensor, []).append(d.t_s)
    assert seen, "the ball was never located"
    cfg = _config()
    n_cal = cfg.calibration.frames + cfg.calibration.validation_frames
    saved = list(FrameLogReader(Path(s["log_dir"]) / "models" / CALIBRATION_FRAMES))
    for name in ("right", "centre", "left"):
        cruise = sorted(f.t_s for f in saved if f.sensor == name)[n_cal:]
        for t in cruise:
            near = [u for u in seen.get(name, []) if abs(u - t) < 0.45]
            assert not near, (name, t, near)
