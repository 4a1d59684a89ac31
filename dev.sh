#!/usr/bin/env bash
# One entry point for a fresh Debian/Ubuntu machine (root, or a user with sudo):
#   ./dev.sh demo   set up, simulate the sample session, run the whole pipeline, open the GUI
#                   (or write its screenshot to out/demo.png where there is no display)
#   ./dev.sh test   set up, then run the test suite
#   ./dev.sh setup  set up only
# Both are idempotent and fast once set up.
set -euo pipefail
cd "$(dirname "$0")"

APT_PACKAGES=(
  espeak-ng libespeak-ng1            # speech synthesis with phoneme events
  ffmpeg                             # media tools (PyAV brings its own libraries)
  praat                              # the reference aligner in the speech benchmark
  libgl1 libegl1 libglib2.0-0 libfontconfig1 libdbus-1-3 libxkbcommon0
  libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxcb-shape0
  libxcb-xinerama0 libxcb-randr0 libxcb-render-util0 libxcb-image0 libxrender1 libxi6
  libx11-xcb1 libopengl0 fonts-dejavu-core libsndfile1
  xvfb xauth libgl1-mesa-dri libglx-mesa0 libegl-mesa0  # Qt runtime and fonts; a virtual screen with Mesa's OpenGL for the 3D face view
)
VENV=.venv
PY=${PYTHON:-python3}

need_sudo() { if [ "$(id -u)" -ne 0 ]; then echo sudo; fi; }

setup_system() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "dev.sh: installing system packages: ${missing[*]}" >&2
    $(need_sudo) apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $(need_sudo) apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

setup_python() {
  if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV" || { $(need_sudo) apt-get install -y -qq python3-venv >/dev/null && "$PY" -m venv "$VENV"; }
  fi
  local stamp="$VENV/.setup-stamp" want
  want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "dev.sh: installing the Python package and its dependencies into $VENV" >&2
    "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
    "$VENV/bin/python" -m pip install -q -e ".[test]"
    echo "$want" > "$stamp"
  fi
}

setup_node() {
  # the Khronos glTF validator for the glTF export test (tests/package.json); Node.js and npm
  # from Debian where the machine has no Node.js; without them the test skips, saying why
  if ! command -v node >/dev/null 2>&1; then
    echo "dev.sh: installing Node.js and npm (for the glTF validator)" >&2
    $(need_sudo) apt-get update -qq || true
    DEBIAN_FRONTEND=noninteractive $(need_sudo) apt-get install -y -qq --no-install-recommends nodejs npm >/dev/null \
      || echo "dev.sh: could not install Node.js; the glTF validation test will be skipped" >&2
  fi
  if command -v npm >/dev/null 2>&1 && [ ! -f tests/node_modules/gltf-validator/package.json ]; then
    echo "dev.sh: installing the glTF validator (npm) into tests/node_modules" >&2
    (cd tests && npm install --no-audit --no-fund --silent >/dev/null) \
      || echo "dev.sh: npm install failed; the glTF validation test will be skipped" >&2
  fi
}

setup() { setup_system; setup_python; setup_node; }

demo() {
  setup
  local session=out/demo
  if [ ! -f "$session/session.json" ]; then
    "$VENV/bin/visemes" simulate "$session" --corpus demo --seed 1
  fi
  "$VENV/bin/visemes" pipeline "$session"
  if [ -n "${DISPLAY:-}${WAYLAND_DISPLAY:-}" ]; then
    "$VENV/bin/visemes-app" "$session"
  else
    QT_QPA_PLATFORM=offscreen "$VENV/bin/visemes-app" "$session" --screenshot out/demo.png
    echo "dev.sh: no display; the workbench window was written to out/demo.png" >&2
  fi
}

run_tests() {
  setup
  QT_QPA_PLATFORM=offscreen "$VENV/bin/python" -m pytest -q "$@"
}

case "${1:-}" in
  demo) shift; demo "$@" ;;
  test) shift; run_tests "$@" ;;
  setup) setup ;;
  *) echo "usage: ./dev.sh demo | test [pytest args] | setup" >&2; exit 2 ;;
esac
