#!/usr/bin/env bash
# Bootstrap .venv/, lint (ruff, lint-imports), then run the whole test suite (pytest, 2 workers) twice: as
# this machine's CPU runs it, then under the foreign-machine settings (torch's and numpy's
# baseline kernels, one thread), as another CPU would — what CI runs (see docs/testing.md).
#
#   bash scripts/test.sh                   both runs
#   bash scripts/test.sh --standard-only   the first run only (the everyday loop)
#   bash scripts/test.sh --foreign-only    the second run only
# Further arguments go to pytest (e.g. -m "not slow", tests/execution, -k name).
set -euo pipefail
cd "$(dirname "$0")/.."

standard=1
foreign=1
args=()
for arg in "$@"; do
  case "$arg" in
    --standard-only) foreign=0 ;;
    --foreign-only) standard=0 ;;
    *) args+=("$arg") ;;
  esac
done
if [ "$standard" = 0 ] && [ "$foreign" = 0 ]; then
  echo "error: --standard-only and --foreign-only leave no run" >&2
  exit 2
fi

bash scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/lint-imports --no-cache  # the robot side may not import the world side (pyproject.toml)

# One pytest run; $1 names it. Exit 5 (no test collected) is a failure, not a pass.
run_suite() {
  local name="$1"
  shift
  echo "== $name run: pytest -n 2 ${args[*]:-}"
  local start=$SECONDS rc=0
  "$@" .venv/bin/python -m pytest -q -n 2 --dist worksteal --durations=20 ${args[@]+"${args[@]}"} || rc=$?
  echo "== $name run: exit $rc, $((SECONDS - start)) s wall"
  if [ "$rc" = 5 ]; then
    echo "error: pytest collected no tests" >&2
    return 1
  fi
  return "$rc"
}

rc=0
if [ "$standard" = 1 ]; then
  run_suite standard env || rc=$?
fi
if [ "$foreign" = 1 ]; then
  # torch's and numpy's own kernels at their baseline, MKL (torch's BLAS) at AVX2 as on an AMD
  # or older Intel CPU, OpenBLAS (numpy's) at Haswell's kernels where the CPU has AVX2, one
  # thread: the last bits of sums differ, and long physics episodes take another course. A
  # machine that sets OPENBLAS_CORETYPE itself (some do, for processors an older OpenBLAS
  # misdetects) keeps its own.
  coretype=()
  if [ -z "${OPENBLAS_CORETYPE:-}" ] && grep -qw avx2 /proc/cpuinfo 2>/dev/null; then
    coretype=(OPENBLAS_CORETYPE=Haswell)
  fi
  run_suite foreign-machine env ATEN_CPU_CAPABILITY=default NPY_DISABLE_CPU_FEATURES=X86_V3 \
    MKL_ENABLE_INSTRUCTIONS=AVX2 ${coretype[@]+"${coretype[@]}"} OMP_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 || rc=$?
fi
exit "$rc"
