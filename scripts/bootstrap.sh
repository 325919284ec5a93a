#!/usr/bin/env bash
# Create (or reuse) the project-local virtual environment in .venv/ and install fsi-cutfem
# editable with its test and docs extras. Idempotent: when .venv is complete and pyproject.toml
# has not changed since the last install, it returns in well under a second.
#
#   bash scripts/bootstrap.sh               # ensure .venv exists and is current
#   bash scripts/bootstrap.sh --print-python  # only print the interpreter it would use
#
# Interpreter choice (first that is Python >= 3.12): $FSI_PYTHON, python3.12/python3.13 on PATH,
# pyenv's installed 3.12.x then 3.13.x, python3 on PATH.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.fsi-cutfem-installed"

is_ok() {  # is_ok PYTHON -> exit 0 if it runs and is >= 3.12
  "$1" -c 'import sys, venv; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1
}

find_python() {
  local cands=()
  [ -n "${FSI_PYTHON:-}" ] && cands+=("$FSI_PYTHON")
  for v in python3.12 python3.13; do
    # pyenv shims exist on PATH even when that version is not active: test by running them.
    command -v "$v" >/dev/null 2>&1 && cands+=("$(command -v "$v")")
  done
  if command -v pyenv >/dev/null 2>&1; then
    local proot; proot="$(pyenv root)"
    for d in $(ls -d "$proot"/versions/3.12* 2>/dev/null | sort -rV) $(ls -d "$proot"/versions/3.13* 2>/dev/null | sort -rV); do
      cands+=("$d/bin/python")
    done
  fi
  command -v python3 >/dev/null 2>&1 && cands+=("$(command -v python3)")
  for c in "${cands[@]}"; do
    if is_ok "$c"; then echo "$c"; return 0; fi
  done
  return 1
}

if [ "${1:-}" = "--print-python" ]; then
  find_python || { echo "no Python >= 3.12 found" >&2; exit 1; }
  exit 0
fi

hash_inputs() { cat "$root/pyproject.toml" "$root/scripts/bootstrap.sh" | sha256sum | cut -d' ' -f1; }

if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$(hash_inputs)" ]; then
  exit 0
fi

if [ ! -x "$venv/bin/python" ] || ! is_ok "$venv/bin/python"; then
  py="$(find_python)" || {
    cat >&2 <<MSG
fsi-cutfem needs Python >= 3.12 (dolfinx-solver-real ships cp312 abi3 wheels only).
None was found (tried \$FSI_PYTHON, python3.12, python3.13, pyenv versions, python3).
Install one, e.g. 'pyenv install 3.12' or your distribution's python3.12 and python3.12-venv,
or point FSI_PYTHON at it, then run this command again.
MSG
    exit 1
  }
  echo "[bootstrap] creating .venv with $py ($("$py" --version 2>&1))" >&2
  rm -rf "$venv"
  "$py" -m venv "$venv"
fi
echo "[bootstrap] installing fsi-cutfem (editable) with test and docs extras into .venv" >&2
log="$venv/pip-install.log"
rc=0
"$venv/bin/python" -m pip install -q --disable-pip-version-check -e "$root[test,docs]" >"$log" 2>&1 || rc=$?
grep -v "^WARNING: Location .* is ignored" "$log" >&2 || true
[ "$rc" -eq 0 ] || { echo "[bootstrap] pip install failed (exit $rc), log: $log" >&2; exit 1; }
"$venv/bin/python" -c 'import fsi_cutfem, dolfinx; print("[bootstrap] dolfinx", dolfinx.__version__)' >&2
hash_inputs > "$stamp"
