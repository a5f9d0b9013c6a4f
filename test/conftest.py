"""Suite-wide guards: DDS traffic stays on this machine, and shared real data is located once."""
import os
import pathlib

import pytest

from support.gait_data import GAIT_DATA  # noqa: E402  (test/ is on sys.path: this file's folder)

# Never let a test's DDS participant use UDP (multicast discovery would leave the machine).
os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = "SHM"
os.environ.setdefault("ROS_DOMAIN_ID", str((os.getpid() % 200) + 10))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # small matrices: threading only costs (see tools/env.sh)


@pytest.fixture(scope="session")
def gait_data_dir() -> pathlib.Path:
    """The real gait data folder, or a clean skip when it is absent (a user's fresh machine)."""
    if not GAIT_DATA.is_dir():
        pytest.skip(f"real gait data not found at {GAIT_DATA} (set HEXO_GAIT_DATA)")
    return GAIT_DATA

