"""Application benchmark: the loop's latency and CPU on the robot's code path, the
headless simulator's speed, and a one-hour simulated soak.

1. Three fake TMF8820s at 4 Hz on ptys (in a separate process, so their encoding does
   not count), the real drivers with one reader thread each, a null base, models fitted
   beforehand: frame-to-command latency (processing, and the frame's age when its command
   goes out) and the robot process's CPU, for the histogram detector beside the two
   distance-only baselines on the same frames (the baselines do less work).
2. Headless simulation: simulated seconds per wall second on the default world, beside
   the emulator's render alone (the loop's ceiling).
   Beside each loop row, in the same seconds: a probe process that does the loop's
   processing of the frames the fakes send, in their order, at the same 12 Hz: a ``Core``
   built as ``run_robot`` builds it from the session's config and models, its
   ``on_frame`` timed as the runner times it (without the null base's ~3 us),
   single-threaded, with no I/O and no threads, asleep between frames (the
   machine's own tail for the same work; ``p99 ratio`` is the loop's processing p99 over
   the probe's; ``scoring p99`` is the probe's ``detect`` calls alone). That work is the
   scoring, the policy, the staleness check and the ramp: with saved models the robot
   learns no new floors (``Core`` gets no calibration frames to fit a floor geometry on),
   so no floor checks. Woken from sleep, the same work takes ~0.2 ms longer in the median
   than on an awake CPU (a reviewer's measurement, 2026-12-25), and the loop's main
   thread is woken by a reader thread that has just run: the ratio may understate the
   loop's tail. Kept awake instead (spinning the last 2 ms before each frame), the
   probe's p99 rose to 2.6-4.2 ms on 2 cores (three runs): worse. Until the fifteenth
   session (2026-12-25) the probe ran only the scoring; before the thirteenth it scored
   one fixed frame per sensor, whose ambient level was remembered after the first call. ``thread CPU p99`` is the loop's
   own CPU time inside processing: on this VM a descheduled vCPU shows up there too (a
   2 us numpy call has been seen to cost 136 ms of thread CPU), so a tail the probe
   shares is the machine's, not the loop's. ``main %``, ``readers %`` and ``other %``
   split the process's CPU by thread (utime + stime from /proc/self/task, over the same
   run): the loop's main thread (detection, policy, logging), the three sensor reader
   threads together (reading and parsing), and anything else (a view's threads).
0. The machine's own tail: the loop's scoring work alone in one thread, sleeping or
   busy-waiting between frames (no threads, no I/O, no other process of ours).
3. Soak: one simulated hour (sessions back to back when one ends in an incident), RSS
   sampled every simulated five minutes.

    .venv/bin/python tests/benchmarks/bench_app.py [--seconds 20] [--soak-s 3600] [--skip-soak]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

NAMES = ("right", "centre", "left")
FAKE_FRAMES = 60  # frames per fake sensor, sent in a loop
RANGE_M = 0.5  # the loop's sensors' range (the config's default ``range_m``)


def _fakes(conn, n_frames):
    from drivers.tmf8820.fake import FakeTMF8820
    from tests.app.test_robot_faults import sim_frames

    frames = sim_frames(n_frames, seed=3)
    fakes = [FakeTMF8820(frames[n], fps=4.0, loop=True).start() for n in NAMES]
    conn.send([f.port for f in fakes])
    conn.recv()  # run until told to stop
    for f in fakes:
        f.stop()


def _probe(conn, cfg_path: str, models_dir: str, hz: float) -> None:
    """The loop's processing alone: a ``Core`` built as ``run_robot`` builds it (the
    session's config and models), fed the frames the fakes send, in their order, at
    ``hz``, each ``on_frame`` timed as the runner times it, in one thread with no I/O
    and no other thread, until told to stop. Sends back the wall and thread-CPU times
    of each frame, and the wall time of its scoring (``detect``) within (ms)."""
    import dataclasses

    from robot_app.calibration import load_models
    from robot_app.config import load_config
    from robot_app.robot_run import build_core

    cfg = load_config(Path(cfg_path))
    names = [s.name for s in cfg.sensors]
    ranges = {s.name: s.range_m for s in cfg.sensors}
    dets = load_models(Path(models_dir), names, kind=cfg.detector.kind, ranges_m=ranges)
    scoring: list[float] = []
    for det in dets.values():

        def detect(frame, seq, _orig=det.detect):
            w0 = time.perf_counter()
            out = _orig(frame, seq)
            scoring.append(1e3 * (time.perf_counter() - w0))
            return out

        det.detect = detect
    core, _ = build_core(cfg, dets)
    work = [frame for _, frame in _sent_frames()]
    wall, cpu = [], []
    conn.send("ready")
    k = 0
    next_t = time.monotonic()
    while not conn.poll(max(0.0, next_t - time.monotonic())):
        frame = dataclasses.replace(work[k % len(work)], t_s=time.monotonic())
        k += 1
        w0, c0 = time.perf_counter(), time.thread_time()
        core.on_frame(frame)
        cpu.append(1e3 * (time.thread_time() - c0))
        wall.append(1e3 * (time.perf_counter() - w0))
        core.drain_events()
        next_t += 1.0 / hz
    conn.recv()
    conn.send((wall, cpu, scoring))


def _sent_frames(n_frames: int = FAKE_FRAMES) -> list:
    """``(sensor, frame)`` in the order the fakes send them (``_fakes``: each sensor's
    frames in turn, looped). The probe and the machine's tail score these, not one fixed
    frame per sensor: the ambient level of a frame is remembered (``detection.ambient``,
    the last few inputs), so a fixed frame skips work that every new frame of the loop
    pays, and the reference is no longer the same work."""
    from tests.app.test_robot_faults import sim_frames

    frames = sim_frames(n_frames, seed=3)
    return [(name, frames[name][i]) for i in range(n_frames) for name in NAMES]


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds (utime + stime) of each of this process's threads so far, from
    /proc/self/task/<tid>/stat, grouped: ``main``, ``readers`` (the sensors' reader
    threads), ``other`` (any other thread: a view's, the interpreter's helpers)."""
    import os
    import threading

    names = {t.native_id: t.name for t in threading.enumerate()}
    main_id = threading.main_thread().native_id
    tick = os.sysconf("SC_CLK_TCK")
    out = {"main": 0.0, "readers": 0.0, "other": 0.0}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rpartition(")")[2].split()
        except OSError:  # the thread ended meanwhile
            continue
        cpu = (int(fields[11]) + int(fields[12])) / tick  # utime, stime (fields 14, 15)
        t = int(tid)
        group = (
            "main"
            if t == main_id
            else "readers"
            if names.get(t, "").startswith("reader-")
            else "other"
        )
        out[group] += cpu
    return out


