#!/usr/bin/env bash
# Install the system libraries fmgrasp needs at run time, or say how.
#   libusb-1.0-0 : open3d links it at import time
#   libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri : MuJoCo offscreen rendering (MUJOCO_GL=egl)
#   libglib2.0-0 libgomp1 : open3d / scikit-learn runtime
set -euo pipefail
PKGS=(libusb-1.0-0 libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri libglib2.0-0 libgomp1)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "installing system libraries: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "fmgrasp needs system libraries that are missing; run:" >&2
  echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
