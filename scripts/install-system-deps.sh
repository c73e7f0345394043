#!/usr/bin/env bash
# Installs the Debian packages MuJoCo needs for headless rendering, only when they are missing.
# EGL (tried first by rig/envs/mujoco_gl.py): the glvnd loader libegl1, Mesa's EGL vendor
# libegl-mesa0, its software rasteriser libgl1-mesa-dri (only libgl1's GLX side depends on it, so
# it is named), and libgl1 for PyOpenGL's GL entry points. OSMesa, the fallback: libosmesa6.
# On an NVIDIA machine the driver's own EGL vendor is used; Mesa's is then unused but harmless.
set -euo pipefail
packages=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "install-system-deps: missing Debian packages ${missing[*]}; run: sudo apt-get install ${missing[*]}" >&2
  exit 2
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
