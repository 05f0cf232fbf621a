#!/usr/bin/env bash
# Installs the Debian packages the Python wheels need at run time, only when missing:
# open3d loads libusb-1.0, libGL/libEGL and libgomp; usd-core and ifcopenshell need libGL/X11.
set -euo pipefail
need=()
have() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have libusb-1.0.so.0 || need+=(libusb-1.0-0)
have libgomp.so.1 || need+=(libgomp1)
have libGL.so.1 || need+=(libgl1)
have libEGL.so.1 || need+=(libegl1)
have libX11.so.6 || need+=(libx11-6)
have libudev.so.1 || need+=(libudev1)
# node and npm run web-ifc, the second IFC reader of the tests
command -v node >/dev/null || need+=(nodejs)
command -v npm >/dev/null || need+=(npm)
# Debian's chromium: it prints datasheet.pdf, and the viewer page's and the datasheet's tests drive it
# headless with Playwright (no browser download)
[[ -x /usr/bin/chromium ]] || need+=(chromium)
# docker compose (or the standalone docker-compose) checks docker/compose.yaml in the tests
docker compose version >/dev/null 2>&1 || command -v docker-compose >/dev/null || need+=(docker-compose)
((${#need[@]})) || exit 0
echo "installing Debian packages: ${need[*]}"
SUDO=""
if [[ $(id -u) -ne 0 ]]; then
  command -v sudo >/dev/null || { echo "need root (or sudo) to apt-get install ${need[*]}" >&2; exit 1; }
  SUDO=sudo
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
