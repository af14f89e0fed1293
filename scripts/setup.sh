#!/usr/bin/env bash
# One-command set-up for a fresh Debian/Ubuntu machine with Python >= 3.10.
#
#   bash scripts/setup.sh app    install everything, then open vsynth-studio on the virtual speaker
#   bash scripts/setup.sh test   install everything, then run the whole test suite under Xvfb
#
# System libraries pip cannot provide: Xvfb (headless tests), the xcb libraries Qt's X11 plugin
# needs, PortAudio (sounddevice), flite (the virtual speaker's second family of voices).  Installed with apt-get when run as root (or with sudo when
# available); otherwise the missing ones are named and the script stops.
set -euo pipefail
cd "$(dirname "$0")/.."
MODE="${1:-app}"
PY="${PYTHON:-python3}"
APT_PACKAGES=(xvfb xauth libxcb-icccm4 libxcb-keysyms1 libxcb-image0 libxcb-render-util0 libxcb-xinerama0
              libxcb-randr0 libxcb-shape0 libxcb-xkb1 libxkbcommon-x11-0 libxcb-cursor0 libegl1 libgl1
              libportaudio2 libglib2.0-0 libdbus-1-3 libfontconfig1 flite
              festival festvox-kallpc16k festvox-kdlpc16k alsa-utils)
APT_PACKAGES+=(blender python3-numpy nodejs npm)  # glTF round trip: headless Blender (its importer needs numpy), the Khronos validator
APT_PACKAGES+=(chromium)  # headless tests of the page vsynth serve serves (tests/test_serve_page.py)

missing=()
if command -v dpkg-query >/dev/null 2>&1; then
  for p in "${APT_PACKAGES[@]}"; do
    # NodeSource's nodejs bundles npm and conflicts with Debian's npm package: a working npm is enough
    if [ "$p" = npm ] && command -v npm >/dev/null 2>&1; then continue; fi
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
fi
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing system packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    sudo apt-get update -qq
    sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: these system packages are missing; install them as root and run again:" >&2
    echo "  apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e ".[test]"
# the Khronos glTF validator (tests check every .glb vsynth writes with it)
if command -v npm >/dev/null 2>&1 && [ ! -d .tools/node/node_modules/gltf-validator ]; then
  npm install -s --prefix .tools/node --no-audit --no-fund gltf-validator@2.0.0-dev.3.10 >/dev/null
fi

# What this machine has and lacks, each with its fix (a failed required check stops here).
echo "setup: vsynth doctor"
if ! .venv/bin/vsynth doctor; then
  echo "setup: a required check failed; apply its fix (above) and run again" >&2
  exit 1
fi

case "$MODE" in
  app)
    exec .venv/bin/vsynth-studio
    ;;
  test)
    echo "setup: ruff check (the rules in pyproject.toml)"
    .venv/bin/ruff check .
    echo "setup: lint-imports (the engine's layers; no Qt in the engine)"
    .venv/bin/lint-imports
    set +e
    # numba's on-disk kernel caches filled by one process first (scripts/warm_caches.py: processes compiling the
    # same kernel at once can leave a corrupt entry, which crashes every later process that loads it)
    echo "setup: warming the compiled kernels' caches"
    .venv/bin/python scripts/warm_caches.py
    # one worker process per core (at most 4), each test file whole in one worker (its module fixtures are
    # built once); each worker has its own Xvfb display (pytest-xvfb)
    .venv/bin/python -m pytest -q -n auto --maxprocesses 4 --dist loadfile
    code=$?
    set -e
    if [ "$code" -eq 5 ]; then
      echo "setup: pytest collected no tests" >&2
      exit 1
    fi
    exit "$code"
    ;;
  *)
    echo "usage: bash scripts/setup.sh [app|test]" >&2
    exit 2
    ;;
esac
