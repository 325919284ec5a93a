"""Direct solver: every MUMPS ordering gives the same solution; bad options fail clearly."""

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from fsi_cutfem.linalg import DirectSolver


def _saddle(comm, n=40, m=10, singular=False):
    """[[K, B^T], [B, 0]] with K the 1D Laplacian (n) and B a (m x n) averaging operator:
    indefinite, zero diagonal block, as in the Stokes/FSI systems (pivoting is needed).
    ``singular``: the last multiplier never appears (zero column) and its row repeats the
    one before."""
    N = n + m
    top = m - 2 if singular else m - 1
    A = PETSc.Mat().createAIJ(((PETSc.DECIDE, N), (PETSc.DECIDE, N)), nnz=(12, 12), comm=comm)
    r0, r1 = A.getOwnershipRange()
    for i in range(r0, r1):
        if i < n:
            A.setValue(i, i, 2.0)
            if i > 0:
                A.setValue(i, i - 1, -1.0)
            if i < n - 1:
                A.setValue(i, i + 1, -1.0)
            A.setValue(i, n + min((i * m) // n, top), 1.0)
        else:
            k = min(i - n, top)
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


@pytest.mark.mpi
def test_badly_scaled_rows_pass_singular_fails(comm):
    """Rows 1e12 apart (a stiff solid next to a viscous fluid, exaggerated): round-off of
    the large rows alone puts |b - A x| / |b| above the 1e-6 bound, though the solution is
    exact to round-off; the componentwise backward error accepts it. A singular matrix still
    fails."""
    n, m = 40, 10
    A = _saddle(comm, n, m)
    b = A.createVecLeft()
    r0, r1 = b.getOwnershipRange()
    # right-hand side 1e-12 in the rows that get scaled by 1e12 below: O(1) after scaling
    b.setValues(range(r0, r1), [np.sin(i + 1.0) * (1e-12 if i < n // 2 else 1.0)
                                for i in range(r0, r1)])
    b.assemble()
    x_ref = A.createVecRight()
    lu = DirectSolver(A, "mumps")
    lu.solve(b, x_ref)
    lu.destroy()
    D = A.createVecLeft()
    D.setValues(range(r0, r1), [1e12 if i < n // 2 else 1.0 for i in range(r0, r1)])
    D.assemble()
    A.diagonalScale(D, None)  # rows of D A x = D b: the same solution
    b.pointwiseMult(D, b)
    x = A.createVecRight()
    lu = DirectSolver(A, "mumps")
    lu.solve(b, x)
    # measured 5.6e-5 plain (eps x 1e12 x |x| over |b| ~ 1): above the bound ...
    assert lu.timings["residual"] > 1e-6
    # ... while the componentwise backward error is at round-off (measured 5e-16)
    assert lu.timings["backward_error"] < 1e-14
    lu.destroy()
    xr = x_ref.getArray(readonly=True)
    # the scaled solve reproduces the unscaled one (both backward stable; cond ~ 1e3)
    assert np.max(np.abs(x.getArray(readonly=True) - xr)) <= 1e-11 * np.max(np.abs(xr))
    S = _saddle(comm, n, m, singular=True)
    y = S.createVecRight()
    with pytest.raises((RuntimeError, FloatingPointError), match="singular"):
        lu = DirectSolver(S, "mumps")
        try:
            lu.solve(b, y)
        finally:
            lu.destroy()
    for o in (A, S, b, x, x_ref, y, D):
        o.destroy()
    PETSc.garbage_cleanup(comm)
