"""ParaView-readable time series of dolfinx Functions, one file (set) per frame.

Formats (``FieldWriter(..., fmt=...)``, scene key ``output.format``):

* ``"vtk"`` (default): ``NAME.pvd`` indexes one ``.vtu`` per frame (serial) or one ``.pvtu``
  with a ``.vtu`` piece per rank. The pieces are binary: VTK XML *appended raw* data, zlib
  compressed (``vtkZLibDataCompressor``, ``header_type="UInt64"``), written here with numpy
  and zlib. Fields keep their degree: the points are the nodes of one Lagrange output space of
  the highest field degree (at least the mesh geometry degree), discontinuous if any field of
  degree >= 1 is, with VTK Lagrange cells (type 69 for triangles) for degree >= 2; cell-wise
  constant (DG0) fields are VTK cell data. Any ParaView opens ``.pvd`` directly.
* ``"xdmf"``: ``NAME.xdmf`` indexes the frames' ``.h5`` files (one ``.xdmf`` + ``.h5`` per
  frame, each written by ``dolfinx.io.XDMFFile`` and readable on its own). XDMF stores point
  fields on the mesh's geometry nodes: every field of degree >= 1 is *interpolated* to
  Lagrange of the geometry degree (P1 on an affine mesh: P2 velocities lose their mid-side
  values, DG1 fields such as the vorticity become continuous, each vertex taking the value
  of one of its cells); DG0 fields stay cell data. ParaView: *Xdmf3 Reader*.
* ``"vtx"``: ADIOS2 ``NAME.bp`` written by ``dolfinx.io.VTXWriter``, all fields at their
  degree in one (discontinuous if any field is) Lagrange space, DG0 fields included; the mesh
  is written once. ParaView: *ADIOS2VTXReader* (ParaView >= 5.10 builds with ADIOS2). A
  ``.bp`` file cannot be cut back: a writer created with ``entries`` (a resumed run) starts a
  new file ``NAME_resume<k>.bp``, and frames of an earlier file after the resume time are
  superseded by the new file's (``entries`` names the file of each kept frame).

Every format keeps ``entries``, the (time, file) list of the frames, and rewrites its index
atomically after each frame, so a crash leaves a valid index and :meth:`FieldWriter.truncate`
drops the frames after a checkpoint.
"""

from __future__ import annotations

import copy
import json
import os
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
from mpi4py import MPI

import dolfinx.cpp
import dolfinx.fem as fem
import dolfinx.io
import dolfinx.mesh

__all__ = ["FORMATS", "FieldWriter", "write_json", "write_polyline_vtp", "write_pvd"]

#: the accepted ``fmt`` values (the scene schema's ``output.format`` choices)
FORMATS = ("vtk", "xdmf", "vtx")

# VTK cell type codes: (linear, Lagrange) per dolfinx cell type
_VTK_TYPES = {dolfinx.mesh.CellType.interval: (3, 68), dolfinx.mesh.CellType.triangle: (5, 69),
              dolfinx.mesh.CellType.quadrilateral: (9, 70),
              dolfinx.mesh.CellType.tetrahedron: (10, 71),
              dolfinx.mesh.CellType.hexahedron: (12, 72)}
#: uncompressed bytes per zlib block of the appended data (any size is valid for VTK readers)
ZLIB_BLOCK = 1 << 20
#: zlib level: 1 compresses float data almost as well as 6 (the level only trades write time)
ZLIB_LEVEL = 1


def _degree(f: fem.Function) -> int:
    return f.function_space.ufl_element().embedded_superdegree


def _is_discontinuous(f: fem.Function) -> bool:
    return bool(f.function_space.ufl_element().discontinuous)


def _is_dg0(f: fem.Function) -> bool:
    return _degree(f) == 0


def _components(shape: tuple) -> int:
    """VTK components of a value shape: 2D vectors and tensors are padded to 3 and 3x3."""
    if len(shape) == 1 and shape[0] == 2:
        return 3
    if len(shape) == 2 and shape == (2, 2):
        return 9
    return int(np.prod(shape)) if shape else 1


def _pad(values: np.ndarray, shape: tuple) -> np.ndarray:
    """(n, prod(shape)) values to the (n, components) layout of :func:`_components`."""
    n = values.shape[0]
    if len(shape) == 1 and shape[0] == 2:
        out = np.zeros((n, 3))
        out[:, :2] = values
        return out
    if len(shape) == 2 and shape == (2, 2):
        out = np.zeros((n, 3, 3))
        out[:, :2, :2] = values.reshape(n, 2, 2)
        return out.reshape(n, 9)
    return values.reshape(n, -1)


