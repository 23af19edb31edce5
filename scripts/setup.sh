#!/usr/bin/env bash
# Set up mmhub on a fresh Debian machine: system packages, a virtual environment in .venv, and the
# pinned Python stack. Idempotent: a second run only checks and returns.
set -euo pipefail
cd "$(dirname "$0")/.."

# ffmpeg: torchcodec (LeRobot's default video decoder) needs its libraries;
# libegl1/libgl1/libosmesa6: MuJoCo offscreen rendering (MUJOCO_GL=egl or osmesa);
# a Java runtime: pycocoevalcap's METEOR (the captioner's evaluation) is a Java program.
SYSTEM_PACKAGES=(ffmpeg libegl1 libgl1 libosmesa6 libglib2.0-0 openjdk-17-jre-headless)
missing=()
for pkg in "${SYSTEM_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv

# Reinstall only when the pins change.
stamp=.venv/.mmhub-installed
want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing the Python stack into .venv (several minutes from an empty pip cache)"
  .venv/bin/python -m pip install -q --upgrade "pip==25.3" "setuptools<81" wheel
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
  echo "$want" > "$stamp"
fi
echo "setup: ready (.venv)"