def bench_loop(seconds: float, kinds=None) -> None:
    """``kinds``: the rows to run (default: all four, see below)."""
    import yaml

    from robot_app.config import load_config
    from robot_app.robot_run import run_robot

    parent, child = mp.Pipe()
    proc = mp.Process(target=_fakes, args=(child, FAKE_FRAMES), daemon=True)
    proc.start()
    ports = parent.recv()
    try:
        tmp = Path(tempfile.mkdtemp())
        print(f"loop: 3 fake sensors at 4 Hz on ptys, real drivers, null base, {seconds:g} s each")
        print(
            f"{'detector':>10} {'frames':>7} {'proc med':>9} {'proc p99':>9} {'thread CPU p99':>15}"
            f" {'age med':>8} {'age p99':>8} {'CPU %':>6} {'main %':>6} {'readers %':>9}"
            f" {'other %':>7} | {'probe med':>9} {'probe p99':>9}"
            f" {'probe CPU p99':>13} {'p99 ratio':>9} {'scoring p99':>11}"
        )
        # the histogram detector, each baseline, and the histogram detector with the
        # rerun view saving to a file (issue: the view must not slow the loop)
        rows = (
            ("histogram", False),
            ("peaks", False),
            ("distances", False),
            ("histogram", True),
        )
        for kind, view in rows if kinds is None else [r for r in rows if r in kinds]:
            doc = {
                "sensors": [
                    {"name": n, "port": p, "position_m": [0.15, y, 0.1], "yaw_deg": yaw}
                    for n, p, y, yaw in zip(NAMES, ports, (-0.08, 0, 0.08), (-30, 0, 30))
                ],
                "base": {"type": "null"},
                "detector": {"kind": kind, "target_fpr": 0.05},
                "calibration": {"frames": 30, "time_limit_s": 60},
                "log_dir": str(tmp / "logs"),
            }
            cfgp = tmp / f"{kind}{'-view' if view else ''}.yaml"
            cfgp.write_text(yaml.safe_dump(doc))
            cfg = load_config(cfgp)
            cal = run_robot(cfg, calibrate_only=True)
            models = Path(cal["models_dir"])
            import robot_app.runner as runner_mod

            captured = {}
            orig = runner_mod.Runner.run

            def run(self, _orig=orig, captured=captured):
                c0 = time.process_time()
                th0 = thread_cpu_s()
                w0 = time.monotonic()
                out = _orig(self)
                wall = time.monotonic() - w0
                captured["cpu"] = (time.process_time() - c0) / wall
                th1 = thread_cpu_s()
                captured["threads"] = {k: (th1[k] - th0[k]) / wall for k in th1}
                captured["lat"] = np.array(self.latency_s) * 1e3
                captured["age"] = np.array(self.age_s) * 1e3
                return out

            runner_mod.Runner.run = run
            core_cls = runner_mod.Core
            orig_on_frame = core_cls.on_frame
            thread_cpu: list[float] = []

            def on_frame(self, frame, _orig=orig_on_frame, out=thread_cpu):
                c0 = time.thread_time()
                r = _orig(self, frame)
                out.append(1e3 * (time.thread_time() - c0))
                return r

            core_cls.on_frame = on_frame
            pp, pc = mp.Pipe()
            probe = mp.Process(target=_probe, args=(pc, str(cfgp), str(models), 12.0), daemon=True)
            probe.start()
            pp.recv()
            sinks = []
            if view:
                from robot_app import viz

                sinks = [viz.RerunSink(viz.parse_rerun_spec(f"save={tmp / 'view.rrd'}"))]
            try:
                s = run_robot(cfg, models=models, duration_s=seconds, sinks=sinks)
            finally:
                runner_mod.Runner.run = orig
                core_cls.on_frame = orig_on_frame
                pp.send("stop")
                pwall, pcpu, pscore = (np.array(v) for v in pp.recv())
                probe.join(5)
            lat, age, th = captured["lat"], captured["age"], captured["threads"]
            label = "hist+rerun" if view else kind
            print(
                f"{label:>10} {sum(s['frames'].values()):7d} {np.median(lat):8.2f}ms {np.percentile(lat, 99):8.2f}ms "
                f"{np.percentile(thread_cpu, 99):13.2f}ms "
                f"{np.median(age):7.2f}ms {np.percentile(age, 99):7.2f}ms {100 * captured['cpu']:6.2f} "
                f"{100 * th['main']:6.2f} {100 * th['readers']:9.2f} {100 * th['other']:7.2f} | "
                f"{np.median(pwall):7.2f}ms {np.percentile(pwall, 99):7.2f}ms {np.percentile(pcpu, 99):11.2f}ms "
                f"{np.percentile(lat, 99) / np.percentile(pwall, 99):8.2f}x "
                f"{np.percentile(pscore, 99):9.2f}ms",
                flush=True,
            )
    finally:
        parent.send("stop")
        proc.join(5)
    print(
        "  targets: p99 < 5 ms, < 5% of one core (CPU includes the three reader threads and logging);"
        "\n  p99 ratio: the loop's processing p99 over the probe's (the same processing of the"
        " same frames, Core.on_frame with the session's config and models, alone in one"
        " thread of another process, at the same time), target <= 1.2x; scoring p99: the"
        " probe's detect calls within it"
    )


