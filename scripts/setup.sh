#!/usr/bin/env bash
# Sets up everything gm needs in ./.venv: the pinned ROS 2 Jazzy wheels, torch (CPU),
# the Python dependencies, gm_msgs built with rosidl, and the four node packages.
# Idempotent: each step is skipped while its inputs are unchanged (stamps in .venv/.gm/).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV=${GM_VENV:-$ROOT/.venv}
STAMPS=$VENV/.gm
log() { printf '[setup] %s\n' "$*"; }

pick_python() {
  if [ -n "${PYTHON:-}" ]; then echo "$PYTHON"; return; fi
  for p in python3.11 python3.12 python3; do
    if command -v "$p" >/dev/null 2>&1; then
      v=$("$p" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) || continue
      case "$v" in 3.11|3.12) echo "$p"; return;; esac
    fi
  done
  echo "setup: need Python 3.11 or 3.12 (the ROS 2 Jazzy wheels exist only for these)" >&2
  exit 1
}

hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -c1-16; }

if [ ! -x "$VENV/bin/python" ]; then
  PY=$(pick_python)
  log "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
mkdir -p "$STAMPS"
PIPLOG=$STAMPS/pip.log
# pip's progress and warnings go to a log; it is shown only when a step fails.
pip_q() { "$VENV/bin/python" -m pip "$@" >>"$PIPLOG" 2>&1 || { tail -40 "$PIPLOG"; echo "setup: pip $* failed (log: $PIPLOG)" >&2; exit 1; }; }

# 1. Python dependencies (pinned).
req_hash=$(hash_of requirements.txt)
if [ "$(cat "$STAMPS/requirements" 2>/dev/null)" != "$req_hash" ]; then
  log "installing requirements.txt"
  pip_q install -q --upgrade pip
  pip_q install -q -r requirements.txt
  # mediapipe's declared dependencies pull opencv-contrib-python (clashes with
  # opencv-python-headless) and jax (unused for pose): install it without them.
  pip_q install -q --no-deps -r requirements-nodeps.txt
  echo "$req_hash" > "$STAMPS/requirements"
fi

# 2. The Jazzy wheels' CMake files hard-code their build host's include paths; point them here.
if [ ! -f "$STAMPS/cmake-fixed" ]; then
  log "fixing include paths in the ROS wheels' CMake files"
  "$VENV/bin/python" - "$VENV" <<'PY'
import pathlib, sys, sysconfig
import numpy
venv = pathlib.Path(sys.argv[1])
repl = {
    "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    "/opt/python/cp312-cp312/lib/python3.12/site-packages/numpy/_core/include": numpy.get_include(),
    "/opt/python/cp311-cp311/include/python3.11": sysconfig.get_paths()["include"],
    "/opt/python/cp312-cp312/include/python3.12": sysconfig.get_paths()["include"],
}
n = 0
for f in (venv / "share").rglob("*.cmake"):
    text = f.read_text(errors="surrogateescape")
    new = text
    for a, b in repl.items():
        new = new.replace(a, b)
    if new != text:
        f.write_text(new, errors="surrogateescape")
        n += 1
print(f"[setup] rewrote {n} cmake files")
PY
  touch "$STAMPS/cmake-fixed"
fi

# 3. gm_msgs with rosidl (plain cmake, no colcon), installed into the venv prefix.
msg_hash=$(hash_of src/gm_msgs/CMakeLists.txt src/gm_msgs/package.xml src/gm_msgs/msg/*.msg)
if [ "$(cat "$STAMPS/gm_msgs" 2>/dev/null)" != "$msg_hash" ]; then
  log "building gm_msgs"
  BUILD=$ROOT/build/gm_msgs
  rm -rf "$BUILD"; mkdir -p "$BUILD"
  ( cd "$BUILD" && AMENT_PREFIX_PATH=$VENV cmake "$ROOT/src/gm_msgs" \
      -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
      -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF >cmake.log 2>&1 \
    || { tail -30 cmake.log; exit 1; } )
  ( cd "$BUILD" && AMENT_PREFIX_PATH=$VENV make -j2 install >make.log 2>&1 \
    || { tail -30 make.log; exit 1; } )
  echo "$msg_hash" > "$STAMPS/gm_msgs"
fi

# 4. The node packages, editable, so a source change needs no re-install.
pkg_hash=$(hash_of src/gm_*/setup.py src/gm_*/package.xml)
if [ "$(cat "$STAMPS/packages" 2>/dev/null)" != "$pkg_hash" ]; then
  log "installing node packages"
  for p in gm_estimator gm_detect gm_odometry gm_eval; do
    pip_q install -q --no-deps --no-build-isolation -e "src/$p"
  done
  echo "$pkg_hash" > "$STAMPS/packages"
fi
log "ready: $VENV"
