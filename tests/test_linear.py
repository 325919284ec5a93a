"""Direct solver: every MUMPS ordering gives the same solution; bad options fail clearly."""

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from fsi_cutfem.solvers.linear import DirectSolver


def _saddle(comm, n=40, m=10):
    """[[K, B^T], [B, 0]] with K the 1D Laplacian (n) and B a (m x n) averaging operator:
    indefinite, zero diagonal block, as in the Stokes/FSI systems (pivoting is needed)."""
    N = n + m
    A = PETSc.Mat().createAIJ(((PETSc.DECIDE, N), (PETSc.DECIDE, N)), nnz=(12, 12), comm=comm)
    r0, r1 = A.getOwnershipRange()
    for i in range(r0, r1):
        if i < n:
            A.setValue(i, i, 2.0)
            if i > 0:
                A.setValue(i, i - 1, -1.0)
            if i < n - 1:
                A.setValue(i, i + 1, -1.0)
            A.setValue(i, n + (i * m) // n, 1.0)
        else:
            k = i - n
            for j in range(k * n // m, (k + 1) * n // m):
                A.setValue(i, j, 1.0)
    A.assemble()
    return A


@pytest.mark.mpi
def test_orderings_agree(comm):
    A = _saddle(comm)
    b = A.createVecLeft()
    r0, r1 = b.getOwnershipRange()
    b.setValues(range(r0, r1), np.sin(np.arange(r0, r1) + 1.0))
    b.assemble()
    sols = {}
    for name in DirectSolver.ORDERINGS:
        x = A.createVecRight()
        lu = DirectSolver(A, "mumps", ordering=name)
        lu.solve(b, x)
        # the solver's own residual check; its bound is 1e-6, a 50x50 system reaches ~1e-15
        assert lu.timings["residual"] < 1e-12, name
        sols[name] = x.getArray(readonly=True).copy()
        lu.destroy()
        x.destroy()
    ref = sols["amf"]
    for name, s in sols.items():
        # orderings change only the elimination order: round-off level differences
        assert np.max(np.abs(s - ref)) <= 1e-12 * np.max(np.abs(ref)), name
    with pytest.raises(ValueError, match="ordering must be one of"):
        DirectSolver(A, "mumps", ordering="nested")
    A.destroy()
    b.destroy()
    PETSc.garbage_cleanup(comm)
