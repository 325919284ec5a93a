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
