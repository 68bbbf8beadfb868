"""World files: every bad input is a ConfigError naming the file and the key (issue 12)."""

import copy
import math
import tracemalloc

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import ConfigError
from drivers.schema import Reader, load_yaml, parse_yaml
from sim.world import load_world, load_world_dict
from sim.world_loader import MAX_SCATTER

BASE = {
    "name": "t",
    "surface": [{"material": "tile", "rect": [0, 0, 2, 2]}],
    "obstacles": [],
    "robot": {"start": [1.0, 1.0, 0]},
}


def _write(tmp_path, data, name="w.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def _edited(edit):
    data = copy.deepcopy(BASE)
    edit(data)
    return data


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d["obstacles"].append({"type": "box", "at": [1.5, 1.5], "size": [0, 1, 1]}),
            r"obstacles\[0\]\.size: every size must be > 0",
        ),
        (
            lambda d: d["obstacles"].append(
                {"type": "box", "at": [1.5, 1.5], "size": [0.1, 0.1, -0.2]}
            ),
            r"obstacles\[0\]\.size: every size must be > 0",
        ),
        (
            lambda d: d["surface"].append(
                {"material": "tile", "polygon": [[0, 0], [1, 0], [0, math.nan]]}
            ),
            r"surface\[1\]\.polygon\[2\]: expected finite \[x, y\]",
        ),
        (
            lambda d: d["surface"].append(
                {"material": "tile", "polygon": [[0, 0], [math.inf, 0], [0, 1]]}
            ),
            r"surface\[1\]\.polygon\[1\]: expected finite",
        ),
        (
            lambda d: d["obstacles"].append({"type": "cable", "points": [[0, 0], [math.nan, 1]]}),
            r"obstacles\[0\]\.points\[1\]: expected finite",
        ),
        (
            lambda d: d["obstacles"].append({"type": "cable", "points": [[0, 0], [-math.inf, 1]]}),
            r"obstacles\[0\]\.points\[1\]: expected finite",
        ),
        (
            lambda d: d.update(scatter=[{"count": 3, "region": [1, 0, 0, 1]}]),
            r"scatter\[0\]\.region: needs x1 > x0 and y1 > y0",
        ),
        (
            lambda d: d.update(scatter=[{"count": 10**6, "region": [0, 0, 1, 1]}]),
            rf"scatter\[0\]\.count: 1000000 objects would exceed the limit of {MAX_SCATTER}",
        ),
        (
            lambda d: d.update(
                scatter=[
                    {"count": 600, "region": [0, 0, 1, 1]},
                    {"count": 600, "region": [0, 0, 1, 1]},
                ]
            ),
            r"scatter\[1\]\.count: 600 objects would exceed .* \(400 left\)",
        ),
        (
            lambda d: d["obstacles"].append(
                {"type": "cylinder", "at": [1.5, 1.5], "radius_m": 0.1, "height_m": math.inf}
            ),
            r"obstacles\[0\]\.height_m: expected a number, got inf",
        ),
        (
            lambda d: d["robot"].update(start=[1e9, 0, 0]),
            r"robot\.start: every value must be <= 1000",
        ),
        (
            lambda d: d["robot"].update(wheel_base_m=0.5),
            r"robot\.wheel_base_m: must be <= 0\.34",
        ),
        (
            lambda d: d.update(sensors=[{"name": "a", "at": [0.1, 0, -0.01]}]),
            r"sensors\[0\]\.at: the sensor is at z = -0\.01 m, on or below the floor",
        ),
        (
            lambda d: d.update(sensors=[{"name": "a", "at": [0.1, 0, 0.0]}]),
            r"sensors\[0\]\.at: .* on or below the floor",
        ),
        (
            lambda d: d.update(sensors=[{"name": "a", "at": [0.1, 0, 0.1], "roll_deg": 400}]),
            r"sensors\[0\]\.roll_deg: must be <= 360",
        ),
        (
            lambda d: d.update(sensors=[{"name": "a", "at": [0.1, 0, 0.1], "roll_deg": "-90"}]),
            r"sensors\[0\]\.roll_deg: expected a number, got the string '-90' \(quoted",
        ),
        (
            lambda d: d["surface"][0].update(rect=[10**400, 0, 1, 1]),
            r"surface\[0\]\.rect: expected a list of 4 numbers",
        ),
    ],
)
def test_bad_values_are_refused_naming_file_and_key(tmp_path, edit, message):
    with pytest.raises(ConfigError, match=r"w\.yaml: " + message):
        load_world(_write(tmp_path, _edited(edit)))


