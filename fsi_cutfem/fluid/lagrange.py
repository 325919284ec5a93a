"""Fictitious-domain Stokes with a Lagrange multiplier on the interface (section 4.2.1).

The baseline the thesis improves on (chapter 3's method): the fluid equations hold on the
whole box, inside the solid too (no cut cells), and u = u_fs on Gamma_fs is a constraint with
a multiplier lambda (4.20)-(4.22):

    (D(v), sigma)_Omega - (q, div u)_Omega + (v, lambda)_Gamma = 0
    (mu, u - u_fs)_Gamma = 0

lambda is continuous piecewise linear along the solid boundary curve with one node per
boundary segment start. The interface integrals use the cutter's interface rule (points,
ds weights), so both methods see the same Gamma. Serial only (the multiplier dofs are not
distributed).
"""

from __future__ import annotations

import time

import basix
import numpy as np
import scipy.sparse
import ufl
from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
from fsi_cutfem.assembly.integration import CutIntegration
from fsi_cutfem.assembly.gerstenberger_wall import velocity_cell_dofs
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid.stokes import (CutStokes, StokesResult, outer_bcs, solve_direct,
                                     taylor_hood_space)
from fsi_cutfem.fluid.models import as_model, model_constants
from fsi_cutfem.forms.rheology import fluid_volume_residual

__all__ = ["FictitiousDomainLM"]


