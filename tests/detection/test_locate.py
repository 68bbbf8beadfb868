"""Locating deviations in range: emulated scenes of known geometry (3 seeds), and the
real posed captures of the lab's pyramid (needs ../shared/data/lcspc-pyramid, or
$ROBOT_APP_SHARED; skipped without it)."""

import numpy as np
import pytest

from drivers.errors import ConfigError, ModelError
from robot_app.detection.locate import MISSING, OBJECT, FloorTemplate, locate, unmix
from robot_app.detection.ranges import bin_to_range, range_to_bin, zone_trims_for_range
from tests.detection.locate_scenes import frames, truth

SCENES = (("wall", 0.40), ("box", 0.30), ("cliff", 0.28), ("divot", 0.28))
KIND = {"wall": OBJECT, "box": OBJECT, "cliff": MISSING, "divot": MISSING}


def errors_by_scene(seed: int, n_cal: int = 16, n_query: int = 2) -> dict[str, list[float]]:
    tpl = FloorTemplate.fit(frames(None, 0.0, n_cal, seed), zone_trims_for_range(0.5))
    out: dict[str, list[float]] = {}
    for kind, at in SCENES:
        true_m, seen = truth(kind, at)
        seen &= true_m < 0.5  # only what lies within the detection range
        errs = []
        for f in frames(kind, at, n_query, seed + 1000):
            got = {loc.zone: loc for loc in locate(f, tpl)}
            for z in np.flatnonzero(seen):
                assert z in got, f"{kind} at {at} m: zone {z} not located (seed {seed})"
                assert got[z].kind == KIND[kind], (kind, got[z])
                errs.append(got[z].range_m - true_m[z])
        assert errs, kind
        out[kind] = errs
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_emulated_deviations_are_located_within_a_few_cm(seed):
    errs = errors_by_scene(seed)
    for kind, e in errs.items():
        a = np.abs(e)
        # the emulated pulse's centre lies within ~2 cm of the centre ray's hit for a
        # return, ~5 cm for where the floor's return went missing (the zone's cone spans
        # more floor than its centre ray)
        limit = 0.03 if KIND[kind] == OBJECT else 0.06
        assert np.median(a) <= limit, (kind, np.median(a))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_clear_floor_locates_next_to_nothing(seed):
    tpl = FloorTemplate.fit(frames(None, 0.0, 16, seed), zone_trims_for_range(0.5))
    found = sum(len(locate(f, tpl)) for f in frames(None, 0.0, 6, seed + 2000))
    assert found <= 2, found  # of 54 zones


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_post_is_located_where_its_zones_see_it_not_in_the_halo(seed):
    """A post 0.2 m ahead, right of the centre line: the optics spread 8 % of every zone's
    light over the others (``Optics.spread``), so the left zones, which never see it,
    get a weak copy of its return. Located as the same optics without the halo locate it
    (the right column), not in every zone (which put it 8 cm left of where it is)."""
    clean = FloorTemplate.fit(frames(None, 0.0, 16, seed, halo=False), zone_trims_for_range(0.5))
    tpl = FloorTemplate.fit(frames(None, 0.0, 16, seed), zone_trims_for_range(0.5))
    for a, b in zip(
        frames("post", 0.2, 2, seed + 1000, halo=False), frames("post", 0.2, 2, seed + 1000)
    ):
        want = {g.zone: g for g in locate(a, clean, halo=0.0)}
        got = {g.zone: g for g in locate(b, tpl)}
        assert set(want) == {0, 3, 6}, want  # the right column (roll 0, looking out)
        assert set(got) == set(want), (sorted(got), sorted(want))
        for z, g in got.items():
            assert g.kind == OBJECT and abs(g.range_m - want[z].range_m) < 0.01, (g, want[z])
        # without taking the halo out, the left zones locate it too
        assert len(locate(b, tpl, halo=0.0)) > len(want)


