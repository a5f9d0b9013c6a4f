"""Where the real gait data is, for every test folder (a module with a unique name: test folders
have no __init__.py, so `from conftest import ...` would pick whichever conftest came first)."""
import pathlib

import pytest
from hexo_motion.datasets.gait_data import gait_data_dir

GAIT_DATA = gait_data_dir()


def gait_file(name: str) -> pathlib.Path:
    """Path of one real gait data file, skipping the calling test when it is missing."""
    path = GAIT_DATA / name
    if not path.is_file():
        pytest.skip(f"real gait data file {path} not found (set HEXO_GAIT_DATA)")
    return path
