"""Point evaluation of Taylor-Hood fields (u, grad u, p) on given cells, vectorised.

Used for interface fields (velocity, pressure, vorticity, wall shear stress along Gamma_fs)
from the polynomial of a chosen (fluid-side) cell, which a global point evaluation cannot
guarantee for points on the interface.
"""

from __future__ import annotations

import basix
import numpy as np

import dolfinx.fem as fem

from fsi_cutfem.coupling.weak_dirichlet import pressure_cell_dofs, velocity_cell_dofs

__all__ = ["evaluate_taylor_hood", "reference_coordinates"]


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
