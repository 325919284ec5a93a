"""Inactive dofs: exactly the dofs with no fluid in their support, same on 2 ranks."""

import numpy as np
import pytest
from mpi4py import MPI

import basix.ufl
import dolfinx.fem as fem
from fsi_cutfem.assembly import inactive_dofs
from fsi_cutfem.cut import SolidBoundary, Cutter
from fsi_cutfem.geometry import box_mesh


def _taylor_hood(msh):
    el = basix.ufl.mixed_element([basix.ufl.element("Lagrange", "triangle", 2, shape=(2,)),
                                  basix.ufl.element("Lagrange", "triangle", 1)])
    return fem.functionspace(msh, el)


def _global_inactive_coords(V, dofs):
    """Coordinates (rounded) of owned inactive dofs of the velocity x-component, gathered."""
    W0, m0 = V.sub(0).sub(0).collapse()
    x = W0.tabulate_dof_coordinates()[:, :2]
    m0 = np.asarray(m0[0])  # dolfinx 0.11: collapse() returns (space, [parent dofs])
    own = V.dofmap.index_map.size_local
    mask = np.isin(m0, dofs[dofs < own])
    pts = x[mask]
    allpts = np.concatenate(V.mesh.comm.allgather(pts))
    return np.unique(np.round(allpts, 10), axis=0)


@pytest.mark.mpi
def test_inactive_dofs_disk(comm):
    R, c = 0.3, np.array([0.5, 0.5])
    msh, _ = box_mesh((0, 0), (1, 1), (12, 12), comm=comm)
    cm = Cutter(msh).cut(SolidBoundary.circle(c, R))
    V = _taylor_hood(msh)
    dofs = inactive_dofs(V, cm.cell_class)
    pts = _global_inactive_coords(V, dofs)
    # every inactive velocity dof is deep inside the disk: its support (cells around it,
    # within one cell diameter h = sqrt(2)/12) lies in the solid
    r = np.linalg.norm(pts - c, axis=1)
    assert pts.shape[0] > 0 and r.max() < R
    # and every dof whose support is inside the disk is inactive: P2 nodes of the mesh with
    # all touching cells' vertices at r < R (checked by brute force on the serial mesh)
    ms, _ = box_mesh((0, 0), (1, 1), (12, 12), comm=MPI.COMM_SELF)
    Vs = _taylor_hood(ms)
    X = ms.geometry.x[ms.geometry.dofmaps[0]][:, :, :2]
    cell_in = np.all(np.linalg.norm(X - c, axis=2) < R, axis=1)
    W0, _ = Vs.sub(0).sub(0).collapse()
    cd = W0.dofmap.list
    bad = np.zeros(W0.dofmap.index_map.size_local, bool)
    np.logical_or.at(bad, cd[~cell_in].ravel(), True)
    xs = W0.tabulate_dof_coordinates()[:, :2]
    expect = np.unique(np.round(xs[~bad], 10), axis=0)
    assert np.array_equal(pts, expect)
    with pytest.raises(ValueError, match="cell_class"):
        inactive_dofs(V, cm.cell_class[:-1])
