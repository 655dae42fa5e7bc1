#!/usr/bin/env bash
# Install empbench into ./.venv on a fresh Debian/Ubuntu machine, system GL libraries included.
#   bash scripts/install.sh            # runtime + test dependencies (+ Ray, for `empbench sweep --engine ray`)
# As root, missing system packages are installed with apt-get; otherwise the exact command is printed.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
GL_PACKAGES=(libegl1 libgl1-mesa-dri libopengl0 libosmesa6)
# Debian's chromium: the tests open `empbench view --web` in it headless (docs/viewing.md); nothing downloads a
# browser build of its own. Without it those tests skip, saying why.
BROWSER_PACKAGES=(chromium)

missing=()
for pkg in "${GL_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing system packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "empbench renders offscreen and needs these system libraries: ${missing[*]}" >&2
    echo "install them with:  sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi

browser_missing=()
for pkg in "${BROWSER_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || browser_missing+=("$pkg")
done
if [ ${#browser_missing[@]} -gt 0 ]; then  # optional: its absence only makes the browser test skip
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing ${browser_missing[*]} (headless browser for the web-viewer test)"
    export DEBIAN_FRONTEND=noninteractive
    { apt-get update -qq && apt-get install -y -qq --no-install-recommends "${browser_missing[@]}" >/dev/null; } \
      || echo "note: could not install ${browser_missing[*]}; the web-viewer browser test will skip" >&2
  else
    echo "note: ${browser_missing[*]} is not installed; the web-viewer browser test skips" \
         "(sudo apt-get install -y ${browser_missing[*]})" >&2
  fi
fi

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
# torch==2.13.0 is pinned to the CPU wheel; pip's other choices would pull a multi-GB CUDA build.
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test,ray]"
# the example third-party estimator plugin, its own distribution (docs/plugins.md); CI runs its tests
.venv/bin/python -m pip install -q --disable-pip-version-check -e plugins/empbench-reachable --no-deps
.venv/bin/python -c "import empbench, mujoco; print('empbench', empbench.__version__, '| mujoco', mujoco.__version__, '| MUJOCO_GL =', empbench.GL_BACKEND)"
