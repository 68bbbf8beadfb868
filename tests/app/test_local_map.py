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


def test_past_its_time_a_point_goes_only_where_a_sensor_looks_and_at_unseen_s_anywhere():
    view = View((0.16, 0.0), 0.0, 16.8, 0.18, 0.49)
    m = LocalMap(object_s=3.0, missing_s=8.0, unseen_s=20.0, near_m=0.35)
    pose = (0.0, 0.0, 0.0)
    near = MapPoint(0.17, 0.0, "object")  # under the near edge of the view
    ahead = MapPoint(0.40, 0.0, "object")  # in it
    cliff = MapPoint(0.40, 0.05, "missing")
    for t in (-0.2, -0.1, 0.0):  # three frames report the same spots
        m.observe(t, pose, [near, ahead, cliff], looking=view)
    m.points = m.points[-3:]  # the last report of each
    m.forget(3.5, pose, view)
    assert sorted((p.x_m, p.kind) for p in m.points) == [(0.17, "object"), (0.4, "missing")]
    m.forget(8.5, pose, view)
    assert [p.x_m for p in m.points] == [0.17]
    assert m.in_robot_frame(pose, 19.9)[2] == ["object"]
    m.forget(20.0, pose, view)
    assert m.points == []
    # without a view the times hold everywhere, as before
    m.observe(0.0, pose, [near], looking=None)
    m.forget(3.5)
    assert m.points == []


def test_a_point_under_the_robot_is_dropped():
    m = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4, body_m=0.14)
    m.observe(0.0, (0.0, 0.0, 0.0), [MapPoint(0.30, 0.0, "object"), MapPoint(0.30, 0.3, "object")])
    m.forget(0.5, (0.2, 0.0, 0.0))  # drove 0.2 m: the first is 0.1 m from the centre
    assert [(p.x_m, p.y_m) for p in m.points] == [(0.30, 0.3)]


def test_a_spot_reported_once_is_not_kept_out_of_view():
    """A false deviation is seldom reported twice at one spot; kept out of view it held
    the robot turning beside nothing. Three reports within CONFIRM_M: kept."""
    from robot_app.local_map import CONFIRM_M, CONFIRMED

    view = View((0.16, 0.0), 0.0, 16.8, 0.18, 0.49)
    pose = (0.0, 0.0, 0.0)
    once = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    once.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")], looking=view)
    assert once.points[0].seen == 1
    once.forget(3.5, pose, view)
    assert once.points == []
    again = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    for k in range(CONFIRMED):  # reports that wander by less than CONFIRM_M
        again.observe(0.1 * k, pose, [MapPoint(0.17 + 0.4 * CONFIRM_M * k, 0.0, "object")])
    assert [p.seen for p in again.points] == list(range(1, CONFIRMED + 1))
    again.forget(3.5, pose, view)
    assert [p.seen for p in again.points] == [CONFIRMED]
    # two frames at the same instant (two sensors) do not confirm each other
    same = LocalMap(object_s=3.0, unseen_s=20.0, near_m=0.4)
    same.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")])
    same.observe(0.0, pose, [MapPoint(0.17, 0.0, "object")])
    assert [p.seen for p in same.points] == [1, 1]
