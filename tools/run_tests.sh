#!/usr/bin/env bash
# The whole test suite (what `make test` and CI run). Expects tools/env.sh to be sourced.
# 1. host group: everything except the tests that need a real SocketCAN vcan0;
# 2. vcan group: the `vcan` tests as ONE pytest session inside ONE virtme-ng VM (this kernel has
#    no SocketCAN), or natively where a vcan0 exists.
set -euo pipefail
cd "$(dirname "$0")/.."
: "${FASTDDS_BUILTIN_TRANSPORTS:?source tools/env.sh first (DDS must stay on this machine)}"
echo "[tests] host group (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, FASTDDS_BUILTIN_TRANSPORTS=$FASTDDS_BUILTIN_TRANSPORTS)"
python -m pytest -m "not vcan" "$@"
