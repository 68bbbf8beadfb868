"""The emulator against the real sensor, and physics it must get right."""

import numpy as np
import pytest

from robot_app.detection import ambient_level
from robot_app.emulator_fit.plane import compare, table
from sim import emulate_plane
from sim.emulator import Pose, TMF8820Emulator, plane_scene, rotation_ypr
from sim.geometry import Scene
from sim.optics import Unit, default_optics


@pytest.fixture(scope="module")
def rows(sweep):
    out = compare(sweep)
    print("\n" + table(out))
    return out


# What the fit reaches on the real sweep, plus the capture-to-capture spread of the real
# captures themselves (adjacent captures: totals 0.6-0.8% after 1/d^2, spline peaks
# 0.08-0.10 bins about each zone's line, at most 0.29): the fit puts every zone's peak
# within 0.2 bins from 10 to 40 cm (0.5 at 5-7.5 cm, where pile-up is strongest) and its
# totals within 0.98-1.02.
PEAK_MAX_BINS = {0.05: 0.7, 0.075: 0.7}  # else 0.45
COUNTS_WITHIN = 1.06  # from 10 to 40 cm


def plane_failures(rows) -> list[str]:
    """Every way the plane-sweep table misses the tightened limits (empty: it passes)."""
    out = []
    for r in rows:
        d = r["d_m"]
        limit = next((v for k, v in PEAK_MAX_BINS.items() if abs(k - d) < 1e-6), 0.45)
        if r["peak_err_bins"].max() > limit:
            out.append(f"{d:.3f} m: peak error {r['peak_err_bins'].max():.2f} > {limit} bins")
        if d >= 0.10 - 1e-9 and not (
            1 / COUNTS_WITHIN <= r["count_ratio"].min() and r["count_ratio"].max() <= COUNTS_WITHIN
        ):
            out.append(
                f"{d:.3f} m: counts {r['count_ratio'].min():.2f}..{r['count_ratio'].max():.2f}"
            )
        if r["l1"].max() > 0.25:
            out.append(f"{d:.3f} m: L1 {r['l1'].max():.3f} > 0.25")
    return out


def test_the_plane_sweep_table_meets_the_tightened_limits(rows):
    assert plane_failures(rows) == []


@pytest.mark.parametrize("seed", [2, 3])
def test_the_limits_hold_for_other_noise_seeds(sweep, seed):
    assert plane_failures(compare(sweep, seed=seed)) == []


@pytest.mark.parametrize(
    "what, change",
    [
        ("gain 1.4x too high", lambda u: dict(gain=1.4 * u.gain)),
        ("gain 1.1x too high", lambda u: dict(gain=1.1 * u.gain)),
        ("time zero 0.8 bins late", lambda u: dict(zero_bin=u.zero_bin + 0.8)),
        ("time zero 0.5 bins late", lambda u: dict(zero_bin=u.zero_bin + 0.5)),
    ],
)
def test_a_miscalibrated_unit_fails_the_limits(sweep, what, change):
    op = default_optics()
    u = op.unit
    fields = dict(zero_bin=u.zero_bin, gain=u.gain, onsensor_bias_mm=u.onsensor_bias_mm)
    fields.update(change(u))
    bad = op.with_unit(Unit(**fields, crosstalk_counts=u.crosstalk_counts))
    assert plane_failures(compare(sweep, optics=bad)), what


def test_pile_up_suppresses_ambient_after_a_strong_return_as_the_real_sensor_does(sweep):
    # The real captures' ambient after the return (bins 100+) against before time zero
    # (bins 0-9) falls from ~0.96 at 40 cm to ~0.41 at 5 cm: first-photon pile-up.
    for d in (0.05, 0.10, 0.20, 0.40):
        i = int(np.argmin(np.abs(sweep.dist_to_plane_m - d)))
        real = sweep.histograms[i].astype(float)
        emu = emulate_plane(float(sweep.dist_to_plane_m[i]), n=4, seed=0).astype(float)
        ratio = lambda h: h[..., 100:].mean() / h[..., :10].mean()  # noqa: E731
        assert abs(ratio(emu) - ratio(real)) < 0.2, (d, ratio(emu), ratio(real))


def test_emulate_plane_contract():
    h = emulate_plane(0.2, n=3, seed=4)
    assert h.shape == (3, 9, 128) and h.dtype == np.uint32
    np.testing.assert_array_equal(h, emulate_plane(0.2, n=3, seed=4))
    assert not np.array_equal(h, emulate_plane(0.2, n=3, seed=5))
    assert not np.array_equal(h[0], h[1])  # noise between frames


