#!/usr/bin/env bash
# Idempotent set-up of the tuna workspace on a fresh Debian 12 / Python 3.11 machine:
#   1. .venv with the pinned ROS 2 Jazzy wheels and Python dependencies (requirements.txt),
#   2. the CMake include-path patch the manylinux-built wheels need,
#   3. colcon build of src/ into install/.
# Each step is skipped when its inputs have not changed since it last succeeded.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
cd "$ROOT"
mkdir -p log

say() { printf '[setup] %s\n' "$*"; }

req_hash="$(cat requirements.txt scripts/setup.sh | sha256sum | cut -d' ' -f1)"
if [ ! -f "$VENV/.tuna-installed" ] || [ "$(cat "$VENV/.tuna-installed")" != "$req_hash" ]; then
  say "creating $VENV and installing pinned dependencies (about 2 minutes the first time)"
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements.txt \
    2>&1 | { grep -v "is ignored: it is neither a file nor a directory" || true; }
  # The wheels' exported CMake targets name the include folders of the container they were
  # built in; point them at this interpreter's and numpy's.
  py_inc="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  np_inc="$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')"
  grep -rlZ '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null | xargs -0 -r sed -i \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/core/include#$np_inc#g" \
    -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g"
  left="$(grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" || true)"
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
  echo "$src_hash" > install/.tuna-built
fi
say "ready"