def _zlib_appended(a: np.ndarray) -> bytes:
    """One appended DataArray block: the vtkZLibDataCompressor header (UInt64 little endian:
    number of blocks, uncompressed block size, uncompressed size of the last block if it is
    partial else 0, compressed size of each block) followed by the compressed blocks."""
    raw = np.ascontiguousarray(a).tobytes()
    n = len(raw)
    blocks = [zlib.compress(raw[i:i + ZLIB_BLOCK], ZLIB_LEVEL) for i in range(0, n, ZLIB_BLOCK)]
    header = np.array([len(blocks), ZLIB_BLOCK, n % ZLIB_BLOCK, *map(len, blocks)], dtype="<u8")
    return header.tobytes() + b"".join(blocks)


def _data_array(name, dtype: str, ncomp: int, offset: int) -> str:
    nm = f' Name="{name}"' if name else ""
    return (f'<DataArray type="{dtype}"{nm} NumberOfComponents="{ncomp}" format="appended" '
            f'offset="{offset}"/>')


class _VTKPieceWriter:
    """The points and cells of one rank's piece (owned cells) of an output space, and the
    writer of its binary ``.vtu`` frames. The compressed points/cells are reused while the
    mesh coordinates do not change (the usual case: a fixed mesh)."""

    def __init__(self, V: fem.FunctionSpace, msh):
        tdim = msh.topology.dim
        nc = msh.topology.index_map(tdim).size_local
        self.num_cells = nc
        ct = msh.topology.cell_type
        if ct not in _VTK_TYPES:
            raise ValueError(f"no VTK cell type for {ct}")
        self.V = V
        dofs = np.asarray(V.dofmap.list)[:nc]
        k = dofs.shape[1]
        degree = V.ufl_element().embedded_superdegree
        vtk_type = _VTK_TYPES[ct][0 if degree == 1 else 1]
        # perm_vtk(ct, k)[i] is the VTK position of dolfinx node i
        perm = np.asarray(dolfinx.cpp.io.perm_vtk(ct, k))
        order = np.argsort(perm)
        self.used, conn = np.unique(dofs[:, order], return_inverse=True)
        self.conn = conn.reshape(nc, k).astype("<i8")
        self._static_cells = (_zlib_appended(self.conn),
                              _zlib_appended(np.arange(1, nc + 1, dtype="<i8") * k),
                              _zlib_appended(np.full(nc, vtk_type, dtype="u1")))
        self._points = None  # (X, compressed) of the last frame

    def points(self) -> tuple[np.ndarray, bytes]:
        X = np.ascontiguousarray(self.V.tabulate_dof_coordinates()[self.used], dtype="<f8")
        if self._points is None or not np.array_equal(self._points[0], X):
            self._points = (X, _zlib_appended(X))
        return self._points

    def write(self, path: Path, point_data: list, cell_data: list) -> None:
        """``point_data``/``cell_data``: (name, (n, ncomp) float64) pairs."""
        X, xbytes = self.points()
        blocks, off = [], 0

        def add(b):
            nonlocal off
            blocks.append(b)
            off += len(b)
            return off - len(b)

        pd = [_data_array(n, "Float64", a.shape[1], add(_zlib_appended(a.astype("<f8"))))
              for n, a in point_data]
        cd = [_data_array(n, "Float64", a.shape[1], add(_zlib_appended(a.astype("<f8"))))
              for n, a in cell_data]
        pts = _data_array(None, "Float64", 3, add(xbytes))
        c_conn, c_off, c_type = self._static_cells
        cells = [_data_array("connectivity", "Int64", 1, add(c_conn)),
                 _data_array("offsets", "Int64", 1, add(c_off)),
                 _data_array("types", "UInt8", 1, add(c_type))]
        head = "\n".join([
            '<?xml version="1.0"?>',
            '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
            'header_type="UInt64" compressor="vtkZLibDataCompressor">',
            "<UnstructuredGrid>",
            f'<Piece NumberOfPoints="{X.shape[0]}" NumberOfCells="{self.num_cells}">',
            "<PointData>", *pd, "</PointData>", "<CellData>", *cd, "</CellData>",
            "<Points>", pts, "</Points>", "<Cells>", *cells, "</Cells>",
            "</Piece>", "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"])
        with open(path, "wb") as fh:
            fh.write(head.encode())
            for b in blocks:
                fh.write(b)
            fh.write(b"\n</AppendedData>\n</VTKFile>\n")


