#!/usr/bin/env bash
# Bootstrap .venv/ and run the main job (`scl demo`), passing any arguments through.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/scl demo "$@"
