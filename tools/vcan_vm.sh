#!/usr/bin/env bash
# The `vcan` test group (test/vcan/) as ONE pytest session over a REAL SocketCAN vcan0.
#
# Where the host kernel has SocketCAN and a vcan0 (a laptop after `modprobe vcan`), the group runs
# natively. Otherwise (this machine, CI) it runs inside ONE throwaway virtme-ng VM that boots a
# Debian kernel with vcan under TCG (no KVM here), sharing the host's root filesystem read-only.
#
#   tools/vcan_vm.sh [pytest args]           boot the VM, run the group inside, exit with its code
#   tools/vcan_vm.sh --auto [pytest args]    native when vcan0 works here, else the VM (run_tests.sh)
#   tools/vcan_vm.sh --native [pytest args]  run the group on this host's vcan0
#   tools/vcan_vm.sh --prepare               only install host packages + fetch the kernel
#   tools/vcan_vm.sh --has-native-vcan       exit 0 when vcan0 exists here and AF_CAN works
# Expects tools/env.sh to be sourced (the VM sources it again inside).
#
# Idempotent set-up, nothing installed by hand: missing Debian packages are installed with apt
# (qemu-system-x86: the emulator; udev: without it virtme-ng-init cannot create the virtio-serial
# port links, so vng returns 255 whatever the command did; busybox-static: the initramfs that
# loads the 9p/virtio modules; kmod: depmod/modprobe; file: vng reads the kernel version with it).
# The kernel package is fetched with `apt-get download`, unpacked with `dpkg -x` into
# .cache/vcan-kernel/<version>/root (virtme-ng finds the modules next to boot/ by walking up to
# lib/modules/<version>), and depmod'ed once.
#
# Results: results/vcan/{junit.xml,pytest.log,rc,timings,artifacts/} (the guest writes them to
# /run/hexo-out, a --rwdir: the guest root is read-only; /tmp and /dev/shm are tmpfs in there).
# The group fails when it ran 0 tests, skipped all of them, or skipped any for want of SocketCAN,
# so a missing vcan0 can never pass CI silently.
# Inside the VM: HEXO_IN_VM=1, HEXO_VCAN_SLOWDOWN (measured Python slowdown, for waits),
# HEXO_VCAN_ARTIFACTS (process logs), HOME/ROS_LOG_DIR under /tmp, FASTDDS_BUILTIN_TRANSPORTS=SHM.
#
# Environment knobs: HEXO_VCAN_KERNEL_PKG (default linux-image-6.1.0-58-amd64; if the archive has
# dropped it, the version linux-image-amd64 depends on is used, with a note), HEXO_VCAN_CACHE,
# HEXO_VCAN_MEMORY (2G), HEXO_VCAN_CPUS (2), HEXO_VCAN_TIMEOUT (s, 1500), HEXO_VCAN_OUT (results
# dir, wiped at start: give each of several parallel runs its own).
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
SELF="$REPO/tools/vcan_vm.sh"
KPKG=${HEXO_VCAN_KERNEL_PKG:-linux-image-6.1.0-58-amd64}
CACHE=${HEXO_VCAN_CACHE:-$REPO/.cache/vcan-kernel}
OUT=${HEXO_VCAN_OUT:-$REPO/results/vcan}
MEMORY=${HEXO_VCAN_MEMORY:-2G}
CPUS=${HEXO_VCAN_CPUS:-2}
TIMEOUT=${HEXO_VCAN_TIMEOUT:-1500}
CHANNEL=${HEXO_VCAN_CHANNEL:-vcan0}
HOST_PACKAGES=(qemu-system-x86 udev busybox-static kmod file iproute2)
# Modules the guest does not need (KVM, AHCI/CD-ROM, crypto accelerators, watchdog, input): not
# probing them halves udev's settle time under TCG.
BLACKLIST=kvm_amd,kvm_intel,kvm,irqbypass,ccp,crct10dif_pclmul,crc32_pclmul,crc32c_intel
BLACKLIST+=,ghash_clmulni_intel,sha512_ssse3,sha256_ssse3,sha1_ssse3,aesni_intel,crypto_simd,cryptd
BLACKLIST+=,sr_mod,cdrom,sg,ahci,libahci,libata,iTCO_wdt,iTCO_vendor_support,intel_pmc_bxt,psmouse
BLACKLIST+=,i6300esb,i2c_i801,i2c_smbus,lpc_ich,pcspkr,serio_raw,evdev,button,watchdog
# Tag of a second, read-only 9p export of the host root that the guest mounts with cache=loose.
ROOT_TAG=hexoroot
# Where the guest sees the results dir (outside the repo, which the guest re-mounts cached).
GUEST_OUT=/run/hexo-out

