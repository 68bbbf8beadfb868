import pytest

from drivers.labjson import read_lab_json
from robot_app.evaluation.datasets import plane_sweep_path


@pytest.fixture(scope="session")
def real_frames():
    """The 159 real captures as Frame records (through the lab JSON importer)."""
    return [c.frame for c in read_lab_json(plane_sweep_path(), sensor="s0")]
