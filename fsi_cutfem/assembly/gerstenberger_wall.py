"""Cell-local elimination of the Gerstenberger-Wall variables on cut cells (eqs 4.23-4.33).

The extra rate of deformation E (modified scheme, 4.27-4.29) or extra stress sigma_hat
(original scheme, 4.23-4.26) lives in the discontinuous space of symmetric-tensor P1 fields
on each cut cell; on affine triangles it contains D(u) of the P2 velocity and p I of the P1
pressure, so the projections in (4.31) are exact. With the orthonormal basis
phi_{k,c} = lambda_k S_c (lambda_k the barycentric P1 functions, S_c an orthonormal basis
of symmetric 2x2 tensors) the local mass matrix is M = m (x) I_3 with m = (lambda_k,
lambda_l)_{K_f}, and the interface functional H(w)_{k,c} = (lambda_k S_c : n (x) w)_Gamma.

Modified GW, eliminated (4.33): the fluid equation gains

    + 2 kappa H(v)^T M^{-1} H(u - u_fs)

Original GW (4.26) eliminated on the same spaces: sigma_hat = M^{-1}(2 eta B_D(u) - B_p(p)
- 2 eta H(u - u_fs)) with B_D(u) = (phi, D(u))_{K_f}, B_p(p) = (phi, p I)_{K_f}, and the
momentum term -(v, n . sigma_hat)_Gamma = -H(v)^T sigma_hat.

All cell matrices are computed at once with numpy from the runtime rules (basis values only;
no per-point Python), then added to the PETSc matrix cell by cell.
"""

from __future__ import annotations

import math

import basix
import numpy as np
from petsc4py import PETSc

import dolfinx.fem as fem
from fsi_cutfem.cut.cutter import CellRule, InterfaceRule

__all__ = ["SYM_BASIS", "GWLocal", "add_cell_matrices", "velocity_cell_dofs", "pressure_cell_dofs"]

#: orthonormal basis S_c of symmetric 2x2 tensors (the E-space tensor part)
SYM_BASIS = np.array([[[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]],
               [[0.0, 1.0], [1.0, 0.0]]]) / np.array([1.0, 1.0, math.sqrt(2.0)])[:, None, None]


def velocity_cell_dofs(W: fem.FunctionSpace, cells: np.ndarray) -> np.ndarray:
    """Local dofs of the vector P2 velocity (sub 0 of W) as int32[nc, 6, 2] (node, component)."""
    Vu = W.sub(0)
    return np.stack([Vu.sub(a).dofmap.list[cells] for a in range(2)], axis=-1)


def pressure_cell_dofs(W: fem.FunctionSpace, cells: np.ndarray) -> np.ndarray:
    """Local dofs of the P1 pressure (sub 1 of W), int32[nc, 3]."""
    return W.sub(1).dofmap.list[cells]


def _p1(pts):
    return np.stack([1.0 - pts[..., 0] - pts[..., 1], pts[..., 0], pts[..., 1]], axis=-1)


def _tab(element, pts, nderiv=0):
    nc, nq, _ = pts.shape
    t = element.tabulate(nderiv, pts.reshape(-1, 2))  # (nd, nc*nq, ndofs, 1)
    return t[..., 0].reshape(t.shape[0], nc, nq, t.shape[2])  # explicit: nc may be 0