def _write_pvtu(path: Path, pieces: list[str], point_arrays, cell_arrays) -> None:
    """The parallel index of one frame: ``*_arrays`` are (name, components) pairs."""
    pa = "".join(f'<PDataArray type="Float64" Name="{n}" NumberOfComponents="{c}"/>'
                 for n, c in point_arrays)
    ca = "".join(f'<PDataArray type="Float64" Name="{n}" NumberOfComponents="{c}"/>'
                 for n, c in cell_arrays)
    text = "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="PUnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        '<PUnstructuredGrid GhostLevel="0">',
        f"<PPointData>{pa}</PPointData>", f"<PCellData>{ca}</PCellData>",
        '<PPoints><PDataArray type="Float64" NumberOfComponents="3"/></PPoints>',
        *[f'<Piece Source="{p}"/>' for p in pieces],
        "</PUnstructuredGrid>", "</VTKFile>", ""])
    path.write_text(text)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class FieldWriter:
    """Write a list of Functions on one mesh at successive times (a ParaView time series).

    Example:
        >>> with FieldWriter(comm, "out/fluid", [u, p]) as w:
        ...     w.write(0.0)

    Args:
        comm: communicator of the mesh.
        path: index path without extension (``out/fluid`` -> ``out/fluid.pvd``).
        fields: Functions on one mesh, each with a unique ``name``; Lagrange or discontinuous
            Lagrange of any degree, scalar, 2D vector or 2x2 tensor valued.
        fmt: ``"vtk"`` (default), ``"xdmf"`` or ``"vtx"`` (see the module docstring).
        frames_dir: folder of the frame files, relative to the index folder (default: the
            index folder itself).
        entries: (time s, file relative to the index folder) of the frames already written
            (a resumed run); new frames are numbered after them.
    """

    def __init__(self, comm: MPI.Comm, path: str | Path, fields: list[fem.Function],
                 fmt: str = "vtk", frames_dir: str | None = None, entries: list | None = None):
        if fmt not in FORMATS:
            raise ValueError(f"output format must be one of {FORMATS}, got {fmt!r}")
        if not fields:
            raise ValueError("FieldWriter needs at least one Function")
        meshes = {id(f.function_space.mesh) for f in fields}
        if len(meshes) != 1:
            raise ValueError("all Functions written together must live on the same mesh")
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"Function names must be unique in one file, got {names}")
        self.comm, self.fmt, self.fields = comm, fmt, list(fields)
        self.mesh = fields[0].function_space.mesh
        path = Path(path)
        self.folder, self.stem = path.parent, path.name
        self.frames_dir = frames_dir
        self._frames = self.folder / frames_dir if frames_dir else self.folder
        self.entries = [(float(t), str(f)) for t, f in (entries or [])]
        if comm.rank == 0:
            self._frames.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        gdeg = max(self.mesh.geometry.cmaps[0].degree, 1)
        self._xdmf_grids: dict[str, tuple] = {}
        self._vtx = None
        if fmt == "vtk":
            pf = [f for f in self.fields if not _is_dg0(f)]
            deg = max([gdeg] + [_degree(f) for f in pf])
            disc = any(_is_discontinuous(f) for f in pf)
            V = self._space(deg, disc, ())
            self._point = [(f, self._output(f, V)) for f in pf]
            self._cell = [f for f in self.fields if _is_dg0(f)]
            self._piece = _VTKPieceWriter(V, self.mesh)
            self.filename = self.folder / f"{self.stem}.pvd"
        elif fmt == "xdmf":
            V = self._space(gdeg, False, ())
            self._point = [(f, f if _is_dg0(f) else self._output(f, V)) for f in self.fields]
            self.filename = self.folder / f"{self.stem}.xdmf"
        else:
            deg = max([gdeg] + [_degree(f) for f in self.fields])
            disc = any(_is_discontinuous(f) for f in self.fields)
            V = self._space(deg, disc, ())
            self._point = [(f, self._output(f, V)) for f in self.fields]
            name = f"{self.stem}.bp"
            if self.entries:  # a resumed series: a new file (see the module docstring)
                k = 1
                if comm.rank == 0:
                    while (self.folder / f"{self.stem}_resume{k}.bp").exists():
                        k += 1
                name = f"{self.stem}_resume{comm.bcast(k, root=0)}.bp"
            self._vtx_name = name
            self.filename = self.folder / name
        if self.entries:
            self._index()  # a resumed series: the index drops the frames after the checkpoint

    # ---------------------------------------------------------------- output spaces
    def _space(self, deg: int, disc: bool, shape: tuple):
        fam = "DG" if disc else "Lagrange"
        return fem.functionspace(self.mesh, (fam, deg, shape) if shape else (fam, deg))

    def _output(self, f: fem.Function, V: fem.FunctionSpace) -> fem.Function:
        """``f`` itself if its space has the element and the dof numbering of the scalar
        output space ``V`` (the written node order is ``V``'s), else a Function on ``V``'s
        element with ``f``'s value shape, interpolated into before each frame. A space of the
        same element can number its dofs differently: a collapsed sub-space of a mixed space
        (the runner's velocity and displacement) does."""
        el, Vf = V.ufl_element(), f.function_space
        nc = self.mesh.topology.index_map(self.mesh.topology.dim).size_local
        if (_degree(f) == el.embedded_superdegree and _is_discontinuous(f) == el.discontinuous
                and np.array_equal(np.asarray(Vf.dofmap.list)[:nc],
                                   np.asarray(V.dofmap.list)[:nc])):
            return f
        shape = Vf.value_shape
        W = V if not shape else self._space(el.embedded_superdegree, el.discontinuous, shape)
        return fem.Function(W, name=f.name)

    def _refresh(self) -> None:
        for f, g in self._point:
            if g is not f:
                g.interpolate(f)

    # ---------------------------------------------------------------- frames
    @property
    def files(self) -> list[str]:
        """The files to open in ParaView, relative to the index folder."""
        if self.fmt == "vtx":
            return sorted({f for _, f in self.entries} | {self._vtx_name})
        return [self.filename.name]

    def write(self, t: float) -> None:
        """Write all fields at time ``t`` (s) as the next frame. Collective."""
        self._refresh()
        k = len(self.entries)
        stem = f"{self.stem}_{k:05d}"
        rel = Path(self.frames_dir) if self.frames_dir else Path()
        if self.fmt == "vtk":
            self._write_vtk(t, stem)
            name = f"{stem}.pvtu" if self.comm.size > 1 else f"{stem}.vtu"
            self.entries.append((float(t), (rel / name).as_posix()))
        elif self.fmt == "xdmf":
            with dolfinx.io.XDMFFile(self.comm, self._frames / f"{stem}.xdmf", "w") as xf:
                xf.write_mesh(self.mesh)
                for _, g in self._point:
                    xf.write_function(g, t)
            self.entries.append((float(t), (rel / f"{stem}.xdmf").as_posix()))
        else:
            if self._vtx is None:  # opened at the first frame (the file is created then)
                if any(f == self._vtx_name for _, f in self.entries):
                    raise RuntimeError(f"{self.filename} was closed: reopening would erase it")
                self._vtx = dolfinx.io.VTXWriter(self.comm, self.filename,
                                                 [g for _, g in self._point],
                                                 mesh_policy=dolfinx.io.VTXMeshPolicy.reuse)
            self._vtx.write(t)
            self.entries.append((float(t), self._vtx_name))
        self.comm.barrier()  # every rank's piece is on disk before the index names it
        self._index()

    def _write_vtk(self, t: float, stem: str) -> None:
        pw = self._piece
        pdata = []
        for _, g in self._point:
            shape = g.function_space.value_shape
            bs = g.function_space.dofmap.index_map_bs
            vals = g.x.array.reshape(-1, bs)[pw.used]
            pdata.append((g.name, _pad(vals, shape)))
        cdata = []
        for f in self._cell:
            shape = f.function_space.value_shape
            bs = f.function_space.dofmap.index_map_bs
            d = np.asarray(f.function_space.dofmap.list)[:pw.num_cells, 0]
            cdata.append((f.name, _pad(f.x.array.reshape(-1, bs)[d], shape)))
        if self.comm.size == 1:
            pw.write(self._frames / f"{stem}.vtu", pdata, cdata)
            return
        pw.write(self._frames / f"{stem}_p{self.comm.rank}.vtu", pdata, cdata)
        if self.comm.rank == 0:
            _write_pvtu(self._frames / f"{stem}.pvtu",
                        [f"{stem}_p{r}.vtu" for r in range(self.comm.size)],
                        [(n, a.shape[1]) for n, a in pdata], [(n, a.shape[1]) for n, a in cdata])

    def truncate(self, t: float) -> None:
        """Drop the frames after time ``t`` (s) from the index (a resume from a checkpoint)."""
        self.entries = [e for e in self.entries if e[0] <= t * (1 + 1e-12) + 1e-300]
        self._index()

    def _index(self) -> None:
        if self.comm.rank != 0:
            return
        if self.fmt == "vtk":
            write_pvd(self.filename, self.entries)
        elif self.fmt == "xdmf":
            _atomic_write(self.filename, self._xdmf_index())

    def _xdmf_index(self) -> str:
        """A temporal collection of the frames' grids, their HDF5 paths made relative to the
        index folder (each frame file holds its mesh and its fields at one time)."""
        coll = ET.Element("Grid", Name=self.stem, GridType="Collection",
                          CollectionType="Temporal")
        for t, f in self.entries:
            if f not in self._xdmf_grids:
                self._xdmf_grids[f] = self._xdmf_frame(f)
            topo, geom, attrs = self._xdmf_grids[f]
            g = ET.SubElement(coll, "Grid", Name=self.stem, GridType="Uniform")
            g.extend(copy.deepcopy([topo, geom]))
            ET.SubElement(g, "Time", Value=repr(float(t)))
            g.extend(copy.deepcopy(attrs))
        root = ET.Element("Xdmf", Version="3.0")
        ET.SubElement(root, "Domain").append(coll)
        ET.indent(root)
        return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"

    def _xdmf_frame(self, rel: str):
        doc = ET.parse(self.folder / rel).getroot()
        prefix = Path(rel).parent
        for d in doc.iter("DataItem"):
            if d.get("Format") == "HDF":
                d.text = (prefix / d.text.strip()).as_posix()
                # dolfinx stores 8-byte floats and ints; XDMF's default precision is 4
                # bytes, which an XDMF2 reader (VTK's vtkXdmfReader) applies
                d.set("Precision", "8")
        mesh = doc.find("./Domain/Grid[@GridType='Uniform']")
        attrs = [a for g in doc.findall("./Domain/Grid[@GridType='Collection']")
                 for a in g.iter("Attribute")]
        return mesh.find("Topology"), mesh.find("Geometry"), attrs

    def close(self) -> None:
        """Close the file (idempotent; only VTX holds one open, from its first frame on)."""
        if self._vtx is not None:
            self._vtx.close()
            self._vtx = None

    def __enter__(self) -> FieldWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o)}")


