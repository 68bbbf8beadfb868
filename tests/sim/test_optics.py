"""The emulator's constants: one frozen value from a JSON file, fitted by a pure function."""

import json

import numpy as np
import pytest

from drivers.errors import ConfigError
from robot_app.evaluation.datasets import plane_sweep_path
from sim.emulator import Pose, TMF8820Emulator, plane_scene
from sim.optics import Optics, default_optics, default_path


def test_the_shipped_fit_round_trips_through_json(tmp_path):
    o = default_optics()
    o.save(tmp_path / "o.json")
    back = Optics.load(tmp_path / "o.json")
    assert back.to_dict() == o.to_dict()
    with pytest.raises(ValueError):
        o.unit.gain[0] = 1.0  # frozen arrays too


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda d: d.pop("pulse"), "pulse"),
        (lambda d: d["unit"].update(gain=[1.0] * 8), "gain"),
        (lambda d: d.update(pileup_n="abc"), "pileup_n"),
        (lambda d: d.update(extra=1), "extra"),
        (lambda d: d.update(edge_deg=float("nan")), "edge_deg"),
    ],
)
def test_a_damaged_optics_file_is_a_clear_error(tmp_path, damage, match):
    d = json.loads(default_path().read_text())
    damage(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match=match):
        Optics.load(p)
    p.write_bytes(b"\x00\xff")
    with pytest.raises(ConfigError, match=r"bad\.json"):
        Optics.load(p)


# What the emulator's own ray sampling moves in a refit: the fit runs the emulator (the
# deconvolved pulse, the gains against its totals), and the shipped file was fitted
# before issue 20's footprint sampling. Refitted today, the gains move by at most 0.15 %
# and the pulse table by at most 0.0018 (each phase sums to 1); everything else is the
# same to rounding. The shipped file is kept; these tolerances hold the fit to it.
REFIT_RTOL = {"unit.gain": 5e-3}
REFIT_ATOL = {"pulse": 5e-3}


@pytest.mark.slow
def test_the_fit_reproduces_the_shipped_file_within_the_sampling_change():
    from robot_app.emulator_fit.fit import calibrate

    fitted = calibrate(str(plane_sweep_path())).to_dict()
    shipped = json.loads(default_path().read_text())
    assert fitted.keys() == shipped.keys()

    def close(key, got, want):
        np.testing.assert_allclose(
            got, want, rtol=REFIT_RTOL.get(key, 1e-9), atol=REFIT_ATOL.get(key, 0.0), err_msg=key
        )

    for k, v in shipped.items():
        if k == "unit":
            assert fitted["unit"]["name"] == v.pop("name")
            for uk, uv in v.items():
                close(f"unit.{uk}", fitted["unit"][uk], uv)
        else:
            close(k, fitted[k], v)


def test_two_emulators_with_different_optics_do_not_share_state():
    o = default_optics()
    hot = o.with_unit(o.unit.__class__(o.unit.zero_bin, 2 * o.unit.gain, o.unit.onsensor_bias_mm))
    pose = [Pose(np.zeros(3), np.eye(3))]
    a = TMF8820Emulator(plane_scene(0.3, 0.0, "white"), seed=0, pileup=False)
    b = TMF8820Emulator(plane_scene(0.3, 0.0, "white"), seed=0, optics=hot, pileup=False)
    la, amb_a = a.expected(pose)
    lb, amb_b = b.expected(pose)
    la2, _ = TMF8820Emulator(plane_scene(0.3, 0.0, "white"), seed=0, pileup=False).expected(pose)
    np.testing.assert_array_equal(la, la2)  # b changed nothing global
    sig_a, sig_b = (la - amb_a[..., None]).sum(), (lb - amb_b[..., None]).sum()
    assert 1.95 < (sig_b - 150 * 9) / (sig_a - 150 * 9) < 2.05
