"""ParaView writers: files exist and read back with independent readers (XML, h5py)."""

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.io import FieldWriter, write_json


def _fields(comm):
    m = dolfinx.mesh.create_unit_square(comm, 6, 5)
    u = fem.Function(fem.functionspace(m, ("Lagrange", 2, (2,))), name="u")
    u.interpolate(lambda x: np.vstack([x[0] ** 2, x[0] * x[1]]))
    p = fem.Function(fem.functionspace(m, ("Lagrange", 1)), name="p")
    p.interpolate(lambda x: 1 + x[1])
    return m, u, p


@pytest.mark.mpi
def test_vtk_readback(comm, tmp_path_shared):
    m, u, p = _fields(comm)
    with FieldWriter(comm, tmp_path_shared / "f", [u, p]) as w:
        w.write(0.0)
        w.write(0.5)
    comm.barrier()
    pvd = ET.parse(tmp_path_shared / "f.pvd").getroot()
    steps = [d.attrib for d in pvd.iter("DataSet")]
    assert [float(s["timestep"]) for s in steps] == [0.0, 0.5]
    # every rank's piece: P2 Lagrange points, u and p exact at the points (quadratic data)
    pieces = sorted(tmp_path_shared.glob("f_p*_000001.vtu"))
    assert len(pieces) == comm.size
    npts = 0
    for piece in pieces:
        grid = ET.parse(piece).getroot()
        arrays = {a.attrib["Name"]: np.array(a.text.split(), float)
                  for a in grid.iter("DataArray") if "Name" in a.attrib}
        X = np.array(grid.find(".//Points/DataArray").text.split(), float).reshape(-1, 3)
        U = arrays["u"].reshape(X.shape[0], -1)
        assert np.allclose(U[:, 0], X[:, 0] ** 2, atol=1e-12)
        assert np.allclose(U[:, 1], X[:, 0] * X[:, 1], atol=1e-12)
        assert np.allclose(arrays["p"], 1 + X[:, 1], atol=1e-12)
        npts += X.shape[0]
    assert npts >= (2 * 6 + 1) * (2 * 5 + 1)  # P2 points (shared ones repeated per piece)


@pytest.mark.mpi
def test_xdmf_readback_h5py(comm, tmp_path_shared):
    m, u, p = _fields(comm)
    with FieldWriter(comm, tmp_path_shared / "g", [u, p], fmt="xdmf") as w:
        w.write(1.0)
    comm.barrier()
    with h5py.File(tmp_path_shared / "g.h5", "r") as f:
        X = f["Mesh/mesh/geometry"][:]
        # XDMF stores fields at the P1 geometry nodes
        U = f["Function/u/1"][:]
        P = f["Function/p/1"][:]
    assert X.shape[0] == 7 * 6
    assert np.allclose(U[:, 0], X[:, 0] ** 2, atol=1e-12)
    assert np.allclose(P.ravel(), 1 + X[:, 1], atol=1e-12)


def test_vtx_writes(tmp_path):
    m, u, p = _fields(MPI.COMM_SELF)
    with FieldWriter(MPI.COMM_SELF, tmp_path / "h", [u], fmt="vtx") as w:
        w.write(0.0)
    assert (tmp_path / "h.bp").is_dir() and any((tmp_path / "h.bp").iterdir())


def test_bad_input(tmp_path):
    m, u, p = _fields(MPI.COMM_SELF)
    with pytest.raises(ValueError, match="format"):
        FieldWriter(MPI.COMM_SELF, tmp_path / "x", [u], fmt="vtu")
    q = fem.Function(p.function_space, name="u")
    with pytest.raises(ValueError, match="unique"):
        FieldWriter(MPI.COMM_SELF, tmp_path / "x", [u, q])


def test_write_json(tmp_path):
    path = write_json(tmp_path / "a/b.json", {"x": np.float64(1.5), "y": np.arange(3)},
                      MPI.COMM_SELF)
    import json

    assert json.loads(path.read_text()) == {"x": 1.5, "y": [0, 1, 2]}
