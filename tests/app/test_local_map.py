"""The local map under odometry: points stay put in the world as the robot moves and
turns, drop when their sensor looks there again, and are forgotten in time."""

import math

import numpy as np
import pytest

from robot_app.local_map import LocalMap, MapPoint, View, to_odom, to_robot


def test_to_robot_undoes_to_odom():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = tuple(rng.uniform(-3, 3, 2)) + (float(rng.uniform(-math.pi, math.pi)),)
        x, y = rng.uniform(-1, 1, 2)
        ox, oy = to_odom(pose, x, y)
        rx, ry = to_robot(pose, np.array([ox]), np.array([oy]))
        assert rx[0] == pytest.approx(x, abs=1e-12) and ry[0] == pytest.approx(y, abs=1e-12)


def test_a_point_ahead_moves_back_as_the_robot_drives_and_sideways_as_it_turns():
    m = LocalMap(object_s=10.0)
    m.observe(0.0, (1.0, 2.0, math.pi / 2), [MapPoint(0.5, 0.0, "object")])
    x, y, kinds, age = m.in_robot_frame((1.0, 2.3, math.pi / 2), 1.0)  # 0.3 m on
    assert x[0] == pytest.approx(0.2, abs=1e-12) and y[0] == pytest.approx(0.0, abs=1e-12)
    assert kinds == ["object"] and age[0] == pytest.approx(1.0)
    x, y, _, _ = m.in_robot_frame((1.0, 2.0, math.pi), 1.0)  # turned 90 deg left
    assert x[0] == pytest.approx(0.0, abs=1e-12) and y[0] == pytest.approx(-0.5, abs=1e-12)


def test_objects_are_forgotten_before_missing_returns():
    m = LocalMap(object_s=3.0, missing_s=8.0)
    pose = (0.0, 0.0, 0.0)
    m.observe(0.0, pose, [MapPoint(0.4, 0.1, "object"), MapPoint(0.4, -0.1, "missing")])
    assert len(m.in_robot_frame(pose, 2.9)[2]) == 2
    assert m.in_robot_frame(pose, 3.1)[2] == ["missing"]
    assert m.in_robot_frame(pose, 8.1)[2] == []
    m.observe(8.2, pose, [])
    assert m.points == []


def test_a_sensor_looking_there_again_clears_what_it_no_longer_sees():
    view = View((0.16, 0.0), 0.0, 16.8, 0.18, 0.49)
    m = LocalMap(object_s=10.0)
    pose = (0.0, 0.0, 0.0)
    m.observe(0.0, pose, [MapPoint(0.5, 0.0, "object"), MapPoint(0.3, 0.4, "object")], view)
    # after a turn of 90 deg right, the first point is to the left, out of view: kept
    m.observe(1.0, (0.0, 0.0, -math.pi / 2), [], view)
    assert len(m.points) == 2
    # back facing it, clear frames: the point in view goes, the one beside stays
    m.observe(2.0, pose, [], view)
    assert [(p.x_m, p.y_m) for p in m.points] == [(0.3, 0.4)]
    # too near to be seen (under the view): kept
    m.observe(3.0, pose, [MapPoint(0.2, 0.0, "object")], view)
    m.observe(3.5, pose, [], view)
    assert sorted(p.x_m for p in m.points) == [0.2, 0.3]


def test_past_its_time_a_point_goes_except_a_confirmed_spot_near_the_robot():
    """A spot reported twice and within ``near_m`` is kept up to ``unseen_s`` whether a
    sensor's view holds it or not (in view, a small object at the detection limit is
    missed in some frames); farther out, and without a pose, the times hold."""
    view = View((0.16, 0.0), 0.0, 16.8, 0.18, 0.49)
    m = LocalMap(object_s=3.0, missing_s=8.0, unseen_s=20.0, near_m=0.35)
    pose = (0.0, 0.0, 0.0)
    near = MapPoint(0.17, 0.0, "object")  # under the near edge of the view
    in_view = MapPoint(0.345, 0.0, "object")  # in the view, near the robot
    ahead = MapPoint(0.40, 0.0, "object")  # in it, farther than near_m
    cliff = MapPoint(0.40, 0.05, "missing")
    assert not view.contains(np.array([0.17]), np.array([0.0]))[0]
    assert view.contains(np.array([0.345]), np.array([0.0]))[0]
    for t in (-0.1, 0.0):  # two frames report the same spots
        m.observe(t, pose, [near, in_view, ahead, cliff])
    m.points = m.points[-4:]  # the last report of each
    assert [p.seen for p in m.points] == [2, 2, 2, 2]
    m.forget(3.5, pose)
    assert sorted((p.x_m, p.kind) for p in m.points) == [
        (0.17, "object"), (0.345, "object"), (0.4, "missing")
    ]
    m.forget(8.5, pose)
    assert sorted(p.x_m for p in m.points) == [0.17, 0.345]
    assert m.in_robot_frame(pose, 19.9)[2] == ["object", "object"]
    m.forget(20.0, pose)
    assert m.points == []
    # without a pose the times hold everywhere, as before
    m.observe(0.0, pose, [near])
    m.observe(0.1, pose, [near])
    m.forget(3.5)
    assert m.points == []


