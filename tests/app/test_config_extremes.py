"""Config and YAML input at the extremes (issue 21): numbers too large for arithmetic,
nesting that costs the parser time, names that become paths, one device under two names.
Every refusal is a ``ConfigError`` naming the file (and the key where there is one)."""

from __future__ import annotations

import os
import string
import tracemalloc
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import ConfigError
from drivers.schema import (
    MAX_YAML_DEPTH,
    Reader,
    check_name,
    load_yaml,
    name_problem,
    parse_yaml,
)
from robot_app.config import config_from_dict, load_config, port_identity

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(text, encoding="utf-8")
    return p


# -- numbers ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, key",
    [
        (f"calibration: {{frames: {10**299}}}\n", "calibration.frames"),  # was OverflowError
        (f"calibration: {{frames: {10**25}}}\n", "calibration.frames"),
        (f"calibration: {{frames: 1{'0' * 4999}}}\n", "calibration.frames"),  # was ValueError
        (f"detector: {{random_state: {2**70}}}\n", "detector.random_state"),
        (f"sim: {{seed: -{10**40}}}\n", "sim.seed"),
        (f"policy: {{enter_k: {2**64}, enter_n: {2**64}}}\n", "policy.enter_k"),
        (f"range_m: 1{'0' * 400}\n", "range_m"),
    ],
)
def test_huge_integers_are_config_errors_naming_file_and_key(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(path) in str(err.value) and key in str(err.value)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    key=st.sampled_from(
        [
            ("calibration", "frames"),
            ("detector", "random_state"),
            ("policy", "enter_n"),
            ("sim", "seed"),
            ("sim", "rays_per_zone"),
            ("policy", "cruise_mps"),
            ("timeouts", "sensor_timeout_s"),
        ]
    ),
    value=st.one_of(
        st.integers(min_value=-(10**40), max_value=10**40),
        st.integers(min_value=10**40, max_value=10**60),
        st.integers(min_value=10**300, max_value=10**320),  # was OverflowError
        st.floats(allow_nan=True, allow_infinity=True),
        st.booleans(),
        st.text(max_size=20),
        st.none(),
    ),
)
def test_any_scalar_in_a_numeric_key_loads_or_is_a_config_error(key, value):
    """Property: whatever scalar a numeric key holds, the config loads or says why in a
    ConfigError; never OverflowError, ValueError or TypeError."""
    block, name = key
    text = yaml.safe_dump({block: {name: value}})
    try:
        config_from_dict(parse_yaml(text, "prop.yaml", "config file"), where="prop.yaml")
    except ConfigError as err:
        assert "prop.yaml" in str(err)


# -- nesting ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    [
        "[" * 200_000 + "]" * 200_000,  # flow: 1.5 s of CPU before, then RecursionError
        "{a: " * 100_000 + "1" + "}" * 100_000,
        "- " * 100_000 + "x\n",  # block sequences on one line
        "".join(" " * i + f"k{i}:\n" for i in range(200)) + " " * 200 + "v: 1\n",
    ],
    ids=["flow-seq", "flow-map", "block-seq", "block-map"],
)
def test_deep_nesting_is_refused_early_and_cheaply(tmp_path, text):
    """Refused while scanning: the cost is bounded by the depth limit, not the file.
    Checked by memory, not time: the scanner keeps one entry per open level, so a
    refusal past ``MAX_YAML_DEPTH`` levels allocates almost nothing."""
    path = _write(tmp_path, text)
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match=r"nested deeper than 32 levels") as err:
            load_config(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert str(path) in str(err.value) and "line " in str(err.value)
    # the text itself (read and decoded) is most of it; a parse would take 100s of MB
    assert peak < 12 * len(text) + 2_000_000, peak


def test_aliases_that_nest_deeper_than_the_limit_are_refused():
    chain = "a0: &a0 [1]\n" + "".join(f"a{i}: &a{i} [*a{i - 1}]\n" for i in range(1, 60))
    with pytest.raises(ConfigError, match="nest it deeper"):
        parse_yaml(chain, "chain.yaml", "config file")


def test_nesting_up_to_the_limit_still_loads_and_shipped_files_are_far_below():
    ok = "[" * (MAX_YAML_DEPTH - 1) + "1" + "]" * (MAX_YAML_DEPTH - 1)
    assert parse_yaml(ok, "ok.yaml") is not None
    for p in [*ROOT.glob("configs/*.yaml"), *ROOT.glob("configs/worlds/*.yaml")]:
        load_yaml(p)  # none refused


@settings(max_examples=80, deadline=None)
@given(st.text(alphabet="[]{}:,- \n#&*!|>'\"ab1", max_size=300))
def test_any_text_parses_or_is_a_config_error(text):
    """Fuzz: YAML punctuation soup is a document or a ConfigError naming the file."""
    try:
        parse_yaml(text, "fuzz.yaml", "config file")
    except ConfigError as err:
        assert str(err).startswith("fuzz.yaml: ")


# -- names that become paths -----------------------------------------------------------
BAD_NAMES = ["../../x", "/abs", "a/b", "a\\b", "a\x00b", "a\nb", "..", ".", "", "x" * 65, "é" * 33]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_names_that_would_leave_their_folder_are_refused(name):
    assert name_problem(name) is not None
    with pytest.raises(ConfigError, match=r"world\.yaml: sensors"):
        check_name(name, "world.yaml: sensors[0].name")
    with pytest.raises(ConfigError, match=r"c\.yaml: sensors\[0\]\.name"):
        config_from_dict({"sensors": [{"name": name}]}, where="c.yaml")


@pytest.mark.parametrize("name", ["centre", "left-2", "front_low", "Ü1", "a.b", "x" * 64])
def test_ordinary_names_pass(name):
    assert name_problem(name) is None and check_name(name, "w") == name
    assert config_from_dict({"sensors": [{"name": name}]}).sensors[0].name == name


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=80))
def test_a_name_that_passes_stays_one_file_inside_its_folder(tmp_path_factory, name):
    """Property: any name ``name_problem`` accepts is exactly one path component below
    the folder it is joined to."""
    if name_problem(name) is not None:
        return
    base = Path("/srv/models")
    p = base / f"{name}.npz"
    assert p.parent == base and os.path.normpath(p) == str(p)
    assert "\x00" not in name and "\n" not in name


