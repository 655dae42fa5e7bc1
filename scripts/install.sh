#!/usr/bin/env bash
# Install empbench into ./.venv on a fresh Debian/Ubuntu machine, system GL libraries included.
#   bash scripts/install.sh          # what `empbench run` needs (the README's first command)
#   bash scripts/install.sh --test   # and the test, lint and sweep tools: pytest, ruff, mypy, Ray, headless Chromium
# Versions come from requirements/main.lock (or test.lock): the ones the committed leaderboard rows were made with.
# As root, missing system packages are installed with apt-get; otherwise the exact command is printed.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
LOCK=requirements/main.lock
SYSTEM_PACKAGES=(libegl1 libgl1-mesa-dri libopengl0 libosmesa6)   # headless GL: EGL, or OSMesa
OPTIONAL_PACKAGES=()
if [ "${1:-}" = "--test" ]; then
  LOCK=requirements/test.lock
  # Debian's chromium: the tests open `empbench view --web` in it headless (docs/viewing.md); nothing downloads a
  # browser build of its own. Without it those tests skip, saying why.
  OPTIONAL_PACKAGES=(chromium)
elif [ -n "${1:-}" ]; then
  echo "usage: bash scripts/install.sh [--test]" >&2
  exit 2
fi

missing_of() { for pkg in "$@"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || echo "$pkg"; done; }
apt_install() { export DEBIAN_FRONTEND=noninteractive; apt-get update -qq && apt-get install -y -qq --no-install-recommends "$@" >/dev/null; }

read -r -a missing <<< "$(missing_of "${SYSTEM_PACKAGES[@]}" | tr '\n' ' ')"
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing system packages: ${missing[*]}"
    apt_install "${missing[@]}"
  else
    echo "empbench renders offscreen and needs these system libraries: ${missing[*]}" >&2
    echo "install them with:  sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi
if [ ${#OPTIONAL_PACKAGES[@]} -gt 0 ]; then
  read -r -a optional <<< "$(missing_of "${OPTIONAL_PACKAGES[@]}" | tr '\n' ' ')"
  if [ ${#optional[@]} -gt 0 ]; then  # optional: its absence only makes the browser test skip
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      echo "installing ${optional[*]} (headless browser for the web-viewer test)"
      apt_install "${optional[@]}" || echo "note: could not install ${optional[*]}; the web-viewer test will skip" >&2
    else
      echo "note: ${optional[*]} is not installed; the web-viewer test skips (sudo apt-get install -y ${optional[*]})" >&2
    fi
  fi
fi

[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
# uv (from PyPI) installs the locked versions in parallel; torch is its CPU build: a local wheel where the machine has
# one ($PIP_FIND_LINKS, /opt/wheels), else PyTorch's CPU index (pip's default would pull a multi-GB CUDA build).
.venv/bin/python -m pip install -q --disable-pip-version-check uv 2>/dev/null || { echo "could not install uv (pip install uv failed)" >&2; exit 1; }
SOURCES=()
local_torch=no
for links in ${PIP_FIND_LINKS:-} /opt/wheels; do
  [ -d "$links" ] || continue
  SOURCES+=(--find-links "$links")
  compgen -G "$links/torch-*.whl" >/dev/null && local_torch=yes
done
[ "$local_torch" = yes ] || SOURCES+=(--extra-index-url https://download.pytorch.org/whl/cpu)
.venv/bin/uv pip install -q --python .venv/bin/python "${SOURCES[@]}" -r "$LOCK"
.venv/bin/uv pip install -q --python .venv/bin/python --no-deps -e .   # builds the latent plugin's C kernels
if [ "$LOCK" = requirements/test.lock ]; then
  # the example third-party estimator plugin, its own distribution (docs/plugins.md); CI runs its tests
  .venv/bin/uv pip install -q --python .venv/bin/python --no-deps -e plugins/empbench-reachable
fi
.venv/bin/python -c "import empbench, mujoco; print('empbench', empbench.__version__, '| mujoco', mujoco.__version__, '| MUJOCO_GL =', empbench.GL_BACKEND)"
