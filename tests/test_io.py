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

from scenes_small import small_scene

FORMATS = ("vtk", "xdmf", "vtx")  # the scene schema's output.format choices

# test extras (pyproject.toml): vtk (VTK's readers, as in ParaView), adios2 (VTX files)
import adios2
import vtkmodules.vtkIOXML as vtk_xml
from vtkmodules.util.numpy_support import vtk_to_numpy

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
    assert np.allclose(pd["u"][:, :2], 2 * _u(X), rtol=0, atol=TOL) and np.all(pd["u"][:, 2] == 0)
    assert np.allclose(pd["p"], 1 + X[:, 1], rtol=0, atol=TOL)
    assert np.allclose(pd["v"], X[:, 0] - 2 * X[:, 1], rtol=0, atol=TOL)
    # DG0 is cell data: x at the midpoint of the cell's three vertices (VTK nodes 0-2)
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray()).reshape(ncells, 6)
    assert np.allclose(cd["c"], X[conn[:, :3], 0].mean(axis=1), rtol=0, atol=TOL)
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
    assert np.allclose(U[:, :2], 2 * _u(Y), rtol=0, atol=1e-10)  # interpolation round-off


def _collapsed(m):
    """u (P2 vector) and p (P1) on the collapsed sub-spaces of a Taylor-Hood mixed space,
    as the runner's fields: same elements as fresh spaces, other dof numbers."""
    import basix.ufl
    el = basix.ufl.mixed_element([basix.ufl.element("Lagrange", "triangle", 2, shape=(2,)),
                                  basix.ufl.element("Lagrange", "triangle", 1)])
    W = fem.functionspace(m, el)
    (Vu, _), (Vp, _) = W.sub(0).collapse(), W.sub(1).collapse()
    u, p = fem.Function(Vu, name="u"), fem.Function(Vp, name="p")
    u.interpolate(lambda x: np.vstack([x[0] ** 2, x[0] * x[1]]))
    p.interpolate(lambda x: 1 + x[1])
    fresh = fem.functionspace(m, ("Lagrange", 2, (2,)))
    assert not np.array_equal(Vu.dofmap.list, fresh.dofmap.list)  # the case under test
    return u, p


@pytest.mark.parametrize("collapsed", [False, True])
def test_vtk_continuous_points(tmp_path, collapsed):
    """Continuous fields only: the points are the P2 nodes, each once (serial piece); fields
    on collapsed sub-spaces are written at the right nodes (their dofs are numbered
    differently; the solid's displacement was written scrambled before this was checked)."""
    m, u, p, v, c = _fields(MPI.COMM_SELF)
    if collapsed:
        u, p = _collapsed(m)
    with FieldWriter(MPI.COMM_SELF, tmp_path / "g", [u, p]) as w:
        w.write(1.0)
    g = _read_vtu(tmp_path / "g_00000.vtu")
    X = vtk_to_numpy(g.GetPoints().GetData())
    assert X.shape[0] == (2 * 6 + 1) * (2 * 5 + 1)
    pd = _arrays(g.GetPointData())
    assert np.allclose(pd["u"][:, :2], _u(X), rtol=0, atol=TOL)
    assert np.allclose(pd["p"], 1 + X[:, 1], rtol=0, atol=TOL)
    if collapsed:  # the same through VTX (one dof numbering for all its fields)
        with FieldWriter(MPI.COMM_SELF, tmp_path / "h", [u, p], fmt="vtx") as w:
            w.write(1.0)
        with adios2.FileReader(str(tmp_path / "h.bp")) as f:
            Xb, Ub, Pb = f.read("geometry"), f.read("u"), f.read("p")
        assert np.allclose(Ub[:, :2], _u(Xb), rtol=0, atol=TOL)
        assert np.allclose(np.ravel(Pb), 1 + Xb[:, 1], rtol=0, atol=TOL)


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
    assert np.allclose(pd["u"][:, :2], 3 * _u(X), rtol=0, atol=TOL)  # P2 -> P1: vertex values
    assert np.allclose(pd["p"], 1 + X[:, 1], rtol=0, atol=TOL)
    assert np.allclose(pd["v"], X[:, 0] - 2 * X[:, 1], rtol=0, atol=TOL)  # continuous data: exact
    assert cd["c"].size == 60 and np.all((cd["c"] > 0) & (cd["c"] < 1))
    # the frame files hold the same data (h5py)
    with h5py.File(tmp_path_shared / "frames" / "g_00001.h5", "r") as f:
        Xh = f["Mesh/mesh/geometry"][:]
        assert np.allclose(f["Function/u/1"][:, :2], 3 * _u(Xh), rtol=0, atol=TOL)