def test_tilted_plane_spreads_the_return_across_zone_rows():
    flat = emulate_plane(0.3, n=1, seed=0)[0].astype(float)
    tilt = emulate_plane(0.3, incidence_deg=40, n=1, seed=0)[0].astype(float)
    peak = lambda h: np.argmax(h - ambient_level(h)[:, None], axis=1)  # noqa: E731
    # tilted about the horizontal axis: the top row sees the plane farther than the bottom
    assert peak(tilt)[1] > peak(tilt)[7] and abs(int(peak(flat)[1]) - int(peak(flat)[7])) <= 1


def test_darker_material_lowers_the_counts_and_ambient_doubles_the_floor():
    white = emulate_plane(0.25, material="white", seed=0)[0].astype(float)
    dark = emulate_plane(0.25, material="dark_floor", seed=0)[0].astype(float)
    assert (dark - ambient_level(dark)[:, None]).sum() < 0.2 * (
        white - ambient_level(white)[:, None]
    ).sum()
    bright = emulate_plane(0.25, ambient=2.0, seed=0)[0].astype(float)
    ratio = ambient_level(bright) / ambient_level(white)
    assert np.all((ratio > 1.8) & (ratio < 2.2))


def _floor_scene(edge_x=None, box=None):
    s = Scene()
    far = 5.0 if edge_x is None else edge_x
    s.regions.append(
        (
            0.0,
            np.array([[-1, -3], [far, -3], [far, 3], [-1, 3]], float),
            s.material_index("solid_carpet"),
        )
    )
    if box is not None:
        s.boxes.append((*box, s.material_index("plastic")))
    return s


def _centre_pose():
    return Pose(np.array([0.0, 0.0, 0.10]), rotation_ypr(0.0, np.radians(17.1)))


def test_a_cliff_empties_the_far_bins():
    lam_floor, amb_f = TMF8820Emulator(_floor_scene(), seed=0).expected([_centre_pose()])
    lam_cliff, amb_c = TMF8820Emulator(_floor_scene(edge_x=0.30), seed=0).expected([_centre_pose()])
    far = slice(40, 120)  # beyond ~0.38 m of range
    top = slice(0, 3)  # the top row looks past the edge; the bottom row sees near floor
    sig_f = (lam_floor[0] - amb_f[0][:, None])[top, far].sum()
    sig_c = (lam_cliff[0] - amb_c[0][:, None])[top, far].sum()
    # what is left is the optical spread of the near returns' pulse tails (~3%)
    assert sig_f > 1000 and sig_c < 0.05 * sig_f


def test_a_taller_object_returns_earlier():
    # The paper's top-down setup: 28 cm above the floor, looking straight down.
    down = Pose(np.array([0.0, 0.0, 0.28]), rotation_ypr(0.0, np.radians(90.0)))

    def peak_bin(height):
        lam, amb = TMF8820Emulator(
            _floor_scene(box=(0.0, 0.0, 0.0, 0.1, 0.1, 0.0, height)), seed=0
        ).expected([down])
        return float(np.argmax(lam[0, 4] - amb[0, 4]))  # the centre zone sees the box top

    assert peak_bin(0.15) < peak_bin(0.08) < peak_bin(0.02)


def test_onsensor_distances_match_the_real_sensor(sweep):
    # the paper's distance baseline reads these; the real ones carry a per-zone bias
    for d in (0.10, 0.20, 0.30, 0.40):
        i = int(np.argmin(np.abs(sweep.dist_to_plane_m - d)))
        emu = TMF8820Emulator(plane_scene(float(sweep.dist_to_plane_m[i]), 0.0, "white"), seed=0)
        frame = emu.render([Pose(np.zeros(3), np.eye(3))], names=["s"])[0]
        diff = frame.distances_mm.astype(int) - sweep.distances_mm[i].astype(int)
        assert np.abs(diff).max() <= 10, (d, diff)
        assert (frame.confidences > 0).all()


def test_unpile_inverts_pile_up():
    from sim.emulator import pile_up, unpile

    rng = np.random.default_rng(0)
    x = rng.uniform(0, 2e3, (3, 9, 128))
    x[..., 20] = 1.5e6  # a strong return
    np.testing.assert_allclose(unpile(pile_up(x, 3.5e6), 3.5e6), x, rtol=1e-9)
    with pytest.raises(ValueError, match="bin 20"):
        unpile(x, 1e6)  # more counts than the chances pile-up leaves


def test_pile_up_loses_more_of_a_stronger_return():
    from sim.emulator import pile_up

    pulse = np.zeros(128)
    pulse[30:34] = [0.2, 0.4, 0.3, 0.1]
    weak, strong = 1e4 * pulse, 2e6 * pulse
    assert pile_up(weak, 3.5e6).sum() / weak.sum() > 0.99
    piled = pile_up(strong, 3.5e6)
    assert piled.sum() / strong.sum() < 0.85
    # the trailing bins lose more than the leading ones
    assert piled[33] / strong[33] < piled[30] / strong[30]