class FictitiousDomainLM:
    """Stokes on the whole box with a Lagrange-multiplier no-slip constraint on Gamma.

    Args:
        msh, boundary, fluid, u_fs, dirichlet, pressure_point, degree: as :class:`CutStokes`;
            the fluid must be linear (Newtonian): this baseline is a one-shot linear solve.
    """

    def __init__(self, msh, boundary: SolidBoundary, fluid, u_fs=None, dirichlet=None,
                 pressure_point=None, degree: int = 4):
        if msh.comm.size > 1:
            raise NotImplementedError("the Lagrange-multiplier baseline runs serially only")
        self.model = as_model(fluid)
        if not self.model.linear:
            raise ValueError(f"the Lagrange-multiplier baseline solves a linear (Newtonian) "
                             f"fluid, not {self.model.describe()}")
        self.msh, self.eta, self.u_fs = msh, self.model.zero_shear_viscosity, u_fs
        self.method = "lagrange_multiplier"
        t0 = time.perf_counter()
        self.ci = CutIntegration(msh, boundary, degree=degree)  # interface rule + error norms
        self.timings = {"cut": time.perf_counter() - t0}
        self.W = taylor_hood_space(msh)
        self.w = fem.Function(self.W, name="w")
        u, p = ufl.TrialFunctions(self.W)
        v, q = ufl.TestFunctions(self.W)
        a = fluid_volume_residual(self.model, u, p, v, q, model_constants(msh, self.model),
                                  ufl.dx(domain=msh))
        self.a = fem.form(a)
        self.L = fem.form(ufl.inner(fem.Constant(msh, np.zeros(2)), v) * ufl.dx(domain=msh))
        self.bcs = outer_bcs(self.W, dirichlet, pressure_point)

    def _constraint(self):
        """B (2 n_nodes x n_dofs) with B[(j, a), dof] = int_Gamma N_j psi_dof e_a, and g."""
        b = self.ci.boundary
        r = self.ci.cut.interface
        nseg = b.num_segments
        nxt = np.empty(nseg, np.int64)
        nxt[b.prev] = np.arange(nseg)
        X = self.msh.geometry.x[self.msh.geometry.dofmaps[0]][r.cells][:, :, :2]
        detJ = np.abs(np.linalg.det(np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], -1)))
        w = r.weights * detJ[:, None]
        p2 = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, 2,
                                  basix.LagrangeVariant.gll_warped)
        nc, nq = w.shape
        psi = p2.tabulate(0, r.points.reshape(-1, 2))[0, :, :, 0].reshape(nc, nq, 6)
        vd = velocity_cell_dofs(self.W, r.cells)  # (nc, 6, 2)
        ok = w != 0
        seg = np.where(ok, r.segment, 0)
        rows, cols, vals = [], [], []
        for node, shape in ((seg, 1.0 - r.t), (nxt[seg], r.t)):
            for comp in range(2):
                for a in range(6):
                    rows.append((2 * node + comp)[ok])
                    cols.append(np.broadcast_to(vd[:, None, a, comp], (nc, nq))[ok])
                    vals.append((w * shape * psi[..., a])[ok])
        nd = self.W.dofmap.index_map.size_local
        B = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                     np.concatenate(cols))), shape=(2 * nseg, nd))
        g = np.zeros(2 * nseg)
        if self.u_fs is not None:
            ufs = np.asarray(self.u_fs(r.x))
            for node, shape in ((seg, 1.0 - r.t), (nxt[seg], r.t)):
                for comp in range(2):
                    np.add.at(g, (2 * node + comp)[ok], (w * shape * ufs[..., comp])[ok])
        return B, g

    def solve(self) -> StokesResult:
        t0 = time.perf_counter()
        A = dolfinx.fem.petsc.assemble_matrix(self.a, bcs=self.bcs)
        A.assemble()
        b = dolfinx.fem.petsc.assemble_vector(self.L)
        dolfinx.fem.petsc.apply_lifting(b, [self.a], bcs=[self.bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, self.bcs)
        B, g = self._constraint()
        # constrained velocity dofs: their multiplier columns go (B x = g with x fixed)
        bc_dofs = np.concatenate([bc.dof_indices()[0] for bc in self.bcs])
        bc_vals = np.zeros(B.shape[1])
        tmp = fem.Function(self.W)
        for bc in self.bcs:
            bc.set(tmp.x.array)
        bc_vals[bc_dofs] = tmp.x.array[bc_dofs]
        g = g - B[:, bc_dofs] @ bc_vals[bc_dofs]
        B = B.tolil()
        B[:, bc_dofs] = 0.0
        B = B.tocsr()
        ai, aj, av = A.getValuesCSR()
        Asp = scipy.sparse.csr_matrix((av, aj, ai), shape=A.getSize())
        K = scipy.sparse.bmat([[Asp, B.T], [B, None]], format="csr")
        rhs = np.concatenate([b.getArray(), g])
        self.timings["assemble"] = time.perf_counter() - t0
        M = PETSc.Mat().createAIJ(K.shape, csr=(K.indptr, K.indices, K.data),
                                  comm=PETSc.COMM_SELF)
        bb = M.createVecLeft()
        bb.setArray(rhs)
        x = M.createVecRight()
        reason = solve_direct(M, bb, x, "mumps", self.timings)
        nd = B.shape[1]
        sol = x.getArray(readonly=True)
        self.w.x.array[:nd] = sol[:nd]
        self.w.x.scatter_forward()
        self.lam = sol[nd:].reshape(-1, 2)
        for m in (A, b, M, bb, x):
            m.destroy()
        return StokesResult(self.w, dict(self.timings), nd + self.lam.size, reason)

    def l2_errors(self, u_exact, p_exact):
        """Relative L2 errors over Omega_f (4.58), (4.59)."""
        return CutStokes.l2_errors(self, u_exact, p_exact)

    def interface_force(self) -> np.ndarray:
        """Force on the solid, F = int_Gamma lambda ds (lambda = minus the traction jump)."""
        b = self.ci.boundary
        nseg = b.num_segments
        nxt = np.empty(nseg, np.int64)
        nxt[b.prev] = np.arange(nseg)
        gl, gw = np.polynomial.legendre.leggauss(4)
        gl, gw = 0.5 * (gl + 1), 0.5 * gw
        seg = np.repeat(np.arange(nseg)[:, None], gl.size, 1)
        ds = np.linalg.norm(b.deriv(seg, np.broadcast_to(gl, seg.shape)), axis=-1) * gw
        lam = (self.lam[seg] * (1 - gl)[None, :, None] + self.lam[nxt[seg]] * gl[None, :, None])
        return np.einsum("sq,sqj->j", ds, lam)
