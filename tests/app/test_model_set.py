"""A models folder is saved whole or not at all (issue 21: SIGTERM during
``calibrate --append DIR`` after the first model file left DIR mixed, then refused).

A real subprocess saves a set and is killed (SIGKILL: no cleanup runs) at each point of
the save: inside the writer after the first file, after the index, between the two
renames, after the swap. Afterwards the folder, once recovered (as every load does),
holds exactly the old set or exactly the new one."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.errors import ConfigError, ModelFileError
from robot_app.model_set import (
    INDEX,
    model_file,
    recover_model_set,
    retired_dir,
    save_model_set,
    staging_dir,
)

ROOT = Path(__file__).resolve().parents[2]
SENSORS = ("right", "centre", "left")


def write_set(tag: str, kill_after: int | None = None):
    """A writer like ``calibration._save_models``: one file per sensor, the frames, the
    index last. ``kill_after``: SIGKILL this process after that many files."""

    def write(d: Path) -> None:
        import os

        files = [*(f"{s}.npz" for s in SENSORS), "calibration.tmflog"]
        for i, name in enumerate(files):
            (d / name).write_text(f"{tag}:{name}")
            if kill_after is not None and i + 1 == kill_after:
                os.kill(os.getpid(), signal.SIGKILL)
        (d / INDEX).write_text(json.dumps({s: {"kind": tag, "range_m": 0.5} for s in SENSORS}))

    return write


def contents(d: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(d.iterdir())}


def expected(tag: str) -> dict[str, str]:
    files = [*(f"{s}.npz" for s in SENSORS), "calibration.tmflog"]
    out = {n: f"{tag}:{n}" for n in files}
    out[INDEX] = json.dumps({s: {"kind": tag, "range_m": 0.5} for s in SENSORS})
    return dict(sorted(out.items()))


CHILD = f"""
import os, signal, sys
sys.path.insert(0, {str(ROOT)!r})
from pathlib import Path
import robot_app.model_set as ms
from tests.app.test_model_set import SENSORS, write_set
point = sys.argv[2]
real_rename = os.rename
calls = []
def rename(a, b):
    real_rename(a, b)
    calls.append(b)
    if point == f"after-rename-{{len(calls)}}":
        os.kill(os.getpid(), signal.SIGKILL)
ms.os.rename = rename
kill_after = int(point.split("-")[1]) if point.startswith("file-") else None
ms.save_model_set(Path(sys.argv[1]), SENSORS, write_set("new", kill_after))
"""

POINTS = ["file-1", "file-2", "file-4", "after-rename-1", "after-rename-2", "none"]


@pytest.mark.parametrize("first_save", [False, True], ids=["replace", "first"])
def test_a_save_killed_at_any_point_leaves_the_old_set_or_the_new(tmp_path, first_save):
    for point in POINTS:
        d = tmp_path / point / "models"
        d.parent.mkdir()
        if not first_save:
            save_model_set(d, SENSORS, write_set("old"))
            assert contents(d) == expected("old")
        r = subprocess.run(
            [sys.executable, "-c", CHILD, str(d), point], capture_output=True, text=True
        )
        killed = point != "none" and not (first_save and point == "after-rename-2")
        if killed:
            assert r.returncode == -signal.SIGKILL, (point, r.stderr)
        else:
            assert r.returncode in (0, -signal.SIGKILL), (point, r.stderr)
        recover_model_set(d)  # what every load does first
        leftovers = sorted(p.name for p in d.parent.iterdir())
        assert leftovers == ["models"] or (
            not d.exists() and first_save and leftovers == []
        ), (point, leftovers)
        got = contents(d) if d.exists() else None
        assert got in (expected("new"), None if first_save else expected("old")), (point, got)
        if point in ("after-rename-2", "none") or (point == "after-rename-1" and first_save):
            assert got == expected("new"), point  # the swap was done: the new set


def test_a_writer_that_fails_between_files_leaves_the_old_set(tmp_path):
    d = tmp_path / "models"
    save_model_set(d, SENSORS, write_set("old"))

    def failing(folder: Path) -> None:
        (folder / "right.npz").write_text("new:right.npz")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        save_model_set(d, SENSORS, failing)
    assert contents(d) == expected("old")
    assert not staging_dir(d).exists() and not retired_dir(d).exists()


def test_a_set_without_its_index_is_never_swapped_in(tmp_path):
    d = tmp_path / "models"
    save_model_set(d, SENSORS, write_set("old"))
    with pytest.raises(ModelFileError, match=INDEX):
        save_model_set(d, SENSORS, lambda f: (f / "right.npz").write_text("x"))
    assert contents(d) == expected("old")


def test_a_folder_with_other_files_is_refused_not_swapped_away(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("keep me")
    with pytest.raises(ModelFileError, match=r"notes\.txt"):
        save_model_set(d, SENSORS, write_set("new"))
    assert contents(d) == {"notes.txt": "keep me"}


def test_a_symlinked_folder_stays_a_link_to_the_new_set(tmp_path):
    real = tmp_path / "real"
    save_model_set(real, SENSORS, write_set("old"))
    link = tmp_path / "link"
    link.symlink_to(real)
    save_model_set(link, SENSORS, write_set("new"))
    assert link.is_symlink() and contents(link) == expected("new")


@pytest.mark.parametrize("name", ["../../x", "/etc/x", "a\x00b", "a\nb", "..", ""])
def test_names_that_become_paths_are_checked_before_anything_is_written(tmp_path, name):
    d = tmp_path / "logs" / "s" / "models"
    with pytest.raises(ConfigError, match="a sensor name"):
        save_model_set(d, [name], write_set("new"))
    with pytest.raises(ConfigError, match="a sensor name"):
        model_file(d, name)
    assert not (tmp_path / "logs").exists() and not (tmp_path / "x.npz").exists()


def test_calibration_saves_and_loads_through_the_set(tmp_path, monkeypatch):
    """``save_models`` goes through the set (a failure mid-save leaves the old one), and
    ``read_index`` recovers a half-done swap before it reads."""
    from robot_app import calibration

    d = tmp_path / "models"
    save_model_set(d, SENSORS, write_set("old"))
    # a swap that died between its two renames: no folder, a complete new set beside it
    staging = staging_dir(d)
    staging.mkdir()
    write_set("new")(staging)
    d.rename(retired_dir(d))
    assert calibration.read_index(d) == {s: {"kind": "new", "range_m": 0.5} for s in SENSORS}
    assert not retired_dir(d).exists() and not staging.exists()

    class Det:
        kind, range_m, hash = "histogram", 0.5, "h"

        def __init__(self, name: str, fail: bool) -> None:
            self.name, self.fail = name, fail

        def save(self, folder: Path) -> None:
            if self.fail:
                raise OSError(28, "No space left on device")
            (folder / f"{self.name}.npz").write_text("newer")

    dets = {"right": Det("right", False), "centre": Det("centre", True)}
    with pytest.raises(OSError):
        calibration.save_models(d, dets, {})
    assert contents(d) == expected("new")
