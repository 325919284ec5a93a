"""Linear solves with fail-loud checks (MUMPS LU or GMRES), shared by all solvers."""

from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

__all__ = ["DirectSolver", "solve_direct", "nest_to_aij", "block_values"]


class DirectSolver:
    """A factorised (MUMPS LU) or preconditioned (GMRES + ILU) operator, reusable for several
    right-hand sides (chord Newton); every solve is checked (finite; relative residual
    <= 1e-6 or componentwise backward error <= 1e-10, see :meth:`solve`).

    Args:
        A: the operator (kept referenced; do not destroy it before :meth:`destroy`).
        solver: ``mumps`` or ``iterative``.
        timings: optional dict; ``factor`` (s) is set here, ``solve`` and ``residual`` by
            :meth:`solve`.
        ordering: MUMPS fill-reducing ordering (ICNTL(7)): ``amf`` (default), ``amd``,
            ``scotch``, ``pord``, ``metis`` or ``auto`` (MUMPS chooses).
    """

    ORDERINGS = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "auto": 7}
    #: accepted: relative residual |b - A x| / |b| below RESIDUAL_BOUND, or componentwise
    #: backward error below BACKWARD_ERROR_BOUND (after up to REFINEMENTS refinement steps)
    RESIDUAL_BOUND = 1e-6
    BACKWARD_ERROR_BOUND = 1e-10
    REFINEMENTS = 2

    def __init__(self, A: PETSc.Mat, solver: str = "mumps", timings: dict | None = None,
                 ordering: str = "amf"):
        if ordering not in self.ORDERINGS:
            raise ValueError(f"ordering must be one of {sorted(self.ORDERINGS)}, got {ordering!r}")
        self.A, self.solver = A, solver
        self._absA = None  # |A| entrywise, built on the first componentwise check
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
            # fill-reducing ordering, default approximate minimum fill (AMF): on the default
            # cilium scene's monolithic matrix (43.8k dofs, 1.4M nonzeros) analysis plus
            # factorisation is ~35% faster than with MUMPS's automatic choice (METIS), at
            # the same residual (benchmarks/mumps_ordering.py -> results/mumps_ordering_np2.json)
            F.setMumpsIcntl(7, self.ORDERINGS[ordering])
            # petsc4py defers the destruction of garbage-collected objects on parallel
            # communicators to PETSc.garbage_cleanup(): drop this reference explicitly, or
            # every parallel solve leaks its MUMPS factor (measured: ~14 MB per solve at
            # 10k dofs)
            F.destroy()
            pc.destroy()
        elif solver == "iterative":
            ksp.setType("gmres")
            ksp.getPC().setType("bjacobi" if A.getComm().getSize() > 1 else "ilu")
            ksp.setTolerances(rtol=1e-12, atol=1e-30, max_it=5000)
            ksp.setGMRESRestart(300)
        else:
            ksp.destroy()
            raise ValueError(f"solver must be 'mumps' or 'iterative', got {solver!r}")
        t0 = time.perf_counter()
        ksp.setUp()
        self.ksp = ksp
        self.timings = timings if timings is not None else {}
        self.timings["factor"] = time.perf_counter() - t0

    def solve(self, b: PETSc.Vec, x: PETSc.Vec) -> int:
        """Solve A x = b; returns the KSP reason.

        Raises:
            RuntimeError: when the solver fails or the residual check fails;
            FloatingPointError: when the solution is not finite.
        """
        t1 = time.perf_counter()
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            hint = ("the matrix is singular or MUMPS ran out of pivots: check boundary "
                    "conditions and the pressure constraint" if self.solver == "mumps" else
                    "for ill-conditioned cut systems use solver='mumps'")
            raise RuntimeError(f"linear solver ({self.solver}) failed with PETSc reason "
                               f"{reason}; {hint}")
        arr = x.getArray(readonly=True)
        if not np.all(np.isfinite(arr)):
            raise FloatingPointError("linear solve produced non-finite values (singular "
                                     "system? check boundary conditions and the pressure "
                                     "constraint)")
        # residual check. Accepted: |b - A x| / |b| <= 1e-6, or a componentwise backward
        # error max_i |b - A x|_i / (|A| |x| + |b|)_i <= 1e-10 (x solves a system whose every
        # entry is within 1e-10 relative of A's: the best a direct solve can promise when
        # entries span many decades, e.g. a 1e8 Pa solid, or the solid velocity d / dt at
        # dt = 1e-10 s, next to a 1 Pa s fluid; there round-off alone can exceed the plain
        # bound). Otherwise up to two steps of iterative refinement with the same
        # factorisation (x += A^-1 (b - A x)), which restore a small componentwise backward
        # error after a pivoting-limited solve; a singular system stays above both.
        r = b.duplicate()
        dx = x.duplicate()
        bn = max(b.norm(), 1e-300)
        self.timings["refinements"] = 0
        omega = None  # computed only when the plain residual misses its bound
        try:
            for k in range(self.REFINEMENTS + 1):
                self.A.mult(x, r)
                r.aypx(-1.0, b)  # r = b - A x
                rel = r.norm() / bn
                if rel <= self.RESIDUAL_BOUND:
                    break
                omega = self._backward_error(x, b, r)
                if omega <= self.BACKWARD_ERROR_BOUND or k == self.REFINEMENTS:
                    break
                self.ksp.solve(r, dx)
                x.axpy(1.0, dx)
                self.timings["refinements"] = k + 1
        finally:
            r.destroy()
            dx.destroy()
        self.timings["solve"] = time.perf_counter() - t1
        self.timings["residual"] = rel
        self.timings["backward_error"] = omega
        if not (rel <= self.RESIDUAL_BOUND or omega <= self.BACKWARD_ERROR_BOUND):
            raise RuntimeError(
                f"linear solve inaccurate: relative residual {rel:.2e}, componentwise "
                f"backward error {omega:.2e} after {self.timings['refinements']} refinement "
                "steps (singular or badly conditioned system: check constraints; for tiny cut "
                "cells enable the ghost penalty)")
        return reason

    def _backward_error(self, x: PETSc.Vec, b: PETSc.Vec, r: PETSc.Vec) -> float:
        """max_i |r_i| / (|A| |x| + |b|)_i (0/0 rows count as 0)."""
        if self._absA is None:
            try:
                ip, jj, vals = self.A.getValuesCSR()
            except PETSc.Error:  # not an AIJ matrix: no componentwise measure
                return np.inf
            self._absA = PETSc.Mat().createAIJ(self.A.getSizes(), csr=(ip, jj, np.abs(vals)),
                                              comm=self.A.getComm())
        ax = x.duplicate()
        ad = x.copy()
        ad.abs()
        self._absA.mult(ad, ax)
        den = ax.getArray(readonly=True) + np.abs(b.getArray(readonly=True))
        num = np.abs(r.getArray(readonly=True))
        loc = float(np.max(np.where(den > 0, num / np.where(den > 0, den, 1.0),
                                    np.where(num > 0, np.inf, 0.0)), initial=0.0))
        ax.destroy()
        ad.destroy()
        return self.A.getComm().tompi4py().allreduce(loc, op=MPI.MAX)

    def destroy(self) -> None:
        if self._absA is not None:
            self._absA.destroy()
        self.ksp.destroy()
        PETSc.garbage_cleanup(self.A.getComm())  # collective; see the note on F above


def solve_direct(A: PETSc.Mat, b: PETSc.Vec, x: PETSc.Vec, solver: str = "mumps",
                 timings: dict | None = None) -> int:
    """Solve A x = b once with :class:`DirectSolver` (MUMPS LU or GMRES + ILU); returns reason.

    Raises:
        RuntimeError: when the solver fails or the solution is inaccurate;
        FloatingPointError: when the solution is not finite.
    """
    ds = DirectSolver(A, solver, timings)
    try:
        return ds.solve(b, x)
    finally:
        ds.destroy()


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
