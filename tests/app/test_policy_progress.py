"""Progress figures (robot_app.progress) and the located deviations' place in the log."""

import math

import numpy as np
import pytest

from robot_app.detection.locate import Located
from robot_app.progress import ProgressSink, format_progress, integrate_commands, progress
from robot_app.records import Command, Decision, Detection


def dec(t, state="driving", pose=None, v=0.1, w=0.0, odometry=None):
    return Decision(t, 0, "c", Command(v, w, state, "x"), {}, pose=pose, odometry=odometry)


def test_back_and_forth_is_path_not_displacement():
    xs = [0.0, 0.5, 1.0, 0.5, 0.0, 0.5]
    p = progress([dec(i, pose=(x, 0.0, 0.0)) for i, x in enumerate(xs)])
    assert p["net_displacement_m"] == pytest.approx(0.5)
    assert p["max_displacement_m"] == pytest.approx(1.0)
    assert p["area_cells"] == 3 and p["area_m2"] == pytest.approx(0.03)
    assert p["progress_from"] == "pose"


def test_cells_of_10_cm_visited():
    pts = [(0.01 * i, 0.0, 0.0) for i in range(101)]  # 0 .. 1 m along x
    assert progress([dec(i, pose=p) for i, p in enumerate(pts)])["area_cells"] == 11
    diag = [(0.05 * i, 0.05 * i, 0.0) for i in range(21)]
    assert progress([dec(i, pose=p) for i, p in enumerate(diag)])["area_cells"] == 11


def test_share_of_time_avoiding_is_time_weighted():
    ds = [dec(0.0), dec(1.0, "avoiding"), dec(4.0), dec(5.0, "stopped"), dec(9.0), dec(10.0)]
    ds = [Decision(d.t_s, 0, "c", d.command, {}, pose=(0.0, 0.0, 0.0)) for d in ds]
    # moving time: 0-1 driving, 1-4 avoiding, 4-5 driving, (5-9 stopped), 9-10 driving
    assert progress(ds)["avoiding_share"] == pytest.approx(3.0 / 6.0)


def test_without_poses_odometry_then_commands():
    odo = progress([dec(i, odometry=(0.2 * i, 0.0, 0.0)) for i in range(6)])
    assert odo["progress_from"] == "odometry" and odo["net_displacement_m"] == pytest.approx(1.0)
    cmds = [dec(i * 0.5, v=0.2, w=0.0) for i in range(11)]
    p = progress(cmds)
    assert p["progress_from"] == "commands" and p["net_displacement_m"] == pytest.approx(1.0)
    # a quarter circle: v = 1, w = pi/2 over 1 s, radius v / w
    path = integrate_commands([dec(i / 100, v=1.0, w=math.pi / 2) for i in range(101)])
    r = 2.0 / math.pi
    assert path[-1][0] == pytest.approx(r, abs=1e-3) and path[-1][1] == pytest.approx(r, abs=1e-3)


def test_the_sink_gives_the_summary_keys():
    s = ProgressSink()
    s.start({})
    for i in range(5):
        s.decision(dec(i, pose=(0.3 * i, 0.0, 0.0)))
    out = s.summary()
    assert out["net_displacement_m"] == pytest.approx(1.2) and out["area_cells"] == 5
    assert "net displacement 1.20 m" in format_progress(out)
    assert progress([])["area_cells"] == 0


def test_located_deviations_round_trip_through_the_log_and_old_logs_still_read():
    loc = (Located(4, "object", 0.31, 0.02, 34.9, 12.0), Located(7, "missing", 0.2, 0.05, 27, 5))
    d = Detection("c", 1.0, 3, 0.9, True, np.zeros(9), 0.0, np.zeros(9), "h", 0.5, located=loc)
    back = Detection.from_dict(d.to_dict())
    assert back.located == loc
    old = d.to_dict()
    del old["located"]
    assert Detection.from_dict(old).located == ()
    bad = d.to_dict()
    bad["located"] = [{"zone": 1}]
    with pytest.raises(Exception, match="located"):
        Detection.from_dict(bad)
