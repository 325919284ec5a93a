"""Degrees of freedom whose support lies entirely in the solid (XFEM Heaviside, eqs 4.4-4.9).

With the Heaviside enrichment H = 0 in the solid, a fluid basis function whose support contains
no fluid has an identically zero row and column. Such dofs are *inactive*: they are
constrained (identity rows, zero value) so the system stays non-singular, and they are kept
identifiable so history transport can re-activate them when the solid moves away.
"""

from __future__ import annotations

import numpy as np

import dolfinx.fem as fem
import dolfinx.la
from fsi_cutfem.cut.cutter import CUT, FLUID

__all__ = ["active_cells", "inactive_dofs"]


def active_cells(cell_class: np.ndarray) -> np.ndarray:
    """Local indices (owned and ghost) of cells that contain fluid (FLUID or CUT)."""
    return np.flatnonzero((cell_class == FLUID) | (cell_class == CUT)).astype(np.int32)


def inactive_dofs(V: fem.FunctionSpace, cell_class: np.ndarray) -> np.ndarray:
    """Local dof (block) indices of ``V`` not in the closure of any fluid-containing cell.

    Works in parallel: activity marked on each rank's local cells is summed onto the owning
    rank and sent back to the ghosts, so a dof is active if any cell on any rank that contains
    it has fluid.

    Args:
        V: a function space on the background fluid mesh (may be mixed or blocked).
        cell_class: per local cell FLUID / CUT / SOLID (from :class:`fsi_cutfem.cut.Cutter`).

    Returns:
        int32 array of local (owned and ghost) dofmap indices, usable with
        ``dolfinx.fem.dirichletbc``.
    """
    imap = V.dofmap.index_map
    nloc = imap.size_local + imap.num_ghosts
    ncells = V.mesh.topology.index_map(V.mesh.topology.dim).size_local + \
        V.mesh.topology.index_map(V.mesh.topology.dim).num_ghosts
    if cell_class.shape[0] != ncells:
        raise ValueError(f"cell_class has {cell_class.shape[0]} entries, the mesh has {ncells} "
                         "local cells: was it computed on this mesh?")
    dofs = V.dofmap.list[active_cells(cell_class)].ravel()
    x = dolfinx.la.vector(imap, 1, dtype=np.float64)
    x.array[:] = 0.0
    x.array[dofs] = 1.0
    x.scatter_reverse(dolfinx.la.InsertMode.add)
    x.scatter_forward()
    return np.flatnonzero(x.array[:nloc] == 0.0).astype(np.int32)
