#!/usr/bin/env bash
# The documentation site, built offline with Sphinx into docs/_build/html (warnings are
# errors). Creates .venv if missing (the bootstrap installs the docs extra). Extra arguments
# go to sphinx-build (e.g. -E to rebuild everything).
#
#   bash scripts/docs.sh          # -> docs/_build/html/index.html
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
export OMP_NUM_THREADS=1
.venv/bin/python -m sphinx -W --keep-going -b html -d docs/_build/doctrees "$@" docs docs/_build/html
echo "[docs.sh] open docs/_build/html/index.html"
