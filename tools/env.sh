# Source this file to get the workspace environment (what `make shell` does).
# It replaces `source /opt/ros/jazzy/setup.bash && source install/setup.bash` on a machine
# where ROS 2 comes from PyPI wheels inside a venv.
_hexo_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export HEXO_ROOT="$_hexo_root"
export HEXO_VENV="${HEXO_VENV:-$_hexo_root/.venv}"
export HEXO_INSTALL="${HEXO_INSTALL:-$_hexo_root/install}"
# The venv's pythonX.Y folder name, without starting Python (costs seconds inside the test VM).
_pyver=$(basename "$(ls -d "$HEXO_VENV"/lib/python3.* 2>/dev/null | head -n1)")
export VIRTUAL_ENV="$HEXO_VENV"
export PATH="$HEXO_INSTALL/bin:$HEXO_VENV/bin:$PATH"
# Every node is also a console script: put the ament executable folders (lib/<pkg>) on PATH too.
for _d in "$HEXO_INSTALL"/lib/hexo_*/; do [ -d "$_d" ] && PATH="${_d%/}:$PATH"; done
unset _d
export AMENT_PREFIX_PATH="$HEXO_INSTALL:$HEXO_VENV"
export COLCON_PREFIX_PATH="$HEXO_INSTALL"
export PYTHONPATH="$HEXO_INSTALL/lib/$_pyver/site-packages${PYTHONPATH:+:$PYTHONPATH}"
export LD_LIBRARY_PATH="$HEXO_INSTALL/lib:$HEXO_VENV/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# DDS stays on this machine: shared-memory transport only, and a domain of our own.
export FASTDDS_BUILTIN_TRANSPORTS="${FASTDDS_BUILTIN_TRANSPORTS:-SHM}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 200) + 10 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
# One BLAS thread: our matrices are small (<= 200x200), where OpenBLAS threading on this 2-core
# machine costs 100x (measured: np.linalg.solve 110x110 15-140 ms threaded, 0.14 ms single).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
unset _hexo_root _pyver