def write_json(path: str | Path, data: dict, comm: MPI.Comm = MPI.COMM_WORLD) -> Path:
    """Write ``data`` as indented JSON on rank 0 (numpy values converted); returns the path."""
    path = Path(path)
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    comm.barrier()
    return path


def write_polyline_vtp(path: str | Path, points: np.ndarray, closed: bool = True) -> Path:
    """One polyline (e.g. a material line) as a VTK XML PolyData file (``.vtp``, ASCII).

    Serial: call it on one rank. ParaView opens it directly or through a ``.pvd`` index.
    """
    path = Path(path)
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    n = x.shape[0]
    conn = np.arange(n + (1 if closed and n > 2 else 0)) % max(n, 1)
    pts = " ".join(f"{a!r} {b!r} 0" for a, b in x)
    text = "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">',
        "  <PolyData>",
        f'    <Piece NumberOfPoints="{n}" NumberOfVerts="0" NumberOfLines="1" '
        'NumberOfStrips="0" NumberOfPolys="0">',
        '      <Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">'
        f"{pts}</DataArray></Points>",
        '      <Lines><DataArray type="Int64" Name="connectivity" format="ascii">'
        f'{" ".join(map(str, conn))}</DataArray>'
        f'<DataArray type="Int64" Name="offsets" format="ascii">{conn.size}</DataArray></Lines>',
        "    </Piece>", "  </PolyData>", "</VTKFile>", ""])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def write_pvd(path: str | Path, entries) -> Path:
    """Write (atomically) a ParaView collection ``path`` (``.pvd``) of (t, file) entries;
    the files are relative to the collection's folder. Serial: call it on one rank."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0">',
             "  <Collection>"]
    lines += [f'    <DataSet timestep="{t!r}" part="0" file="{f}" />' for t, f in entries]
    lines += ["  </Collection>", "</VTKFile>", ""]
    _atomic_write(path, "\n".join(lines))
    return path
