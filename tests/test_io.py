"""ParaView writers, read back with real readers: VTK's own XML and XDMF readers (the library
ParaView is built on), ADIOS2 for VTX, h5py; values compared with the dolfinx fields."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.io import FieldWriter, write_json
from fsi_cutfem.io.fields import FORMATS

vtk_xml = pytest.importorskip("vtkmodules.vtkIOXML")  # test extra: pip install vtk
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402

# exact fields of the test: u quadratic (P2 holds it exactly), p and v linear, c = x at the
# cell midpoints (DG0 interpolation point): every written value is exact up to round-off
# (|values| <= 2, so 1e-12 is a few hundred ulps)
TOL = 1e-12


def _u(X):
    return np.c_[X[:, 0] ** 2, X[:, 0] * X[:, 1]]


def _fields(comm, n=(6, 5)):
    m = dolfinx.mesh.create_unit_square(comm, *n)
    u = fem.Function(fem.functionspace(m, ("Lagrange", 2, (2,))), name="u")
    u.interpolate(lambda x: np.vstack([x[0] ** 2, x[0] * x[1]]))
    p = fem.Function(fem.functionspace(m, ("Lagrange", 1)), name="p")
    p.interpolate(lambda x: 1 + x[1])
    v = fem.Function(fem.functionspace(m, ("DG", 1)), name="v")
    v.interpolate(lambda x: x[0] - 2 * x[1])
    c = fem.Function(fem.functionspace(m, ("DG", 0)), name="c")
    c.interpolate(lambda x: x[0])
    return m, u, p, v, c


def _read_vtu(path: Path):
    """One frame (.vtu, or .pvtu with its pieces) through VTK's XML readers."""
    r = (vtk_xml.vtkXMLPUnstructuredGridReader() if path.suffix == ".pvtu"
         else vtk_xml.vtkXMLUnstructuredGridReader())
    r.SetFileName(str(path))
    r.Update()
    g = r.GetOutput()
    assert g.GetNumberOfCells() > 0, f"VTK read no cells from {path}"
    return g


def _arrays(data):
    return {data.GetArrayName(i): vtk_to_numpy(data.GetArray(i))
            for i in range(data.GetNumberOfArrays())}


@pytest.mark.mpi
def test_vtk_binary_readback(comm, tmp_path_shared):
    m, u, p, v, c = _fields(comm)
    ncells = m.topology.index_map(2).size_global
    with FieldWriter(comm, tmp_path_shared / "f", [u, p, v, c], frames_dir="frames") as w:
        w.write(0.0)
        u.x.array[:] *= 2
        w.write(0.5)
    comm.barrier()
    pvd = ET.parse(tmp_path_shared / "f.pvd").getroot()
    steps = [d.attrib for d in pvd.iter("DataSet")]
    assert [float(s["timestep"]) for s in steps] == [0.0, 0.5]
    if comm.rank != 0:
        return
    last = tmp_path_shared / steps[-1]["file"]
    assert last.suffix == (".pvtu" if comm.size > 1 else ".vtu")
    pieces = sorted((tmp_path_shared / "frames").glob("f_00001*.vtu"))
    assert len(pieces) == comm.size
    for piece in pieces:  # binary: appended raw zlib blocks, no ASCII data arrays
        head = piece.read_bytes().split(b"<AppendedData", 1)[0].decode()
        assert 'compressor="vtkZLibDataCompressor"' in head and 'header_type="UInt64"' in head
        assert 'format="ascii"' not in head
    g = _read_vtu(last)
    assert g.GetNumberOfCells() == ncells
    assert g.GetCellType(0) == 69  # VTK_LAGRANGE_TRIANGLE: the P2 nodes are kept
    X = vtk_to_numpy(g.GetPoints().GetData())
    pd, cd = _arrays(g.GetPointData()), _arrays(g.GetCellData())
    assert np.allclose(pd["u"][:, :2], 2 * _u(X), atol=TOL) and np.all(pd["u"][:, 2] == 0)
    assert np.allclose(pd["p"], 1 + X[:, 1], atol=TOL)
    assert np.allclose(pd["v"], X[:, 0] - 2 * X[:, 1], atol=TOL)
    # DG0 is cell data: x at the midpoint of the cell's three vertices (VTK nodes 0-2)
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray()).reshape(ncells, 6)
    assert np.allclose(cd["c"], X[conn[:, :3], 0].mean(axis=1), atol=TOL)
    # the node order of the Lagrange cells: VTK's own interpolation inside each cell
    # reproduces the quadratic u only if the mid-side nodes are where VTK expects them
    from vtkmodules.vtkCommonDataModel import vtkPolyData
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkFiltersCore import vtkProbeFilter
    from vtkmodules.util.numpy_support import numpy_to_vtk
    rng = np.random.default_rng(0)
    Y = np.c_[rng.uniform(0.01, 0.99, (200, 2)), np.zeros(200)]
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(Y, deep=True))
    probe_in = vtkPolyData()
    probe_in.SetPoints(pts)
    probe = vtkProbeFilter()
    probe.SetInputData(probe_in)
    probe.SetSourceData(g)
    probe.Update()
    out = probe.GetOutput()
    assert np.all(vtk_to_numpy(out.GetPointData().GetArray("vtkValidPointMask")) == 1)
    U = vtk_to_numpy(out.GetPointData().GetArray("u"))
    assert np.allclose(U[:, :2], 2 * _u(Y), atol=1e-10)  # interpolation round-off