def test_a_binary_file_is_refused_naming_it(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match=r"bin\.yaml: world file is binary"):
        load_world(p)
    p.write_bytes(b"name: caf\xe9\n")  # latin-1, not UTF-8
    with pytest.raises(
        ConfigError, match=r"bin\.yaml: world file is not UTF-8 text \(byte offset 9\)"
    ):
        load_world(p)


def test_an_oversized_file_is_refused(tmp_path):
    p = tmp_path / "big.yaml"
    p.write_text("# " + "x" * 1_000_001)
    with pytest.raises(ConfigError, match=r"big\.yaml: world file is larger than 1000000 bytes"):
        load_world(p)


def test_duplicate_keys_are_refused(tmp_path):
    text = "name: a\nsurface:\n  - {material: tile, rect: [0, 0, 2, 2]}\nname: b\n"
    with pytest.raises(
        ConfigError, match=r"d\.yaml: .*duplicate key 'name' \(first given on line 1\)"
    ):
        load_world(_write(tmp_path, text, "d.yaml"))
    nested = "surface:\n  - {material: tile, rect: [0, 0, 2, 2], material: wood}\n"
    with pytest.raises(ConfigError, match="duplicate key 'material'"):
        load_world(_write(tmp_path, nested, "d.yaml"))
    # a merge key then an override is not a duplicate
    assert parse_yaml("a: &a {x: 1, y: 2}\nb: {<<: *a, x: 3}") == {
        "a": {"x": 1, "y": 2},
        "b": {"x": 3, "y": 2},
    }


def test_yaml_11_exponent_without_a_dot_is_explained(tmp_path):
    text = (
        "surface:\n  - {material: tile, rect: [0, 0, 2, 2]}\n"
        "robot: {start: [1, 1, 0], clearance_m: 3e-2}\n"
    )
    with pytest.raises(
        ConfigError,
        match=r"e\.yaml: robot\.clearance_m: expected a number, got the string '3e-2' "
        r"\(YAML 1\.1 reads .* write 3\.0e-2 or 0\.03\)",
    ):
        load_world(_write(tmp_path, text, "e.yaml"))
    fixed = text.replace("3e-2", "3.0e-2")
    assert load_world(_write(tmp_path, fixed, "e.yaml")).robot.clearance_m == 0.03
    with pytest.raises(ConfigError, match=r"rect: expected a list of 4 numbers, got .*'1e0'"):
        Reader({"rect": [0, 0, "1e0", 1]}, "f", "").vector("rect", 4)


def test_yaml_11_booleans_are_explained():
    with pytest.raises(
        ConfigError, match=r"name: expected a string, got False \(YAML 1\.1 reads yes/no"
    ):
        Reader(parse_yaml("name: no"), "f", "").string("name")
    assert Reader({"x": True}, "f", "").boolean("x") is True
    with pytest.raises(ConfigError, match="x: expected true or false"):
        Reader({"x": "yes please"}, "f", "").boolean("x")


@pytest.mark.parametrize(
    ("start", "message"),
    [
        (
            [2.5, 1.0, 0],
            r"robot\.start: the robot cannot start .* fall: the left_wheel went off the edge",
        ),
        ([1.0, 1.9, 0], r"robot\.start: .*the left_wheel went off the edge"),
        ([1.9, 1.0, 0], r"robot\.start: .*the caster went off the edge"),
        ([0.5, 1.0, 0], r"robot\.start: .*went into surface\[1\] \(0\.050 m deep\)"),
        ([1.5, 1.5, 0], r"robot\.start: the robot starts inside an obstacle: collision with crate"),
    ],
)
def test_a_robot_that_cannot_start_is_refused(tmp_path, start, message):
    data = _edited(
        lambda d: (
            d["surface"].append({"material": "tile", "rect": [0.0, 0.0, 0.55, 2.0], "z_m": -0.05}),
            d["obstacles"].append(
                {"type": "box", "name": "crate", "at": [1.6, 1.6, 0], "size": [0.1, 0.1, 0.1]}
            ),
            d["robot"].update(start=start),
        )
    )
    data["surface"][0]["rect"] = [0, 0, 2, 2]
    with pytest.raises(ConfigError, match=r"w\.yaml: " + message):
        load_world(_write(tmp_path, data))
    load_world_dict(data)  # documents built in code are not checked unless asked
    with pytest.raises(ConfigError, match=r"robot\.start"):
        load_world_dict(data, check_start=True)


