"""Flow metrics: flux through vertical sections (exact for P2), serial and 2 ranks."""

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.geometry import box_mesh
from fsi_cutfem.metrics import flow_rate_vertical, sample_velocity


def _flux(comm, x0):
    msh, _ = box_mesh((0, 0), (2, 1), (14, 9), comm=comm, grading={"y": (0.3, 2.0)})
    u = fem.Function(fem.functionspace(msh, ("Lagrange", 2, (2,))))
    # total degree 2: reproduced exactly by P2
    u.interpolate(lambda x: np.vstack([x[1] * (1 - x[1]) + 0.5 * x[0], 0 * x[0]]))
    return flow_rate_vertical(u, x0), u


@pytest.mark.mpi
def test_flow_rate_exact(comm):
    x0 = 0.7371
    q, u = _flux(comm, x0)
    # int_0^1 y (1 - y) + x0/2 dy = 1/6 + x0/2; per-chord Gauss rules are exact for
    # quadratics, so only round-off remains
    assert q == pytest.approx(1 / 6 + 0.5 * x0, rel=1e-13)
    if comm.size > 1:
        assert abs(q - _flux(MPI.COMM_SELF, x0)[0]) < 1e-14
    v = sample_velocity(u, np.array([[x0, 0.25], [5.0, 0.5]]))
    assert v[0, 0] == pytest.approx(0.1875 + 0.5 * x0, rel=1e-12)
    assert np.isnan(v[1]).all()  # outside the mesh


def test_flow_rate_rejects_mesh_line():
    with pytest.raises(ValueError, match="mesh vertices"):
        _flux(MPI.COMM_SELF, 1.0 / 7.0 * 2)  # x = 2/7 is a vertex column of the 14x9 mesh



@pytest.mark.mpi
def test_section_flux_polynomial(comm):
    """u = (y (1 - y) + c, 0) on a graded mesh: every section and both boundaries carry
    1/6 + c exactly (for each y the P1 ramp rises by 1 across its cells; the integrand is
    quadratic per cell and integrated exactly), serial and 2 ranks alike."""
    from fsi_cutfem.fluid.stokes import taylor_hood_space
    from fsi_cutfem.metrics import SectionFlux

    msh, _ = box_mesh((0, 0), (2, 1), (14, 9), comm=comm, grading={"y": (0.3, 2.0)})
    W = taylor_hood_space(msh)
    w = fem.Function(W)
    w.sub(0).interpolate(lambda x: np.vstack([x[1] * (1 - x[1]) + 0.25, 0 * x[0]]))
    sf = SectionFlux(W, ["left", 0.7371, 2.0 / 7.0 * 2, "right"])
    q = sf(w)
    assert q == pytest.approx([1 / 6 + 0.25] * 4, rel=1e-13)  # round-off only
    assert sf.valid(np.zeros(msh.topology.index_map(2).size_local, np.int32)) == [True] * 4
    cut = np.zeros(msh.topology.index_map(2).size_local, np.int32)
    cut[sf.ramp_cells(1)] = 1
    assert sf.valid(cut) == [True, False, True, True]
    with pytest.raises(ValueError, match="outside the mesh"):
        SectionFlux(W, [2.5])
    # conservation regions: a cut cell at x ~ 1.5 lies between 0.7371 and the right side
    nc = msh.topology.index_map(2).size_local
    mid = fem.Function(fem.functionspace(msh, ("DG", 0)))
    mid.interpolate(lambda x: (np.abs(x[0] - 1.5) < 0.08) & (np.abs(x[1] - 0.5) < 0.1))
    cc = (mid.x.array[:nc] > 0.5).astype(np.int32)
    assert [sf.conserved(0, 1, cc), sf.conserved(1, 3, cc), sf.conserved(0, 3, cc)] == \
        [True, False, False]
    # one layer around the region counts too (the pressure ghost penalty on a cut cell's
    # facets reaches the pressure tests of its neighbours): a cut cell just right of the
    # ramp of x = 0.7371 breaks Q_left = Q(0.7371), one two columns further does not
    ramp_x = fem.Function(fem.functionspace(msh, ("DG", 0)))
    ramp_x.interpolate(lambda x: x[0])
    xr = comm.allreduce(float(np.max(ramp_x.x.array[sf.ramp_cells(1)], initial=-1.0)), MPI.MAX)
    hx = 2.0 / 14
    for dx, expect in ((0.5 * hx, False), (2.5 * hx, True)):
        near = fem.Function(fem.functionspace(msh, ("DG", 0)))
        near.interpolate(lambda x: np.abs(x[0] - (xr + dx)) < 0.25 * hx)
        assert sf.conserved(0, 1, (near.x.array[:nc] > 0.5).astype(np.int32)) is expect, dx
    with pytest.raises(ValueError, match="'left', 'right' or an abscissa"):
        SectionFlux(W, ["Left"])
    # a pinned pressure vertex (its continuity equation is dropped) counts as non-fluid
    sp = SectionFlux(W, ["left", 0.7371], pinned_point=(0.0 + 2.0 / 14 * 2, 1.0))
    assert not sp.conserved(0, 1, np.zeros(nc, np.int32))
    assert sf.conserved(0, 1, np.zeros(nc, np.int32))
