"""Linear solves with fail-loud checks (MUMPS LU or GMRES), shared by all solvers."""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

__all__ = ["solve_direct", "nest_to_aij", "block_values"]


def solve_direct(A: PETSc.Mat, b: PETSc.Vec, x: PETSc.Vec, solver: str = "mumps",
                 timings: dict | None = None) -> int:
    """Solve A x = b with MUMPS LU (``mumps``) or GMRES + ILU (``iterative``); returns reason.

    Raises:
        RuntimeError: when the solver fails or the solution is not finite.
    """
    ksp = PETSc.KSP().create(A.getComm())
    ksp.setOperators(A)
    if solver == "mumps":
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        pc.setFactorSetUpSolverType()
        F = pc.getFactorMatrix()
        F.setMumpsIcntl(14, 80)  # working-space headroom for pivoting
        # petsc4py defers the destruction of garbage-collected objects on parallel
        # communicators to PETSc.garbage_cleanup(): drop this reference explicitly, or every
        # parallel solve leaks its MUMPS factor (measured: ~14 MB per solve at 10k dofs)
        F.destroy()
    elif solver == "iterative":
        ksp.setType("gmres")
        ksp.getPC().setType("bjacobi" if A.getComm().getSize() > 1 else "ilu")
        ksp.setTolerances(rtol=1e-12, atol=1e-30, max_it=5000)
        ksp.setGMRESRestart(300)
    else:
        raise ValueError(f"solver must be 'mumps' or 'iterative', got {solver!r}")
    t0 = time.perf_counter()
    ksp.setUp()
    t1 = time.perf_counter()
    ksp.solve(b, x)
    t2 = time.perf_counter()
    reason = ksp.getConvergedReason()
    ksp.destroy()
    if timings is not None:
        timings["factor"] = t1 - t0
        timings["solve"] = t2 - t1
    if reason < 0:
        raise RuntimeError(f"linear solver ({solver}) failed with PETSc reason {reason}; "
                           "for ill-conditioned cut systems use solver='mumps'")
    arr = x.getArray(readonly=True)
    if not np.all(np.isfinite(arr)):
        raise FloatingPointError("linear solve produced non-finite values (singular system? "
                                 "check boundary conditions and the pressure constraint)")
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    rel = r.norm() / max(b.norm(), 1e-300)
    r.destroy()
    PETSc.garbage_cleanup(A.getComm())  # collective; see the note on F above
    if timings is not None:
        timings["residual"] = rel
    if rel > 1e-6:
        raise RuntimeError(f"linear solve inaccurate: relative residual {rel:.2e} (singular or "
                           "badly conditioned system: check constraints; for tiny cut cells "
                           "enable the ghost penalty)")
    return reason


def nest_to_aij(blocks: list[list], parts: list[np.ndarray], comm):
    """Monolithic AIJ matrix and right-hand side from a block layout.

    Args:
        blocks: 2D list of PETSc matrices (None for zero blocks), as for ``createNest``.
        parts: the local right-hand-side array of each block row.
        comm: communicator.

    Returns:
        (K, rhs, index_sets, nest): the converted matrix, its right-hand side, the index set
        of each block row (to read a block of a solution with :func:`block_values`) and the
        nest itself. The converted matrix shares the blocks' memory: destroy it before them.
    """
    nest = PETSc.Mat().createNest(blocks, comm=comm)
    isr = nest.getNestISs()[0]
    K = nest.convert("aij")
    rhs = K.createVecLeft()
    for iset, arr in zip(isr, parts):
        sub = rhs.getSubVector(iset)
        sub.array[:] = arr
        rhs.restoreSubVector(iset, sub)
    return K, rhs, isr, nest


def block_values(x: PETSc.Vec, iset) -> np.ndarray:
    """Copy of the local entries of block ``iset`` of a monolithic vector (collective)."""
    sub = x.getSubVector(iset)
    vals = sub.getArray(readonly=True).copy()
    x.restoreSubVector(iset, sub)
    return vals
