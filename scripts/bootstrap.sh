#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment at .venv/ and install scl with its pinned
# dependencies. Safe to run again: it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  # libusb: a runtime library some optional geometry packages need; chromium: the report's
  # browser test (tests/report) and its screenshots. Harmless if present.
  need=""
  for pkg in libusb-1.0-0 chromium; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need="$need $pkg"
  done
  if [ -n "$need" ]; then
    (apt-get update -qq && apt-get install -y -qq $need) >/dev/null 2>&1 || echo "warning: apt-get could not install:$need" >&2
  fi
fi

if [ ! -x .venv/bin/python ]; then
  python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
fi
stamp=.venv/.scl-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  # ray: the optional distributed backend (scl generate/evaluate --backend ray); installed here
  # so that the tests comparing it with local processes run
  .venv/bin/python -m pip install -q -e ".[dev,ray]"
  touch "$stamp"
fi
