#!/usr/bin/env bash
# Set up a fresh machine for scanner: system libraries, .venv, the project and its tools.
# Idempotent: a second run installs nothing new. Usage: bash scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."

# System libraries: libusb for open3d and pyusb; OpenGL, EGL and Mesa's drivers for the
# moderngl projectors; the X libraries glfw loads; OpenMP for the compiled kernels; Xvfb
# for the window tests.
need=()
for pkg in libusb-1.0-0 libgl1 libegl1 libgl1-mesa-dri libegl-mesa0 libglx-mesa0 \
           libx11-6 libxrandr2 libxinerama1 libxcursor1 libxi6 libgomp1 xvfb; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing system packages: ${need[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
stamp=.venv/.scanner-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing Python packages into .venv"
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
# Compile the kernels now (numba caches them beside the modules), not in the first scan.
.venv/bin/python -m scanner.warmup | tail -1
echo "setup: ready (.venv/bin/scanner)"
