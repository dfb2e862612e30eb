#!/usr/bin/env bash
# System tools the tests need beyond .venv: Debian's chromium (headless) for the report's
# browser test. Installed with apt-get when missing (CI and the developers run as root).
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo '[setup] the tests need chromium: install it (Debian: apt-get install chromium)' >&2
  exit 1
fi
echo '[setup] installing chromium for the browser tests (apt-get, about 30 s)'
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
