#!/usr/bin/env bash
# The test suite. Creates .venv if missing, then runs
#   1. the fast suite serially (everything not marked slow), and
#   2. the tests marked 'mpi' on 2 ranks (each compares its parallel result with the serial one).
# Fails when any test fails or when a stage collected no test (pytest exit 5).
#
#   bash scripts/test.sh            # fast suite, serial + 2 ranks (what CI runs)
#   bash scripts/test.sh --slow     # the long studies (marked slow), serial
#   bash scripts/test.sh -k cut     # extra pytest arguments go to both stages
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh" || exit 1
cd "$root"
py=.venv/bin/python
export OMP_NUM_THREADS=1

check() {  # check STAGE RC
  case "$2" in
    0) ;;
    5) echo "[test.sh] $1: no test was collected (pytest exit 5) - failing" >&2; exit 1 ;;
    *) echo "[test.sh] $1 failed (exit $2)" >&2; exit "$2" ;;
  esac
}

if [ "${1:-}" = "--slow" ]; then
  shift
  $py -m pytest -p no:cacheprovider -m slow "$@"; check "slow studies" $?
  exit 0
fi

start=$(date +%s)
$py -m pytest -p no:cacheprovider -m "not slow" "$@"; check "serial suite" $?
mid=$(date +%s)

# 2 ranks: rank 0 reports, rank 1 logs to a file that is shown if it fails.
log="$root/.pytest-rank1.log"
.venv/bin/mpiexec -n 1 $py -m pytest -p no:cacheprovider -m "mpi and not slow" "$@" \
  : -n 1 bash -c "exec $py -m pytest -p no:cacheprovider -q -m 'mpi and not slow' $* > '$log' 2>&1"
rc=$?
if [ $rc -ne 0 ] && [ $rc -ne 5 ]; then echo "--- rank 1 log ---" >&2; tail -50 "$log" >&2; fi
check "2-rank suite" $rc
end=$(date +%s)
echo "[test.sh] serial suite $((mid - start)) s, 2-rank suite $((end - mid)) s"
