#!/usr/bin/env bash
# The optional Ray extra (requirements-ray.txt) into the workspace's .venv, for
# `tuna sweep|optimize --executor ray` and their tests: `make ray`, and `make test` before the
# tests. Idempotent: skipped while requirements-ray.txt is what was last installed. Needs the
# .venv of `make setup` (scripts/setup.sh).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
cd "$ROOT"
if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] no $VENV: run make setup first" >&2
  exit 1
fi
tag="$( (cat requirements-ray.txt; "$VENV/bin/python" -c 'import sys; print(sys.version)') \
  | sha256sum | cut -d' ' -f1)"
if [ -f "$VENV/.tuna-ray-installed" ] && [ "$(cat "$VENV/.tuna-ray-installed")" = "$tag" ]; then
  exit 0
fi
echo "[setup] installing the Ray extra into $VENV (requirements-ray.txt: 250 MB)"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements-ray.txt \
  2>&1 | { grep -v "is ignored: it is neither a file nor a directory" || true; }
"$VENV/bin/python" -c 'import ray' || { echo "[setup] ray does not import" >&2; exit 1; }
echo "$tag" > "$VENV/.tuna-ray-installed"
