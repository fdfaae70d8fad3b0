#!/usr/bin/env bash
# Set up everything the workbench needs on a fresh Debian machine: the system libraries the
# Python wheels link against, then a venv in .venv with the project installed (editable).
set -euo pipefail
cd "$(dirname "$0")/.."

# Open3D (open3d-cpu) links libusb-1.0, libEGL, libGL, libX11; VTK renders offscreen through
# EGL on Mesa's llvmpipe (libegl-mesa0, libgl1-mesa-dri) when there is no display.
# xvfb: the tests open a real window on a virtual X display; Qt's xcb platform plugin (the GUI's
# shell, PySide6) needs libxcb-cursor0, libxcb-icccm4, libxcb-keysyms1 and libxkbcommon-x11-0.
# pocl-opencl-icd: Debian's PoCL 3.1 picks its code-generation target from the CPU's features; the
# PoCL 3.0 inside the pyopencl wheel (LLVM 14) builds nothing on CPUs its LLVM predates (AMD Zen 5:
# "unknown target CPU 'generic'"). Both are listed; gpu/context.py defaults to one that builds.
PKGS="libusb-1.0-0 libegl1 libgl1 libx11-6 libegl-mesa0 libgl1-mesa-dri xvfb
      libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxkbcommon-x11-0 pocl-opencl-icd"
missing=""
for p in $PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
