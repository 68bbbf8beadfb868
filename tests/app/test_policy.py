"""The avoidance policy on crafted detections: pure, deterministic, never into a deviation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.tmf8820.zones import zone_centres_deg
from robot_app.config import PolicyConfig
from robot_app.policy import CENTRE, LEFT, RIGHT, Mount, Policy, max_cruise_mps
from robot_app.records import Detection

MOUNTS = [
    Mount("right", (0.139, -0.08, 0.10), -30.0, 17.1, 0.0, 0.5),
    Mount("centre", (0.16, 0.0, 0.10), 0.0, 17.1, 0.0, 0.5),
    Mount("left", (0.139, 0.08, 0.10), 30.0, 17.1, 0.0, 0.5),
]
CFG = PolicyConfig(decision="k_of_n")  # the crafted detections carry no p-values


def det(sensor, t, deviating=False, zones=None):
    zp = np.zeros(9) if zones is None else np.asarray(zones, float)
    return Detection(
        sensor, t, 0, 0.99 if deviating else 0.1, deviating, zp, 0.0, np.zeros(9), "h", 0.5
    )


def feed(policy, frames):
    """frames: list of (sensor, deviating, zone probs); one every 1/12 s."""
    out = []
    for i, (s, dev, zp) in enumerate(frames):
        out.append(policy.step(det(s, i / 12.0, dev, zp)))
    return out


def all_clear(n=3):
    return [(s, False, None) for _ in range(n) for s in ("right", "centre", "left")]


def test_clear_floor_cruises_straight():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    cmds = feed(p, all_clear(4))
    assert all(c.state == "driving" and c.v_mps == 0.15 and c.omega_radps == 0.0 for c in cmds)


def test_one_deviating_frame_is_not_enough_two_of_three_are():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    c1 = p.step(det("centre", 0.0, True, hot))
    assert c1.state == "driving"
    c2 = p.step(det("centre", 0.25, False, None))
    assert c2.state == "driving"
    c3 = p.step(det("centre", 0.5, True, hot))
    assert c3.state == "avoiding" and c3.v_mps == 0.0 and c3.omega_radps != 0.0


@pytest.mark.parametrize("side, sign", [("left", -1.0), ("right", 1.0)])
def test_a_blocked_side_turns_away_while_creeping(side, sign):
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    cmds = [p.step(det(side, t, True, hot)) for t in (0.0, 0.25)]
    c = cmds[-1]
    assert c.state == "avoiding"
    assert math.copysign(1.0, c.omega_radps) == sign
    assert 0 < c.v_mps <= CFG.slow_mps


def test_centre_blocked_stops_and_turns_toward_the_clearer_side():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    # the left sensor sees a little, the right nothing: turn right
    p.step(det("left", 0.0, False, np.full(9, 0.6)))
    p.step(det("right", 0.0, False, np.zeros(9)))
    hot = np.full(9, 0.99)
    c = [p.step(det("centre", t, True, hot)) for t in (0.1, 0.35)][-1]
    assert c.v_mps == 0.0 and c.omega_radps < 0


def test_turn_direction_is_kept_until_clear():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    first = [p.step(det("centre", t, True, hot)) for t in (0.0, 0.25)][-1]
    # evidence now favours the other side, but the robot keeps turning the same way
    p.step(det("right", 0.3, False, np.full(9, 0.7)))
    again = p.step(det("centre", 0.5, True, hot))
    assert math.copysign(1, again.omega_radps) == math.copysign(1, first.omega_radps)


def test_release_needs_m_clear_frames():
    cfg = PolicyConfig(clear_turn_s=0.5, decision="k_of_n")
    p = Policy(MOUNTS, cfg, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    for t in (0.0, 0.25):
        p.step(det("centre", t, True, hot))
    blocked = []
    for k in range(CFG.clear_m):
        p.step(det("centre", 0.5 + 0.25 * k, False, None))
        blocked.append(bool(p.blocked_sectors()))
    assert blocked == [True] * (CFG.clear_m - 1) + [False]
    t_clear = 0.5 + 0.25 * (CFG.clear_m - 1)
    # once clear it turns a little further, then drives on
    c = p.step(det("centre", t_clear + 0.01, False, None))
    assert c.state == "avoiding" and c.v_mps == 0.0 and "further" in c.reason
    c = p.step(det("centre", t_clear + cfg.clear_turn_s + 0.01, False, None))
    assert c.state == "driving" and c.v_mps > 0


def test_boxed_in_backs_off_then_turns():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    cmds = []
    for _ in range(3):
        for s in ("right", "centre", "left"):
            cmds.append(p.step(det(s, 0.1 * len(cmds), True, hot)))
    back = [c for c in cmds if c.v_mps < 0]
    assert back and "boxed" in back[0].reason
    # after the back-off time the robot turns in place again
    later = p.step(det("centre", 0.1 * len(cmds) + CFG.backoff_s + 0.1, True, hot))
    assert later.v_mps == 0.0 and later.omega_radps != 0.0


def test_zone_columns_follow_the_roll():
    """The same physical scene (a deviation on the robot's left) seen by a centre sensor
    mounted with two different rolls lands in different zone indices, and the policy
    turns right both times."""
    for roll in (0.0, -90.0, 90.0, 180.0):
        m = [Mount("centre", (0.16, 0.0, 0.1), 0.0, 17.1, roll, 0.5)]
        p = Policy(m, PolicyConfig(side_deg=5.0, decision="k_of_n"), cruise_mps=0.15)
        az = zone_centres_deg(roll)[:, 0]
        zp = np.where(az > 5.0, 0.99, 0.0)  # the zones looking left
        c = [p.step(det("centre", t, True, zp)) for t in (0.0, 0.25)][-1]
        assert c.omega_radps < 0, roll
        assert set(p.blocked_sectors()) == {LEFT}


def test_sector_of_each_default_sensor():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    assert set(p._sector["left"]) == {LEFT}
    assert set(p._sector["right"]) == {RIGHT}
    assert set(p._sector["centre"]) == {CENTRE}


def test_cruise_bound_stops_within_the_range():
    for rng in (0.3, 0.5, 0.8):
        mounts = [Mount("c", (0.16, 0.0, 0.10), 0.0, 17.1, 0.0, rng)]
        for period in (0.25, 0.35):
            v = max_cruise_mps(
                mounts, CFG, frame_period_s=period, decel_mps2=0.5, robot_front_m=0.16
            )
            stop = v * (CFG.latency_s + CFG.enter_k * period) + v * v / (2 * 0.5)
            reach = mounts[0].reach_ahead_m(0.16)
            assert v > 0 and stop <= reach - 0.05 + 1e-9
            assert stop == pytest.approx(reach - 0.05)
    # a range that does not reach past the robot's nose allows no cruising at all
    short = [Mount("c", (0.16, 0.0, 0.10), 0.0, 17.1, 0.0, 0.11)]
    assert (
        max_cruise_mps(short, CFG, frame_period_s=0.25, decel_mps2=0.5, robot_front_m=0.16) == 0.0
    )


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["right", "centre", "left"]),
            st.booleans(),
            st.lists(st.floats(0, 1), min_size=9, max_size=9),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_never_drives_forward_into_a_deviating_centre(frames):
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    for i, (s, dev, zp) in enumerate(frames):
        c = p.step(det(s, i * 0.1, dev, zp))
        if CENTRE in p.blocked_sectors():
            assert c.v_mps <= 0.0
        assert abs(c.v_mps) <= 0.15 + 1e-12


def test_the_policy_is_deterministic():
    rng = np.random.default_rng(3)
    seq = [
        (str(rng.choice(["right", "centre", "left"])), bool(rng.random() < 0.3), rng.random(9))
        for _ in range(200)
    ]
    a = [c for c in feed(Policy(MOUNTS, CFG, cruise_mps=0.15), seq)]
    b = [c for c in feed(Policy(MOUNTS, CFG, cruise_mps=0.15), seq)]
    assert a == b


def test_a_block_on_the_other_side_soon_after_does_not_swing_back():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    hot = np.full(9, 0.99)
    first = [p.step(det("left", t, True, hot)) for t in (0.0, 0.25)][-1]
    assert first.omega_radps < 0  # away from the left
    for k in range(CFG.clear_m):
        p.step(det("left", 0.5 + 0.25 * k, False, None))
    t = 0.5 + 0.25 * (CFG.clear_m - 1) + 0.1
    c = [p.step(det("right", t + dt, True, hot)) for dt in (0.0, 0.25)][-1]
    # within turn_memory_s: keep turning right, in place, not back toward the left obstacle
    assert c.omega_radps < 0 and c.v_mps == 0.0
    # long after, a block on the right turns the robot left as usual
    late = t + CFG.turn_memory_s + 5.0
    p2 = Policy(MOUNTS, CFG, cruise_mps=0.15)
    c2 = [p2.step(det("right", late + dt, True, hot)) for dt in (0.0, 0.25)][-1]
    assert c2.omega_radps > 0 and c2.v_mps > 0
