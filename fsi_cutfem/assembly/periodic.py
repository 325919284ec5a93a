"""Periodic (left/right) constraint for channels on the background box mesh (DESIGN.md section 6).

dolfinx 0.11 has no periodic boundary conditions and dolfinx_mpc is not available, so the
periodicity x(right) = x(left) is imposed by a *constraint operator*: a PETSc matrix ``P``
(full dofs x reduced dofs, exactly one 1.0 per row) with

* every dof not on the RIGHT boundary ("kept" dof) mapped to its own reduced dof,
* every RIGHT-boundary dof ("slave") mapped to the reduced dof of its image on the LEFT
  boundary ("master"), matched by coordinates (x_right - period = x_left) and by sub-space /
  component, so the right corners map onto the left corners.

The reduced problem is ``P^T A P x_r = P^T b`` and the full solution is ``x = P x_r``. Reduced dofs
are numbered contiguously per rank: rank r owns the reduced images of its owned kept dofs, in
the order of the full (dolfinx/PETSc) numbering.

Dirichlet conditions (how they interact with the periodic map)
-------------------------------------------------------------
Assemble ``A`` and ``b`` as usual with dolfinx and the bcs (rows/columns of constrained dofs
zeroed with 1 on the diagonal, lifting applied to ``b``, ``b = g`` on constrained rows). Then:

* A bc whose dofs are *pair-consistent* (for every periodic pair, both dofs or neither are
  constrained, with equal values; e.g. no-slip on TOP/BOTTOM: the corner pairs are on both
  walls) needs nothing else: the reduced row of a constrained pair reads ``2 x = 2 g``.
  ``reduce_matrix`` / ``reduce_vector`` are exact without telling the constraint about the bcs.
* A *one-sided* constraint (only the left or only the right dof of a pair, e.g. a pressure
  point at a corner, or inactive dofs touching a periodic side) must be passed as
  ``bcs=...`` to :class:`PeriodicConstraint`. The reduced images of all constrained dofs then
  become Dirichlet rows of the *reduced* system (identity row and column, value g) and the
  partner's column is lifted into the right-hand side; :meth:`reduce_vector` needs the full
  ``A`` for that lifting (``reduce_vector(b, A)``), :meth:`reduce_system` and :meth:`solve` do
  it automatically. Values that differ across a pair raise ``ValueError``. With ``bcs`` given
  to the constraint, ``A`` and ``b`` may also be assembled *without* bcs: the lifting done by
  ``reduce_vector(b, A)`` then covers every constrained column.
* Dirichlet dofs stay Dirichlet in the reduced system; the reduced row of a periodic pair is
  the sum of its two full rows, so a pair with a physics row on one side and a bc row on the
  other is only correct through the bcs re-imposed here.

Parallel: the boundary dofs of both sides (O(n^{d-1}) of them) are allgathered with their
global indices and coordinates, and every rank performs the same matching, so a mismatch raises
the same error on every rank (no deadlock). Pairs may live on different ranks.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc
from scipy.spatial import cKDTree

import dolfinx.cpp.mesh
import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.geometry.background import LEFT, RIGHT
from fsi_cutfem.linalg import solve_direct

__all__ = ["PeriodicConstraint", "PeriodicMismatchError"]


class PeriodicMismatchError(ValueError):
    """The LEFT and RIGHT boundary dofs do not match under the periodic shift."""


def _leaves(V: fem.FunctionSpace, path: tuple = ()):
    """Scalar leaf sub-spaces of V (recursing through mixed and blocked spaces)."""
    if V.num_sub_spaces == 0:
        yield path, V
    else:
        for i in range(V.num_sub_spaces):
            yield from _leaves(V.sub(i), path + (i,))


def _min_edge_length(msh: dolfinx.mesh.Mesh) -> float:
    """Smallest cell edge length (vertex nodes of the affine cells), global over ranks."""
    tdim = msh.topology.dim
    ncell = msh.topology.index_map(tdim).size_local
    nv = dolfinx.cpp.mesh.cell_num_vertices(msh.topology.cell_type)
    h = np.inf
    if ncell > 0:
        xc = msh.geometry.x[msh.geometry.dofmaps[0][:ncell, :nv]]  # (ncell, nv, 3)
        for i in range(nv):
            for j in range(i + 1, nv):
                h = min(h, float(np.linalg.norm(xc[:, i] - xc[:, j], axis=1).min()))
    return msh.comm.allreduce(h, MPI.MIN)


class PeriodicConstraint:
    """Left/right periodicity of a function space on a box mesh as a constraint operator P.

    Args:
        V: any function space on the background mesh (scalar, blocked vector, or mixed, e.g.
            the Taylor-Hood space of :func:`fsi_cutfem.fluid.stokes.taylor_hood_space`).
        facet_tags: boundary facet tags (as returned by :func:`fsi_cutfem.geometry.box_mesh`);
            ``None`` locates the sides geometrically (x = min / max of the mesh along ``axis``).
        left, right: tags of the master (image) and slave sides.
        period: shift from left to right; default: mesh extent along ``axis``.
        axis: periodic direction (0 = x).
        tol: absolute matching tolerance; default ``rtol * h_min`` (smallest cell edge).
        rtol: relative tolerance for the default ``tol``. Dof coordinates of a Lagrange space are
            at least ``h_min / degree`` apart, so 1e-6 can never pair the wrong dofs, and is
            far above round-off of the box coordinates (~1e-16).
        bcs: Dirichlet conditions to re-impose on the reduced system (needed for one-sided
            constraints; see the module docstring). May be changed with :meth:`set_bcs`.

    Attributes:
        P: the PETSc constraint matrix (rows: full dofs, columns: reduced dofs).
        slaves, masters: global (unrolled PETSc) indices of the paired RIGHT / LEFT dofs,
            identical on all ranks.
        size_global, size_local: number of reduced dofs (global / owned by this rank).
        timings: seconds spent in ``locate``, ``match`` and ``build``.

    Raises:
        PeriodicMismatchError: when the sides have different dof counts per sub-space or a
            RIGHT dof has no LEFT image within ``tol`` (non-periodic mesh, wrong period).
    """

    def __init__(self, V: fem.FunctionSpace, facet_tags: dolfinx.mesh.MeshTags | None = None,
                 left: int = LEFT, right: int = RIGHT, period: float | None = None,
                 axis: int = 0, tol: float | None = None, rtol: float = 1e-6,
                 bcs: Sequence[fem.DirichletBC] | None = None):
        self.V = V
        msh = V.mesh
        comm = self.comm = msh.comm
        self.timings: dict[str, float] = {}
        t0 = time.perf_counter()
        gdim = msh.geometry.dim
        xg = msh.geometry.x[:, axis]
        xmin = comm.allreduce(float(xg.min()) if xg.size else np.inf, MPI.MIN)
        xmax = comm.allreduce(float(xg.max()) if xg.size else -np.inf, MPI.MAX)
        self.period = float(xmax - xmin) if period is None else float(period)
        if not self.period > 0:
            raise ValueError(f"period must be positive, got {self.period}")
        self.h_min = _min_edge_length(msh)
        self.tol = float(rtol * self.h_min) if tol is None else float(tol)

        imap = V.dofmap.index_map
        bs = V.dofmap.index_map_bs
        self._bs = bs
        self._n_owned = imap.size_local * bs
        self._start = imap.local_range[0] * bs
        self.size_full_global = imap.size_global * bs
        fdim = msh.topology.dim - 1

        # --- locate the side dofs of every scalar leaf, with global indices and coordinates
        side_data = {left: [], right: []}
        for leaf_id, (path, S) in enumerate(_leaves(V)):
            if path:
                Sc, _ = S.collapse()
                spaces = (S, Sc)
            else:
                Sc = S
                spaces = None
            X = Sc.tabulate_dof_coordinates()
            for tag, xs in ((left, xmin), (right, xmax)):
                if facet_tags is not None:
                    facets = facet_tags.find(tag)
                    if spaces is None:
                        par = fem.locate_dofs_topological(S, fdim, facets)
                        col = par
                    else:
                        par, col = fem.locate_dofs_topological(spaces, fdim, facets)
                else:
                    tol_loc = self.tol

                    def marker(x, xs=xs):
                        return np.abs(x[axis] - xs) < tol_loc
                    if spaces is None:
                        par = fem.locate_dofs_geometrical(S, marker)
                        col = par
                    else:
                        par, col = fem.locate_dofs_geometrical(spaces, marker)
                par = np.asarray(par, dtype=np.int64)
                blk = imap.local_to_global((par // bs).astype(np.int32)).astype(np.int64)
                gidx = blk * bs + par % bs
                side_data[tag].append((gidx, np.full(gidx.size, leaf_id, np.int64),
                                       X[np.asarray(col), :gdim]))
        self.num_leaves = leaf_id + 1

        def gather(tag):
            g = np.concatenate([d[0] for d in side_data[tag]])
            lf = np.concatenate([d[1] for d in side_data[tag]])
            xc = np.concatenate([d[2] for d in side_data[tag]]).reshape(-1, gdim)
            parts = comm.allgather((g, lf, xc))
            g = np.concatenate([p[0] for p in parts])
            lf = np.concatenate([p[1] for p in parts])
            xc = np.concatenate([p[2] for p in parts])
            g, first = np.unique(g, return_index=True)  # owned + ghost copies -> one each
            return g, lf[first], xc[first]

        gl, ll, xl = gather(left)
        gr, lr, xr = gather(right)
        self.timings["locate"] = time.perf_counter() - t0

        # --- match (identical on every rank)
        t0 = time.perf_counter()
        if np.intersect1d(gl, gr).size:
            raise PeriodicMismatchError("some dofs lie on both the left and the right side")
        xr = xr.copy()
        xr[:, axis] -= self.period
        slaves, masters = [], []
        for leaf in range(self.num_leaves):
            iL = np.flatnonzero(ll == leaf)
            iR = np.flatnonzero(lr == leaf)
            if iL.size != iR.size:
                raise PeriodicMismatchError(
                    f"sub-space {leaf}: {iL.size} dofs on the left side but {iR.size} on the "
                    "right side; the mesh is not periodic")
            if iL.size == 0:
                continue
            dist, j = cKDTree(xl[iL]).query(xr[iR])
            bad = dist > self.tol
            if bad.any() or np.unique(j).size != j.size:
                k = int(np.argmax(dist))
                raise PeriodicMismatchError(
                    f"sub-space {leaf}: {int(bad.sum())} of {iR.size} right-side dofs have no "
                    f"left-side image within tol={self.tol:.3g} under the shift "
                    f"{self.period:.6g} along axis {axis} (worst: right dof at "
                    f"{(xr[iR[k]] + np.eye(gdim)[axis] * self.period).tolist()}, "
                    f"distance {dist[k]:.3g}); the left/right boundary nodes do not match "
                    "(non-periodic mesh or wrong period)")
            slaves.append(gr[iR])
            masters.append(gl[iL[j]])
        slaves = np.concatenate(slaves) if slaves else np.zeros(0, np.int64)
        masters = np.concatenate(masters) if masters else np.zeros(0, np.int64)
        order = np.argsort(slaves)
        self.slaves, self.masters = slaves[order], masters[order]
        self.timings["match"] = time.perf_counter() - t0

        # --- reduced numbering and P
        t0 = time.perf_counter()
        n, r0 = self._n_owned, self._start
        owned = np.arange(r0, r0 + n, dtype=np.int64)
        pos = np.searchsorted(self.slaves, owned)
        pos_c = np.minimum(pos, max(self.slaves.size - 1, 0))
        is_slave = self.slaves[pos_c] == owned if self.slaves.size else np.zeros(n, bool)
        kept = ~is_slave
        nk = int(kept.sum())
        off = comm.exscan(nk)
        off = 0 if off is None or comm.rank == 0 else int(off)
        self.size_local, self.offset = nk, off
        self.size_global = comm.allreduce(nk, MPI.SUM)
        red = np.full(n, -1, np.int64)
        red[kept] = off + np.arange(nk, dtype=np.int64)
        # reduced index of every master, computed by its owner, shared by a MAX reduction
        mo = (self.masters >= r0) & (self.masters < r0 + n)
        red_m = np.full(self.masters.size, -1, np.int64)
        red_m[mo] = red[self.masters[mo] - r0]
        if comm.size > 1:
            comm.Allreduce(MPI.IN_PLACE, red_m, op=MPI.MAX)
        cols = red.copy()
        cols[is_slave] = red_m[pos[is_slave]]
        assert (cols >= 0).all()
        self._is_slave_owned = is_slave
        idx_t = PETSc.IntType
        P = PETSc.Mat().createAIJ(
            size=((n, self.size_full_global), (nk, self.size_global)),
            csr=(np.arange(n + 1, dtype=idx_t), cols.astype(idx_t), np.ones(n)), comm=comm)
        P.assemble()
        self.P = P
        self.timings["build"] = time.perf_counter() - t0
        self._bc_rows = None
        self.set_bcs(bcs)

    # ----------------------------------------------------------------------------------------
    def set_bcs(self, bcs: Sequence[fem.DirichletBC] | None):
        """Set the Dirichlet conditions re-imposed on the reduced system (None: none).

        Raises:
            ValueError: if the two dofs of a periodic pair carry different prescribed values.
        """
        self._bc_rows, self._bc_vals, self._one_sided = None, None, False
        if not bcs:
            return
        nloc = (self.V.dofmap.index_map.size_local + self.V.dofmap.index_map.num_ghosts) * self._bs
        g = np.full(nloc, np.nan)
        for bc in bcs:
            bc.set(g)
        g = g[: self._n_owned]
        mask = np.isfinite(g)
        gz = np.where(mask, g, 0.0)
        m, s, q = (self.P.createVecLeft() for _ in range(3))
        m.array[:] = mask
        s.array[:] = gz
        q.array[:] = gz * gz
        cnt, sm, sq = (self.P.createVecRight() for _ in range(3))
        self.P.multTranspose(m, cnt)
        self.P.multTranspose(s, sm)
        self.P.multTranspose(q, sq)
        c = cnt.array
        rows = np.flatnonzero(c > 0)
        mean = sm.array[rows] / c[rows]
        spread = np.sqrt(np.maximum(sq.array[rows] / c[rows] - mean ** 2, 0.0))
        scale = max(self.comm.allreduce(float(np.abs(mean).max()) if rows.size else 0.0,
                                        MPI.MAX), 1e-300)
        bad = self.comm.allreduce(int((spread > 1e-10 * scale).sum()), MPI.SUM)
        if bad:
            raise ValueError(f"{bad} periodic pairs carry different Dirichlet values on their "
                             "left and right dofs; periodic bcs must be consistent")
        # one-sided: a reduced bc row whose images are not all constrained
        mult = self.P.createVecRight()
        one = self.P.createVecLeft()
        one.set(1.0)
        self.P.multTranspose(one, mult)
        self._one_sided = self.comm.allreduce(
            bool((mult.array[rows] != c[rows]).any()), MPI.LOR)
        vals = self.P.createVecRight()
        vals.set(0.0)
        vals.array[rows] = mean
        self._bc_rows = (self.offset + rows).astype(PETSc.IntType)
        self._bc_vals = vals
        for v in (m, s, q, cnt, sm, sq, mult, one):
            v.destroy()

    # ----------------------------------------------------------------------------------------
    def create_reduced_vector(self) -> PETSc.Vec:
        """A PETSc vector in the reduced layout."""
        return self.P.createVecRight()

    def reduce_matrix(self, A: PETSc.Mat, out: PETSc.Mat | None = None) -> PETSc.Mat:
        """Return P^T A P (with the reduced bc rows/columns if bcs are set).

        A new matrix unless ``out`` (a previous result for a matrix ``A`` with the same
        sparsity, e.g. in a Newton loop) is given, which is then refilled (about 3x faster).
        """
        Ar = A.ptap(self.P) if out is None else A.ptap(self.P, result=out)
        if self._bc_rows is not None:
            Ar.zeroRowsColumns(self._bc_rows, diag=1.0)
        return Ar

    def reduce_vector(self, b: PETSc.Vec, A: PETSc.Mat | None = None) -> PETSc.Vec:
        """Return the new vector P^T b (owned entries of ``b`` are used).

        With bcs set, the reduced bc rows get their values and, when ``A`` (the full matrix,
        assembled with the bcs) is given, the reduced bc columns are lifted into the result.
        ``A`` is required when a bc is one-sided across a periodic pair.
        """
        br = self.P.createVecRight()
        self.P.multTranspose(b, br)
        if self._bc_rows is not None:
            if A is not None:
                y = self.P.createVecLeft()
                z = self.P.createVecLeft()
                self.P.mult(self._bc_vals, y)
                A.mult(y, z)
                t = self.P.createVecRight()
                self.P.multTranspose(z, t)
                br.axpy(-1.0, t)
                for v in (y, z, t):
                    v.destroy()
            elif self._one_sided:
                raise ValueError("a Dirichlet condition constrains only one dof of some "
                                 "periodic pairs: pass the full matrix, reduce_vector(b, A)")
            lr = self._bc_rows - self.offset
            br.array[lr] = self._bc_vals.array[lr]
        return br

    def reduce_system(self, A: PETSc.Mat, b: PETSc.Vec) -> tuple[PETSc.Mat, PETSc.Vec]:
        """(P^T A P, P^T b) with the bcs (if set) imposed on the reduced system."""
        return self.reduce_matrix(A), self.reduce_vector(b, A if self._bc_rows is not None
                                                         else None)

    def expand(self, x_r: PETSc.Vec, x) -> None:
        """x = P x_r; ``x`` is a dolfinx Function (ghosts are updated) or a PETSc Vec."""
        if isinstance(x, fem.Function):
            self.P.mult(x_r, x.x.petsc_vec)
            x.x.scatter_forward()
        else:
            self.P.mult(x_r, x)

    def solve(self, A: PETSc.Mat, b: PETSc.Vec, x, solver: str = "mumps",
              timings: dict | None = None) -> int:
        """Solve the reduced system and expand into ``x`` (Function or Vec); returns the reason.

        Args:
            solver: ``mumps`` (LU) or ``iterative`` (GMRES + ILU / block Jacobi).

        Raises:
            RuntimeError: if the solver fails or the residual check fails; FloatingPointError
                on a non-finite solution (see :func:`fsi_cutfem.linalg.solve_direct`).
        """
        t0 = time.perf_counter()
        Ar, br = self.reduce_system(A, b)
        t1 = time.perf_counter()
        xr = self.create_reduced_vector()
        sub: dict = {}
        reason = solve_direct(Ar, br, xr, solver, sub)
        t2 = time.perf_counter()
        self.expand(xr, x)
        for o in (Ar, br, xr):
            o.destroy()
        if timings is not None:
            timings["reduce"] = t1 - t0
            timings["solve"] = t2 - t1
        return reason