def test_the_halo_comes_out_of_the_excess_by_sign():
    """``unmix``: one zone's return, copied at ``halo / 8`` into the other eight as the
    optics do, leaves the others nothing and the zone its own; a missing return likewise;
    and nothing changes sign."""
    bins = np.arange(128, dtype=float)
    own = np.zeros((9, 128))
    own[4] = 5000.0 * np.exp(-0.5 * ((bins - 40.0) / 1.5) ** 2)
    own[0] = -3000.0 * np.exp(-0.5 * ((bins - 30.0) / 1.5) ** 2)
    h = 0.08
    observed = (1 - h) * own
    for k in range(9):  # each zone records the others' light at its own bins for that range
        at = range_to_bin(bin_to_range(bins, zone=np.int64(k)), zone=np.int64(4))
        at0 = range_to_bin(bin_to_range(bins, zone=np.int64(k)), zone=np.int64(0))
        if k != 4:
            observed[k] += h / 8 * np.interp(at, bins, own[4])
        if k != 0:
            observed[k] += h / 8 * np.interp(at0, bins, own[0])
    got = unmix(observed, h)
    assert np.abs(got[[1, 2, 3, 5, 6, 7, 8]]).max() < 0.01 * 5000.0 / 8
    np.testing.assert_allclose(got[4], own[4], atol=0.002 * 5000.0)
    np.testing.assert_allclose(got[0], own[0], atol=0.002 * 5000.0)
    assert np.all(np.sign(got) * np.sign(observed) >= 0)
    np.testing.assert_array_equal(unmix(observed, 0.0), observed)


def test_uncertainty_and_range_follow_the_bin():
    # a synthetic pulse added two bins wide at a known bin: the range is that bin's
    rng = np.random.default_rng(0)
    base = rng.poisson(200.0, (20, 9, 128)).astype(float)
    base[:, :, 30:36] += 2000.0
    tpl = FloorTemplate.fit(base, zone_trims_for_range(0.5))
    q = rng.poisson(200.0, (9, 128)).astype(float)
    q[:, 30:36] += 2000.0
    b = 20.0
    q[:, 19:22] += np.array([1500.0, 3000.0, 1500.0])
    got = locate(q, tpl)
    assert [g.zone for g in got] == list(range(9))
    for g in got:
        assert g.kind == OBJECT
        assert abs(g.bin - b) < 0.2
        assert abs(float(range_to_bin(g.range_m, zone=np.int64(g.zone))) - g.bin) < 1e-9
        assert 0.004 < g.sigma_m < 0.02  # the pulse's spread and the bin width
    # the floor's return missing (a cliff): the first departure is negative
    q2 = rng.poisson(200.0, (9, 128)).astype(float)
    got = locate(q2, tpl, zones=[4])
    assert len(got) == 1 and got[0].kind == MISSING and abs(got[0].bin - 32.5) < 0.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_box_at_the_sensor_is_located_no_farther_than_it_is(seed):
    """A 12 cm box 4 cm in front of the sensor (nearer than the window's near end): every
    zone that sees it puts it no farther than the box's true range."""
    tpl = FloorTemplate.fit(frames(None, 0.0, 16, seed), zone_trims_for_range(0.5))
    true_m, seen = truth("box", 0.04)
    for f in frames("box", 0.04, 2, seed + 1000):
        got = {g.zone: g for g in locate(f, tpl)}
        for z in np.flatnonzero(seen):
            assert z in got and got[z].kind == OBJECT, (z, got.get(z))
            assert got[z].range_m <= true_m[z] + 0.02, (z, got[z].range_m, true_m[z])


def test_a_template_needs_frames_of_the_right_shape():
    with pytest.raises(ModelError, match="floor template"):
        FloorTemplate.fit(np.zeros((1, 9, 128)), zone_trims_for_range(0.5))
    with pytest.raises(ModelError, match="nine trim"):
        FloorTemplate.fit(np.zeros((3, 9, 128)), ((13, 40),))


# -- the real pyramid ----------------------------------------------------------------------


