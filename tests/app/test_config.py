"""Config files: typed, validated, and every error names the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.errors import ConfigError
from robot_app.config import AppConfig, config_from_dict, load_config

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_configs_load():
    robot = load_config(ROOT / "configs/robot.yaml")
    assert [s.name for s in robot.sensors] == ["right", "centre", "left"]
    assert robot.base.type == "create2" and robot.detector.kind == "histogram"
    sim = load_config(ROOT / "configs/sim.yaml")
    assert sim.sim is not None and sim.sim.world.endswith("default.yaml")


def test_round_trip_of_the_config_as_used():
    cfg = load_config(ROOT / "configs/robot.yaml")
    again = config_from_dict(cfg.to_dict(), where="again")
    assert again.to_dict() == cfg.to_dict()


@pytest.mark.parametrize(
    "doc, key",
    [
        ({"sensors": [{"name": "a", "bogus": 1}]}, "sensors[0].bogus"),
        ({"detector": {"kind": "magic"}}, "detector.kind"),
        ({"detector": {"target_fpr": "0.05"}}, "detector.target_fpr"),
        ({"detector": {"target_fpr": 0.9}}, "detector.target_fpr"),
        ({"sensors": [{"name": "a", "roll_deg": 45}]}, "sensors[0].roll_deg"),
        ({"sensors": [{"name": "a", "position_m": [0.1, 0, -0.05]}]}, "sensors[0].position_m"),
        ({"sensors": [{"name": "a"}, {"name": "a"}]}, "sensors"),
        ({"sensors": [{"name": "a/b"}]}, "sensors[0].name"),
        ({"base": {"type": "create2"}}, "base.port"),
        ({"base": {"deadline_s": float("nan")}}, "base.deadline_s"),
        ({"policy": {"enter_k": 4, "enter_n": 3}}, "policy.enter_k"),
        ({"calibration": {"frames": 2}}, "calibration.frames"),
        ({"calibration": {"cruise_frames": 12}}, "calibration.cruise_frames"),
        ({"sim": {"rays_per_zone": 10}}, "sim.rays_per_zone"),
        ({"range_m": 5.0}, "range_m"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_values_name_file_and_key(doc, key):
    with pytest.raises(ConfigError) as e:
        config_from_dict(doc, where="robot.yaml")
    assert "robot.yaml" in str(e.value) and key in str(e.value)


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("sensors: [\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml"):
        load_config(p)
    b = tmp_path / "binary.yaml"
    b.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match=r"binary\.yaml"):
        load_config(b)
    with pytest.raises(ConfigError, match=r"missing\.yaml"):
        load_config(tmp_path / "missing.yaml")
    t = tmp_path / "tag.yaml"
    t.write_text("log_dir: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match=r"tag\.yaml"):
        load_config(t)


def test_defaults_are_frozen():
    cfg = AppConfig()
    with pytest.raises(AttributeError):
        cfg.log_dir = "x"  # type: ignore[misc]


def test_an_unquoted_null_base_type_is_the_null_base(tmp_path):
    """README's ``base: {type: null}``: YAML reads the unquoted null as None."""
    for text in ("base: {type: null}\n", "base: {type: 'null'}\n", "base: {type: ~}\n"):
        path = tmp_path / "c.yaml"
        path.write_text(text)
        assert load_config(path).base.type == "null", text
    path.write_text("base: {type: 3}\n")
    with pytest.raises(ConfigError, match=r"base.type: expected a string, got 3"):
        load_config(path)


@pytest.mark.parametrize(("frames", "fpr", "ok"), [(18, 0.05, False), (19, 0.05, True),
                                                   (30, 0.01, False), (99, 0.01, True)])  # fmt: skip
def test_a_config_that_could_never_call_anything_a_deviation_is_refused(frames, fpr, ok):
    """With n calibration frames the smallest p-value is 1/(n+1): a target_fpr below it
    would make a blind robot (an adversarial review drove one into a bottle cap)."""
    doc = {"calibration": {"frames": frames}, "detector": {"target_fpr": fpr}}
    if ok:
        config_from_dict(doc, where="robot.yaml")
    else:
        with pytest.raises(ConfigError, match=r"robot.yaml: calibration.frames .* blind robot"):
            config_from_dict(doc, where="robot.yaml")
