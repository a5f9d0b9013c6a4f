#!/usr/bin/env bash
# Resolve tools/requirements.in in a scratch venv and write the exact resolved set to requirements.txt.
# (pip freeze is not usable: the ROS wheels also register inner dist-infos such as action_msgs.)
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
python3 -m venv "$tmp/v"
"$tmp/v/bin/pip" install -r tools/requirements.in | tee "$tmp/log"
{ echo "# Pinned Python dependencies of the whole workspace (the exact set pip resolved for the"
  echo "# top-level list in tools/requirements.in). Regenerate with tools/pin_requirements.sh."
  grep "Successfully installed" "$tmp/log" | sed 's/Successfully installed //' | tr ' ' '\n' \
    | sed -E 's/^(.*)-([^-]+)$/\1==\2/' | sort -f
  echo "setuptools==$("$tmp/v/bin/python" -c 'import setuptools;print(setuptools.__version__)')"
} > requirements.txt
rm -rf "$tmp"
