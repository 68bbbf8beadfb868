"""Where the sensors have looked lately: the floor held by some sensor's view in the last
few seconds, in the odometry frame. Pure: no clock; time comes from the callers' ``t_s``.

The policy steers round what is in its path along arcs that keep clear of every
remembered point (``Policy._arc_clear``). A point the map never held is not in it: an
arc that sweeps the footprint beside the straight path, over floor no sensor has looked
at (beside the robot after a turn in place; the three views span +-47 deg), can drive
it into a chair leg that was never in any view (the shipped room world, seed 2, with
``unlocated_stops`` off). ``SeenFloor`` answers whether a spot was inside a view, and
the policy allows an arc only where it was (``policy.arc_seen_s``).

- ``add(t_s, pose, view)``: a sensor's frame, taken from ``pose`` (odometry frame) with
  ``view`` (``local_map.View``, robot frame). Frames older than ``keep_s`` go.
- ``seen(x, y, now_s)``: for odometry-frame points, whether a frame of the last
  ``keep_s`` held each in its view, taken at ``z_m`` above the floor (default: the
  view's own height, where its bottom edge reaches the sensor: anything that tall
  standing there was in the view's azimuth span and range; a low object under a view's
  near edge is the map's work, as on the straight path).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from robot_app.local_map import View

Pose = tuple[float, float, float]


class SeenFloor:
    """See the module docstring."""

    def __init__(self, keep_s: float, max_frames: int = 256) -> None:
        if not keep_s >= 0.0:
            raise ValueError(f"keep_s must be >= 0, got {keep_s!r}")
        self.keep_s = float(keep_s)
        self._frames: deque[tuple[float, Pose, View]] = deque(maxlen=max_frames)

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, t_s: float, pose: Pose, view: View) -> None:
        self._frames.append((float(t_s), (float(pose[0]), float(pose[1]), float(pose[2])), view))
        self._forget(float(t_s))

    def _forget(self, now_s: float) -> None:
        while self._frames and now_s - self._frames[0][0] > self.keep_s:
            self._frames.popleft()

    def seen(self, x: np.ndarray, y: np.ndarray, now_s: float, z_m: float | None = None):
        """``bool`` array like ``x``: each odometry-frame point held by a view within
        ``keep_s`` before ``now_s`` (see the module docstring for ``z_m``)."""
        return self.at(now_s, z_m)(x, y)

    def at(self, now_s: float, z_m: float | None = None):
        """``seen`` at ``now_s`` as a test ``(x, y) -> bool array``, the frames gathered
        once (the policy asks it for every candidate arc of a decision)."""
        by_view: dict[View, list[Pose]] = {}
        for t, pose, view in self._frames:
            if 0.0 <= now_s - t <= self.keep_s:
                by_view.setdefault(view, []).append(pose)
        # each view's frames as columns: (frames, 1), against (1, points)
        stacks = [
            (view, *(np.array(p, float)[:, None] for p in zip(*poses, strict=True)))
            for view, poses in by_view.items()
        ]

        def test(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            x, y = np.asarray(x, float), np.asarray(y, float)
            out = np.zeros(x.size, bool)
            for view, px, py, th in stacks:
                c, s = np.cos(th), np.sin(th)
                dx, dy = x.ravel()[None, :] - px, y.ravel()[None, :] - py
                z = np.full(dx.shape, view.height_m if z_m is None else z_m)
                out |= view.contains(c * dx + s * dy, -s * dx + c * dy, z).any(axis=0)
            return out.reshape(x.shape)

        return test
