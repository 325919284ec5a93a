"""ParaView-readable time series of dolfinx Functions.

Formats:
  * ``"vtk"`` (default): ``NAME.pvd`` + ``.pvtu``/``.vtu`` pieces, written by ``dolfinx.io.VTKFile``.
    All fields are interpolated to one Lagrange output space of the highest degree among them,
    so P2 fields keep their P2 (VTK Lagrange) cells. Any ParaView opens ``.pvd`` directly.
  * ``"xdmf"``: ``NAME.xdmf`` + ``NAME.h5``. XDMF stores functions on the mesh's own geometry
    element, so fields are interpolated to Lagrange of the mesh geometry degree (P1 on an affine
    mesh: P2 data lose their mid-side values). Opens in ParaView with the Xdmf3 readers.
  * ``"vtx"``: ``NAME.bp`` (ADIOS2). Native degree; needs a ParaView built with ADIOS2.

Fields may come from different spaces on the same mesh; discontinuous fields are written
through a discontinuous Lagrange output space.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.io

__all__ = ["FieldWriter", "write_json", "write_polyline_vtp", "write_pvd"]

_FORMATS = ("vtk", "xdmf", "vtx")


def _degree(f: fem.Function) -> int:
    return f.function_space.ufl_element().embedded_superdegree


def _is_discontinuous(f: fem.Function) -> bool:
    return bool(f.function_space.ufl_element().discontinuous)


class FieldWriter:
    """Write a list of Functions on one mesh at successive times.

    Example:
        >>> with FieldWriter(comm, "out/fluid", [u, p]) as w:
        ...     w.write(0.0)

    Args:
        comm: communicator of the mesh.
        path: output path without extension (the extension is added per format).
        fields: Functions on one mesh, each with a ``name``.
        fmt: ``"vtk"`` (default), ``"xdmf"`` or ``"vtx"``.
    """

    def __init__(self, comm: MPI.Comm, path: str | Path, fields: list[fem.Function],
                 fmt: str = "vtk"):
        if fmt not in _FORMATS:
            raise ValueError(f"output format must be one of {_FORMATS}, got {fmt!r}")
        if not fields:
            raise ValueError("FieldWriter needs at least one Function")
        meshes = {id(f.function_space.mesh) for f in fields}
        if len(meshes) != 1:
            raise ValueError("all Functions written together must live on the same mesh")
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"Function names must be unique in one file, got {names}")
        self.comm = comm
        self.fmt = fmt
        self.fields = list(fields)
        self.mesh = fields[0].function_space.mesh
        path = Path(path)
        if comm.rank == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        if fmt == "vtx":
            self._out = self.fields
        else:
            if fmt == "vtk":
                deg = max(_degree(f) for f in fields)
            else:
                deg = self.mesh.geometry.cmaps[0].degree
            deg = max(deg, 1)
            disc = any(_is_discontinuous(f) for f in fields) and fmt == "vtk"
            self._out = [self._output_function(f, deg, disc) for f in fields]
        if fmt == "vtk":
            self.filename = path.with_suffix(".pvd")
            self._file = dolfinx.io.VTKFile(comm, self.filename, "w")
        elif fmt == "xdmf":
            self.filename = path.with_suffix(".xdmf")
            self._file = dolfinx.io.XDMFFile(comm, self.filename, "w")
            self._file.write_mesh(self.mesh)
        else:
            self.filename = path.with_suffix(".bp")
            self._file = dolfinx.io.VTXWriter(comm, self.filename, self._out)

    def _output_function(self, f: fem.Function, deg: int, disc: bool) -> fem.Function:
        shape = f.function_space.value_shape
        family = "DG" if disc else "Lagrange"
        if (_degree(f) == deg and _is_discontinuous(f) == disc
                and f.function_space.ufl_element().family_name in ("P", "Q", "Lagrange")):
            return f
        V = fem.functionspace(self.mesh, (family, deg, shape) if shape else (family, deg))
        g = fem.Function(V, name=f.name)
        return g

    def write(self, t: float) -> None:
        """Write all fields at time ``t`` (interpolating to the output space if needed)."""
        for f, g in zip(self.fields, self._out):
            if g is not f:
                g.interpolate(f)
        if self.fmt == "vtk":
            self._file.write_function(self._out, t)
        elif self.fmt == "xdmf":
            for g in self._out:
                self._file.write_function(g, t)
        else:
            self._file.write(t)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None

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
    import os
    path = Path(path)
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0">',
             "  <Collection>"]
    lines += [f'    <DataSet timestep="{t!r}" part="0" file="{f}" />' for t, f in entries]
    lines += ["  </Collection>", "</VTKFile>", ""]
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path
