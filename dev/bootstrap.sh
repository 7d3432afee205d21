#!/usr/bin/env bash
# Creates (or refreshes) the project venv in .venv with the pinned dependencies and the package
# itself in editable mode. Sourced by dev/demo.sh and dev/test.sh; safe to run again.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
python=${PYTHON:-python3.11}
command -v "$python" >/dev/null || python=python3
stamp="$venv/.requirements.sha"
want=$(sha256sum "$root/requirements.txt" "$root/setup.py" | sha256sum | cut -d' ' -f1)
# MuJoCo renders offscreen through EGL (Mesa on the CPU); Debian images normally have it.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    echo "bootstrap: installing EGL/Mesa (libegl1 libegl-mesa0 libgl1-mesa-dri)" >&2
    apt-get update -qq >/dev/null && apt-get install -y -qq libegl1 libegl-mesa0 \
      libgl1-mesa-dri >/dev/null
  else
    echo "bootstrap: libEGL.so.1 is missing; install libegl1 and libegl-mesa0" >&2
  fi
fi
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "bootstrap: installing requirements.txt into $venv (log: $venv/install.log)" >&2
  if ! { "$venv/bin/python" -m pip install -q --upgrade pip &&
         "$venv/bin/python" -m pip install -q -r "$root/requirements.txt" &&
         "$venv/bin/python" -m pip install -q --no-deps -e "$root"; } >"$venv/install.log" 2>&1
  then
    tail -n 40 "$venv/install.log" >&2
    echo "bootstrap: pip install failed (full log: $venv/install.log)" >&2
    exit 1
  fi
  echo "$want" >"$stamp"
fi
# The numba kernels, once per version and CPU (docs/kernels.md), so that the first start does
# not compile them; silent when the cache is warm. From $root: its sources are the ones cached.
if ! (cd "$root" && "$venv/bin/python" -m stewart_vision.tools.compile_kernels --if-needed) >&2
then
  echo "bootstrap: compile_kernels failed; the nodes will compile on their first start" >&2
fi
# DDS discovery stays on this machine; each caller picks its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
export MUJOCO_GL=${MUJOCO_GL:-egl}
export PATH="$venv/bin:$PATH"
