"""``robot-app sim --serial``: the robot's own code path, end to end, on the simulator.

The simulated world runs in real time on a thread of its own. Each emulated sensor's
frames go out through a ``FakeTMF8820`` on a pty as the firmware's exact text stream, and
the wheels are whatever a ``FakeCreate2`` on a pty last decoded. On the other side the
real ``TMF8820`` and ``Create2`` drivers, one reader thread per sensor and the host's
monotonic clock: exactly what ``calibrate-then-drive`` runs on the robot.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.clock import MonotonicClock
from drivers.errors import EndOfStream
from robot_app.calibration import save_models
from robot_app.config import AppConfig
from robot_app.runner import Runner, ThreadedSource, drop_summary
from robot_app.session import Counter, close_sinks, make_log, start_sinks, summarise
from robot_app.sim_run import prepare_sim

log = logging.getLogger(__name__)


class RealtimeWorld:
    """Steps a ``SimHub`` at wall-clock pace under the fake Create 2's wheel speeds and
    hands each sensor's frames to its fake firmware."""

    def __init__(self, hub, fake_base, wheel_base_m: float) -> None:
        self.hub, self.fake_base, self.wheel_base_m = hub, fake_base, wheel_base_m
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._queues: dict[str, list] = {n: [] for n in hub.names}
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="sim-world", daemon=True)

    def start(self) -> RealtimeWorld:
        self._thread.start()
        return self

    def _command(self) -> tuple[float, float]:
        st = self.fake_base.state
        left, right = st.left_mmps / 1000.0, st.right_mmps / 1000.0
        return (left + right) / 2.0, (right - left) / self.wheel_base_m

    def _run(self) -> None:
        env = self.hub.env
        wall0, t0 = time.monotonic(), env.t_s
        try:
            while not self._stop.is_set():
                ahead = (env.t_s - t0) - (time.monotonic() - wall0)
                if ahead > 0:
                    self._stop.wait(ahead)
                    continue
                self.hub.command = self._command()
                try:
                    self.hub._step()
                except EndOfStream:
                    break
                if self.hub.incident is not None:
                    self._report(self.hub.incident)
                with self._cond:
                    for name, q in self.hub._pending.items():
                        while q:
                            self._queues[name].append(q.popleft())
                    self._cond.notify_all()
        except BaseException as err:
            self.error = err
        finally:
            with self._cond:
                self._stop.set()
                self._cond.notify_all()

    def _report(self, inc: dict) -> None:
        """An incident reaches the robot's code the way it would on a Create 2: through
        its bumper, wheel-drop or cliff sensors in the Open Interface stream."""
        if inc["kind"] == "collision":
            self.fake_base.set_bump(True, True)
        elif inc.get("contact") in ("left_wheel", "right_wheel"):
            self.fake_base.set_wheel_drop(
                inc["contact"] == "left_wheel", inc["contact"] == "right_wheel"
            )
        else:
            self.fake_base.set_cliff(front_left=True, front_right=True)

    def source(self, name: str) -> Callable[[int], Any]:
        def next_frame(i: int):
            with self._cond:
                while not self._queues[name]:
                    if self._stop.is_set():
                        return None
                    self._cond.wait(0.1)
                return self._queues[name].pop(0)

        return next_frame

    def stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=2.0)


def run_sim_serial(
    cfg: AppConfig,
    *,
    world_path: str | Path,
    seed: int,
    duration_s: float,
    log_dir: str | None = None,
    detector: str | None = None,
    rays_per_zone: int | None = None,
    sinks: list[Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """One simulated session through the real drivers on pty fakes, in real time."""
    from drivers.create2.device import Create2
    from drivers.create2.fake import FakeCreate2
    from drivers.tmf8820.device import TMF8820
    from drivers.tmf8820.fake import FakeTMF8820

    su = prepare_sim(
        cfg,
        world_path=world_path,
        seed=seed,
        duration_s=duration_s,
        detector=detector,
        rays_per_zone=rays_per_zone,
    )
    hub, core, world = su.hub, su.core, su.world
    names = [s.name for s in su.sensors]
    clock = MonotonicClock()
    run_block = {**su.run_block(world_path, seed, duration_s), "serial": True}
    session = make_log(su.cfg, "sim-serial", log_dir, extra_config={"robot_run": run_block})
    counter = Counter()
    all_sinks = [session, counter, *(sinks or [])]
    with contextlib.ExitStack() as stack:
        stack.callback(close_sinks, all_sinks)  # last: the logs close after the motors stop
        fake_base = stack.enter_context(FakeCreate2())
        rt = RealtimeWorld(hub, fake_base, world.robot.wheel_base_m)
        fakes = [stack.enter_context(FakeTMF8820(rt.source(n), fps=None)) for n in names]
        base = stack.enter_context(
            Create2(
                fake_base.port,
                wheel_base_m=world.robot.wheel_base_m,
                stream_timeout_s=su.cfg.timeouts.sensor_timeout_s,
            )
        )
        devices = [
            stack.enter_context(TMF8820(f.port, name=n)) for f, n in zip(fakes, names, strict=True)
        ]
        stack.callback(rt.stop)
        rt.start()
        source = ThreadedSource(
            devices,
            clock,
            reconnect_min_s=su.cfg.timeouts.reconnect_min_s,
            reconnect_max_s=su.cfg.timeouts.reconnect_max_s,
            max_age_s=su.cfg.timeouts.sensor_timeout_s,
        )
        stack.callback(source.close)
        start_sinks(all_sinks, su.info("sim-serial", session))
        runner = Runner(
            core,
            source,
            base,
            clock,
            all_sinks,
            duration_s=duration_s,
            pose=hub.pose,
            on_fitted=lambda d: save_models(session.models_dir, d, core.calibration_frames()),
            progress=progress,
        )
        result = runner.run()
        stopped = fake_base.wait_for(lambda st: st.left_mmps == 0 and st.right_mmps == 0, 1.0)
        summary = summarise(
            result,
            runner,
            {
                "mode": "sim-serial",
                "world": world.name,
                "seed": seed,
                "distance_m": hub.distance_m,
                **su.incidents(),
                **counter.summary(su.cfg, su.cruise_mps, session),
                "wheels_stopped_at_end": stopped,
                **drop_summary(source),
                "frame_age_s": runner.age_summary(),
            },
        )
        if rt.error is not None:
            summary["faults"].append(f"simulator thread: {rt.error}")
        session.write_summary(summary)
    return summary
