"""Where the views have been: a spot is seen while a recent frame's view held it, in the
odometry frame, from the pose the frame was taken at; old frames are forgotten."""

import math

import numpy as np
import pytest

from robot_app.local_map import View, to_odom
from robot_app.seen_floor import SeenFloor

VIEW = View((0.16, 0.0), 0.0, 16.8, 0.15, 0.49, 0.10)  # the centre sensor's


def _inside(view, x, y, z):
    return bool(view.contains(np.array([x]), np.array([y]), np.array([z]))[0])


@pytest.mark.parametrize("seed", range(5))
def test_a_spot_is_seen_exactly_where_a_frame_s_view_held_it(seed):
    """Random poses and spots: ``seen`` agrees with the view's own test in the robot
    frame of each frame's pose, at the view's height (no near edge) and on the floor."""
    rng = np.random.default_rng(seed)
    sf = SeenFloor(keep_s=10.0)
    poses = [(*rng.uniform(-1, 1, 2), float(rng.uniform(-math.pi, math.pi))) for _ in range(4)]
    for i, pose in enumerate(poses):
        sf.add(float(i), pose, VIEW)
    pts = rng.uniform(-1.5, 1.5, (400, 2))
    for z in (None, 0.0):
        got = sf.seen(pts[:, 0], pts[:, 1], 4.0, z_m=z)
        want = np.zeros(len(pts), bool)
        for pose in poses:
            c, s = math.cos(pose[2]), math.sin(pose[2])
            for k, (x, y) in enumerate(pts):
                dx, dy = x - pose[0], y - pose[1]
                zk = VIEW.height_m if z is None else z
                want[k] |= _inside(VIEW, c * dx + s * dy, -s * dx + c * dy, zk)
        assert np.array_equal(got, want)
        assert 0 < want.sum() < len(pts)  # the case is not trivial


def test_at_the_view_s_height_the_near_edge_goes_on_the_floor_it_stays():
    """Just in front of the sensor (under the floor's near edge): seen at the sensor's
    height, not on the floor."""
    sf = SeenFloor(keep_s=5.0)
    sf.add(0.0, (0.0, 0.0, 0.0), VIEW)
    assert sf.seen(np.array([0.2]), np.array([0.0]), 1.0)[0]
    assert not sf.seen(np.array([0.2]), np.array([0.0]), 1.0, z_m=0.0)[0]
    assert sf.seen(np.array([0.5]), np.array([0.0]), 1.0, z_m=0.0)[0]


def test_a_frame_older_than_keep_s_no_longer_counts():
    sf = SeenFloor(keep_s=2.0)
    x, y = to_odom((1.0, 1.0, 0.5), 0.4, 0.0)
    sf.add(0.0, (1.0, 1.0, 0.5), VIEW)
    assert sf.seen(np.array([x]), np.array([y]), 2.0)[0]
    assert not sf.seen(np.array([x]), np.array([y]), 2.01)[0]
    sf.add(3.0, (0.0, 0.0, 0.0), VIEW)  # adding forgets the old frame
    assert len(sf) == 1


def test_a_frame_stamped_after_the_query_does_not_count():
    sf = SeenFloor(keep_s=2.0)
    sf.add(5.0, (0.0, 0.0, 0.0), VIEW)
    assert not sf.seen(np.array([0.4]), np.array([0.0]), 4.0)[0]


def test_no_frames_nothing_seen_and_shapes_are_kept():
    sf = SeenFloor(keep_s=2.0)
    got = sf.seen(np.zeros((2, 3)), np.zeros((2, 3)), 0.0)
    assert got.shape == (2, 3) and not got.any()
    with pytest.raises(ValueError, match="keep_s"):
        SeenFloor(keep_s=-1.0)
