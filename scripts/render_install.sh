#!/usr/bin/env bash
# Install what `madpo eval --video` needs to render offscreen without a display or GPU (Debian/Ubuntu):
# Mesa's EGL (libegl1, libegl-mesa0) and its software rasteriser (libgl1-mesa-dri). Idempotent: does
# nothing when the libraries are already there. Needs root (or sudo) only when it installs.
set -euo pipefail

if ldconfig -p | grep -q 'libEGL_mesa.so.0' && ldconfig -p | grep -q 'libEGL.so.1'; then
  echo "render_install: Mesa EGL is already installed"
  exit 0
fi
if [ "$(id -u)" -eq 0 ]; then
  sudo_cmd=()
elif command -v sudo >/dev/null 2>&1; then
  sudo_cmd=(sudo)
else
  echo "render_install: error: not root and no sudo; cannot apt-get install libegl1 libegl-mesa0" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -qq
"${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri
echo "render_install: installed Mesa EGL"