def bench_sim(seconds: float) -> None:
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim
    from sim.emulator import TMF8820Emulator
    from sim.env import SimEnv
    from sim.world import load_world

    world_path = ROOT / "configs/worlds/default.yaml"
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    t0 = time.monotonic()
    s = run_sim(cfg, world_path=world_path, seed=0, duration_s=seconds, log_dir=tempfile.mkdtemp())
    wall = time.monotonic() - t0
    env = SimEnv(load_world(world_path), seed=0)
    poses = [env.sensor_pose(m) for m in env.world.sensors]
    emu: TMF8820Emulator = env.emulator
    names = [m.name for m in env.world.sensors]
    emu.render(poses, names=names)
    n = 50
    t1 = time.perf_counter()
    for _ in range(n):
        emu.render(poses, names=names)
    render = (time.perf_counter() - t1) / n
    ceiling = 1.0 / (4.0 * render)  # three sensors render together 4 times a simulated second
    print(
        f"headless sim, default world: {s['sim_time_s']:.1f} simulated s in {wall:.2f} s wall "
        f"= {s['sim_time_s'] / wall:.1f}x real time (ended: {s['reason']}, {s['distance_m']:.2f} m)"
    )
    print(
        f"  the emulator alone, all three sensors in one render ({1e3 * render:.2f} ms): "
        f"{ceiling:.1f}x (the loop renders each sensor at its own phase); target >= 20x"
    )