@pytest.mark.mpi
def test_vtx_readback(comm, tmp_path_shared):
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
            assert np.allclose(U[:, :2], -_u(X), rtol=0, atol=TOL)  # P2 data exact
            assert np.allclose(np.ravel(P), 1 + X[:, 1], rtol=0, atol=TOL)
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
    from fsi_cutfem.io.fields import FORMATS as written
    from fsi_cutfem.scenes.schema import SCHEMA
    out = next(t for t in SCHEMA if t.name == "output")
    fmt = next(f for f in out.fields if f.name == "format")
    assert set(fmt.choices) == set(FORMATS) == set(written)


# ---------------------------------------------------------------- runs and their progress
# a short channel run (tests/test_runner.py's small scene without tracking): 2 steps of
# 4e-3 s, frames at t = 0, 0.004, 0.008
RUN = small_scene(
    time={"end": 0.008, "dt": 4e-3, "dt_max": 4e-3, "adaptive": False},
    output={"field_interval": 0.004, "checkpoint_interval": 0.004, "plots": False})


def _run_scene(out, fmt, **kw):
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import load_scene
    sc = json.loads(json.dumps(RUN))
    sc["output"]["format"] = fmt
    return Simulation(load_scene(sc), out=out, **kw)


def _nearest(A, B):
    """Index in B of each row of A (the same points, up to round-off)."""
    from scipy.spatial import cKDTree
    d, i = cKDTree(B[:, :2]).query(A[:, :2])
    assert np.max(d) < 1e-12
    return i


