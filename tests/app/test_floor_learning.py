"""New floors are crossed, obstacles are not: the whole application in the simulator.

Each world is driven over three seeds. The frames of one drive are correlated, so a
seed is one sample: the assertions are about each run (learned or not, incidents), not
about rates pooled over frames.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from robot_app.commands.common import load_sim_config
from robot_app.logbook import read_events
from robot_app.sim_run import run_sim
from tests.app.fit_stops import assert_fits_start_near_rest

ROOT = Path(__file__).resolve().parents[2]
SEEDS = [0, 1, 2]

PAPER = {"material": "white_paper", "rect": [-1.0, -3.0, 1.0, 3.0]}
WORLDS = {
    # paper, then patterned carpet at the same height from x = 1 m
    "new_floor": {
        "surface": [PAPER, {"material": "patterned_carpet", "rect": [1.0, -3.0, 4.0, 3.0]}],
    },
    # the same, with a tennis ball on the new floor
    "new_floor_ball": {
        "surface": [PAPER, {"material": "patterned_carpet", "rect": [1.0, -3.0, 4.0, 3.0]}],
        "obstacles": [{"type": "object", "kind": "tennis_ball", "at": [1.7, 0.0, 0]}],
    },
    # a new floor that ends in a cliff 0.8 m on
    "new_floor_cliff": {
        "surface": [PAPER, {"material": "patterned_carpet", "rect": [1.0, -3.0, 1.8, 3.0]}],
        "below": {"depth_m": 0.75, "material": "wood"},
    },
    # paper, patterned carpet, solid carpet (the shipped floors world's first three, 2 m
    # wide), a 1.2 cm bottle cap on the third: learned floors must not hide it
    "third_floor_cap": {
        "surface": [
            {"material": "white_paper", "rect": [-1.0, -1.0, 1.0, 1.0]},
            {"material": "patterned_carpet", "rect": [1.0, -1.0, 2.5, 1.0]},
            {"material": "solid_carpet", "rect": [2.5, -1.0, 5.0, 1.0]},
        ],
        "obstacles": [{"type": "object", "kind": "bottle_cap", "at": [3.58, -0.06, 0]}],
    },
    # paper, patterned carpet, then tile: a glossy floor learned after a matte one, whose
    # far zones' returns end nearer than the carpet's past the detection window
    "carpet_then_tile": {
        "surface": [
            PAPER,
            {"material": "patterned_carpet", "rect": [1.0, -3.0, 2.2, 3.0]},
            {"material": "tile", "rect": [2.2, -3.0, 6.0, 3.0]},
        ],
    },
    # steps and divots of another material: geometry, never a new floor
    "steps": {
        "surface": [
            PAPER,
            {"material": "patterned_carpet", "rect": [1.0, -3.0, 1.6, 3.0], "z_m": 0.012},
            {"material": "white_paper", "rect": [1.6, -3.0, 4.0, 3.0]},
            {"material": "tile", "rect": [-1.0, 1.2, 4.0, 3.0], "z_m": -0.03},
            {"material": "tile", "rect": [-1.0, -3.0, 4.0, -1.2], "z_m": -0.03},
        ],
    },
}


def _world(tmp_path: Path, name: str) -> Path:
    doc = {"name": name, "seed": 0, **WORLDS[name], "robot": {"start": [-0.5, 0.0, 0]}}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _learning_config():
    """The shipped config (floor learning is on by default), checked to say so."""
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    assert cfg.policy.learn_new_floors
    return cfg


def _run(tmp_path: Path, name: str, seed: int, duration: float = 90.0):
    cfg = _learning_config()
    s = run_sim(
        cfg,
        world_path=_world(tmp_path, name),
        seed=seed,
        duration_s=duration,
        log_dir=str(tmp_path / "logs"),
        rays_per_zone=64,
        keep_decisions=True,
    )
    events = read_events(Path(s["log_dir"]))
    learned = [e for e in events if e.kind == "floor" and e.data.get("learned")]
    return s, learned


def _incidents(summary) -> list:
    return list(summary.get("collisions", [])) + list(summary.get("falls", []))


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_a_new_floor_at_the_same_height_is_learned_and_crossed(tmp_path, seed):
    s, learned = _run(tmp_path, "new_floor", seed)
    assert learned, "the robot never learned the carpet"
    assert not _incidents(s)
    assert assert_fits_start_near_rest(s["_decisions"]) >= 2  # calibration, the new floor
    xs = [d.pose[0] for d in s["_decisions"] if d.pose is not None]
    assert max(xs) > 1.3, f"never on the carpet (x reached {max(xs):.2f} m)"


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_a_glossy_floor_after_a_carpet_is_crossed(tmp_path, seed):
    """Tile after the carpet: the tile returns little at grazing incidence, so its far
    zones' returns end 5-8 bins nearer than the carpet's, past the detection window. The
    test of a floor to learn asks only that they reach the window's end; before (the
    strict test), seed 0 turned at the tile's edge for the rest of the run (x <= 3.99 m),
    and seed 2 refused to learn it once: "zone 3: return ends nearer (bin 50, floor 55.3)"
    (the window's last bin there is 48)."""
    s, learned = _run(tmp_path, "carpet_then_tile", seed, duration=120.0)
    assert not _incidents(s), _incidents(s)
    xs = [d.pose[0] for d in s["_decisions"] if d.pose is not None]
    assert max(xs) > 5.0, f"never across the tile (x reached {max(xs):.2f} m; {len(learned)} learned)"
    refused = [
        e.message
        for e in read_events(Path(s["log_dir"]))
        if e.kind == "floor" and e.data.get("learned") is False and "ends nearer" in e.message
    ]
    assert not refused, refused


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_an_object_on_the_new_floor_is_still_avoided(tmp_path, seed):
    s, _ = _run(tmp_path, "new_floor_ball", seed)
    assert not [c for c in s.get("collisions", []) if c.get("height_m", 1.0) >= 0.02], s


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_a_small_object_on_a_third_floor_is_not_driven_into(tmp_path, seed):
    """Two ways a learned floor hid the cap (seed 1 here before the fix; the shipped floors
    world, seeds 1-3): a model fitted on frames that straddled the paper-carpet boundary
    accepted the solid carpet and the cap on it; and learning started on the cap itself
    (plane-like: it returns no earlier than the floor) once it was under the view's near
    edge, and drove onto it. Seed 0 (a strict known failure from the sixth session to
    2026-12-24's ninth): the right sensor located the cap 1.6 cm from where it was in the
    frame before its block and 4 cm too far in the blocking frame, and only the second went
    into the map; after a turn left the robot drove along it with the cap 1-2 cm inside
    its footprint. The frames that built a block now go into the map with it."""
    s, _ = _run(tmp_path, "third_floor_cap", seed)
    assert not _incidents(s), _incidents(s)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_a_new_floor_that_ends_in_a_cliff_does_not_take_the_robot_over_it(tmp_path, seed):
    s, _ = _run(tmp_path, "new_floor_cliff", seed)
    assert not s.get("falls"), s.get("falls")


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_steps_and_divots_are_never_learned(tmp_path, seed):
    _, learned = _run(tmp_path, "steps", seed, duration=60.0)
    assert not learned, [e.message for e in learned]


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_objects_walls_and_edges_of_one_floor_are_never_learned(tmp_path, seed):
    """The default world: one floor (carpet), the paper's objects, a wall, table edges."""
    cfg = _learning_config()
    s = run_sim(
        cfg,
        world_path=ROOT / "configs/worlds/default.yaml",
        seed=seed,
        duration_s=60.0,
        log_dir=str(tmp_path / "logs"),
        rays_per_zone=64,
    )
    events = read_events(Path(s["log_dir"]))
    assert not [e for e in events if e.kind == "floor" and e.data.get("learned")]
    assert not s.get("falls")


@pytest.mark.slow
@pytest.mark.parametrize(
    "material",
    [
        "white_paper",
        "patterned_carpet",
        "tile",
        "wood",
        "solid_carpet",
        "dark_floor",
    ],
)
def test_clear_floors_stay_within_the_false_stop_budget(tmp_path, material):
    """Open floors, nothing on them, edges 100 m away (the benchmark's worlds): every
    avoidance is a false one. At the default budget (1 an hour) three seeds of two
    simulated minutes (~5 min of driving) expect 0.08 false stops; more than one would
    put the budget's promise at a 0.3 % chance. (The old two-of-three rule made 31 in
    four minutes on wood.) Seeds are independent drives; frames within a drive are not,
    which is why the unit is a run. Over longer drives the benchmark still measures more
    false stops than the budget on some floors (README, Measured): this test is a lower bar."""
    path = ROOT / "configs/worlds/bench" / f"open_{material}.yaml"
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    avoid = 0
    for seed in SEEDS:
        s = run_sim(cfg, world_path=path, seed=seed, duration_s=120.0,
                    log_dir=str(tmp_path / "logs"), rays_per_zone=64)
        assert s.get("exit_code", 0) == 0, s.get("faults")
        avoid += int(s["avoidance_entries"])
    assert avoid <= 1, f"{avoid} false avoidances in {len(SEEDS)} x 120 s on {material}"


@pytest.mark.slow
def test_the_robot_path_on_the_pty_fakes_uses_the_same_rules(tmp_path):  # default config
    """The real TMF8820 and Create 2 drivers on pty fakes fed by the simulator (the
    robot's code path): the validation stretch runs, the budgeted decision drives, and
    replay reproduces it."""
    from robot_app.logbook import read_decisions
    from robot_app.replay_run import run_replay
    from robot_app.serial_sim import run_sim_serial

    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    assert cfg.policy.decision == "budget" and cfg.calibration.validation_frames > 0
    s = run_sim_serial(
        cfg,
        world_path=ROOT / "configs/worlds/default.yaml",
        seed=0,
        duration_s=25.0,
        log_dir=str(tmp_path),
        rays_per_zone=16,
    )
    assert s["exit_code"] == 0, s
    events = read_events(Path(s["log_dir"]))
    assert {e.data["sensor"] for e in events if e.kind == "validation"} == set(s["frames"])
    decisions = read_decisions(Path(s["log_dir"]))
    driving = [d for d in decisions if d.command.state in ("driving", "avoiding")]
    assert driving, "never drove after calibrating"
    assert all(
        all(x.log_p_value <= 0 for x in d.detections.values()) for d in driving
    )
    rep = run_replay(Path(s["log_dir"]), log_dir=str(tmp_path / "replays"))
    assert rep["check"], rep["check_message"]


@pytest.mark.slow
def test_an_object_ahead_while_learning_a_floor_ends_the_learning(tmp_path):
    """The shipped floors world, seed 2, at the emulator's default 256 rays: on the drive
    onto the solid carpet the new floor's model failed twice on its last frames, which
    located a 1.2 cm bottle cap 0.45 m ahead; the core drove on, refitted on frames that
    held the cap and ran it over (57.6 s). Then the learning ended there and the robot
    kept clear. Since learning starts only while a blocked sensor's frames deviate in a
    row, this seed no longer starts learning the solid carpet within 70 s (its frames
    in full view do not deviate); the rule itself is tested on emulated frames
    (``test_validation_stretch``). Here: no incident, and a learning that ends for
    something ahead says why."""
    s = run_sim(
        _learning_config(),
        world_path=ROOT / "configs/worlds/floors.yaml",
        seed=2,
        duration_s=70.0,
        log_dir=str(tmp_path / "logs"),
        rays_per_zone=256,
    )
    assert not _incidents(s), _incidents(s)
    events = read_events(Path(s["log_dir"]))
    ended = [e.message for e in events if "something ahead in the new floor" in e.message]
    assert all(" return, first at " in m for m in ended), ended


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_a_cap_under_the_near_edge_is_not_learned_as_a_floor(tmp_path, seed):
    """A straight approach to a 1.2 cm bottle cap 4 m ahead on white paper, at the
    emulator's default 256 rays (``bench_reach.py``; seeds 1 and 2 touched it): the
    centre sensor was blocked by frames that deviated with no range read; once the cap
    was under the view's near edge its frames no longer deviated, every sensor's frame
    was plane-like, and the floor learning started ("a plane where the floor is") and
    drove onto the cap. Now learning waits for a blocked sensor's frames to deviate in a
    row (a new floor in view does, a small object at the near edge now and then); a
    learning that starts ends once the deviation has left the view with a spot in the
    path that no view contains; and a block's lead frames are mapped with it."""
    from tests.benchmarks.bench_reach import _world as reach_world

    world = tmp_path / "reach.yaml"
    world.write_text(yaml.safe_dump(reach_world("bottle_cap", "white_paper", seed)))
    s = run_sim(
        _learning_config(),
        world_path=world,
        seed=seed,
        duration_s=40.0,
        log_dir=str(tmp_path / "logs"),
        rays_per_zone=256,
        keep_decisions=True,
    )
    assert not _incidents(s), _incidents(s)
    xs = [d.pose[0] for d in s["_decisions"] if d.pose is not None]
    assert max(xs) > 3.5, f"never near the cap (x reached {max(xs):.2f} m)"