ARENA = """
name: arena
surface:
  - {material: solid_carpet, rect: [-3.0, -3.0, 3.0, 3.0]}
  - {material: patterned_carpet, rect: [0.5, -2.0, 2.5, 2.0]}
obstacles:
  - {type: wall, from: [-3.0, 3.0], to: [3.0, 3.0], height_m: 1.0}
  - {type: wall, from: [-3.0, -3.0], to: [3.0, -3.0], height_m: 1.0}
  - {type: wall, from: [3.0, -3.0], to: [3.0, 3.0], height_m: 1.0}
  - {type: wall, from: [-3.0, -3.0], to: [-3.0, 3.0], height_m: 1.0}
robot: {start: [-2.0, 0.0, 0]}
"""


class RssSampler:
    """A sink that samples the process's RSS every ``every_s`` of simulated time."""

    def __init__(self, samples: list, offset_s: float, every_s: float = 300.0) -> None:
        self.samples, self.offset_s, self.every_s = samples, offset_s, every_s
        self._next = every_s

    def decision(self, dec) -> None:
        if dec.t_s >= self._next:
            self._next += self.every_s
            self.samples.append((self.offset_s + dec.t_s, rss_mb()))
            print(
                f"  soak {self.samples[-1][0]:7.0f} s simulated, RSS {self.samples[-1][1]:.1f} MB",
                flush=True,
            )

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


def bench_soak(total_s: float) -> None:
    """One long session in a walled arena (a new one only if an incident ends it)."""
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    arena = Path(tempfile.mkdtemp()) / "arena.yaml"
    arena.write_text(ARENA)
    done, seed, samples, sessions = 0.0, 0, [(0.0, rss_mb())], []
    t0 = time.monotonic()
    while done < total_s:
        s = run_sim(
            cfg,
            world_path=arena,
            seed=seed,
            duration_s=total_s - done,
            log_dir=tempfile.mkdtemp(),
            sinks=[RssSampler(samples, done)],
        )
        done += max(s["sim_time_s"], 1.0)
        seed += 1
        sessions.append(f"{s['sim_time_s']:.0f} s ({s['reason']}, {s['distance_m']:.0f} m)")
    rss = [r for _, r in samples]
    print(
        f"soak: {done:.0f} simulated s in {time.monotonic() - t0:.0f} s wall, sessions: "
        f"{', '.join(sessions)}; RSS at 5 min {rss[1] if len(rss) > 1 else rss[0]:.1f} MB, "
        f"at the end {rss[-1]:.1f} MB, max {max(rss):.1f} MB"
    )


def bench_machine_tail(seconds: float) -> None:
    """The machine's own tail for the loop's scoring work: the same fitted models score
    frames at 12 Hz in this one thread, waiting between frames by sleeping (as the loop
    does) and by busy-waiting (the CPU never idles), with no other thread or process of
    ours running. What exceeds 5 ms here is the machine's, not the loop's."""
    from robot_app.calibration import fit_detectors
    from robot_app.config import DetectorConfig

    sent = _sent_frames()
    fit = {n: [f for name, f in sent if name == n][:30] for n in NAMES}
    dets = fit_detectors(fit, kind="histogram", cfg=DetectorConfig(),
                         ranges_m=dict.fromkeys(fit, RANGE_M))  # fmt: skip
    work = [(dets[n], f) for n, f in sent]
    print(f"machine tail: the loop's scoring alone at 12 Hz, {seconds:g} s per round")
    for mode in ("sleep", "busy-wait", "sleep", "busy-wait"):
        out, k = [], 0
        nxt = time.monotonic()
        end = nxt + seconds
        while nxt < end:
            if mode == "sleep":
                time.sleep(max(0.0, nxt - time.monotonic()))
            else:
                while time.monotonic() < nxt:
                    pass
            det, fr = work[k % len(work)]
            k += 1
            t0 = time.perf_counter()
            det.detect(fr, k)
            out.append(1e3 * (time.perf_counter() - t0))
            nxt += 1.0 / 12.0
        a = np.array(out)
        print(
            f"  {mode:>9}: {len(a)} frames, median {np.median(a):.2f} ms, p99 "
            f"{np.percentile(a, 99):.2f} ms, over 5 ms: {100 * np.mean(a > 5):.1f}%",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--seconds", type=float, default=20.0, help="wall seconds of driving per detector"
    )
    ap.add_argument(
        "--sim-s", type=float, default=60.0, help="simulated seconds for the speed figure"
    )
    ap.add_argument("--soak-s", type=float, default=3600.0, help="simulated seconds of soak")
    ap.add_argument("--skip-soak", action="store_true")
    args = ap.parse_args()
    bench_machine_tail(args.seconds)
    bench_loop(args.seconds)
    bench_sim(args.sim_s)
    if not args.skip_soak:
        bench_soak(args.soak_s)


if __name__ == "__main__":
    main()
