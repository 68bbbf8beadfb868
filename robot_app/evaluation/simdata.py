"""The paper's three datasets (Sec. V), generated with the simulator's public API.

Each capture is a small world (``sim.world.load_world_dict``) rendered by its own
``TMF8820Emulator``, seeded per capture: a new seed gives the floor a new patch of the
same material's texture, which stands in for the paper's "sensor moved between every
capture"; the sensor's position and heading are drawn too, and the object is placed at a
drawn distance and bearing. Like the paper, which checked with a depth camera that every
object lay in the field of view, a placement the sensor cannot see (its noise-free
histograms unchanged) is drawn again (``place``). Captures are independent, so they
render in a process pool, and the same ``seed`` gives the same frames in any order.

- ``forward``: 10 cm up, pitched so the top edge of the field of view is horizontal
  (``sim.zones.TOP_EDGE_DEG``); five surfaces; per surface 30 empty captures (15 to fit,
  15 to test) and 10 of each of the eight objects at 10-80 cm (ground distance from the
  point below the sensor to the object's centre), bearing within +-14 deg. Room light 1.0
  +-15%, the wood floor 2.0 +-15% (the paper: "direct sunlight filtered through a window").
- ``topdown``: 28 cm above solid carpet looking straight down; 30 empty, six objects x 10,
  within 6 cm of the axis.
- ``cliff``: the forward mount on a wooden table top 0.75 m above the floor; 15 empty to fit
  and 15 to test (edge 3 m away), and four captures at each distance 5-75 cm (5 cm steps)
  from the edge, facing it within +-10 deg, from lateral positions along it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.tmf8820.frame import Frame
from robot_app.evaluation.datasets import EMPTY, label_row
from robot_app.evaluation.pool import n_workers, process_pool

log = logging.getLogger(__name__)

KINDS = ("forward", "topdown", "cliff")
SURFACES = ("white_paper", "patterned_carpet", "solid_carpet", "tile", "wood")
FORWARD_OBJECTS = (
    "bottle_cap",
    "cable",
    "chair",
    "fork",
    "glove",
    "sd_card",
    "tennis_ball",
    "wall",
)
TOPDOWN_OBJECTS = ("bottle_cap", "cable", "fork", "glove", "sd_card", "tennis_ball")
FORWARD_HEIGHT_M = 0.10
TOPDOWN_HEIGHT_M = 0.28
TABLE_DEPTH_M = 0.75
N_EMPTY = 30
N_PER_OBJECT = 10
CLIFF_DISTANCES_M = tuple(round(0.05 * k, 2) for k in range(1, 16))
CLIFF_PER_DISTANCE = 4
CLIFF_N_EMPTY = 15  # each for fitting and for testing
MAX_BEARING_DEG = 14.0  # inside the outer columns' 16.8 deg
SENSOR = "s0"
N_CANDIDATES = 20
VISIBLE_COUNTS = 1.0  # an object is in view when it changes some bin by this much


@dataclass(frozen=True)
class Capture:
    """One capture to render: its world, the sensor's pose, the emulator's settings, labels."""

    world: dict
    position: tuple[float, float, float]
    yaw_rad: float
    pitch_down_rad: float
    ambient: float
    seed: int
    labels: dict
    # object placements to try in order; the first the sensor sees is used (the paper
    # checked every capture with a depth camera); empty for captures without an object
    candidates: tuple[dict, ...] = ()


def _forward_pitch() -> float:
    from sim.zones import TOP_EDGE_DEG

    return math.radians(TOP_EDGE_DEG)


def _floor(material: str, x0=-3.0, y0=-3.0, x1=3.0, y1=3.0) -> list[dict]:
    return [{"material": material, "rect": [x0, y0, x1, y1]}]


def _world(seed: int, surface: list[dict], obstacles: list[dict], below=None) -> dict:
    w = {"name": "capture", "seed": seed, "surface": surface, "obstacles": obstacles}
    if below is not None:
        w["below"] = below
    return w


def _object_at(kind: str, x: float, y: float, yaw_deg: float) -> dict:
    return {"type": "object", "kind": kind, "at": [round(x, 5), round(y, 5), round(yaw_deg, 3)]}


def forward_captures(seed: int) -> list[Capture]:
    """The forward-facing dataset: 5 surfaces x (30 empty + 8 objects x 10) = 550."""
    rng = np.random.default_rng([seed, 1])
    pitch = _forward_pitch()
    out = []
    for surface in SURFACES:
        light = 2.0 if surface == "wood" else 1.0
        jobs = [(EMPTY, i) for i in range(N_EMPTY)]
        jobs += [(k, i) for k in FORWARD_OBJECTS for i in range(N_PER_OBJECT)]
        for obj, i in jobs:
            x, y = rng.uniform(-1.0, 1.0, 2)
            yaw = rng.uniform(-math.pi, math.pi)
            ambient = light * rng.uniform(0.85, 1.15)
            cap_seed = int(rng.integers(2**31))
            candidates = []
            if obj != EMPTY:
                for _ in range(N_CANDIDATES):
                    dist = float(rng.uniform(0.10, 0.80))
                    bearing = float(rng.uniform(-MAX_BEARING_DEG, MAX_BEARING_DEG))
                    a = yaw + math.radians(bearing)
                    if obj == "wall":  # facing the sensor
                        oyaw = math.degrees(yaw) + rng.uniform(-10, 10)
                    else:
                        oyaw = rng.uniform(0, 360)
                    ox, oy = x + dist * math.cos(a), y + dist * math.sin(a)
                    candidates.append(
                        {
                            "obstacle": _object_at(obj, ox, oy, oyaw),
                            "distance_m": dist,
                            "azimuth_deg": round(bearing, 3),
                        }
                    )
            split = ("fit" if i < N_EMPTY // 2 else "test") if obj == EMPTY else "test"
            out.append(
                Capture(
                    _world(cap_seed % 100000, _floor(surface), []),
                    (float(x), float(y), FORWARD_HEIGHT_M),
                    float(yaw),
                    pitch,
                    float(ambient),
                    cap_seed,
                    {"surface": surface, "obj": obj, "distance_m": None, "split": split},
                    tuple(candidates),
                )
            )
    return out


def topdown_captures(seed: int) -> list[Capture]:
    """The top-down dataset: solid carpet, 30 empty + 6 objects x 10 = 90."""
    rng = np.random.default_rng([seed, 2])
    out = []
    jobs = [(EMPTY, i) for i in range(N_EMPTY)]
    jobs += [(k, i) for k in TOPDOWN_OBJECTS for i in range(N_PER_OBJECT)]
    for obj, i in jobs:
        x, y = rng.uniform(-1.0, 1.0, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        ambient = rng.uniform(0.85, 1.15)
        cap_seed = int(rng.integers(2**31))
        candidates = []
        if obj != EMPTY:
            for _ in range(N_CANDIDATES):
                r, a = 0.06 * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
                ox, oy = x + r * math.cos(a), y + r * math.sin(a)
                # distance_m: the object's offset on the floor from the point below the sensor
                candidates.append(
                    {"obstacle": _object_at(obj, ox, oy, rng.uniform(0, 360)), "distance_m": r}
                )
        split = ("fit" if i < N_EMPTY // 2 else "test") if obj == EMPTY else "test"
        out.append(
            Capture(
                _world(cap_seed % 100000, _floor("solid_carpet"), []),
                (float(x), float(y), TOPDOWN_HEIGHT_M),
                float(yaw),
                math.pi / 2,
                float(ambient),
                cap_seed,
                {"surface": "solid_carpet", "obj": obj, "distance_m": None, "split": split},
                tuple(candidates),
            )
        )
    return out


def cliff_captures(seed: int) -> list[Capture]:
    """The cliff dataset: a wooden table top; 15 + 15 empty, 15 distances x 4 = 90."""
    rng = np.random.default_rng([seed, 3])
    pitch = _forward_pitch()
    below = {"depth_m": TABLE_DEPTH_M, "material": "solid_carpet"}
    out = []
    jobs = [(EMPTY, None, i) for i in range(2 * CLIFF_N_EMPTY)]
    jobs += [("cliff", d, k) for d in CLIFF_DISTANCES_M for k in range(CLIFF_PER_DISTANCE)]
    for obj, d, i in jobs:
        cap_seed = int(rng.integers(2**31))
        yaw = math.radians(rng.uniform(-10, 10))
        y = rng.uniform(-0.6, 0.6)
        edge = 3.0 if d is None else d  # the table ends at x = edge; the sensor is at x = 0
        # a 2 m wide table reaching 3 m behind the sensor; it ends `edge` m ahead
        surface = _floor("wood", -3.0, y - 1.0, edge, y + 1.0)
        split = ("fit" if i < CLIFF_N_EMPTY else "test") if obj == EMPTY else "test"
        out.append(
            Capture(
                _world(cap_seed % 100000, surface, [], below=below),
                (0.0, float(y), FORWARD_HEIGHT_M),
                float(yaw),
                pitch,
                float(rng.uniform(0.85, 1.15)),
                cap_seed,
                {"surface": "wood_table", "obj": obj, "distance_m": d, "split": split},
            )
        )
    return out


BUILDERS: dict[str, Callable[[int], list[Capture]]] = {
    "forward": forward_captures,
    "topdown": topdown_captures,
    "cliff": cliff_captures,
}


def _emulator(world: dict, cap: Capture, rays_per_zone: int):
    from sim.emulator import TMF8820Emulator
    from sim.world import load_world_dict

    scene = load_world_dict(world, where="capture").scene()
    return TMF8820Emulator(scene, rays_per_zone=rays_per_zone, ambient=cap.ambient, seed=cap.seed)


def _pose(cap: Capture):
    from sim.emulator import Pose, rotation_ypr

    rot = rotation_ypr(cap.yaw_rad, cap.pitch_down_rad)
    return Pose(np.array(cap.position, dtype=np.float64), rot)


def _with(world: dict, obstacle: dict) -> dict:
    return {**world, "obstacles": [*world["obstacles"], obstacle]}


def place(cap: Capture, rays_per_zone: int = 256) -> tuple[dict, dict]:
    """The world and labels of ``cap``: its first candidate placement that changes the
    sensor's noise-free histograms by ``VISIBLE_COUNTS`` in some bin (same seed, so the
    same rays and floor texture with and without the object)."""
    labels = {k: v for k, v in cap.labels.items()}
    if not cap.candidates:
        return cap.world, labels
    pose = [_pose(cap)]
    bare, _ = _emulator(cap.world, cap, rays_per_zone).expected(pose)
    chosen = cap.candidates[-1]
    for c in cap.candidates:
        world = _with(cap.world, c["obstacle"])
        seen, _ = _emulator(world, cap, rays_per_zone).expected(pose)
        if np.abs(seen - bare).max() >= VISIBLE_COUNTS:
            chosen = c
            break
    else:
        log.warning("no placement of %s in view after %d tries", labels["obj"], N_CANDIDATES)
    labels.update({k: v for k, v in chosen.items() if k != "obstacle"})
    return _with(cap.world, chosen["obstacle"]), labels


def render_capture(cap: Capture, rays_per_zone: int = 256) -> tuple[Frame, dict]:
    """The frame the emulator gives for ``cap`` and its labels (deterministic)."""
    world, labels = place(cap, rays_per_zone)
    frame = _emulator(world, cap, rays_per_zone).render([_pose(cap)], names=[SENSOR])[0]
    return frame, labels


def _render_chunk(args: tuple[list[Capture], int]) -> list[tuple[Frame, dict]]:
    caps, rays = args
    return [render_capture(c, rays) for c in caps]


def generate(
    kind: str,
    seed: int = 0,
    *,
    rays_per_zone: int = 256,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[Frame], list[dict], dict]:
    """Render dataset ``kind``: ``(frames, label rows, metadata)``.

    ``workers``: processes (default: every core); 1 renders in this process.
    ``progress(done, total)`` is called after each chunk of captures.
    """
    if kind not in BUILDERS:
        raise ValueError(f"unknown dataset kind {kind!r}; known: {list(KINDS)}")
    caps = BUILDERS[kind](seed)
    n = len(caps)
    workers = n_workers(workers)
    chunk = 10
    chunks = [(caps[i : i + chunk], rays_per_zone) for i in range(0, n, chunk)]
    done: list[tuple[Frame, dict]] = []
    if workers <= 1 or len(chunks) <= 1:
        for c in chunks:
            done.extend(_render_chunk(c))
            if progress:
                progress(len(done), n)
    else:
        with process_pool(workers) as pool:
            for part in pool.map(_render_chunk, chunks):
                done.extend(part)
                if progress:
                    progress(len(done), n)
    frames = [f for f, _ in done]
    # frame times: one capture a second, so a log reads like a session
    frames = [_retime(f, float(i)) for i, f in enumerate(frames)]
    labels = []
    for i, (_, lab) in enumerate(done):
        extra = {} if lab.get("azimuth_deg") is None else {"azimuth_deg": lab["azimuth_deg"]}
        labels.append(
            label_row(i, lab["surface"], lab["obj"], lab["distance_m"], lab["split"], **extra)
        )
    meta = {
        "kind": kind,
        "seed": seed,
        "rays_per_zone": rays_per_zone,
        "roll_deg": 0.0,
        "height_m": TOPDOWN_HEIGHT_M if kind == "topdown" else FORWARD_HEIGHT_M,
        "pitch_down_deg": round(math.degrees(caps[0].pitch_down_rad), 4),
        "generator": "robot_app.evaluation.simdata",
        "emulator_commit": emulator_commit(),
    }
    return frames, labels, meta


def _retime(frame: Frame, t_s: float) -> Frame:
    import dataclasses

    return dataclasses.replace(frame, t_s=t_s, systick=int(t_s * 1e6) % 2**32)


def emulator_commit() -> str:
    """The git commit that last changed the simulator's code (``sim/``), or ``"unknown"``."""
    import sim

    return git_commit(Path(sim.__file__).resolve().parent)


def git_commit(where: Path) -> str:
    """``"<short hash> <date>"`` of the last commit touching ``where`` (a directory in a
    git checkout), ``" (modified)"`` appended when it has uncommitted changes."""
    import subprocess

    def git(*args):
        return subprocess.run(["git", *args], cwd=where, capture_output=True, text=True, timeout=10)

    try:
        r = git("log", "-1", "--format=%h %cI", "--", ".")
        dirty = git("status", "--porcelain", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if r.returncode != 0 or not r.stdout.strip():
        return "unknown"
    return r.stdout.strip() + (" (modified)" if dirty.stdout.strip() else "")
