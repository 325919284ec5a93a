"""Linear solves with fail-loud checks (MUMPS LU or GMRES), shared by all solvers."""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

__all__ = ["solve_direct"]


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
        pc.getFactorMatrix().setMumpsIcntl(14, 80)  # working-space headroom for pivoting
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
    if timings is not None:
        timings["residual"] = rel
    if rel > 1e-6:
        raise RuntimeError(f"linear solve inaccurate: relative residual {rel:.2e} (singular or "
                           "badly conditioned system: check constraints; for tiny cut cells "
                           "enable the ghost penalty)")
    return reason
