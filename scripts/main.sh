#!/usr/bin/env bash
# The main job. Creates .venv if missing, then runs the default scene.
# (Until the cilia scenes exist this is the quickstart demo: it builds a gmsh cilium mesh and
# the background fluid mesh and writes ParaView files to output/quickstart/.)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
exec .venv/bin/python demos/quickstart.py "$@"
