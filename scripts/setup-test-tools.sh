#!/usr/bin/env bash
# System tools the tests need beyond .venv: Debian's chromium (headless) for the report's
# browser test, tmux for the teleop test in a real terminal. Installed with apt-get when
# missing (CI and the developers run as root).
set -euo pipefail
missing=()
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
command -v tmux >/dev/null 2>&1 || missing+=(tmux)
if [ "${#missing[@]}" -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "[setup] the tests need ${missing[*]}: install them (Debian: apt-get install ${missing[*]})" >&2
  exit 1
fi
echo "[setup] installing ${missing[*]} for the tests (apt-get, about 30 s)"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
