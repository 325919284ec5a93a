"""Point evaluation of Taylor-Hood fields (u, grad u, p) on given cells, vectorised, and of
the velocity at replicated points (tracers, material lines: :class:`VelocitySampler`).

Used for interface fields (velocity, pressure, vorticity, wall shear stress along Gamma_fs)
from the polynomial of a chosen (fluid-side) cell, which a global point evaluation cannot
guarantee for points on the interface.
"""

from __future__ import annotations

import basix
import numpy as np

import dolfinx.fem as fem

from fsi_cutfem.assembly.gerstenberger_wall import pressure_cell_dofs, velocity_cell_dofs

__all__ = ["evaluate_taylor_hood", "reference_coordinates", "VelocitySampler"]


def reference_coordinates(msh, cells: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Reference coordinates of physical points x[m, 2] in affine cells[m]."""
    X = msh.geometry.x[msh.geometry.dofmaps[0]][cells][:, :, :2]
    J = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=-1)
    return np.einsum("mij,mj->mi", np.linalg.inv(J), x - X[:, 0])


def evaluate_taylor_hood(w: fem.Function, cells: np.ndarray, ref: np.ndarray):
    """u[m, 2], grad u[m, 2, 2] (d u_i / d x_j) and p[m] at reference points ref[m, 2] of cells."""
    W = w.function_space
    msh = W.mesh
    X = msh.geometry.x[msh.geometry.dofmaps[0]][cells][:, :, :2]
    J = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=-1)
    Jinv = np.linalg.inv(J)
    p2 = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, 2,
                              basix.LagrangeVariant.gll_warped)
    tab = p2.tabulate(1, ref)[..., 0]  # (3, m, 6)
    vd = velocity_cell_dofs(W, cells)  # (m, 6, 2)
    uloc = w.x.array[vd]  # (m, 6, 2)
    u = np.einsum("ma,mai->mi", tab[0], uloc)
    dref = np.stack([tab[1], tab[2]], axis=1)  # (m, 2 ref, 6)
    grad_ref = np.einsum("mra,mai->mir", dref, uloc)  # d u_i / d xi_r
    grad = np.einsum("mir,mrj->mij", grad_ref, Jinv)
    pd = pressure_cell_dofs(W, cells)
    lam = np.stack([1 - ref[:, 0] - ref[:, 1], ref[:, 0], ref[:, 1]], axis=1)
    p = np.einsum("mk,mk->m", lam, w.x.array[pd])
    return u, grad, p


class VelocitySampler:
    """Velocity of Taylor-Hood states at replicated points, collective and vectorised.

    For tracers and material lines: every rank passes the same points and gets the same
    values. Each point is evaluated on exactly one rank (the lowest rank owning a cell that
    contains it) and the values are summed over ranks, so a result computed on several
    ranks equals the serial one to round-off. Points outside the mesh are evaluated at
    the nearest point of the bounding box ``[x0, x1] x [y0, y1]`` of the mesh (pulled in by
    ``1e-12`` of its size), which a tracer can leave only by an integration error.

    Args:
        W: the mixed Taylor-Hood space (velocity = sub 0, vector P2 on affine triangles).
        periodic_x: True for a channel periodic in x: points are evaluated at their image
            x0 + (x - x0) mod (x1 - x0), so tracers may leave through one side and carry on
            (their coordinates stay unwrapped, so line lengths stay right).
    """

    def __init__(self, W: fem.FunctionSpace, periodic_x: bool = False):
        import dolfinx.geometry as dg
        from mpi4py import MPI

        self.W = W
        self.msh = W.mesh
        self.comm = self.msh.comm
        self._dg, self._MPI = dg, MPI
        nown = self.msh.topology.index_map(2).size_local
        self._tree = dg.bb_tree(self.msh, 2, entities=np.arange(nown, dtype=np.int32))
        x = self.msh.geometry.x[:, :2]
        lo = x.min(axis=0) if x.size else np.full(2, np.inf)
        hi = x.max(axis=0) if x.size else np.full(2, -np.inf)
        lo = np.array([self.comm.allreduce(float(v), MPI.MIN) for v in lo])
        hi = np.array([self.comm.allreduce(float(v), MPI.MAX) for v in hi])
        pad = 1e-12 * float(np.max(hi - lo))
        self.box = (lo + pad, hi - pad)
        self.periodic_x = bool(periodic_x)
        self._x0, self._Lx = float(lo[0]), float(hi[0] - lo[0])
        self._p2 = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, 2,
                                        basix.LagrangeVariant.gll_warped)

    def locate(self, pts: np.ndarray):
        """(indices of the points this rank evaluates, their cells, reference coordinates)."""
        dg, MPI = self._dg, self._MPI
        p = np.array(pts, dtype=float).reshape(-1, 2)
        if self.periodic_x:
            p[:, 0] = self._x0 + np.mod(p[:, 0] - self._x0, self._Lx)
        p = np.clip(p, self.box[0], self.box[1])
        x = np.zeros((p.shape[0], 3))
        x[:, :2] = p
        coll = dg.compute_colliding_cells(self.msh, dg.compute_collisions_points(self._tree, x), x)
        off, links = coll.offsets, coll.array
        has = np.diff(off) > 0
        mine = np.where(has, self.comm.rank, self.comm.size).astype(np.int32)
        owner = np.empty_like(mine)
        self.comm.Allreduce(mine, owner, op=MPI.MIN)
        if np.any(owner == self.comm.size):
            bad = p[owner == self.comm.size][:3]
            raise ValueError(f"{int(np.sum(owner == self.comm.size))} points lie in no cell of "
                             f"the mesh (e.g. {bad.tolist()})")
        idx = np.flatnonzero(owner == self.comm.rank)
        cells = links[off[idx]].astype(np.int32)
        return idx, cells, reference_coordinates(self.msh, cells, p[idx])

    def __call__(self, states, weights, pts: np.ndarray) -> np.ndarray:
        """sum_k weights[k] u_k(pts) for the mixed-space dof arrays ``states`` (N, 2)."""
        idx, cells, ref = self.locate(pts)
        out = np.zeros((np.asarray(pts).reshape(-1, 2).shape[0], 2))
        if idx.size:
            tab = self._p2.tabulate(0, ref)[0, :, :, 0]  # (m, 6)
            vd = velocity_cell_dofs(self.W, cells)  # (m, 6, 2)
            arr = sum(float(wk) * np.asarray(s)[vd] for s, wk in zip(states, weights))
            out[idx] = np.einsum("ma,mai->mi", tab, arr)
        res = np.empty_like(out)
        self.comm.Allreduce(out, res, op=self._MPI.SUM)
        return res
