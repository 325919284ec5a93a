"""Linear solves with fail-loud checks (MUMPS LU or GMRES), shared by all solvers."""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

__all__ = ["DirectSolver", "solve_direct", "nest_to_aij", "block_values"]


class DirectSolver:
    """A factorised (MUMPS LU) or preconditioned (GMRES + ILU) operator, reusable for several
    right-hand sides (chord Newton); every solve is checked (finite, relative residual
    <= 1e-6, plain or with every row scaled to unit maximum).

    Args:
        A: the operator (kept referenced; do not destroy it before :meth:`destroy`).
        solver: ``mumps`` or ``iterative``.
        timings: optional dict; ``factor`` (s) is set here, ``solve`` and ``residual`` by
            :meth:`solve`.
        ordering: MUMPS fill-reducing ordering (ICNTL(7)): ``amf`` (default), ``amd``,
            ``scotch``, ``pord``, ``metis`` or ``auto`` (MUMPS chooses).
    """

    ORDERINGS = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "auto": 7}
    #: largest accepted relative residual |b - A x| / |b| (plain or with equilibrated rows)
    RESIDUAL_BOUND = 1e-6

    def __init__(self, A: PETSc.Mat, solver: str = "mumps", timings: dict | None = None,
                 ordering: str = "amf"):
        if ordering not in self.ORDERINGS:
            raise ValueError(f"ordering must be one of {sorted(self.ORDERINGS)}, got {ordering!r}")
        self.A, self.solver = A, solver
        self._w = None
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
        # residual check, in two measures: |b - A x| / |b|, and the same with every row
        # divided by its largest entry. The second is invariant to row scaling: a 1e8 Pa solid
        # next to a 1 Pa s fluid gives rows 1e8 apart, whose round-off alone can exceed the
        # bound in the first (tests/test_linear.py); a solve passes when either is below it.
        r = b.duplicate()
        self.A.mult(x, r)
        r.aypx(-1.0, b)  # r = b - A x
        rel = r.norm() / max(b.norm(), 1e-300)
        w = self._row_weights()
        wb = b.duplicate()
        wb.pointwiseMult(w, b)
        wbn = wb.norm()
        wb.pointwiseMult(w, r)
        rel_w = wb.norm() / max(wbn, 1e-300)
        r.destroy()
        wb.destroy()
        self.timings["solve"] = time.perf_counter() - t1
        self.timings["residual"] = rel
        self.timings["residual_row_scaled"] = rel_w
        if not (min(rel, rel_w) <= self.RESIDUAL_BOUND):
            raise RuntimeError(
                f"linear solve inaccurate: relative residual {rel:.2e} ({rel_w:.2e} with "
                "rows scaled to unit maximum) (singular or badly conditioned system: check "
                "constraints; for tiny cut cells enable the ghost penalty)")
        return reason

    def _row_weights(self) -> PETSc.Vec:
        """1 / (largest |entry| of each owned row) (1 for an empty row), cached (the
        operator does not change while this solver lives)."""
        if self._w is None:
            self._w = self.A.createVecLeft()
            try:
                ip, _, vals = self.A.getValuesCSR()
            except PETSc.Error:  # not an AIJ matrix: plain residual only
                self._w.set(1.0)
            else:
                mx = np.zeros(len(ip) - 1)
                nz = np.diff(ip) > 0
                if nz.any():
                    mx[nz] = np.maximum.reduceat(np.abs(vals), ip[:-1][nz])
                self._w.array[:] = np.where(mx > 0, 1.0 / np.where(mx > 0, mx, 1.0), 1.0)
        return self._w

    def destroy(self) -> None:
        if self._w is not None:
            self._w.destroy()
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
