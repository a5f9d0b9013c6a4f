#!/usr/bin/env bash
# The whole test suite (what `make test` and CI run). Expects tools/env.sh to be sourced.
# 1. host group: everything except the tests that need a real SocketCAN vcan0;
# 2. vcan group: test/vcan as ONE pytest session inside ONE virtme-ng VM (this kernel has no
#    SocketCAN; tools/vcan_vm.sh installs what it needs), or natively where a vcan0 works.
#    The group fails when it ran 0 tests or skipped them all: it can never pass silently.
# Arguments are pytest options/paths for both groups. HEXO_VCAN_MODE=auto|vm|native|off
# (default auto: native when vcan0 and AF_CAN work here, else the VM; off skips the group, loudly).
# Both groups always run; the exit code is non-zero when either failed.
set -euo pipefail
cd "$(dirname "$0")/.."
: "${FASTDDS_BUILTIN_TRANSPORTS:?source tools/env.sh first (DDS must stay on this machine)}"
echo "[tests] host group (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, FASTDDS_BUILTIN_TRANSPORTS=$FASTDDS_BUILTIN_TRANSPORTS)"
host_rc=0
python -m pytest -m "not vcan" --durations=25 "$@" || host_rc=$?

vcan_rc=0
case "${HEXO_VCAN_MODE:-auto}" in
  off) echo "[tests] vcan group NOT RUN (HEXO_VCAN_MODE=off)" ;;
  vm) echo "[tests] vcan group in a virtme-ng VM"; tools/vcan_vm.sh "$@" || vcan_rc=$? ;;
  native) echo "[tests] vcan group natively"; tools/vcan_vm.sh --native "$@" || vcan_rc=$? ;;
  auto) echo "[tests] vcan group (native vcan0 if usable, else a virtme-ng VM)"
        tools/vcan_vm.sh --auto "$@" || vcan_rc=$? ;;
  *) echo "[tests] unknown HEXO_VCAN_MODE=${HEXO_VCAN_MODE} (auto|vm|native|off)"; vcan_rc=2 ;;
esac

echo "[tests] host group exit $host_rc, vcan group exit $vcan_rc"
[ "$host_rc" -eq 0 ] && [ "$vcan_rc" -eq 0 ]