def test_a_point_under_the_robot_is_dropped():
    m = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4, body_m=0.14)
    m.observe(0.0, (0.0, 0.0, 0.0), [MapPoint(0.30, 0.0, "object"), MapPoint(0.30, 0.3, "object")])
    m.forget(0.5, (0.2, 0.0, 0.0))  # drove 0.2 m: the first is 0.1 m from the centre
    assert [(p.x_m, p.y_m) for p in m.points] == [(0.30, 0.3)]


def test_a_spot_reported_once_is_not_kept_near_the_robot():
    """A false deviation is seldom reported twice at one spot; kept, it held the robot
    turning beside nothing. CONFIRMED (two) reports within CONFIRM_M: kept."""
    from robot_app.local_map import CONFIRM_M, CONFIRMED

    pose = (0.0, 0.0, 0.0)
    once = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    once.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")])
    assert once.points[0].seen == 1
    once.forget(3.5, pose)
    assert once.points == []
    again = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    for k in range(CONFIRMED):  # reports that wander by less than CONFIRM_M
        again.observe(0.1 * k, pose, [MapPoint(0.17 + 0.4 * CONFIRM_M * k, 0.0, "object")])
    assert [p.seen for p in again.points] == list(range(1, CONFIRMED + 1))
    again.forget(3.5, pose)
    assert [p.seen for p in again.points] == [CONFIRMED]
    # two frames at the same instant (two sensors) do not confirm each other
    same = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    same.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")])
    same.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")])
    assert [p.seen for p in same.points] == [1, 1]


def test_reports_of_unknown_range_do_not_confirm_each_other():
    """A zone that deviates with no range read is mapped where its ray meets the floor:
    the same spot in every frame, real object or not. Two such reports stay unconfirmed
    (forgotten after ``object_s`` even near the robot); one beside a located report (an
    earlier return read from the histogram) confirms it."""
    pose = (0.0, 0.0, 0.0)
    m = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    for t in (0.0, 0.25, 0.5):
        m.observe(t, pose, [MapPoint(0.3, 0.0, "unknown")])
    assert [p.seen for p in m.points] == [1, 1, 1]
    m.forget(3.6, pose)
    assert m.points == []
    m.observe(4.0, pose, [MapPoint(0.3, 0.0, "object")])
    m.observe(4.25, pose, [MapPoint(0.31, 0.0, "unknown")])
    assert [p.seen for p in m.points] == [1, 2]
    m.forget(7.4, pose)
    assert [(p.kind, p.seen) for p in m.points] == [("unknown", 2)]


def test_a_full_map_drops_the_oldest_but_a_confirmed_spot_near_the_robot_last():
    """Over ``max_points`` the oldest points go, except confirmed spots near the robot,
    which go after every other: a chair leg beside the robot, out of every view, was
    dropped by the oldest-first cap while walls filled the map (default world, seed 2)."""
    m = LocalMap(object_s=30.0, unseen_s=60.0, near_m=0.35, max_points=10)
    pose = (0.0, 0.0, 0.0)
    leg = MapPoint(0.05, 0.25, "object")  # beside the robot
    once = MapPoint(0.0, -0.25, "object")  # near too, reported once
    for t in (0.0, 0.1):
        m.observe(t, pose, [leg])
    m.observe(0.2, pose, [once])
    for k in range(20):  # a wall ahead fills the map, one new point a frame
        m.observe(1.0 + 0.1 * k, pose, [MapPoint(0.5, 0.01 * k, "object")])
    assert len(m.points) == 10
    kept = [(p.x_m, p.y_m, p.seen) for p in m.points]
    assert (0.05, 0.25, 2) in kept  # the confirmed report of the leg
    assert not [p for p in m.points if p.y_m == -0.25]  # the single report went
    walls = [p for p in m.points if p.x_m == 0.5]
    assert len(walls) == 9 and min(p.t_s for p in walls) == pytest.approx(2.1)  # the newest
    assert [p.t_s for p in m.points] == sorted(p.t_s for p in m.points)  # order kept
    # far from the robot the same spot has no such place: it goes as the oldest
    m2 = LocalMap(object_s=30.0, unseen_s=60.0, near_m=0.35, max_points=10)
    far = MapPoint(0.6, 0.25, "object")
    for t in (0.0, 0.1):
        m2.observe(t, pose, [far])
    for k in range(20):
        m2.observe(1.0 + 0.1 * k, pose, [MapPoint(0.5, 0.01 * k, "object")])
    assert all(p.x_m == 0.5 for p in m2.points)