class GWLocal:
    """Cut-cell matrices of the Gerstenberger-Wall schemes for one cut configuration.

    Args:
        msh: background mesh (affine triangles).
        volume: the cut volume rule (reference points/weights on the fluid part of cut cells).
        interface: the interface rule on the same cells (weights, normals).
        mass_floor: delta >= 0; the local E-space mass becomes M(K_f) + delta M(K). The
            scheme stays consistent for any SPD M (the kappa term vanishes when
            H(u - u_fs) = 0); delta > 0 bounds the penalty kappa |Gamma_K|^2 / |K_f| on
            tiny cuts. delta = 0 is the thesis' scheme (and kappa = eta the original GW).
        e_degree: polynomial degree of the discontinuous E space (1: the smallest space
            containing D(u) of P2 velocities; 2: a richer space, closer to the thesis'
            Q2 discontinuous choice; a larger space gives a stronger penalty).
    """

    def __init__(self, msh, volume: CellRule, interface: InterfaceRule, mass_floor: float = 0.0,
                 e_degree: int = 1):
        if not np.array_equal(volume.cells, interface.cells):
            raise ValueError("volume and interface rules must be on the same cells")
        self.cells = volume.cells
        X = msh.geometry.x[msh.geometry.dofmaps[0]][self.cells][:, :, :2]
        J = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=-1)  # columns dx/dxi
        self.detJ = np.abs(np.linalg.det(J))
        self.Jinv = np.linalg.inv(J)
        p2 = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, 2,
                                  basix.LagrangeVariant.gll_warped)
        if e_degree not in (1, 2):
            raise ValueError(f"e_degree must be 1 or 2, got {e_degree}")
        ebasis = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, e_degree,
                                      basix.LagrangeVariant.gll_warped, discontinuous=True)
        self.nb = ebasis.dim
        self.ne = 3 * self.nb
        # volume
        wv = volume.weights * self.detJ[:, None]
        lv = _tab(ebasis, volume.points)[0]
        self.m = np.einsum("cq,cqk,cql->ckl", wv, lv, lv)
        if mass_floor < 0:
            raise ValueError(f"mass_floor must be >= 0, got {mass_floor}")
        if mass_floor > 0:  # E-space mass of the whole reference cell, times |det J|
            qp, qw = basix.make_quadrature(basix.CellType.triangle, 2 * e_degree)
            t = ebasis.tabulate(0, qp)[0, :, :, 0]
            mK = np.einsum("q,qk,ql->kl", qw, t, t)
            self.m = self.m + mass_floor * self.detJ[:, None, None] * mK
        self._check_invertible(msh.comm)
        self._wv, self._lv, self._vpts = wv, lv, volume.points
        # interface
        wi = interface.weights * self.detJ[:, None]
        li = _tab(ebasis, interface.points)[0]
        psi = _tab(p2, interface.points)[0]  # (nc, nq, 6)
        Sn = np.einsum("sij,cqi->cqsj", SYM_BASIS, interface.normal)  # (S_s n)_j = S_ij n_i
        # H[c, k, s, a, alpha] = sum_q w lambda_k psi_a (S_s n)_alpha
        self.H = np.einsum("cq,cqk,cqa,cqsj->cksaj", wi, li, psi, Sn).reshape(
            self.cells.size, self.ne, 12)
        self._wi, self._li, self._Sn = wi, li, Sn
        self._p2 = p2
        self._minv_H = None
        self._iface_pts = interface.points
        self._grad_iface = None

    def _check_invertible(self, comm):
        """Collective: every cut cell's local mass must be invertible (a fluid part of zero
        area, e.g. from an overshooting Newton iterate, makes it singular). A rank-local
        LinAlgError would leave the other ranks waiting in the next collective call."""
        from mpi4py import MPI

        from fsi_cutfem.cut.cutter import DegenerateCutError
        bad = 0
        if self.cells.size:  # exactly singular only: tiny cuts are legitimately ill-conditioned
            try:
                bad = int(not np.all(np.isfinite(np.linalg.inv(self.m))))
            except np.linalg.LinAlgError:
                bad = 1
        if comm.allreduce(bad, MPI.MAX):
            raise DegenerateCutError(
                "a cut cell has a singular local Gerstenberger-Wall mass (a fluid part of zero "
                "area): the interface passes through it degenerately; a smaller step (for an "
                "overshooting iterate) or a GW mass floor > 0 avoids it")

    # ---------------------------------------------------------------------------------
    def _Minv(self, B):
        """Apply M^{-1} = m^{-1} (x) I_3 to B[c, ne, ...] (E index = (k, s))."""
        nc = B.shape[0]
        rest = B.shape[2:]
        Bk = B.reshape(nc, self.nb, 3 * int(np.prod(rest, dtype=int)))  # explicit: nc may be 0
        if nc == 0:
            return B.copy()
        X = np.linalg.solve(self.m, Bk)
        return X.reshape((nc, self.ne) + rest)

    def h_of(self, w_pts: np.ndarray) -> np.ndarray:
        """H(w) for values w[c, q, 2] at the interface points: float[c, ne]."""
        return np.einsum("cq,cqk,cqsj,cqj->cks", self._wi, self._li, self._Sn,
                         w_pts).reshape(self.cells.size, self.ne)

    @property
    def grad_basis_interface(self) -> np.ndarray:
        """Physical gradients of the 6 P2 basis functions at the interface points,
        float[nc, nq, 6, 2] (computed once per cut)."""
        if self._grad_iface is None:
            nc, nq = self._wi.shape
            t = _tab(self._p2, self._iface_pts, 1)[1:3]  # (2 ref derivs, nc, nq, 6)
            self._grad_iface = np.einsum("rcqa,cri->cqai", t, self.Jinv)
        return self._grad_iface

    def velocity_gradient_interface(self, u_loc: np.ndarray) -> np.ndarray:
        """grad u at the interface points, float[nc, nq, 2, 2] (grad u[i, j] = d u_i / d x_j),
        for the cells' velocity dofs ``u_loc[nc, 12]`` ordered (node, component)."""
        return np.einsum("cai,cqaj->cqij", u_loc.reshape(-1, 6, 2), self.grad_basis_interface)

    def modified(self, kappa, u_fs: np.ndarray | None = None):
        """Cell matrices 2 kappa H^T M^-1 H (c, 12, 12) and vectors 2 kappa H^T M^-1 H(u_fs).

        Args:
            kappa: the stabilisation viscosity [Pa s], a number or one value per cut cell.
            u_fs: interface velocity at the interface points, float[nc, nq, 2], or None.
        """
        if self._minv_H is None:
            self._minv_H = self._Minv(self.H)
        k = np.asarray(kappa, dtype=float)
        kc = k if k.ndim == 0 else k[:, None]
        K = 2.0 * (kc if k.ndim == 0 else k[:, None, None]) * np.einsum(
            "cei,cej->cij", self.H, self._minv_H)
        f = None
        if u_fs is not None:
            f = 2.0 * kc * np.einsum("cei,ce->ci", self.H, self._Minv(self.h_of(u_fs)))
        return K, f

    def e_minus_d(self, Hu_minus_ufs: np.ndarray) -> np.ndarray:
        """Coefficients of E - D = -M^{-1} H(u - u_fs) in the (k, s) basis: float[c, ne]."""
        return -self._Minv(Hu_minus_ufs)

    def original(self, eta: float, u_fs: np.ndarray | None = None):
        """Original GW (4.23-4.26) eliminated: cell matrix on (u, p) dofs (c, 15, 15).

        Returns (K, f) with the velocity dofs first (12, ordered (node, component)) then
        the 3 pressure dofs; K is the contribution -H(v)^T sigma_hat(u, p).
        """
        nc = self.cells.size
        # B_D(u)[c, (k,s), (a,alpha)] = sum_q w lambda_k S_s : D(psi_a e_alpha)
        dpsi = _tab(self._p2, self._vpts, 1)[1:3]  # (2 ref derivs, nc, nq, 6)
        grad = np.einsum("rcqa,cri->cqai", dpsi, self.Jinv)  # physical gradient
        # D(psi_a e_alpha)_ij = (delta_i,alpha d_j psi_a + delta_j,alpha d_i psi_a)/2
        # S_s : D = (S_s)_{alpha j} d_j psi_a  (S symmetric)
        SD = np.einsum("sAj,cqaj->cqsaA", SYM_BASIS, grad)
        BD = np.einsum("cq,cqk,cqsaA->cksaA", self._wv, self._lv, SD).reshape(nc, self.ne, 12)
        trS = np.einsum("sii->s", SYM_BASIS)
        Bp = np.einsum("cq,cqk,s,cql->cksl", self._wv, self._lv, trS,
                       _p1(self._vpts)).reshape(nc, self.ne, 3)
        R = np.concatenate([2.0 * eta * (BD - self.H), -Bp], axis=2)  # sigma_hat = M^-1 R [u;p]
        K = np.zeros((nc, 15, 15))
        K[:, :12, :] = -np.einsum("cei,cej->cij", self.H, self._Minv(R))
        f = None
        if u_fs is not None:
            f = np.zeros((nc, 15))
            # -H^T M^-1 (R x + 2 eta H(u_fs)) on the left: + H^T M^-1 2 eta H(u_fs) on the right
            f[:, :12] = np.einsum("cei,ce->ci", self.H, self._Minv(2.0 * eta * self.h_of(u_fs)))
        return K, f


