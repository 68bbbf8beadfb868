"""The avoidance policy on crafted detections: pure, deterministic, never into a deviation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.tmf8820.zones import zone_centres_deg
from robot_app.config import PolicyConfig
from robot_app.detection.locate import MISSING, OBJECT, Located
from robot_app.policy import CENTRE, LEFT, RIGHT, Mount, Policy, in_path, max_cruise_mps
from robot_app.records import Detection

MOUNTS = [
    Mount("right", (0.139, -0.08, 0.10), -30.0, 17.1, 0.0, 0.5),
    Mount("centre", (0.16, 0.0, 0.10), 0.0, 17.1, 0.0, 0.5),
    Mount("left", (0.139, 0.08, 0.10), 30.0, 17.1, 0.0, 0.5),
]
CFG = PolicyConfig(decision="k_of_n")  # the crafted detections carry no p-values
HOT = np.full(9, 0.99)


def det(sensor, t, deviating=False, zones=None, located=()):
    zp = np.zeros(9) if zones is None else np.asarray(zones, float)
    return Detection(
        sensor,
        t,
        0,
        0.99 if deviating else 0.1,
        deviating,
        zp,
        0.0,
        np.zeros(9),
        "h",
        0.5,
        located=located,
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


def located_at(mount, zones, ranges_m, kind=OBJECT):
    return tuple(Located(int(z), kind, float(r), 0.01, 30.0, 9.0) for z, r in zip(zones, ranges_m))


def ranges_to_line(mount, y_line_m, zones=range(9)):
    """Per zone, the one-way range at which its centre ray meets the vertical plane
    y = y_line_m (a wall along the path), or None beyond the range."""
    d = mount.zone_directions()
    out = {}
    for z in zones:
        if abs(d[z, 1]) < 1e-9:
            continue
        r = (y_line_m - mount.position_m[1]) / d[z, 1]
        if 0 < r <= mount.range_m:
            out[z] = r
    return out


def test_one_deviating_frame_is_not_enough_two_of_three_are():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    near = located_at(MOUNTS[1], [3, 4, 5], [0.08] * 3)
    c1 = p.step(det("centre", 0.0, True, HOT, near))
    assert c1.state == "driving"
    c2 = p.step(det("centre", 0.25, False, None))
    assert c2.state == "driving"
    c3 = p.step(det("centre", 0.5, True, HOT, near))
    assert c3.state == "avoiding" and c3.v_mps == 0.0 and c3.omega_radps != 0.0


@pytest.mark.parametrize("y_wall", [0.30, -0.30, 0.36, -0.40])
def test_a_wall_beside_the_path_does_not_turn_the_robot(y_wall):
    side = MOUNTS[2] if y_wall > 0 else MOUNTS[0]
    hit = ranges_to_line(side, y_wall)
    assert hit, "the side sensor must see the wall"
    loc = located_at(side, list(hit), list(hit.values()))
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    for t in np.arange(0.0, 3.0, 0.25):
        c = p.step(det(side.name, float(t), True, HOT, loc), pose=(0.15 * t, 0.0, 0.0))
        assert c.omega_radps == 0.0 and c.v_mps > 0.0 and c.state == "driving", c
    # within the slow lane it slows, still without turning
    near_wall = y_wall / abs(y_wall) * 0.24
    hit = ranges_to_line(side, near_wall)
    loc = located_at(side, list(hit), list(hit.values()))
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    cs = [p.step(det(side.name, t, True, HOT, loc)) for t in (0.0, 0.25, 0.5)]
    assert cs[-1].omega_radps == 0.0 and 0 < cs[-1].v_mps <= CFG.beside_mps


@pytest.mark.parametrize("lateral_m", [-0.06, 0.0, 0.06])
def test_a_ball_in_the_path_is_approached_then_stops_and_turns_the_robot(lateral_m):
    """A ball 0.5 m ahead of the robot's centre: the robot slows as it nears it, the
    ball leaves the view below, the map keeps it, and the robot stops and turns in place
    before its footprint reaches it. Each sensor that has the ball in its view locates it
    in its bottom-row zone nearest in azimuth. (The pose here never turns, so steering
    round it is off: ``test_a_ball_in_the_path_with_room_beside_is_steered_round``.)"""
    p = Policy(MOUNTS, dataclasses.replace(CFG, steer_around=False), cruise_mps=0.15)
    ball = np.array([0.5, lateral_m])
    x, t, cmds = 0.0, 0.0, []
    for _ in range(120):
        m = MOUNTS[len(cmds) % 3]
        rel = ball - np.array([x, 0.0]) - np.array(m.position_m[:2])
        rng_m = float(np.hypot(np.hypot(*rel), m.position_m[2] - 0.03))
        az = np.degrees(np.arctan2(rel[1], rel[0]))
        seen = bool(m.view().contains(np.array([ball[0] - x]), np.array([ball[1]]))[0])
        bottom = np.argsort(m.zone_directions()[:, 2])[:3]
        z = int(bottom[np.argmin(np.abs(m.zone_azimuths_deg()[bottom] - az))])
        loc = located_at(m, [z], [rng_m]) if seen else ()
        c = p.step(det(m.name, t, seen, HOT if seen else None, loc), pose=(x, 0.0, 0.0))
        cmds.append(c)
        x += c.v_mps / 12.0
        t += 1.0 / 12.0
        assert np.hypot(ball[0] - x, ball[1]) > CFG.robot_radius_m, "drove into the ball"
        if c.omega_radps != 0.0:
            break
    assert cmds[-1].v_mps == 0.0 and cmds[-1].state == "avoiding"
    speeds = [c.v_mps for c in cmds if c.v_mps > 0]
    assert min(speeds) < 0.15  # it slowed on the way


def _drive_among(policy, things, seconds, y0=0.0):
    """Drive the policy's commands from (0, y0, 0) for ``seconds`` at 12 frames a second
    (the three sensors in turn); ``things`` are points (x, y, z) on the floor that a
    sensor with one in its view locates (kind ``object``) in its bottom-row zone nearest
    in azimuth. Returns the commands and the poses."""
    x, y, th, t = 0.0, y0, 0.0, 0.0
    cmds, poses = [], []
    for i in range(int(seconds * 12)):
        m = MOUNTS[i % 3]
        c, s_ = math.cos(th), math.sin(th)
        sx, sy = x + c * m.position_m[0] - s_ * m.position_m[1], y + s_ * m.position_m[0] + c * m.position_m[1]
        zones, ranges = [], []
        for bx, by, bz in things:
            rx, ry = c * (bx - x) + s_ * (by - y), -s_ * (bx - x) + c * (by - y)  # robot frame
            if not m.view().contains(np.array([rx]), np.array([ry]), np.array([bz]))[0]:
                continue
            az = math.degrees(math.atan2(by - sy, bx - sx) - th)
            az = (az + 180.0) % 360.0 - 180.0
            bottom = np.argsort(m.zone_directions()[:, 2])[:3]
            zones.append(int(bottom[np.argmin(np.abs(m.zone_azimuths_deg()[bottom] - az))]))
            ranges.append(float(np.hypot(np.hypot(bx - sx, by - sy), m.position_m[2] - bz)))
        seen = bool(zones)
        loc = located_at(m, zones, ranges) if seen else ()
        cmd = policy.step(det(m.name, t, seen, HOT if seen else None, loc), pose=(x, y, th))
        cmds.append(cmd)
        poses.append((x, y, th))
        dt = 1.0 / 12.0
        x += cmd.v_mps * dt * math.cos(th + 0.5 * cmd.omega_radps * dt)
        y += cmd.v_mps * dt * math.sin(th + 0.5 * cmd.omega_radps * dt)
        th += cmd.omega_radps * dt
        t += dt
    return cmds, poses


@pytest.mark.parametrize("lateral_m", [-0.05, 0.0, 0.05])
def test_a_ball_in_the_path_with_room_beside_is_steered_round(lateral_m):
    """A ball 0.8 m ahead, nothing else: the robot steers round it without stopping or
    turning in place, its footprint never within the stop margin of it, and goes on past
    it (steering back toward its heading)."""
    ball = (0.8, lateral_m, 0.03)
    cmds, poses = _drive_among(Policy(MOUNTS, CFG, cruise_mps=0.15), [ball], 12.0)
    assert any(c.reason.startswith("steering") for c in cmds)
    assert all(c.state == "driving" and c.v_mps > 0 for c in cmds), [
        c.reason for c in cmds if c.state != "driving"
    ]
    d = min(math.hypot(px - ball[0], py - ball[1]) for px, py, _ in poses)
    assert d > CFG.robot_radius_m + CFG.stop_margin_m
    assert poses[-1][0] > ball[0] + 0.5  # past it
    assert abs(poses[-1][2]) < math.radians(30)  # and back toward its heading


def test_a_row_of_objects_across_the_path_is_not_steered_through():
    """Balls every 0.15 m across the path from y = -0.9 to 0.9 (no gap the footprint
    fits through): no arc is clear, the robot stops and turns in place before them."""
    row = [(0.7, float(y), 0.03) for y in np.arange(-0.9, 0.91, 0.15)]
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    cmds, poses = _drive_among(p, row, 8.0)
    for px, py, _ in poses:
        gap = min(math.hypot(px - bx, py - by) for bx, by, _ in row)
        assert gap > CFG.robot_radius_m + CFG.stop_margin_m
    assert any(c.state == "avoiding" for c in cmds)
    assert max(px for px, _, _ in poses) < 0.7 - CFG.robot_radius_m  # never through it


def test_an_object_that_leaves_the_view_as_the_robot_turns_is_remembered():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    loc = located_at(MOUNTS[1], [3], [0.09])
    zp = np.where(np.arange(9) == 3, 0.99, 0.0)
    for t in (0.0, 0.1, 0.2, 0.25):  # the first blocks; the next three report the spot
        p.step(det("centre", t, True, zp, loc), pose=(0.0, 0.0, 0.0))
    # turned 40 deg: out of the centre sensor's view, still in the map (robot frame)
    for t in (0.5, 0.75, 1.0):
        for s in ("right", "centre", "left"):
            p.step(det(s, t, False, None), pose=(0.0, 0.0, math.radians(40)))
    _, y, kinds, _ = p.map.in_robot_frame(p.pose, 1.0)
    assert set(kinds) == {"object"} and float(np.min(y)) < -0.1
    # out of every view it cannot be seen again: kept past map_object_s (the spot was
    # reported by three frames: a false deviation seldom is) ...
    t = 0.3 + CFG.map_object_s
    p.step(det("centre", t, False, None), pose=(0.0, 0.0, 0.7))
    assert set(p.map.in_robot_frame(p.pose, t)[2]) == {"object"}
    # ... up to map_unseen_s
    t = 0.3 + CFG.map_unseen_s
    c = p.step(det("centre", t, False, None), pose=(0.0, 0.0, 0.7))
    assert p.map.in_robot_frame(p.pose, t)[2] == [] and c.v_mps > 0


def test_an_object_a_sensor_looks_at_and_no_longer_reports_is_forgotten_after_its_time():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    loc = located_at(MOUNTS[1], [4], [0.3])
    for t in (0.0, 0.25):
        p.step(det("centre", t, True, HOT, loc), pose=(0.0, 0.0, 0.0))
    t = 0.25 + CFG.map_object_s - 0.1
    p.step(det("centre", t, False, None), pose=(0.0, 0.0, 0.0))
    assert p.map.in_robot_frame(p.pose, t)[2] == ["object"]
    # the centre sensor looks straight at it: gone once its time is up
    t = 0.25 + CFG.map_object_s + 0.1
    p.step(det("centre", t, False, None), pose=(0.0, 0.0, 0.0))
    assert p.map.in_robot_frame(p.pose, t)[2] == []


def test_cliffs_are_remembered_longer_than_objects():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    cliff = located_at(MOUNTS[1], [4], [0.34], kind=MISSING)
    for t in (0.0, 0.25):
        p.step(det("centre", t, True, HOT, cliff), pose=(0.0, 0.0, 0.0))
    t = 0.25 + CFG.map_object_s + 1.0
    p.step(det("left", t, False, None), pose=(0.0, 0.0, 0.0))
    # the blocking frame's edge and the one before it (the lead), both still there
    kinds = p.map.in_robot_frame(p.pose, t)[2]
    assert kinds and set(kinds) == {"missing"}


def test_the_turn_goes_to_the_freer_side_of_the_map():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    # the left sensor saw a lot ahead-left (out of the lanes), then a ball dead ahead
    wall = ranges_to_line(MOUNTS[2], 0.5)
    for t in (0.0, 0.25):
        p.step(det("left", t, True, HOT, located_at(MOUNTS[2], list(wall), list(wall.values()))))
    ahead = located_at(MOUNTS[1], [4], [0.09])
    c = [p.step(det("centre", t, True, HOT, ahead)) for t in (0.3, 0.55)][-1]
    assert c.v_mps == 0.0 and c.omega_radps < 0  # right, away from the remembered wall


def test_in_place_turns_are_bounded_then_it_backs_off():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    ahead = located_at(MOUNTS[1], [3, 4, 5], [0.09] * 3)
    cmds = []
    t = 0.0
    while t < CFG.max_turn_s + CFG.backoff_s + 1.0:
        cmds.append(p.step(det("centre", t, True, HOT, ahead), pose=(0.0, 0.0, 0.0)))
        t += 0.25
    turning = [c for c in cmds if c.v_mps == 0.0 and c.omega_radps != 0.0]
    back = [c for c in cmds if c.v_mps < 0]
    assert turning and back and "boxed" in back[0].reason
    first_back = next(i for i, c in enumerate(cmds) if c.v_mps < 0)
    assert first_back * 0.25 <= CFG.max_turn_s + 0.25 + 1e-9
    assert cmds[-1].omega_radps != 0.0  # after backing off: turning again


def test_an_unlocated_deviation_is_put_where_its_zone_meets_the_floor():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    zp = np.zeros(9)
    zp[4] = 0.99
    for t in (0.0, 0.25):
        p.step(det("centre", t, True, zp))
    x, y, kinds, _ = p.map.in_robot_frame(p.pose, 0.25)
    m = MOUNTS[1]
    want = m.zone_points(np.array([m.floor_ranges_m()[4]]), np.array([4]))[0]
    assert kinds == ["unknown"] and x[0] == pytest.approx(want[0], abs=0.02)
    assert abs(y[0]) < 0.02 and want[2] == pytest.approx(0.0, abs=1e-9)


def test_zone_columns_follow_the_roll():
    """The same physical scene (something near on the robot's left, in the path) seen by
    a centre sensor mounted with different rolls lands in different zone indices, and
    the policy turns right every time."""
    for roll in (0.0, -90.0, 90.0, 180.0):
        m = [Mount("centre", (0.16, 0.0, 0.1), 0.0, 17.1, roll, 0.5)]
        p = Policy(m, PolicyConfig(side_deg=5.0, decision="k_of_n"), cruise_mps=0.15)
        az = zone_centres_deg(roll)[:, 0]
        left = np.flatnonzero(az > 5.0)
        zp = np.where(az > 5.0, 0.99, 0.0)
        loc = located_at(m[0], left, [0.09] * len(left))
        c = [p.step(det("centre", t, True, zp, loc)) for t in (0.0, 0.25)][-1]
        assert c.omega_radps < 0, roll
        assert set(p.blocked_sectors()) == {LEFT}


def test_the_blocker_is_one_factory_method():
    class Always:
        blocked = True

        def update(self, det):
            self.last = det

    class P(Policy):
        def _make_blocker(self, name):
            return Always()

    p = P(MOUNTS, CFG, cruise_mps=0.15)
    c = p.step(det("centre", 0.0, False, None, located_at(MOUNTS[1], [4], [0.09])))
    assert c.state == "avoiding" and p.is_blocked("centre")


def test_without_a_pose_the_policy_integrates_its_own_commands():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    for k in range(9):
        p.step(det("centre", 0.5 * k, False, None))
    assert p.pose[0] == pytest.approx(0.15 * 4.0) and p.pose[1] == pytest.approx(0.0)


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
            st.lists(st.tuples(st.integers(0, 8), st.floats(0.02, 0.5)), max_size=4),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_never_drives_forward_into_what_is_in_the_stop_lane(frames):
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    for i, (s, dev, zp, locs) in enumerate(frames):
        loc = tuple(Located(z, OBJECT, r, 0.01, 30.0, 9.0) for z, r in dict(locs).items())
        c = p.step(det(s, i * 0.1, dev, zp, loc))
        gaps, _ = p.lanes(i * 0.1)
        if gaps.size and gaps.min() < CFG.stop_gap_m:
            assert c.v_mps <= 0.0
        assert abs(c.v_mps) <= 0.15 + 1e-12


def test_the_policy_is_deterministic():
    rng = np.random.default_rng(3)
    seq = []
    for _ in range(200):
        z = rng.integers(0, 9, 3)
        loc = tuple(
            Located(int(k), OBJECT, float(rng.uniform(0.05, 0.5)), 0.01, 30.0, 9.0) for k in set(z)
        )
        seq.append(
            (
                str(rng.choice(["right", "centre", "left"])),
                bool(rng.random() < 0.3),
                rng.random(9),
                loc,
            )
        )

    def run():
        p = Policy(MOUNTS, CFG, cruise_mps=0.15)
        return [p.step(det(s, i / 12.0, d, zp, loc)) for i, (s, d, zp, loc) in enumerate(seq)]

    a, b = run(), run()
    assert a == b
    assert {c.state for c in a} == {"driving", "avoiding"}


def test_once_past_an_obstacle_the_robot_steers_back_to_its_heading():
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    c = p.step(det("centre", 0.0, False, None), pose=(0.0, 0.0, 0.0))
    assert c.omega_radps == 0.0
    # an avoidance left it 40 deg to the left; with the lanes clear it turns back right,
    # gently, while driving
    p._turn_since = 0.5
    c = p.step(det("centre", 1.0, False, None), pose=(0.3, 0.0, math.radians(40)))
    assert c.state == "driving" and c.v_mps > 0
    assert -CFG.heading_radps - 1e-12 <= c.omega_radps < 0
    # one that left it 120 deg away gives that heading up: it drives straight on
    p._turn_since = 1.5
    c = p.step(det("centre", 2.0, False, None), pose=(0.3, 0.0, math.radians(120)))
    assert c.omega_radps == 0.0 and c.v_mps > 0


def test_boxed_in_it_does_not_back_into_what_it_saw_before_it_turned():
    """A cliff seen while facing the other way is behind the robot now: boxed in by a
    wall ahead, it keeps turning instead of backing off into the remembered edge."""
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    cliff = located_at(MOUNTS[1], [3, 4, 5], [0.12] * 3, kind=MISSING)
    for t in (0.0, 0.25):
        p.step(det("centre", t, True, HOT, cliff), pose=(0.0, 0.0, math.pi))
    x, _, kinds, _ = p.map.in_robot_frame((0.0, 0.0, 0.0), 0.5)
    assert set(kinds) == {"missing"} and float(np.max(x)) < -0.17  # behind, facing 0
    ahead = located_at(MOUNTS[1], [3, 4, 5], [0.09] * 3)
    cmds, t = [], 0.5
    while t < 0.5 + CFG.max_turn_s + CFG.backoff_s + 1.0:
        cmds.append(p.step(det("centre", t, True, HOT, ahead), pose=(0.0, 0.0, 0.0)))
        t += 0.25
    assert not [c for c in cmds if c.v_mps < 0], [c.reason for c in cmds if c.v_mps < 0]
    assert all(c.v_mps == 0.0 and c.omega_radps != 0.0 for c in cmds[1:])


def test_boxed_in_front_and_behind_it_stops_after_a_whole_turn():
    """The floor-changes benchmark's seed 0 at 256 rays: at a corner of four floors every
    way deviated, the lane behind held what it saw before it turned, and it turned in
    place for 213 s. Now, after a whole turn at ``turn_radps`` that has not freed the
    path, it stops (and says so) until the path clears; before that it turns."""
    from robot_app.local_map import MapPoint

    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    ahead = located_at(MOUNTS[1], [3, 4, 5], [0.09] * 3)
    whole = 2 * math.pi / CFG.turn_radps
    assert whole > CFG.max_turn_s
    cmds, t = [], 0.5
    while t < 0.5 + whole + 1.0:
        # an edge behind, remembered (as if seen again now and then while turning)
        p.map.points = [q for q in p.map.points if q.kind != MISSING]
        p.map.points.append(MapPoint(-0.25, 0.0, MISSING, t_s=t, seen=2))
        cmds.append((t, p.step(det("centre", t, True, HOT, ahead), pose=(0.0, 0.0, 0.0))))
        t += 0.25
    start = next(t for t, c in cmds if c.omega_radps != 0.0)  # blocked: the turn starts
    turning = [c for t, c in cmds if start <= t < start + whole - 1e-9]
    stopped = [c for t, c in cmds if t >= start + whole + 1e-9]
    assert turning and all(c.v_mps == 0.0 and c.omega_radps != 0.0 for c in turning)
    assert stopped and all(c.v_mps == 0.0 and c.omega_radps == 0.0 for c in stopped)
    assert all(c.state == "avoiding" and "boxed in" in c.reason for c in stopped)
    p.map.points = []  # the path clears: it drives on
    c = p.step(det("centre", t, False), pose=(0.0, 0.0, 0.0))
    assert c.state == "driving" and c.v_mps > 0


def test_only_a_spot_reported_by_several_frames_counts_as_kept_in_the_path():
    """``kept_in_path`` (what floor learning refuses for): a spot in the stop lane that
    ``CONFIRMED`` (two) frames reported, not a glimpse. A zone marked with no range read
    (``unknown``) is put where its ray meets the floor, the same place in every frame:
    such reports never confirm each other."""
    from robot_app.local_map import CONFIRMED

    assert CONFIRMED == 2
    zp = np.zeros(9)
    zp[4] = 0.99
    for located, args in ((True, (HOT, located_at(MOUNTS[1], [4], [0.3]))), (False, (zp,))):
        p = Policy(MOUNTS, CFG, cruise_mps=0.15)
        kept, reports = [], []
        for i in range(6):
            p.step(det("centre", 0.1 * i, True, *args), pose=(0.0, 0.0, 0.0))
            reports.append(max((q.seen for q in p.map.points), default=0))
            kept.append((p.kept_in_path(0.1 * i), p.kept_in_path(0.1 * i, located=True)))
        first = next(i for i, r in enumerate(reports) if r)  # once the sensor is blocked
        if located:
            # the frames of the block (the one before it, mapped with it) confirm each other
            assert reports[first] == 2 and kept[first] == (True, True)
        else:
            assert set(reports[first:]) == {1} and set(kept) == {(False, False)}
    # a glimpse: one report of a located spot in the path is not kept
    from robot_app.local_map import MapPoint

    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    p.map.points = [MapPoint(0.3, 0.0, OBJECT, t_s=0.0, seen=1)]
    assert p.lanes(0.0)[0].size == 1
    assert not p.kept_in_path(0.0) and not p.kept_in_path(0.0, located=True)
    p.map.points = [MapPoint(0.3, 0.0, OBJECT, t_s=0.0, seen=CONFIRMED)]
    assert p.kept_in_path(0.0, located=True)


def test_steering_slows_for_what_is_beside_the_path_too():
    """A ball ahead in the path and one in the slow lane beside: steering round the first
    is no reason to pass the second faster than ``beside_mps``."""
    p = Policy(MOUNTS, CFG, cruise_mps=0.2)
    ahead = located_at(MOUNTS[1], [4], [0.35])
    side = ranges_to_line(MOUNTS[0], -0.26)
    beside = located_at(MOUNTS[0], list(side), list(side.values()))
    for t in (0.0, 0.1):
        p.step(det("right", t, True, HOT, beside), pose=(0.0, 0.0, 0.0))
    cs = [p.step(det("centre", t, True, HOT, ahead), pose=(0.0, 0.0, 0.0)) for t in (0.2, 0.3)]
    gaps, n_beside = p.lanes(0.3)
    assert gaps.size and n_beside
    assert cs[-1].v_mps <= CFG.beside_mps + 1e-12, cs[-1]


def test_beside_the_centre_line_a_point_counts_up_to_lateral_m_nearer_it():
    """The corridor's cap (seed 0): mapped at (0.18, 0.16) in the robot frame, 4 cm wide
    of where it was. The stop lane's gap is taken with the footprint's edge at
    ``|y| - LATERAL_M``: 0.07 m here (a stop), not the 0.12 m of the point's own place;
    on the centre line and at the lane's edge nothing changes."""
    from robot_app.local_map import MapPoint
    from robot_app.policy import LATERAL_M

    r = CFG.robot_radius_m
    p = Policy(MOUNTS, CFG, cruise_mps=0.2)
    for y, want in ((0.16, 0.18 - math.sqrt(r * r - (0.16 - LATERAL_M) ** 2)), (0.0, 0.18 - r)):
        p.map.points = [MapPoint(0.18, y, OBJECT, t_s=0.0)]
        gaps, _ = p.lanes(0.0)
        assert gaps.size == 1 and gaps[0] == pytest.approx(want, abs=1e-12)
    p.map.points = [MapPoint(0.18, 0.16, OBJECT, t_s=0.0)]
    # under the stop gap (the robot stops and turns), where the point's own place is not
    assert p.lanes(0.0)[0][0] < CFG.stop_gap_m < 0.18 - math.sqrt(r * r - 0.16**2)


def test_a_released_sensor_takes_its_guesses_of_unknown_range_with_it():
    """A sensor blocked by frames that deviate with no range read puts its marked zones
    where their rays meet the floor (``unknown``); once its clear frames release it,
    those guesses go, while what another sensor located stays (the range was read)."""
    zp = np.zeros(9)
    zp[4] = 0.99
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    pose = (0.0, 0.0, 0.0)
    ball = located_at(MOUNTS[0], [4], [0.3])
    t = 0.0
    for _ in range(CFG.enter_k):
        p.step(det("centre", t, True, zp), pose=pose)
        p.step(det("right", t + 0.01, True, HOT, ball), pose=pose)
        t += 0.1
    assert p.is_blocked("centre") and p.is_blocked("right")
    kinds = {(q.sensor, q.kind) for q in p.map.points}
    assert kinds == {("centre", "unknown"), ("right", "object")}
    for _ in range(CFG.clear_m):
        p.step(det("centre", t), pose=pose)
        t += 0.1
    assert not p.is_blocked("centre")
    assert {(q.sensor, q.kind) for q in p.map.points} == {("right", "object")}


@pytest.mark.parametrize("omega", [0.8, -0.8])
def test_a_frame_seen_while_turning_is_placed_from_the_middle_of_its_integration(omega):
    """A frame integrates over ``frame_middle_s`` * 2 before its stamp: what a turning
    robot's sensor saw is placed with its heading then, back by half the turn of the
    frame (11 deg at 0.8 rad/s over 230 ms), not with the heading at the stamp."""
    p = Policy(MOUNTS, CFG, cruise_mps=0.15)
    p._last_cmd = dataclasses.replace(p._last_cmd, v_mps=0.0, omega_radps=omega)
    loc = located_at(MOUNTS[1], [4], [0.4])
    zp = np.where(np.arange(9) == 4, 0.99, 0.0)
    for t in (0.0, 0.1):  # the second blocks and maps the lead frame and itself
        p.step(det("centre", t, True, zp, loc), pose=(0.0, 0.0, 0.0))
        p._last_cmd = dataclasses.replace(p._last_cmd, v_mps=0.0, omega_radps=omega)
    pts = [q for q in p.map.points if q.kind == OBJECT]
    assert pts
    back = -omega * CFG.frame_middle_s
    want = MOUNTS[1].zone_points(np.array([0.4]), np.array([4]))[0]
    wx = math.cos(back) * want[0] - math.sin(back) * want[1]
    wy = math.sin(back) * want[0] + math.cos(back) * want[1]
    for q in pts:  # odometry frame: the robot stood at the origin facing +x at the stamp
        assert abs(q.x_m - wx) < 1e-9 and abs(q.y_m - wy) < 1e-9, (q, wx, wy)
    assert abs(wy) > 0.015  # 4 cm at 0.4 m: a different place from the stamp's
    # driving straight, the points are placed from the stamp's pose
    still = Policy(MOUNTS, CFG, cruise_mps=0.15)
    for t in (0.0, 0.1):
        still._last_cmd = dataclasses.replace(still._last_cmd, v_mps=0.15, omega_radps=0.0)
        still.step(det("centre", t, True, zp, loc), pose=(0.0, 0.0, 0.0))
    assert still.map.points
    for q in still.map.points:
        assert abs(q.x_m - want[0]) < 1e-9 and abs(q.y_m - want[1]) < 1e-9


def test_unlocated_stops_off_a_deviation_with_nothing_located_slows_a_sensor_that_locates():
    """The centre sensor's bottom zones deviate frame after frame and nothing is located
    (the floor looks otherwise, nothing stands out of it): with ``unlocated_stops`` off,
    from a sensor with a floor template the robot slows and drives on; from one without
    (a loaded model), or with ``unlocated_stops`` on, it stops and turns as
    for a located deviation."""
    slow_cfg = dataclasses.replace(CFG, unlocated_stops=False)
    zp = np.zeros(9)
    zp[[6, 7, 8]] = 0.99

    def run(cfg, locates):
        p = Policy(MOUNTS, cfg, cruise_mps=0.15)
        return [
            p.step(det("centre", 0.1 * i, True, zp), pose=(0.015 * i, 0.0, 0.0), locates=locates)
            for i in range(12)
        ]

    slowed = run(slow_cfg, True)
    assert all(c.state == "driving" and c.omega_radps == 0.0 for c in slowed), slowed
    assert all(0.0 < c.v_mps <= CFG.beside_mps for c in slowed[2:]), slowed
    assert slowed[0].v_mps == 0.15  # not blocked yet
    assert not CFG.unlocated_stops  # the default
    stop_cfg = dataclasses.replace(CFG, unlocated_stops=True)
    for cmds in (run(slow_cfg, False), run(stop_cfg, True)):
        assert any(c.state == "avoiding" and c.v_mps == 0.0 for c in cmds), cmds


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_beside_a_wall_it_steers_back_to_its_heading_only_away_from_the_wall(side):
    """An avoidance left the robot 36 deg left of its heading, a wall beside its path (the
    slow lane): it steers back (right) when the wall is on its left, along an arc clear of
    it; with the wall on its right that arc would sweep into it, so it drives straight.
    ``steer_home_beside`` off: straight either way (the old rule)."""
    from robot_app.local_map import MapPoint

    th = math.radians(36)
    for home_beside in (True, False):
        cfg = dataclasses.replace(CFG, steer_home_beside=home_beside)
        p = Policy(MOUNTS, cfg, cruise_mps=0.15)
        p.step(det("centre", 0.0, False, None), pose=(0.0, 0.0, 0.0))
        assert p._heading == 0.0
        # it drove the last 0.15 m at th: its views have held the floor beside the arcs
        for i, d in enumerate(np.linspace(-0.15, 0.0, 9)[:-1]):
            pose = (d * math.cos(th), d * math.sin(th), th)
            p.step(det(("right", "centre", "left")[i % 3], 0.3 + i / 12, False, None), pose=pose)
        for xr in np.linspace(0.0, 0.4, 9):  # the wall, robot frame, beside the path
            yr = side * 0.25
            p.map.points.append(
                MapPoint(xr * math.cos(th) - yr * math.sin(th), xr * math.sin(th) + yr * math.cos(th),
                         OBJECT, t_s=1.0, seen=2)
            )
        c = p.step(det("centre", 1.0, False, None), pose=(0.0, 0.0, th))
        assert c.state == "driving" and c.v_mps == pytest.approx(CFG.beside_mps)
        if home_beside and side > 0:
            assert -CFG.heading_radps - 1e-12 <= c.omega_radps < 0, c
            assert c.reason.endswith("back toward the heading")
        else:
            assert c.omega_radps == 0.0, (home_beside, side, c)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_an_arc_sweeps_beside_the_path_only_floor_the_views_have_held(side):
    """A spot in the path 0.45 m ahead, a little to one side; the arc round it on the
    other side sweeps the footprint beside the stop lane, out of every view from where
    the robot stands. Having just turned there (its views have held only what they see
    from here) it does not take that arc (it approaches, straight); having driven the last 0.2 m straight (its
    views held that floor on the way) it does. With ``arc_seen_s`` 0 it takes it either
    way (the old rule)."""
    from robot_app.local_map import MapPoint

    def first_command(arc_seen_s, drove):
        p = Policy(MOUNTS, dataclasses.replace(CFG, arc_seen_s=arc_seen_s), cruise_mps=0.15)
        poses = [(d, 0.0, 0.0) for d in np.linspace(-0.2, 0.0, 10)] if drove else [(0.0, 0.0, 0.0)] * 10
        for i, pose in enumerate(poses[:-1]):
            p.step(det(("right", "centre", "left")[i % 3], i / 12, False, None), pose=pose)
        p.map.points.append(MapPoint(0.45, side * 0.05, OBJECT, t_s=0.7, seen=2))
        return p.step(det("centre", 0.75, False, None), pose=poses[-1])

    away = "right" if side > 0 else "left"
    for arc_seen_s, drove, steers in ((5.0, False, False), (5.0, True, True), (0.0, False, True)):
        c = first_command(arc_seen_s, drove)
        assert c.reason.startswith(f"steering {away} around") == steers, (arc_seen_s, drove, c)
        if not steers:
            assert c.omega_radps == 0.0 and c.reason.startswith("approaching")  # slows on


def test_a_point_that_only_slows_the_robot_does_not_choose_its_turn():
    """The corridor's glove, seed 8: located points at the right edge of the stop lane
    0.2 m ahead, and a guess of unknown range (a locating sensor's zone with nothing
    located) just right of centre; the preferred heading is 31 deg to the right. With
    ``unlocated_stops`` off the guess only slows the robot, so the turn that frees the
    path is the short one left (20 deg), away from the glove; counted as an obstacle (on) it
    needed 70 deg left against 90 right, and the robot turned right, into the glove (then, more than 90 deg
    off its heading, it took the way back)."""
    from robot_app.local_map import UNKNOWN, MapPoint

    th = math.radians(31)
    turns = {}
    for stops in (False, True):
        p = Policy(MOUNTS, dataclasses.replace(CFG, unlocated_stops=stops), cruise_mps=0.15)
        p.step(det("centre", 0.0, False, None), pose=(0.0, 0.0, 0.0), locates=True)
        pts = [(0.2, y, OBJECT) for y in (-0.2, -0.19, -0.18, -0.17, -0.16, -0.14)] + [(0.21, -0.03, UNKNOWN)]
        for xr, yr, kind in pts:
            p.map.points.append(MapPoint(
                xr * math.cos(th) - yr * math.sin(th), xr * math.sin(th) + yr * math.cos(th),
                kind, sensor="centre", t_s=1.0, seen=2,
            ))
        c = p.step(det("centre", 1.0, False, None), pose=(0.0, 0.0, th), locates=True)
        assert c.state == "avoiding" and c.v_mps == 0.0, c
        turns[stops] = c.omega_radps
    assert turns[False] > 0 > turns[True], turns


@pytest.mark.parametrize("seed", range(5))
def test_steering_picks_the_arc_the_plain_loop_over_the_arcs_picks(seed):
    """``_steer_around`` tests every arc's points at once and the views' floor in the
    order of cost; on random maps (with and without the seen-floor test) it picks what a
    plain loop picks: every arc in turn, the point test by distances to each centre, the
    cheapest clear one, the first tried on a tie."""
    from robot_app import policy as pol
    from robot_app.local_map import MapPoint

    rng = np.random.default_rng(seed)
    kmax = pol.STEER_MAX_TURN_RAD / pol.STEER_HORIZON_M
    length = np.linspace(0.0, pol.STEER_HORIZON_M, 19)[1:]
    picked = 0
    for trial in range(40):
        arc_seen_s = (0.0, 5.0)[trial % 2]
        p = Policy(MOUNTS, dataclasses.replace(CFG, arc_seen_s=arc_seen_s), cruise_mps=0.15)
        for i, d in enumerate(np.linspace(-0.2, 0.0, 10)):
            p.step(det(("right", "centre", "left")[i % 3], i / 12, False, None), pose=(d, 0.0, 0.0))
        n = int(rng.integers(1, 12))
        for x, y in zip(rng.uniform(0.1, 0.9, n), rng.uniform(-0.6, 0.6, n), strict=True):
            kind = MISSING if rng.random() < 0.3 else OBJECT
            p.map.points.append(MapPoint(float(x), float(y), kind, t_s=0.7, seen=2))
        p._heading = float(rng.uniform(-1.0, 1.0))
        now = 0.75
        test = p._arc_clear(now)
        x, y, kinds = p._hard(now)
        clear = p.cfg.robot_radius_m + p.cfg.stop_margin_m + pol.STEER_MARGIN_M + np.where(
            np.array(kinds) == MISSING, p.cfg.missing_margin_m, 0.0
        )
        need = np.minimum(clear, np.hypot(x, y) - 1e-3)
        best = None
        for k in np.linspace(kmax / pol.STEER_ARCS, kmax, pol.STEER_ARCS):
            for sign in (1.0, -1.0):
                kk = sign * k
                cx, cy = np.sin(kk * length) / kk, (1.0 - np.cos(kk * length)) / kk
                dist = np.hypot(x[:, None] - cx[None, :], y[:, None] - cy[None, :]).min(axis=1)
                if np.any(dist < need) or not test.seen(cx, cy):
                    continue
                assert test(kk)  # the one-arc test agrees
                cost = k / kmax + p.cfg.heading_weight * p._off_heading(kk * pol.STEER_HORIZON_M)
                if best is None or cost < best[0]:
                    best = (cost, kk)
        got = p._steer_around(now, 0.1)
        want = None if best is None else (0.1 * best[1], "left" if best[1] > 0 else "right")
        assert got == want, (trial, got, want)
        picked += want is not None
    assert 5 <= picked <= 35  # both outcomes were exercised


@pytest.mark.parametrize("seed", range(3))
def test_the_arc_test_decides_points_at_their_need_as_hypot_does(seed):
    """Points placed a hair (1e-17 to 1e-8 m, either way) from an arc's centre at their
    need: the arc test (squared distances, np.hypot near the need) says of every steering
    arc what np.hypot of the offsets says."""
    from robot_app import policy as pol

    rng = np.random.default_rng(seed)
    for _ in range(200):
        n = int(rng.integers(1, 6))
        arc = rng.integers(pol._STEER_KK.size, size=n)
        centre = rng.integers(pol._ARC_LENGTH.size, size=n)
        need = rng.uniform(0.2, 0.3, n)
        ang = rng.uniform(0, 2 * np.pi, n)
        off = need + rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-17, -8, n)
        x = pol._STEER_CX[arc, centre] + off * np.cos(ang)
        y = pol._STEER_CY[arc, centre] + off * np.sin(ang)
        test = pol._ArcTest(x, y, need, None, None)
        got = test.points_clear_steering()
        d = np.hypot(x[:, None, None] - pol._STEER_CX[None], y[:, None, None] - pol._STEER_CY[None])
        want = ~np.any(d.min(axis=2) < need[:, None], axis=0)
        assert np.array_equal(got, want)


def test_the_reason_for_a_point_behind_the_front_edge_does_not_say_it_is_ahead():
    # a point the map keeps in the lane behind the front edge (or a missing return just
    # ahead, counted missing_margin_m nearer) has a gap below zero: "in the path -0.29 m
    # ahead" was the text before
    assert in_path(0.31) == "in the path 0.31 m ahead"
    assert in_path(0.0) == "in the path 0.00 m ahead"
    assert in_path(-0.004) == "in the path 0.00 m ahead"  # not "-0.00"
    assert in_path(-0.29) == "in the path 0.29 m behind the front edge"