@pytest.mark.parametrize("fmt", FORMATS)
def test_run_writes_its_format(tmp_path, fmt):
    """output.format is honoured (it was stored and ignored: only VTK was written), across a
    resume, and the last fluid frame holds the run's fields."""
    out = tmp_path / "run"
    _run_scene(out, fmt, stop_after=1, progress=False).run()
    sim = _run_scene(out, fmt, progress=False)
    s = sim.run(resume=True)
    assert s["status"] == "finished"
    times = [0.0, 0.004, 0.008]
    u = sim._u  # the run's velocity (P2) at the end
    u.x.array[:] = sim.fsi.fluid.w.x.array[sim._u_map]
    ff = sim._ff.x.array
    ncells = sim.msh.topology.index_map(2).size_local
    uscale = np.max(np.abs(u.x.array))
    assert uscale > 0
    if fmt == "vtk":
        assert s["files"]["fluid"] == "fluid.pvd" and s["files"]["solid"] == "solid.pvd"
        ds = [d.attrib for d in ET.parse(out / "fluid.pvd").getroot().iter("DataSet")]
        assert [float(d["timestep"]) for d in ds] == pytest.approx(times, rel=1e-12)
        g = _read_vtu(out / ds[-1]["file"])
        X = vtk_to_numpy(g.GetPoints().GetData())
        pd, cd = _arrays(g.GetPointData()), _arrays(g.GetCellData())
        Xu = u.function_space.tabulate_dof_coordinates()
        Uu = u.x.array.reshape(-1, 2)[_nearest(X, Xu)]
        assert np.max(np.abs(pd["u"][:, :2] - Uu)) <= 1e-14 * uscale  # copied values
        assert set(pd) == {"u", "p", "vorticity", "shear_rate"}
        assert np.array_equal(cd["fluid_fraction"], ff[:ncells])
        assert np.min(ff) == 0.0 and np.max(ff) == 1.0  # solid-covered cells exist
        # the solid's last frame: the displacement at each written node (reference mesh)
        ds = [d.attrib for d in ET.parse(out / "solid.pvd").getroot().iter("DataSet")]
        g = _read_vtu(out / ds[-1]["file"])
        X = vtk_to_numpy(g.GetPoints().GetData())
        d = sim._d
        d.x.array[:] = sim.sp.w.x.array[sim._d_map]
        D = d.x.array.reshape(-1, 2)[_nearest(X, d.function_space.tabulate_dof_coordinates())]
        dscale = np.max(np.abs(d.x.array))
        assert dscale > 0
        assert np.max(np.abs(_arrays(g.GetPointData())["displacement"][:, :2] - D)) \
            <= 1e-14 * dscale
    elif fmt == "xdmf":
        from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as S
        from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
        assert s["files"]["fluid"] == "fluid.xdmf" and s["files"]["solid"] == "solid.xdmf"
        r = vtkXdmfReader()
        r.SetFileName(str(out / "fluid.xdmf"))
        r.UpdateInformation()
        assert list(r.GetOutputInformation(0).Get(S.TIME_STEPS())) == pytest.approx(times)
        r.UpdateTimeStep(times[-1])
        g = r.GetOutputDataObject(0)
        X = vtk_to_numpy(g.GetPoints().GetData())
        pd, cd = _arrays(g.GetPointData()), _arrays(g.GetCellData())
        # P1 nodes: the velocity's vertex values (the P2 -> P1 interpolation)
        Xu = u.function_space.tabulate_dof_coordinates()
        Uu = u.x.array.reshape(-1, 2)[_nearest(X, Xu)]
        assert np.max(np.abs(pd["u"][:, :2] - Uu)) <= 1e-14 * uscale
        assert g.GetNumberOfCells() == ncells
        assert np.array_equal(cd["fluid_fraction"], ff[:ncells])  # cell data, serial order
        r = vtkXdmfReader()
        r.SetFileName(str(out / "solid.xdmf"))
        r.Update()
        assert r.GetOutputDataObject(0).GetNumberOfCells() == sim.sp.num_cells()
    else:
        # the resumed invocation continues in a new file; its first frame is the first
        # after the checkpoint at t = 0.004
        assert s["files"]["fluid"] == "fluid.bp"
        assert s["files"]["fluid_resumed"] == ["fluid_resume1.bp"]
        with adios2.FileReader(str(out / "fluid_resume1.bp")) as f:
            assert np.allclose(np.ravel(f.read("step", step_selection=[0, 1])), [0.008])
            X = f.read("geometry")
            U = f.read("u", step_selection=[0, 1])
        Xu = u.function_space.tabulate_dof_coordinates()
        assert np.max(np.abs(U[:, :2] - u.x.array.reshape(-1, 2)[_nearest(X, Xu)])) \
            <= 1e-14 * uscale
        with adios2.FileReader(str(out / "fluid.bp")) as f:
            assert np.allclose(np.ravel(f.read("step", step_selection=[0, f.num_steps()])),
                               times[:f.num_steps()])


class _Terminal(__import__("io").StringIO):
    """A captured stream that says it is a terminal (so the progress bar is drawn)."""

    def isatty(self):
        return True


def _screen_lines(text: str) -> list[str]:
    """What a terminal shows: a carriage return moves back to the line start, later
    characters overwrite earlier ones; ANSI sequences are dropped."""
    import re
    lines = []
    for raw in re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", text).split("\n"):
        buf, col = [], 0
        for ch in raw:
            if ch == "\r":
                col = 0
                continue
            if col < len(buf):
                buf[col] = ch
            else:
                buf.append(ch)
            col += 1
        lines.append("".join(buf).rstrip())
    return lines