log() { echo "[vcan] $*" >&2; }
die() { echo "[vcan] ERROR: $*" >&2; exit 1; }

# A fixed pure-Python loop (vcanutil.calibration_seconds): the guest/host ratio is the VM's Python
# slowdown, which test/vcan/conftest.py measures in-process and exports as HEXO_VCAN_SLOWDOWN.
calibrate() { python -c "import sys; sys.path.insert(0, '$REPO/test/vcan'); import vcanutil
print(f'{min(vcanutil.calibration_seconds() for _ in range(5)):.4f}')"; }

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo -n "$@"; else
  die "need root to run: $* (install it by hand or run as root)"; fi; }

apt_update_once() {
  [ -n "${_APT_UPDATED:-}" ] && return 0
  log "apt-get update"
  local i
  for i in 1 2 3 4 5; do  # another apt may hold the lists lock for a moment
    if as_root apt-get update -qq; then _APT_UPDATED=1; return 0; fi
    sleep $((i * 3))
  done
  die "apt-get update failed"
}

ensure_host_packages() {
  command -v dpkg-query >/dev/null || die "not a Debian-based host: install ${HOST_PACKAGES[*]} equivalents by hand"
  local missing=() p
  for p in "${HOST_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  log "installing host packages: ${missing[*]}"
  apt_update_once
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    -o DPkg::Lock::Timeout=600 "${missing[@]}" >/dev/null || die "apt-get install ${missing[*]} failed"
}

