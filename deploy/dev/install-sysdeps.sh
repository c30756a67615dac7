#!/usr/bin/env bash
# Installs the Debian packages that the tests and the simulator need, only those missing.
# openssl: tests/deploy runs deploy/compose/make-secrets.sh, which makes the fleet's TLS files.
set -euo pipefail
need=()
have() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
for pkg in postgresql openssl libegl1 libegl-mesa0 libgl1-mesa-dri; do
  have "$pkg" || need+=("$pkg")
done
# node and npm for the Foxglove reader test, by command: a machine may have them from another
# source (NodeSource's nodejs package bundles npm, and Debian's npm package conflicts with it).
command -v node >/dev/null 2>&1 || need+=(nodejs)
command -v npm >/dev/null 2>&1 || need+=(npm)
[[ ${#need[@]} -eq 0 ]] && exit 0
echo "installing Debian packages: ${need[*]}"
SUDO=""
[[ $(id -u) -ne 0 ]] && SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
# The tests start their own throw-away cluster; the packaged one need not run.
if command -v systemctl >/dev/null 2>&1; then $SUDO systemctl disable --now postgresql >/dev/null 2>&1 || true; fi
