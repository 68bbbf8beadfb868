"""Triangle meshes in worlds: loading, placing, footprints, heights and clear errors."""

import math

import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import ConfigError
from sim import mesh as meshes
from sim.env import SimEnv
from sim.space import slab_hull
from sim.world import load_world, load_world_dict

PYRAMID = "configs/worlds/meshes/pyramid.stl"
RAMP = "configs/worlds/meshes/ramp.obj"


def _box_file(tmp_path, name, size=(0.2, 0.1, 0.05)):
    p = tmp_path / name
    m = trimesh.creation.box(size)
    m.apply_translation([0, 0, size[2] / 2])
    m.export(p)
    return p


def test_stl_and_obj_give_the_same_triangles(tmp_path):
    a = meshes.load_triangles(_box_file(tmp_path, "b.stl"))
    b = meshes.load_triangles(_box_file(tmp_path, "b.obj"))
    assert a.shape == b.shape == (12, 3, 3) and a.dtype == b.dtype == np.float64
    key = lambda t: np.sort(np.round(t.reshape(-1, 9), 6), axis=0)  # noqa: E731
    np.testing.assert_allclose(key(a), key(b), atol=1e-6)  # STL stores float32


def test_shipped_meshes_are_what_the_script_says():
    p = meshes.load_triangles(PYRAMID)
    assert p.shape == (6, 3, 3)
    assert p[:, :, 2].max() == pytest.approx(0.22) and p[:, :, 2].min() == 0.0
    np.testing.assert_allclose(np.abs(p[:, :, :2]).max(), 0.08, rtol=1e-6)
    r = meshes.load_triangles(RAMP)
    assert r.shape == (8, 3, 3) and r[:, :, 2].max() == pytest.approx(0.04)


def test_place_scales_turns_and_moves():
    tri = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    out = meshes.place(tri, 2.0, 3.0, 90.0, 0.5, 0.1)
    np.testing.assert_allclose(
        out[0], [[2.0, 3.5, 0.1], [1.5, 3.0, 0.1], [2.0, 3.0, 0.6]], atol=1e-12
    )


def test_a_mesh_world_fills_the_scene_and_the_space():
    w = load_world("configs/worlds/pyramid.yaml")
    scene = w.scene()
    assert len(scene.meshes) == 2
    tri, mat = scene.meshes[0]
    assert tri.shape == (6, 3, 3) and tri.dtype == np.float64
    assert scene.materials[mat] == "plastic"
    # the pyramid stands at (0.9, 0) turned 20 deg: world coordinates
    assert tri[:, :, :2].reshape(-1, 2).mean(axis=0) == pytest.approx([0.9, 0.0], abs=0.02)
    pyramid = next(o for o in w.obstacles if o.name == "pyramid")
    assert pyramid.type == "mesh" and pyramid.height_m() == pytest.approx(0.22)
    _, names = w.space()
    areas = {name: shape.area for shape, name in names.items()}
    # slices of the slab between the clearance (1 cm) and the robot's top (9 cm): the
    # pyramid's widest is at 1 cm, the ramp's footprint starts where its slope is 1 cm up
    assert areas["pyramid"] == pytest.approx((0.16 * (1 - 0.01 / 0.22)) ** 2, rel=1e-6)
    assert areas["ramp"] == pytest.approx(0.40 * 0.30 * (1 - 0.01 / 0.04), rel=1e-6)


def test_slab_hull_is_exact_for_a_pyramid_cut_anywhere():
    tri = meshes.load_triangles(PYRAMID).astype(np.float64)
    for z_lo in (0.0, 0.05, 0.2):
        hull = slab_hull(tri, z_lo, z_lo + 0.01)
        side = 0.16 * (1 - z_lo / 0.22)
        xy = hull - hull.mean(axis=0)
        area = 0.5 * abs(
            np.dot(xy[:, 0], np.roll(xy[:, 1], 1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], 1))
        )
        assert area == pytest.approx(side**2, rel=1e-5)
    assert slab_hull(tri, 0.3, 0.4) is None  # above the apex


def test_a_mesh_lower_than_the_clearance_is_driven_over(tmp_path):
    p = _box_file(tmp_path, "mat.stl", size=(0.3, 0.3, 0.005))
    w = load_world_dict(
        {
            "surface": [{"material": "tile", "rect": [-1, -1, 2, 1]}],
            "obstacles": [{"type": "mesh", "file": str(p), "at": [0.0, 0.0]}],
        },
        check_start=True,
    )
    assert len(w.space()[1]) == 0 and len(w.scene().meshes) == 1