# Sets KVER and KROOT (the unpacked package root) for package $KPKG; downloads when not cached.
ensure_kernel() {
  local pkg=$KPKG
  KVER=${pkg#linux-image-}
  KROOT="$CACHE/$KVER/root"
  if [ -f "$CACHE/$KVER/.ready" ] && [ -f "$KROOT/boot/vmlinuz-$KVER" ]; then return 0; fi
  mkdir -p "$CACHE"
  local tmp
  tmp=$(mktemp -d "$CACHE/.fetch.XXXXXX")
  if ! (cd "$tmp" && apt-get download -qq -o APT::Sandbox::User=root "$pkg" 2>/dev/null); then
    apt_update_once
    if ! (cd "$tmp" && apt-get download -qq -o APT::Sandbox::User=root "$pkg" 2>/dev/null); then
      local current
      current=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
      [ -n "$current" ] || { rm -rf "$tmp"; die "cannot download $pkg, and no linux-image-amd64 in apt lists"; }
      log "NOTE: $pkg is no longer in the archive; using $current (set HEXO_VCAN_KERNEL_PKG to pin)"
      pkg=$current; KVER=${pkg#linux-image-}; KROOT="$CACHE/$KVER/root"
      if [ -f "$CACHE/$KVER/.ready" ]; then rm -rf "$tmp"; return 0; fi
      (cd "$tmp" && apt-get download -qq -o APT::Sandbox::User=root "$pkg") || { rm -rf "$tmp"; die "apt-get download $pkg failed"; }
    fi
  fi
  log "unpacking $(basename "$tmp"/*.deb)"
  dpkg -x "$tmp"/*.deb "$tmp/root"
  [ -f "$tmp/root/boot/vmlinuz-$KVER" ] || { rm -rf "$tmp"; die "no boot/vmlinuz-$KVER in $pkg"; }
  # Debian ships no modules.dep; virtme-ng (and the guest's modprobe) need it.
  depmod -b "$tmp/root" "$KVER"
  rm -f "$tmp"/*.deb
  rm -rf "${CACHE:?}/$KVER"
  mkdir -p "$CACHE/$KVER"
  mv "$tmp/root" "$KROOT"
  rmdir "$tmp"
  touch "$CACHE/$KVER/.ready"
}

# Host packages + kernel, serialized between concurrent runs (parallel developers, CI).
prepare() {
  mkdir -p "$CACHE"
  exec 9>"$CACHE/.lock"
  flock 9
  ensure_host_packages
  ensure_kernel
  flock -u 9
}

has_native_vcan() {
  ip link show "$CHANNEL" >/dev/null 2>&1 || return 1
  python - "$CHANNEL" <<'PY' >/dev/null 2>&1
import socket, sys
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind((sys.argv[1],))
PY
}

# Fails when the junit report says the group ran nothing, skipped everything, or skipped any test
# for want of SocketCAN (this script only runs the group where vcan0 works, so that is a bug).
check_junit() {
  python - "$1" <<'PY'
import sys, xml.etree.ElementTree as ET
try:
    root = ET.parse(sys.argv[1]).getroot()
except (OSError, ET.ParseError) as exc:
    sys.exit(f"[vcan] ERROR: no readable junit report ({exc})")
suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
tests = sum(int(s.get("tests", 0)) for s in suites)
skipped = sum(int(s.get("skipped", 0)) for s in suites)
no_can = [c.get("name") for c in root.iter("testcase")
          for sk in c.findall("skipped") if "no SocketCAN" in (sk.get("message") or "")]
print(f"[vcan] group summary: {tests} tests, {skipped} skipped", file=sys.stderr)
if tests == 0:
    sys.exit("[vcan] ERROR: the vcan group ran 0 tests")
if skipped == tests:
    sys.exit("[vcan] ERROR: every vcan test was skipped")
if no_can:
    sys.exit(f"[vcan] ERROR: {len(no_can)} vcan tests skipped for want of SocketCAN: {no_can[:5]}")
PY
}

pytest_args() {  # the group is test/vcan (unless the caller names test paths) + pytest options
  local a common="-m vcan -p no:cacheprovider --junitxml=$OUT/junit.xml -o junit_family=xunit2"
  for a in "$@"; do [ -e "${a%%::*}" ] && { echo "$common"; return; }; done
  echo "test/vcan $common"
}
# Third-party pytest plugins are not loaded for this group (hypothesis alone costs ~10 s of
# start-up under TCG); a vcan test that needs one adds `-p <plugin>` here.
export PYTEST_DISABLE_PLUGIN_AUTOLOAD=1

run_native() {
  rm -rf "$OUT"; mkdir -p "$OUT/artifacts"
  export HEXO_VCAN_ARTIFACTS="$OUT/artifacts"
  log "vcan group natively on $CHANNEL"
  local rc=0
  # shellcheck disable=SC2046
  python -m pytest $(pytest_args "$@") "$@" || rc=$?
  [ $rc -eq 0 ] || return $rc
  check_junit "$OUT/junit.xml"
}

run_vm() {
  : "${HEXO_VENV:?source tools/env.sh first}"
  local t0 t1 t2
  t0=$(date +%s.%N)
  prepare
  command -v vng >/dev/null || die "vng (virtme-ng) not on PATH: source tools/env.sh (it is in the venv)"
  t1=$(date +%s.%N)
  rm -rf "$OUT"; mkdir -p "$OUT"
  # What the guest needs from this shell: the workspace selection and the DDS domain.
  local base_prefix trees=() v
  base_prefix=$("$HEXO_VENV/bin/python" -c 'import sys; print(sys.base_prefix)')
  for v in "$REPO" "$base_prefix" "$HEXO_VENV" "$HEXO_INSTALL"; do
    [ -d "$v" ] && trees+=("$(readlink -f "$v")")
  done
  {
    for v in HEXO_INSTALL HEXO_VENV ROS_DOMAIN_ID PYTHONPATH HEXO_GAIT_DATA CI HEXO_VCAN_CHANNEL; do
      [ -n "${!v+x}" ] && printf 'export %s=%q\n' "$v" "${!v}"
    done
    printf 'export HEXO_VM_CACHED_TREES=%q\n' "$(IFS=:; echo "${trees[*]}")"
    printf 'export HEXO_HOST_CALIBRATION=%q\n' "$(calibrate)"
  } > "$OUT/guest.env"
  # The pytest arguments, NUL-separated (no quoting through the kernel command line).
  if [ $# -gt 0 ]; then printf '%s\0' "$@" > "$OUT/pytest.args"; else : > "$OUT/pytest.args"; fi
  log "booting $KVER under TCG (memory $MEMORY, $CPUS vCPUs); results in ${OUT#"$REPO"/}"
  local rc=0
  timeout -k 20 "$TIMEOUT" vng --run "$KROOT/boot/vmlinuz-$KVER" --disable-kvm --force-9p \
    --memory "$MEMORY" --cpus "$CPUS" --rwdir "$GUEST_OUT=$OUT" \
    --append "modprobe.blacklist=$BLACKLIST" \
    --exec "bash $SELF --guest $GUEST_OUT" \
    --qemu-opts="-virtfs local,path=/,mount_tag=$ROOT_TAG,security_model=none,readonly=on,multidevs=remap" \
    < /dev/null 2>&1 | cat || rc=$?
  # (| cat: qemu re-opens /proc/self/fd/1 for the guest's output; on a regular file that new open
  #  has its own offset and truncates, garbling `... > log`. Through a pipe it stays in order.)
  t2=$(date +%s.%N)
  if [ -f "$OUT/rc" ]; then
    rc=$(cat "$OUT/rc")
  else
    log "ERROR: the VM ended (vng exit $rc) before the tests reported; see output above"
    [ "$rc" -eq 0 ] && rc=1
  fi
  python - "$OUT" "$t0" "$t1" "$t2" <<'PY' >&2 || true
import sys, pathlib
out, t0, t1, t2 = pathlib.Path(sys.argv[1]), *map(float, sys.argv[2:])
kv = {}
for line in (out / "timings").read_text().split() if (out / "timings").exists() else []:
    k, _, v = line.partition("=")
    kv[k] = float(v)
host = float(next(l.split("=", 1)[1] for l in (out / "guest.env").read_text().splitlines()
                  if l.startswith("export HEXO_HOST_CALIBRATION=")))
parts = [f"prepare {t1 - t0:.1f} s", f"VM total {t2 - t1:.1f} s"]
if "boot" in kv:
    parts.append(f"boot to guest script {kv['boot']:.1f} s (guest clock)")
if "setup" in kv and "boot" in kv:
    parts.append(f"guest set-up {kv['setup'] - kv['boot']:.1f} s")
if "pytest" in kv:
    parts.append(f"pytest session {kv['pytest']:.1f} s (guest clock)")
if "end" in kv:
    parts.append(f"VM start+power-off overhead {t2 - t1 - kv['end']:.1f} s")
if "calibration" in kv:
    parts.append(f"python slowdown x{kv['calibration'] / host:.1f}")
print("[vcan] timings: " + ", ".join(parts))
PY
  [ "$rc" -eq 0 ] || return "$rc"
  check_junit "$OUT/junit.xml"
}

# ---------------------------------------------------------------- inside the VM
run_guest() {
  OUT=$1
  # Whatever stops this script, the host learns an exit code (never a silent 0).
  trap '_rc=$?; [ -f "$OUT/rc" ] || echo "$_rc" > "$OUT/rc"' EXIT
  local boot
  boot=$(cut -d' ' -f1 /proc/uptime)
  # shellcheck disable=SC1091
  source "$OUT/guest.env"
  echo "boot=$boot" > "$OUT/timings"
  # 1. The repo and the Python trees through a cache=loose 9p mount: the default root mount has
  #    no cache, and every stat/open of an import (sys.path starts with the cwd, the repo) is a
  #    host round trip under TCG (rclpy+can+cantools import: ~54 s uncached, ~14-25 s cached).
  #    Read-only and not changed during the run, so "loose" is safe. Results go to $GUEST_OUT.
  mkdir -p /run/hexo-root
  if mount -t 9p -o ro,trans=virtio,version=9p2000.L,cache=loose,msize=524288,access=any \
      "$ROOT_TAG" /run/hexo-root 2>"$OUT/mount.err"; then
    local d
    for d in ${HEXO_VM_CACHED_TREES//:/ }; do mount --bind "/run/hexo-root$d" "$d" || true; done
  else
    echo "[vcan-guest] cached 9p mount failed (slower imports): $(cat "$OUT/mount.err")"
  fi
  # 2. The real virtual CAN.
  modprobe vcan && modprobe can_raw || { echo "[vcan-guest] modprobe vcan failed"; echo 1 > "$OUT/rc"; exit 1; }
  ip link add dev "${HEXO_VCAN_CHANNEL:-vcan0}" type vcan
  ip link set "${HEXO_VCAN_CHANNEL:-vcan0}" txqueuelen 1000 up
  # 3. Writable places: the root (and /root) are read-only in the guest; /tmp is a tmpfs overlay.
  export HOME=/tmp/hexo-home ROS_HOME=/tmp/hexo-home/.ros ROS_LOG_DIR=/tmp/hexo-home/.ros/log
  mkdir -p "$ROS_LOG_DIR"
  export PYTHONDONTWRITEBYTECODE=1 HEXO_IN_VM=1 HEXO_VCAN_ARTIFACTS="$OUT/artifacts"
  mkdir -p "$HEXO_VCAN_ARTIFACTS"
  cd "$REPO"
  # shellcheck disable=SC1091
  source tools/env.sh
  export FASTDDS_BUILTIN_TRANSPORTS=SHM  # /dev/shm is a writable tmpfs in the guest
  echo "setup=$(cut -d' ' -f1 /proc/uptime)" >> "$OUT/timings"
  export HEXO_VCAN_TIMINGS="$OUT/timings"  # conftest appends calibration=<s> (the slowdown)
  echo "[vcan-guest] $(uname -r), $CHANNEL up, booted in ${boot} s"
  local args=()
  mapfile -d '' args < "$OUT/pytest.args"
  local t0 rc=0
  t0=$(cut -d' ' -f1 /proc/uptime)
  set +e
  # shellcheck disable=SC2046
  python -m pytest $(pytest_args "${args[@]}") "${args[@]}" 2>&1 | tee "$OUT/pytest.log"
  rc=${PIPESTATUS[0]}
  set -e
  echo "pytest=$(awk -v t0="$t0" '{print $1 - t0}' /proc/uptime)" >> "$OUT/timings"
  echo "end=$(cut -d' ' -f1 /proc/uptime)" >> "$OUT/timings"
  echo "$rc" > "$OUT/rc"
  sync
  exit "$rc"
}

case "${1:-}" in
  -h|--help) sed -n '2,/^set -euo/p' "$SELF" | sed '$d; s/^# \{0,1\}//' ;;
  --guest) shift; CHANNEL=${HEXO_VCAN_CHANNEL:-vcan0}; run_guest "$@" ;;
  --prepare) prepare; log "ready: $KROOT/boot/vmlinuz-$KVER" ;;
  --has-native-vcan) has_native_vcan ;;
  --native) shift; run_native "$@" ;;
  --auto) shift
    if [ "${HEXO_VCAN_MODE:-auto}" = native ] || { [ "${HEXO_VCAN_MODE:-auto}" = auto ] && has_native_vcan; }; then
      run_native "$@"
    else
      run_vm "$@"
    fi ;;
  *) run_vm "$@" ;;
esac