def pyramid_errors(every: int = 1, seeds: int = 4, rays: int = 64):
    """Per located zone: located minus true range (m) where the zone's centre ray meets
    the pyramid before the table; and the count of such zones not located as an object.

    The template of each capture is the table alone, emulated at that capture's pose
    (with the unit and hand-eye setup fitted to these captures, ``PosedFit``): the real
    sensor never saw the table without the pyramid from those poses."""
    from drivers.tmf8820.zones import LAB_BOARD_ROLL_DEG, zone_centres_deg
    from robot_app.emulator_fit import posed
    from robot_app.emulator_fit.posed_fit import PosedFit
    from sim.emulator import TMF8820Emulator
    from sim.optics import default_optics

    try:
        caps = posed.load_pyramid()
    except ConfigError as err:
        pytest.skip(f"posed captures not available: {err}")
    fit = PosedFit.load()
    op = default_optics().with_unit(fit.unit)
    tri = caps.triangles
    # the slab: every triangle wholly at or below its top face (z = -0.156 m, README)
    table = np.all(np.abs(tri[:, :, 2] + 0.156) < 1e-3, axis=1) | np.all(
        tri[:, :, 2] < -0.156 + 1e-3, axis=1
    )
    pick = np.arange(len(caps.poses))[::every]
    poses = [posed.sensor_pose(p, LAB_BOARD_ROLL_DEG) for p in fit.setup.apply(caps.poses)[pick]]
    n = len(poses)
    renders = []
    for s in range(seeds):
        emu = TMF8820Emulator(
            posed.pyramid_scene(tri[table]), seed=s, optics=op, rays_per_zone=rays
        )
        renders.append(np.stack([f.histograms for f in emu.render(poses, names=["s"] * n)]))
    tmpl = np.stack(renders, axis=1).astype(np.float64)  # (n, seeds, 9, 128)
    c = np.radians(zone_centres_deg(0.0))  # the pose's rotation holds the roll
    d0 = np.stack(
        [np.cos(c[:, 1]) * np.cos(c[:, 0]), np.cos(c[:, 1]) * np.sin(c[:, 0]), np.sin(c[:, 1])],
        axis=1,
    )
    pyramid, slab = posed.pyramid_scene(tri[~table]), posed.pyramid_scene(tri[table])
    trims = zone_trims_for_range(1.2)
    errs, missed = [], 0
    for i, k in enumerate(pick):
        o, d = np.tile(poses[i].position, (9, 1)), d0 @ poses[i].rotation.T
        tp, ts = pyramid.cast(o, d).t, slab.cast(o, d).t
        got = {g.zone: g for g in locate(caps.histograms[k], FloorTemplate.fit(tmpl[i], trims))}
        for z in np.flatnonzero((tp < ts - 0.02) & (tp < 1.1)):
            if z in got and got[z].kind == OBJECT:
                errs.append(got[z].range_m - tp[z])
            else:
                missed += 1
    return np.array(errs), missed


def test_the_real_pyramid_is_located_within_a_few_cm():
    errs, missed = pyramid_errors(every=16)
    a = np.abs(errs)
    assert len(a) >= 80 and missed <= 0.05 * len(a), (len(a), missed)
    # 16 captures: a looser tail than all 256 have (the slow test below: p90 <= 4 cm)
    assert np.median(a) <= 0.02 and np.percentile(a, 90) <= 0.08, (
        np.median(a),
        np.percentile(a, 90),
    )


@pytest.mark.slow
def test_the_real_pyramid_all_captures():
    errs, missed = pyramid_errors(every=1, seeds=6)
    a = np.abs(errs)
    print(
        f"\npyramid: {len(a)} zones, missed {missed}, |error| median {np.median(a):.4f} m "
        f"p90 {np.percentile(a, 90):.4f} m, bias {np.median(errs):+.4f} m"
    )
    assert missed <= 0.05 * len(a)
    assert np.median(a) <= 0.02 and np.percentile(a, 90) <= 0.04


def test_the_halo_share_is_the_emulator_fits_spread():
    """``HALO_SHARE`` is a copy of the fitted ``spread`` (sim/optics_tmf8820.json): a
    refit of the emulator that moves it must be copied over."""
    from robot_app.detection.locate import HALO_SHARE
    from sim.optics import default_optics

    assert abs(default_optics().spread - HALO_SHARE) < 1e-9