def test_a_robot_may_start_beside_things_it_drives_over():
    data = _edited(
        lambda d: d["obstacles"].append({"type": "object", "kind": "sd_card", "at": [1.0, 1.0, 0]})
    )
    load_world_dict(data, check_start=True)  # 2 mm high: under the 1 cm clearance


def test_obstacles_named_scatter_survive_the_round_trip():
    data = _edited(
        lambda d: (
            d["obstacles"].append(
                {"type": "box", "name": "scatterbrain", "at": [0.3, 0.3], "size": [0.1, 0.1, 0.1]}
            ),
            d.update(scatter=[{"kinds": ["fork"], "count": 2, "region": [0, 0, 2, 2]}]),
        )
    )
    w = load_world_dict(data)
    assert [o.name for o in w.obstacles] == ["scatterbrain", "scatter0_fork0", "scatter0_fork1"]
    again = load_world_dict(yaml.safe_load(yaml.safe_dump(w.to_dict())))
    assert again.to_dict() == w.to_dict()
    assert [o.name for o in again.obstacles] == [o.name for o in w.obstacles]


def test_load_yaml_names_the_file_for_every_failure(tmp_path):
    with pytest.raises(ConfigError, match=r"none\.yaml: cannot read robot config"):
        load_yaml(tmp_path / "none.yaml", "robot config")
    with pytest.raises(ConfigError, match=rf"{tmp_path.name}: cannot read robot config"):
        load_yaml(tmp_path, "robot config")  # a directory
    p = _write(tmp_path, "a: [1, 2", "bad.yaml")
    with pytest.raises(ConfigError, match=r"bad\.yaml: robot config is not valid YAML"):
        load_yaml(p, "robot config")
    deep = "[" * 5000 + "]" * 5000
    with pytest.raises(
        ConfigError, match=r"deep\.yaml: robot config is (nested too deeply|not valid)"
    ):
        load_yaml(_write(tmp_path, deep, "deep.yaml"), "robot config")
    with pytest.raises(ConfigError, match="not valid YAML"):
        parse_yaml("!!python/object:os.system {}")  # never code from data


# -- property: random documents raise nothing but ConfigError -------------------------
KEYS = [
    "name", "seed", "ambient", "surface", "below", "obstacles", "scatter", "robot", "sensors",
    "material", "rect", "polygon", "z_m", "depth_m", "type", "kind", "at", "size", "z_min_m",
    "radius_m", "height_m", "points", "from", "to", "thickness_m", "kinds", "count", "region",
    "start", "wheel_base_m", "clearance_m", "yaw_deg", "pitch_deg", "roll_deg", "file",
    "scale", "caster_x_m", "wheel_x_m",
]  # fmt: skip
WORDS = [
    "box", "cylinder", "sphere", "cable", "wall", "object", "mesh", "tile", "wood",
    "tennis_ball", "chair", "fork", "3e-2", "", "missing.stl", "x.obj", "centre",
]  # fmt: skip
scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from(WORDS)
    | st.text(max_size=5)
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=5)
        | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=3), inner, max_size=6)
    ),
    max_leaves=40,
)


