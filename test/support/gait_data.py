"""Where the real gait data is, for every test folder (test/conftest.py's `gait_data_dir` fixture
and the tests that read one file)."""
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