def add_cell_matrices(A: PETSc.Mat, dofs: np.ndarray, K: np.ndarray, bc_mask: np.ndarray,
                      b: PETSc.Vec | None = None, f: np.ndarray | None = None,
                      bc_values: np.ndarray | None = None, assemble: bool = True) -> None:
    """Add cell matrices K[c] on local dofs[c] to A (and f[c] to b), honouring Dirichlet dofs.

    Rows of constrained dofs (``bc_mask[dof]``) are skipped; their columns are moved to the
    right-hand side with the prescribed values (lifting, b -= K[:, bc] g), so the result is
    what dolfinx's assembly with the same bcs would give.
    """
    nc = dofs.shape[0]
    is_bc = bc_mask[dofs]
    for c in range(nc):
        d = dofs[c]
        keep = ~is_bc[c]
        if not keep.any():
            continue
        Kc = K[c][np.ix_(keep, keep)]
        A.setValuesLocal(d[keep].astype(PETSc.IntType), d[keep].astype(PETSc.IntType),
                         Kc, addv=PETSc.InsertMode.ADD_VALUES)
        if b is not None:
            fc = np.zeros(keep.sum()) if f is None else f[c][keep].copy()
            if bc_values is not None and is_bc[c].any():
                fc -= K[c][np.ix_(keep, ~keep)] @ bc_values[d[~keep]]
            b.setValuesLocal(d[keep].astype(PETSc.IntType), fc, addv=PETSc.InsertMode.ADD_VALUES)
    if assemble:
        A.assemble()