def _plausible():
    """Documents close to valid ones, so the search reaches deep into the loader."""
    num = st.floats(-5, 5) | st.integers(-3, 3) | st.sampled_from([0, -1, 1e9, math.nan, "1"])
    num = num | st.floats(0.01, 0.5)
    vec = st.lists(num, min_size=0, max_size=4)
    obstacle = st.fixed_dictionaries(
        {"type": st.sampled_from(WORDS[:7])},
        optional={
            "kind": st.sampled_from(["tennis_ball", "chair", "cable", "piano"]),
            "at": vec,
            "size": vec,
            "radius_m": num,
            "height_m": num,
            "points": st.lists(vec, max_size=4),
            "from": vec,
            "to": vec,
            "file": st.sampled_from(["missing.stl", "x.obj", "", "/dev/null.stl"]),
            "scale": num,
        },
    )
    return st.fixed_dictionaries(
        {
            "surface": st.just([{"material": "tile", "rect": [-3, -3, 3, 3]}])
            | st.lists(
                st.fixed_dictionaries(
                    {"material": st.sampled_from(["tile", "wood", "lava"])},
                    optional={"rect": vec, "polygon": st.lists(vec, max_size=5), "z_m": num},
                ),
                max_size=3,
            )
        },
        optional={
            "obstacles": st.lists(obstacle, max_size=4),
            "scatter": st.lists(
                st.fixed_dictionaries(
                    {},
                    optional={
                        "count": st.integers(-1, 2000),
                        "region": vec,
                        "kinds": st.lists(st.sampled_from(["fork", "glove", "x"]), max_size=3),
                    },
                ),
                max_size=2,
            ),
            "robot": st.fixed_dictionaries({}, optional={"start": vec, "radius_m": num}),
            "sensors": st.lists(
                st.fixed_dictionaries({"name": st.sampled_from(["a", "b"])}, optional={"at": vec}),
                max_size=3,
            ),
            "below": st.fixed_dictionaries({}, optional={"depth_m": num}),
        },
    )


@settings(
    max_examples=150,
    deadline=5000,  # generous: a hang or a runaway allocation, not speed, is the failure
    suppress_health_check=[HealthCheck.too_slow],
)
@given(st.one_of(values, _plausible()))
def test_random_documents_raise_nothing_but_config_error(doc):
    tracemalloc.start()
    try:
        for check in (False, True):
            try:
                load_world_dict(doc, "random.yaml", check_start=check)
            except ConfigError as err:
                assert str(err).startswith("random.yaml")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50_000_000


@settings(max_examples=100, deadline=5000)
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_random_bytes_as_a_world_file_raise_nothing_but_config_error(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("w") / "r.yaml"
    p.write_bytes(data)
    try:
        load_world(p)
    except ConfigError as err:
        assert "r.yaml" in str(err)


def test_the_reader_and_the_loader_do_not_import_the_emulator():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from sim.world import load_world\n"
        "w = load_world('configs/worlds/default.yaml')\n"
        "assert 'sim.emulator' not in sys.modules, 'emulator imported'\n"
        "from sim import emulate_plane\n"
        "assert 'sim.emulator' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# a sensor's name becomes a file name (a session's models/<name>.npz): issue 21
@pytest.mark.parametrize(
    "name",
    [
        "../../x",
        "/etc/x",
        "a/b",
        "a\\b",
        "a\x00b",
        "a\nb",
        "a\rb",
        "a\tb",
        "a\x7fb",
        "..",
        ".",
        "",
        "x" * 65,
        "é" * 33,
    ],
)
def test_a_sensor_name_that_is_not_a_plain_file_name_is_refused(tmp_path, name):
    data = _edited(lambda d: d.update(sensors=[{"name": name, "at": [0.1, 0, 0.1]}]))
    with pytest.raises(
        ConfigError, match=r"w\.yaml: sensors\[0\]\.name: a sensor name is 1-64 bytes"
    ):
        load_world(_write(tmp_path, data))
    with pytest.raises(ConfigError, match=r"sensors\[0\]\.name"):
        load_world_dict(data)


@settings(max_examples=200, deadline=None)
@given(st.text(min_size=1, max_size=70))
def test_every_sensor_name_the_loader_accepts_stays_one_plain_file_name(name):
    data = _edited(lambda d: d.update(sensors=[{"name": name, "at": [0.1, 0, 0.1]}]))
    try:
        w = load_world_dict(data)
    except ConfigError as err:
        assert "sensors[0].name" in str(err)
        return
    from pathlib import PurePosixPath

    got = w.sensors[0].name
    assert PurePosixPath("models", f"{got}.npz").parent == PurePosixPath("models")
    assert not any(ord(c) < 32 or ord(c) == 127 for c in got)
    assert got not in (".", "..") and 0 < len(got.encode("utf-8", "surrogatepass")) <= 64


@pytest.mark.parametrize(
    "start", [[5.0, 5.0, 0], [-0.05, 1.0, 180], [1.0, -0.1, 90], [2.1, 2.1, 45]]
)
def test_a_world_file_whose_robot_starts_off_the_surface_is_refused(tmp_path, start):
    data = _edited(lambda d: d["robot"].update(start=start))
    with pytest.raises(
        ConfigError, match=r"w\.yaml: robot\.start: the robot cannot start .*off the edge"
    ):
        load_world(_write(tmp_path, data))