def test_log_during_progress_not_on_bar_line(tmp_path, monkeypatch):
    """A warning logged while the progress bar is shown (here: the checkpoint warning of a
    stopped run) gets its own line; it used to be appended to the bar ('ETA 3 s [WARNING
    r0] ...')."""
    import logging
    import sys
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    root = logging.getLogger("fsi_cutfem")
    console = [h for h in root.handlers if type(h) is logging.StreamHandler]
    assert console  # fsi_cutfem.logging's handler
    old = [h.setStream(term) for h in console]
    try:
        sim = _run_scene(tmp_path / "run", "vtk", stop_after=1, progress=True)
        assert sim.run()["status"] == "interrupted"
    finally:
        for h, o in zip(console, old):
            h.setStream(o)
    lines = _screen_lines(term.getvalue())
    warn = [ln for ln in lines if "run interrupted" in ln]
    assert len(warn) == 1 and warn[0].startswith("[WARNING"), lines
    bar = [ln for ln in lines if "ETA" in ln]
    assert bar and all("[WARNING" not in ln for ln in bar), lines
    assert any("t = 0.004/0.008 s" in ln and "step 1" in ln for ln in bar), lines


def test_progress_plain_lines_off_terminal():
    """Not a terminal (CI, a file, a pipe): whole lines, no carriage returns, throttled."""
    import io
    from fsi_cutfem.io.progress import RunProgress
    s = io.StringIO()
    with RunProgress(0.0, 1.0, 0.1, stream=s, interval=3600.0) as p:
        for k in range(1, 11):
            p.update(0.1 * k, k, 0.1, 2)
    text = s.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    # the first step and the last (interval of 1 h in between)
    assert len(lines) == 2 and lines[0].startswith("progress: t = 0.1/1 s (10%)")
    assert lines[1].startswith("progress: t = 1/1 s (100%)") and "ETA 0 s" in lines[1]


def test_eta_seeded_by_cost_model():
    """An adaptive run's start: small steps growing to dt_max. Extrapolating the elapsed
    time in simulated time is far off after the first step; the cost model is not."""
    from fsi_cutfem.io.progress import EtaEstimator, cost_estimate
    T, dt_max, c, its = 1.0, 0.01, 0.5, 3  # s, s, s per Newton iteration, iterations/step
    dts = np.minimum(1e-4 * 1.5 ** np.arange(200), dt_max)
    t = np.cumsum(dts)
    n = int(np.searchsorted(t, T)) + 1
    t, dts = np.minimum(t[:n], T), dts[:n]
    wall = c * its * np.arange(1, n + 1)  # elapsed after each step
    total = wall[-1]
    est = EtaEstimator(0.0, T, dt_max)
    est.update(t[0], its, wall[0])
    truth = total - wall[0]
    naive = wall[0] * (T - t[0]) / t[0]  # the former ETA
    assert naive > 20 * truth  # what users saw
    # the model counts the remaining steps at dt_max (a lower bound on the steps: the
    # start-up's ~11 small steps are not in it) and 4 prior iterations/step blended with
    # the measured 3: within 30 % here
    assert abs(est.eta() - truth) < 0.3 * truth
    for k in range(1, n):
        est.update(t[k], its, wall[k])
        if k == n // 2:
            assert abs(est.eta() - (total - wall[k])) < 0.2 * (total - wall[k])
    assert est.eta() == 0.0
    # the same model as `fsi-cutfem info`: 100 steps x 4 iterations x 0.5 s
    e = cost_estimate({"end": 1.0, "dt_max": 0.01, "adaptive": True, "dt": 1e-4}, 0.5)
    assert e["steps"] == pytest.approx(100) and e["seconds"] == pytest.approx(200)
