"""A models folder saved whole or not at all.

A models folder (``models/`` of a session, or ``calibrate --append DIR``) holds one file
per sensor, the calibration frames and ``models.json``; a reader trusts them together.
Writing them one by one into the folder leaves it mixed when the writer dies between two
files (SIGTERM, a full disk, a power loss), and a mixed folder is refused on load. So
``save_model_set`` writes the whole set into a fresh folder beside the target
(``.<name>.saving``), index last, and then swaps it in with two renames::

    DIR -> .DIR.old      (skipped when DIR does not exist yet)
    .DIR.saving -> DIR
    remove .DIR.old

Whatever instant the writer dies at, the folders left are one of: DIR (old) with a
partial ``.saving``; ``.old`` with a complete ``.saving`` and no DIR (between the
renames); DIR (new) with ``.old``. ``recover_model_set`` (run by every save and every
load) turns each into DIR holding the old set or the new one, never a mix.

A folder that holds anything but a model set (other files) is refused rather than
swapped away. Names that become file names are checked with the config's rule
(``drivers.schema.check_name``) before anything is written.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

from drivers.errors import ModelFileError
from drivers.schema import check_name

log = logging.getLogger(__name__)

INDEX = "models.json"  # robot_app.calibration.INDEX: written last, so it marks a set done
_SET_NAMES = (INDEX, "calibration.tmflog")
_SET_SUFFIXES = (".npz", ".tmp")  # model files, and a save's temporary files


def staging_dir(directory: Path) -> Path:
    return directory.parent / f".{directory.name}.saving"


def retired_dir(directory: Path) -> Path:
    return directory.parent / f".{directory.name}.old"


def model_file(directory: str | os.PathLike, name: str, suffix: str = ".npz") -> Path:
    """``directory/<name><suffix>``, with ``name`` checked as a file name first."""
    check_name(name, f"{directory}", "a sensor name")
    return Path(directory) / f"{name}{suffix}"


def load_sensor_model(directory: str | os.PathLike, name: str, kind: str, range_m: float):
    """The ``SensorDetector`` of sensor ``name`` from ``directory/<name>.npz``: the name
    checked as a file name, the model checked to take this sensor's frames (its zone and
    bin counts), so that a model fitted for another sensor is refused here, naming the
    file, not at the first frame of a run."""
    from robot_app.sensor_models import SensorDetector  # the detectors: scikit-learn

    path = model_file(directory, name)
    det = SensorDetector.load(name, kind, range_m, path)
    check_fits_frames(det.model, path)
    return det


def check_fits_frames(model, path: str | os.PathLike) -> None:
    """``ModelFileError`` naming ``path`` unless ``model`` takes TMF8820 frames: 9 zones
    and (a histogram model) 128 bins per zone."""
    from drivers.tmf8820.frame import N_BINS, N_ZONES

    zones = getattr(model, "n_zones_", None)
    bins = getattr(model, "n_bins_", None)
    if zones != N_ZONES or bins not in (None, N_BINS):
        shape = f"{zones} zones" + (f" of {bins} bins" if bins is not None else "")
        want = f"{N_ZONES} zones" + (f" of {N_BINS} bins" if bins is not None else "")
        raise ModelFileError(
            f"{path}: the model was fitted on frames of {shape}; this sensor's frames have "
            f"{want} (a model of another sensor or mode?); recalibrate"
        )


def _target(directory: str | os.PathLike) -> Path:
    """The folder itself: a symlink to a folder is followed (the link stays a link)."""
    return Path(os.path.realpath(directory))


def _foreign(directory: Path) -> list[str]:
    return sorted(
        p.name
        for p in directory.iterdir()
        if not (p.is_file() and (p.name in _SET_NAMES or p.name.endswith(_SET_SUFFIXES)))
    )


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def save_model_set(
    directory: str | os.PathLike, names: Iterable[str], write: Callable[[Path], None]
) -> None:
    """Save a model set into ``directory`` all or nothing: ``write(folder)`` fills a fresh
    folder (its last file ``models.json``), which then replaces ``directory``.

    ``names`` (the sensors) are checked as file names before anything is written. A
    ``directory`` holding other files than a model set's is refused (``ModelFileError``):
    its files would be swapped away.
    """
    directory = _target(directory)
    for name in names:
        check_name(name, f"{directory}", "a sensor name")
    recover_model_set(directory)
    if directory.exists():
        if not directory.is_dir():
            raise ModelFileError(f"{directory}: not a folder; cannot save models there")
        if foreign := _foreign(directory):
            raise ModelFileError(
                f"{directory}: holds {', '.join(foreign[:5])} besides a model set; save the "
                "models into an empty folder or a models folder"
            )
    new, old = staging_dir(directory), retired_dir(directory)
    if new.exists():
        shutil.rmtree(new)
    new.mkdir(parents=True)
    try:
        write(new)
        if not (new / INDEX).is_file():
            raise ModelFileError(f"{directory}: the model set was written without its {INDEX}")
        _fsync_dir(new)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    if directory.exists():
        os.rename(directory, old)
    os.rename(new, directory)
    _fsync_dir(directory.parent)
    shutil.rmtree(old, ignore_errors=True)


def recover_model_set(directory: str | os.PathLike) -> None:
    """Finish or undo a save that died mid-way (see the module's doc): afterwards
    ``directory`` holds the old set or the new one, or does not exist if it never did."""
    directory = _target(directory)
    new, old = staging_dir(directory), retired_dir(directory)
    if directory.exists():
        if old.exists():  # died after the swap, before the old set was removed
            shutil.rmtree(old, ignore_errors=True)
        if new.exists() and not (new / INDEX).is_file():
            # a save that died before its set was complete: the old set stands. (A
            # complete one is left for its own writer, which may still be swapping.)
            shutil.rmtree(new, ignore_errors=True)
        return
    if new.exists() and (new / INDEX).is_file():  # died between the two renames
        log.warning("%s: finishing an interrupted save of the models", directory)
        os.rename(new, directory)
        shutil.rmtree(old, ignore_errors=True)
    elif old.exists():
        log.warning("%s: undoing an interrupted save of the models", directory)
        os.rename(old, directory)
        shutil.rmtree(new, ignore_errors=True)
    elif new.exists():  # the first save of this folder died before it was complete
        shutil.rmtree(new, ignore_errors=True)
