"""The budgeted decision: e-values, the Shiryaev-Roberts test, the tail-modelled p-values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_app.config import PolicyConfig
from robot_app.detection.tail import fit_tail, log_p_values
from robot_app.evidence import (
    SequentialBlocker,
    alarm_frames,
    frames_to_block,
    log_e_value,
)
from robot_app.policy import frames_to_decide


def test_the_e_value_is_the_mixture_calibrator_and_has_mean_at_most_one():
    for p in (0.9, 0.5, 0.1, 0.01, 1e-4):
        direct = (1 - p + p * math.log(p)) / (p * math.log(p) ** 2)
        assert math.exp(log_e_value(math.log(p))) == pytest.approx(direct, rel=1e-9)
    # E[e(U)] for U uniform: integrate on a log grid (the integrand is 1/(p ln^2 p) near 0)
    lp = np.linspace(-700.0, -1e-7, 400_001)
    e = np.exp([log_e_value(x) for x in lp[::100]])
    p = np.exp(lp[::100])
    mean = np.trapezoid(e * p, lp[::100])  # dp = p dlog p
    assert mean <= 1.0 + 1e-3
    assert mean > 0.9  # and it is not trivially small
    assert log_e_value(-1e-12) == pytest.approx(-math.log(2))
    assert math.isfinite(log_e_value(-1e6))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_false_alarms_on_uniform_p_values_stay_within_the_budget(seed):
    """The budget's promise on i.i.d. uniform p-values (the stated assumption): alarms per
    frame at most 1/A. Run long enough for ~200 alarms at the bound; the check allows the
    Poisson 99.9 % upper quantile."""
    rng = np.random.default_rng(seed)
    a = 400.0
    blocker = SequentialBlocker(a, clear_m=1, release_p=0.0)  # release at once after alarm
    n = 80_000
    alarms = 0
    for lp in np.log(rng.uniform(size=n)):
        if blocker.update_log_p(float(lp)):
            alarms += 1
            blocker.blocked, blocker.log_r = False, -math.inf
    bound = n / a  # 200
    assert alarms <= bound + 3.1 * math.sqrt(bound)
    assert alarms > 0.05 * bound  # the test is not blind either


def test_a_far_deviation_blocks_at_once_a_faint_one_takes_frames_one_odd_frame_never():
    a = alarm_frames(1.0, 3, 0.25)
    assert a == pytest.approx(43_200)
    s = SequentialBlocker(a)
    assert s.update_log_p(math.log(1e-12))  # an object in view
    s = SequentialBlocker(a)
    assert not s.update_log_p(math.log(1 / 31))  # the smallest p of 30 frames, once
    for _ in range(50):
        s.update_log_p(math.log(0.5))
    assert not s.blocked
    s = SequentialBlocker(a)
    got = [s.update_log_p(math.log(1e-6)) for _ in range(3)]
    assert got == [False, True, True]
    assert frames_to_block(a) == 2
    # release after clear_m clear frames, and the evidence starts again from nothing
    for _ in range(3):
        s.update_log_p(math.log(0.5))
    assert not s.blocked and s.evidence == 0.0


def test_the_default_policy_is_the_budget_and_a_tighter_budget_waits_longer():
    cfg = PolicyConfig()
    assert cfg.decision == "budget" and cfg.false_stops_per_hour == 1.0
    assert frames_to_decide(cfg, 3, 0.25) == 2
    assert frames_to_decide(PolicyConfig(false_stops_per_hour=1e-3), 3, 0.25) == 3
    assert frames_to_decide(PolicyConfig(decision="k_of_n", enter_k=3), 3, 0.25) == 3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tail_model_reaches_below_one_over_n_plus_one_and_holds_its_level(seed):
    """Statistics like a least standardised log-likelihood: minus half a chi-square. The
    tail's p-values of new draws hold their level down to 1e-3 (within Monte Carlo error
    and the tail's cautious scale), and a far deviation gets a p-value far below 1/31."""
    rng = np.random.default_rng(seed)
    n, k = 30, 40

    def draw(m):
        return -0.5 * rng.chisquare(k, size=m)

    ref = draw(n)
    tail = fit_tail(ref)
    assert tail is not None and tail.m == 8
    q = draw(200_000)
    conf = (1.0 + np.searchsorted(np.sort(ref), q, side="right")) / (n + 1.0)
    lp = log_p_values(conf, q[:, None], np.ones(1), tail)
    assert np.all(lp <= np.log(conf) + 1e-12)
    body = conf > (tail.m + 1) / (n + 1)
    assert np.allclose(lp[body], np.log(conf[body]))
    for level in (0.01, 1e-3):
        rate = np.mean(lp <= math.log(level))
        assert rate <= 2.5 * level  # one calibration draw of 30: a loose but real bound
    far = log_p_values(np.array([1 / 31]), np.array([[ref.min() - 200.0]]), np.ones(1), tail)
    assert far[0] < math.log(1e-6)


def test_the_tail_needs_enough_references_and_survives_identical_ones():
    assert fit_tail(np.arange(5.0)) is None
    t = fit_tail(np.zeros(30))
    assert t is not None and t.beta > 0