def test_vtk_continuous_points(tmp_path):
    """Continuous fields only: the points are the P2 nodes, each once (serial piece)."""
    m, u, p, v, c = _fields(MPI.COMM_SELF)
    with FieldWriter(MPI.COMM_SELF, tmp_path / "g", [u, p]) as w:
        w.write(1.0)
    g = _read_vtu(tmp_path / "g_00000.vtu")
    X = vtk_to_numpy(g.GetPoints().GetData())
    assert X.shape[0] == (2 * 6 + 1) * (2 * 5 + 1)
    assert np.allclose(_arrays(g.GetPointData())["u"][:, :2], _u(X), atol=TOL)


@pytest.mark.mpi
def test_xdmf_readback(comm, tmp_path_shared):
    """XDMF (written before this fix as one dolfinx file, now per frame + index): VTK's XDMF
    reader sees both times; fields at the P1 nodes (u interpolated), DG0 as cell data."""
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    m, u, p, v, c = _fields(comm)
    with FieldWriter(comm, tmp_path_shared / "g", [u, p, v, c], fmt="xdmf",
                     frames_dir="frames") as w:
        w.write(0.0)
        u.x.array[:] *= 3
        w.write(1.0)
    comm.barrier()
    if comm.rank != 0:
        return
    r = vtkXdmfReader()
    r.SetFileName(str(tmp_path_shared / "g.xdmf"))
    r.UpdateInformation()
    assert tuple(r.GetOutputInformation(0).Get(SDDP.TIME_STEPS())) == (0.0, 1.0)
    r.UpdateTimeStep(1.0)
    g = r.GetOutputDataObject(0)
    assert g.GetNumberOfPoints() == 7 * 6 and g.GetNumberOfCells() == 60
    X = vtk_to_numpy(g.GetPoints().GetData())
    pd, cd = _arrays(g.GetPointData()), _arrays(g.GetCellData())
    assert np.allclose(pd["u"][:, :2], 3 * _u(X), atol=TOL)  # P2 -> P1: vertex values
    assert np.allclose(pd["p"], 1 + X[:, 1], atol=TOL)
    assert np.allclose(pd["v"], X[:, 0] - 2 * X[:, 1], atol=TOL)  # continuous data: exact
    assert cd["c"].size == 60 and np.all((cd["c"] > 0) & (cd["c"] < 1))
    # the frame files hold the same data (h5py)
    with h5py.File(tmp_path_shared / "frames" / "g_00001.h5", "r") as f:
        Xh = f["Mesh/mesh/geometry"][:]
        assert np.allclose(f["Function/u/1"][:, :2], 3 * _u(Xh), atol=TOL)


@pytest.mark.mpi
def test_vtx_readback(comm, tmp_path_shared):
    adios2 = pytest.importorskip("adios2")  # test extra: pip install adios2
    m, u, p, v, c = _fields(comm)
    with FieldWriter(comm, tmp_path_shared / "h", [u, p, c], fmt="vtx") as w:
        w.write(0.0)
        u.x.array[:] *= -1
        w.write(0.25)
    comm.barrier()
    if comm.rank != 0:
        return
    assert w.files == ["h.bp"] and [e[0] for e in w.entries] == [0.0, 0.25]
    with adios2.FileReader(str(tmp_path_shared / "h.bp")) as f:
        assert f.num_steps() == 2
        assert np.allclose(np.ravel(f.read("step", step_selection=[0, 2])), [0.0, 0.25])
        nblocks = len(f.all_blocks_info("geometry")[0])  # one block per writing rank
        assert nblocks == comm.size
        for b in range(nblocks):  # each rank's block: its cells with their ghosts
            X = f.read("geometry", block_id=b)  # written once (mesh policy "reuse")
            U, P, C = (f.read(n, block_id=b, step_selection=[1, 1]) for n in "upc")
            # one DG2 space for all fields (VTX: one element type): 6 nodes per cell
            assert X.shape[0] % 6 == 0 and (comm.size > 1 or X.shape[0] == 6 * 60)
            assert np.allclose(U[:, :2], -_u(X), atol=TOL)  # P2 data exact
            assert np.allclose(np.ravel(P), 1 + X[:, 1], atol=TOL)
            # DG0 on the DG2 nodes: x at the cell midpoint, the same at a cell's 6 nodes
            Cc = np.ravel(C).reshape(-1, 6)
            assert np.all(np.ptp(Cc, axis=1) == 0) and np.all((Cc > 0) & (Cc < 1))


def test_bad_input(tmp_path):
    m, u, p, v, c = _fields(MPI.COMM_SELF)
    with pytest.raises(ValueError, match="format"):
        FieldWriter(MPI.COMM_SELF, tmp_path / "x", [u], fmt="vtu")
    q = fem.Function(p.function_space, name="u")
    with pytest.raises(ValueError, match="unique"):
        FieldWriter(MPI.COMM_SELF, tmp_path / "x", [u, q])


def test_write_json(tmp_path):
    path = write_json(tmp_path / "a/b.json", {"x": np.float64(1.5), "y": np.arange(3)},
                      MPI.COMM_SELF)
    assert json.loads(path.read_text()) == {"x": 1.5, "y": [0, 1, 2]}


def test_schema_formats_are_written():
    """Every output.format the scene schema accepts is a format the writer honours."""
    from fsi_cutfem.scenes.schema import SCHEMA
    out = next(t for t in SCHEMA if t.name == "output")
    fmt = next(f for f in out.fields if f.name == "format")
    assert set(fmt.choices) == set(FORMATS)
