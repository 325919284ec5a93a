"""The environment: bootstrap interpreter choice, stack versions, package layering."""

import ast
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_running_interpreter_is_312_or_newer():
    assert sys.version_info >= (3, 12)
    # the suite must run inside the project venv that scripts/bootstrap.sh makes
    assert pathlib.Path(sys.prefix).resolve() == (ROOT / ".venv").resolve()


def test_bootstrap_picks_a_312_interpreter():
    out = subprocess.run(["bash", str(ROOT / "scripts/bootstrap.sh"), "--print-python"],
                         capture_output=True, text=True, check=True).stdout.strip()
    ver = subprocess.run([out, "-c", "import sys; print(sys.version_info[:2])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert eval(ver) >= (3, 12), (out, ver)


def test_bootstrap_refuses_without_suitable_python(tmp_path):
    # an environment whose only python3 is too old (a fake that reports 3.11) and no pyenv
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "python3").write_text("#!/bin/sh\nexit 1\n")
    (fake / "python3").chmod(0o755)
    env = {"PATH": f"{fake}:/usr/bin:/bin", "HOME": str(tmp_path)}
    r = subprocess.run(["bash", str(ROOT / "scripts/bootstrap.sh"), "--print-python"],
                       capture_output=True, text=True, env=env)
    # /usr/bin/python3 on Debian 12 is 3.11: nothing qualifies unless the system has 3.12+
    sysok = subprocess.run(["/usr/bin/python3", "-c",
                            "import sys; sys.exit(sys.version_info < (3, 12))"]).returncode == 0 \
        if os.path.exists("/usr/bin/python3") else False
    if sysok:
        assert r.returncode == 0
    else:
        assert r.returncode != 0 and "no Python >= 3.12" in r.stderr


def test_stack_versions():
    import basix
    import dolfinx
    import ffcx
    import ufl
    from petsc4py import PETSc

    assert dolfinx.__version__.startswith("0.11")
    assert ffcx.__version__ == "0.11.0"  # the runtime-quadrature module is pinned to it
    assert basix.__version__ == "0.11.0"
    assert ufl.__version__ == "2026.1.0"
    assert PETSc.Sys.getVersion()[:2] == (3, 25)
    # MUMPS is what every direct solve here uses
    assert "mumps" in PETSc.Sys.getVersionInfo() or _has_mumps()


def _has_mumps() -> bool:
    from petsc4py import PETSc

    A = PETSc.Mat().createAIJ([2, 2], comm=PETSc.COMM_SELF)
    A.setValue(0, 0, 2.0)
    A.setValue(1, 1, 3.0)
    A.assemble()
    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    b = A.createVecLeft()
    b.set(6.0)
    x = A.createVecRight()
    ksp.solve(b, x)
    return abs(x.getArray()[0] - 3.0) < 1e-14


def test_forms_import_only_ufl_and_basix():
    """fsi_cutfem.forms is pure UFL: no dolfinx, petsc4py or mpi4py imports."""
    allowed = {"ufl", "basix", "math", "numpy", "dataclasses", "typing", "__future__",
               "collections", "enum", "fsi_cutfem"}
    for f in (ROOT / "fsi_cutfem/forms").rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            for n in names:
                top = n.split(".")[0]
                assert top in allowed, f"{f.name} imports {n}"
                if top == "basix":
                    assert n.startswith("basix.ufl"), f"{f.name} imports {n}"
                if top == "fsi_cutfem":
                    assert n.startswith("fsi_cutfem.forms"), f"{f.name} imports {n}"
