#!/usr/bin/env bash
# Create/refresh the project virtual environment with the pinned ROS 2 Jazzy wheels and tools,
# then point the wheels' exported CMake files at THIS interpreter's include dirs.
#
# Why the rewrite: the ros-jazzy-* wheels are built in a manylinux container and their
# *_rosidl_generator_pyExport.cmake files hard-code /opt/python/cp311-cp311/... include paths.
# Building our own interface package (hexo_msgs) against them needs the real Python and numpy
# include directories of the venv's interpreter.
set -euo pipefail
VENV=${1:?usage: bootstrap_venv.sh VENV_DIR REQUIREMENTS}
REQ=${2:?usage: bootstrap_venv.sh VENV_DIR REQUIREMENTS}
PYTHON=${PYTHON:-python3}

if [ ! -x "$VENV/bin/python" ]; then
  echo "[bootstrap] creating virtual environment $VENV"
  "$PYTHON" -m venv "$VENV"
fi
echo "[bootstrap] installing pinned requirements from $REQ"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQ"

"$VENV/bin/python" - "$VENV" <<'PY'
import pathlib, sys, sysconfig
import numpy
venv = pathlib.Path(sys.argv[1])
py_inc = sysconfig.get_paths()["include"]
np_inc = numpy.get_include()
old_np = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
old_py = "/opt/python/cp311-cp311/include/python3.11"
changed = 0
for path in list(venv.glob("share/**/*.cmake")) + list(venv.glob("lib/**/*.cmake")):
    text = path.read_text()
    if "/opt/python/cp311-cp311" not in text:
        continue
    new = text.replace(old_np, np_inc).replace(old_py, py_inc)
    if new != text:
        path.write_text(new)
        changed += 1
print(f"[bootstrap] CMake include paths rewritten in {changed} files -> {py_inc}, {np_inc}")
PY