def test_driving_into_the_pyramid_is_a_collision_with_a_mesh():
    env = SimEnv(load_world("configs/worlds/pyramid.yaml"), rays_per_zone=4)
    for _ in range(400):
        _, _, term, _, info = env.step((0.3, 0.0))
        if term:
            break
    inc = info["incident"]
    assert inc["kind"] == "collision" and inc["type"] == "mesh" and inc["name"] == "pyramid"
    assert inc["height_m"] == pytest.approx(0.22)
    # the footprint's front meets the pyramid's slice at 1 cm (half-diagonal ~0.108 m)
    assert 0.9 - 0.11 - 0.17 - 0.02 < info["pose"][0] < 0.9 - 0.076 - 0.17 + 0.02


def test_mesh_files_are_relative_to_the_world_file(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    _box_file(tmp_path / "sub", "b.stl")
    doc = {
        "surface": [{"material": "tile", "rect": [-1, -1, 2, 1]}],
        "obstacles": [{"type": "mesh", "file": "sub/b.stl", "at": [1.0, 0.5, 0]}],
    }
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(doc))
    monkeypatch.chdir("/")
    w = load_world(tmp_path / "w.yaml")
    again = load_world_dict(yaml.safe_load(yaml.safe_dump(w.to_dict())), base_dir=w.base_dir)
    assert again.to_dict() == w.to_dict() == {**w.to_dict(), "obstacles": doc["obstacles"]}


def _world_with(tmp_path, name, content: bytes | None = None, **extra):
    if content is not None:
        (tmp_path / name).write_bytes(content)
    doc = {
        "surface": [{"material": "tile", "rect": [-1, -1, 2, 1]}],
        "obstacles": [{"type": "mesh", "file": name, "at": [1.0, 0.5, 0], **extra}],
    }
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "w.yaml"


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("none.stl", None, r"none\.stl: cannot read mesh file"),
        ("m.ply", b"ply", r"m\.ply: a mesh must be an STL or OBJ file"),
        ("zeros.stl", b"\x00" * 200, r"zeros\.stl: not an STL file"),
        ("empty.stl", b"\x00" * 84, r"empty\.stl: the mesh has no triangles"),
        ("latin.obj", b"# caf\xe9\nv 0 0 0\n", r"latin\.obj: not an OBJ file \(not UTF-8"),
        ("text.obj", b"hello\n", r"text\.obj: the mesh has no triangles"),
        ("junk.stl", bytes(range(256)) * 3, r"junk\.stl: not an STL file"),
        (
            "nan.obj",
            b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n",
            r"nan\.obj: (triangle 0 has a non-finite vertex|the mesh has no triangles)",
        ),
    ],
)
def test_bad_mesh_files_are_config_errors_naming_the_file(tmp_path, name, content, message):
    with pytest.raises(ConfigError, match=r"w\.yaml: obstacles\[0\]\.file: .*/" + message) as err:
        load_world(_world_with(tmp_path, name, content))
    assert "\n" not in str(err.value)


def test_too_many_triangles_or_a_bad_scale_are_refused(tmp_path, monkeypatch):
    _box_file(tmp_path, "b.stl")
    monkeypatch.setattr(meshes, "MAX_TRIANGLES", 10)
    with pytest.raises(ConfigError, match=r"b\.stl: the mesh has 12 triangles; at most 10"):
        load_world(_world_with(tmp_path, "b.stl"))
    monkeypatch.setattr(meshes, "MAX_TRIANGLES", 200_000)
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.scale: must be >= 1e-06"):
        load_world(_world_with(tmp_path, "b.stl", scale=0))
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.scale: expected a number"):
        load_world(_world_with(tmp_path, "b.stl", scale=math.nan))
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.mass: unknown key"):
        load_world(_world_with(tmp_path, "b.stl", mass=1))


@settings(max_examples=60, deadline=5000)
@given(
    st.sampled_from(["r.stl", "r.obj"]),
    st.binary(max_size=400)
    | st.text(alphabet="vf0123456789 .-\nsolidfacetnormaloutervertexendloop", max_size=300).map(
        str.encode
    ),
)
def test_random_mesh_bytes_raise_nothing_but_config_error(tmp_path_factory, name, data):
    p = tmp_path_factory.mktemp("m") / name
    p.write_bytes(data)
    try:
        tri = meshes.load_triangles(p)
    except ConfigError as err:
        assert name in str(err)
    else:
        assert tri.ndim == 3 and tri.shape[1:] == (3, 3) and np.isfinite(tri).all()
