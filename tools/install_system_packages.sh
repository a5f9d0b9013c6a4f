#!/usr/bin/env bash
# System packages the tests need beyond the venv: Debian's chromium and chromium-driver (the
# operator view's browser tests drive that Chromium headless through selenium; no browser is ever
# downloaded). Idempotent and quiet: does nothing when both are installed. Installs them with
# apt-get (running `apt-get update` first when the package lists are missing or the install fails)
# when run as root or with password-less sudo; otherwise prints what to run and exits 0, and the
# browser tests skip with a loud reason. Run by `make test` before the tests.
set -uo pipefail
PACKAGES=(chromium chromium-driver)
have() { command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; }
have && exit 0
if [ "$(id -u)" -eq 0 ]; then
  SUDO=()
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  SUDO=(sudo -n)
else
  echo "[system packages] chromium/chromedriver missing and no root: run 'sudo apt-get update && sudo apt-get install -y ${PACKAGES[*]}' (browser tests will be SKIPPED)" >&2
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "[system packages] no apt-get here: install ${PACKAGES[*]} by hand (browser tests will be SKIPPED)" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
install() { "${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >/dev/null 2>&1; }
echo "[system packages] installing ${PACKAGES[*]} (Debian's, for the browser tests)"
if ! compgen -G "/var/lib/apt/lists/*_Packages" >/dev/null || ! install; then
  "${SUDO[@]}" apt-get update -qq >/dev/null 2>&1 || true
  install || { echo "[system packages] apt-get install ${PACKAGES[*]} failed (browser tests will be SKIPPED)" >&2; exit 0; }
fi
have && echo "[system packages] chromium $(chromium --version 2>/dev/null | awk '{print $2}') and chromedriver installed"
exit 0
