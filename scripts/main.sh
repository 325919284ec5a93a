#!/usr/bin/env bash
# The main job: creates .venv if missing, then runs the default scene (one cilium, rotating
# force at R4 = 3e-4, two cycles, periodic channel) on FSI_NP ranks (default 2) and prints
# where the results are and the net flow per cycle. Extra arguments go to 'fsi-cutfem run'
# (e.g. --set time.cycles=1 --out output/short). Each call runs from t = 0 again, replacing
# the folder's previous run (--overwrite).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
np="${FSI_NP:-2}"
if [ "$np" -gt 1 ]; then
  exec .venv/bin/mpiexec -n "$np" .venv/bin/fsi-cutfem run scenes/default.toml --out output/default --overwrite "$@"
else
  exec .venv/bin/fsi-cutfem run scenes/default.toml --out output/default --overwrite "$@"
fi
