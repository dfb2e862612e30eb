#!/usr/bin/env bash
# Idempotent set-up of the tuna workspace (Debian 12; CPython 3.10-3.14 on x86_64):
#   1. .venv with the pinned ROS 2 Jazzy wheels and Python dependencies (requirements.txt, what
#      `./tuna` needs, and requirements-test.txt, what `make test` / `make lint` need),
#   2. the CMake include-path patch the manylinux-built wheels need,
#   3. colcon build of src/ into install/.
# Each step is skipped when its inputs have not changed since it last succeeded.
# PYTHON=python3.12 bash scripts/setup.sh picks the interpreter (default: python3).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
cd "$ROOT"
mkdir -p log

say() { printf '[setup] %s\n' "$*"; }

# The ROS wheels are compiled per interpreter: the pinned rclpy's (ros-rclpy, which
# ros-jazzy-rclpy installs) exist for CPython 3.10-3.14 on manylinux_2_28 x86_64 and not for
# 3.9 (pip download --no-deps --python-version 3.X, 2026-12-15). Refuse others before a venv.
wheels='CPython 3.10-3.14 on x86_64 with glibc 2.28 or newer'
if ! command -v "$PY" >/dev/null 2>&1; then
  say "$PY: no such interpreter; the ROS 2 wheels need $wheels (set PYTHON=python3.12)" >&2
  exit 1
fi
if ! py_tag="$("$PY" -c 'import platform, sys
libc, version = platform.libc_ver()
ok = (sys.implementation.name == "cpython" and (3, 10) <= sys.version_info[:2] <= (3, 14)
      and platform.machine() == "x86_64" and libc == "glibc"
      and tuple(map(int, version.split(".")[:2])) >= (2, 28))
print("cp%d%d" % sys.version_info[:2]) if ok else sys.exit(1)' 2>/dev/null)"; then
  this="$("$PY" -c 'import platform as p, sys; print(sys.implementation.name, p.python_version(),
    p.machine(), *p.libc_ver())' 2>/dev/null || echo "$PY")"
  say "$this: no pinned ROS 2 wheels for it (they exist for $wheels): set PYTHON=python3.12" >&2
  exit 1
fi

req_hash="$( (cat requirements.txt requirements-test.txt scripts/setup.sh; echo "$py_tag") \
  | sha256sum | cut -d' ' -f1)"
if [ ! -f "$VENV/.tuna-installed" ] || [ "$(cat "$VENV/.tuna-installed")" != "$req_hash" ]; then
  say "creating $VENV and installing pinned dependencies (the first time: 1.1 GB, minutes)"
  venv_tag="$("$VENV/bin/python" -c 'import sys; print("cp%d%d" % sys.version_info[:2])' \
    2>/dev/null || true)"
  if [ -n "$venv_tag" ] && [ "$venv_tag" != "$py_tag" ]; then
    say "$VENV is for $venv_tag: making it again for $py_tag"
    rm -rf "$VENV"
  fi
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r requirements.txt -r requirements-test.txt \
    2>&1 | { grep -v "is ignored: it is neither a file nor a directory" || true; }
  # The wheels' exported CMake targets name the include folders of the manylinux container they
  # were built in (/opt/python/cp3XY-cp3XY/...); point them at this interpreter's and numpy's.
  py_inc="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  np_inc="$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')"
  box='/opt/python/cp3[0-9]+-cp3[0-9]+t?'
  grep -rlZE "$box" "$VENV/share" 2>/dev/null | xargs -0 -r sed -i -E \
    -e "s#$box/lib/python3\.[0-9]+t?/site-packages/numpy/(_core|core)/include#$np_inc#g" \
    -e "s#$box/include/python3\.[0-9]+t?#$py_inc#g"
  left="$(grep -rlE --include='*.cmake' '/opt/python/' "$VENV/share" || true)"
  if [ -n "$left" ]; then
    say "CMake files still name the build container's paths:"; echo "$left"; exit 1
  fi
  echo "$req_hash" > "$VENV/.tuna-installed"
  rm -f "$ROOT/install/.tuna-built"
fi

# Interface packages the wheels lack (vendor/README.md): built only where the environment
# has none of that name, so a regular ROS installation's copy is never shadowed.
vendor_paths=()
for pkg in vendor/*/; do
  name="$(basename "$pkg")"
  if [ ! -f "$VENV/share/ament_index/resource_index/packages/$name" ]; then
    vendor_paths+=("$pkg")
  fi
done

src_hash="$( (find src vendor -type f -not -name '*.pyc' -not -path '*/__pycache__/*' -print0 \
  | sort -z | xargs -0 sha256sum; echo "$req_hash") | sha256sum | cut -d' ' -f1)"
if [ ! -f install/.tuna-built ] || [ "$(cat install/.tuna-built)" != "$src_hash" ]; then
  say "building the workspace with colcon"
  export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
  export PATH="$VENV/bin:$PATH"
  # A build log that stays quiet unless something fails.
  if ! "$VENV/bin/colcon" --log-base log build --base-paths src "${vendor_paths[@]}" \
      --event-handlers console_direct- console_cohesion- summary- \
      --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
      > log/colcon-build.txt 2>&1; then
    cat log/colcon-build.txt
    say "colcon build failed (full log: log/colcon-build.txt)"
    exit 1
  fi
  # The numba kernels into their caches beside the installed modules: else the first
  # emulator or simulator of a fresh build compiles them for 10-30 s (tuna_sim/warm.py).
  say "compiling the numba kernels"
  if ! "$ROOT/scripts/with-env" python -m tuna_sim.warm > log/warm.txt 2>&1; then
    cat log/warm.txt
    say "compiling the numba kernels failed (log/warm.txt)"
    exit 1
  fi
  echo "$src_hash" > install/.tuna-built
fi
say "ready"