def test_reader_name_uses_the_same_rule():
    with pytest.raises(ConfigError, match=r"f\.yaml: things\[0\]\.name: a thing"):
        Reader({"name": "../x"}, "f.yaml", "things[0]").name("name", what="a thing")


# -- one device under two names -------------------------------------------------------
def test_a_symlink_and_its_target_are_one_device(tmp_path):
    target = tmp_path / "ttyACM0"
    target.touch()
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    (by_id / "usb-ams_TMF8820-if00").symlink_to(target)
    doc = {
        "sensors": [
            {"name": "a", "port": str(target)},
            {"name": "b", "port": str(by_id / "usb-ams_TMF8820-if00")},
        ]
    }
    with pytest.raises(ConfigError) as err:
        config_from_dict(doc, where="robot.yaml")
    msg = str(err.value)
    assert "robot.yaml" in msg and "sensors[0].port" in msg and "sensors[1].port" in msg


@pytest.mark.parametrize(
    "a, b",
    [("/dev/ttyACM0", "/dev//ttyACM0"), ("/dev/ttyACM0", "/dev/../dev/ttyACM0")],
)
def test_a_sensor_and_the_base_on_one_device_spelled_twice(a, b):
    doc = {"sensors": [{"name": "a", "port": a}], "base": {"type": "create2", "port": b}}
    with pytest.raises(ConfigError, match=r"sensors\[0\]\.port and base\.port"):
        config_from_dict(doc, where="robot.yaml")


def test_urls_compare_as_written_and_distinct_ports_pass():
    assert port_identity("socket://localhost:7001") == "socket://localhost:7001"
    doc = {
        "sensors": [
            {"name": "a", "port": "socket://localhost:7001"},
            {"name": "b", "port": "socket://localhost:7002"},
            {"name": "c", "port": "loop://"},
        ],
        "base": {"type": "create2", "port": "/dev/ttyUSB0"},
    }
    assert len(config_from_dict(doc).sensors) == 3
    doc["sensors"][1]["port"] = "loop://"
    with pytest.raises(ConfigError, match=r"sensors\[1\]\.port and sensors\[2\]\.port"):
        config_from_dict(doc, where="robot.yaml")


def test_shipped_robot_config_has_distinct_ports():
    cfg = load_config(ROOT / "configs/robot.yaml")
    ports = [s.port for s in cfg.sensors] + [cfg.base.port]
    assert len({port_identity(p) for p in ports}) == len(ports)


def test_printable_names_round_trip_through_a_config_file(tmp_path):
    names = ["centre", "left", "right-low", string.ascii_letters[:20]]
    text = yaml.safe_dump({"sensors": [{"name": n} for n in names]})
    assert [s.name for s in load_config(_write(tmp_path, text)).sensors] == names


# -- names checked where they become paths, even if a loader forgot --------------------
@pytest.mark.parametrize("name", ["../../x", "/abs", "a\x00b", "a\nb"])
def test_a_world_sensor_name_is_checked_when_the_session_takes_it(name):
    from types import SimpleNamespace

    from robot_app.config import AppConfig
    from robot_app.session import mounts_for, sensors_from_world

    mount = SimpleNamespace(
        name=name, position=(0.16, 0.0, 0.1), yaw_deg=0.0, pitch_deg=17.1, roll_deg=0.0
    )
    world = SimpleNamespace(sensors=[mount], source="worlds/evil.yaml")
    with pytest.raises(ConfigError, match=r"worlds/evil\.yaml: sensors\[0\]\.name"):
        sensors_from_world(world, AppConfig())
    from robot_app.config import SensorConfig

    with pytest.raises(ConfigError, match="a sensor name"):
        mounts_for([SensorConfig(name)])


def test_a_session_mode_that_is_not_a_file_name_is_refused(tmp_path):
    from robot_app.logbook import new_session_dir

    with pytest.raises(ConfigError):
        new_session_dir(tmp_path / "logs", "../escape")
    assert not (tmp_path / "logs").exists()
    assert new_session_dir(tmp_path / "logs", "sim").parent == tmp_path / "logs"
