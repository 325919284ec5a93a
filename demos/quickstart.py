"""Quickstart: build a cilium on its own gmsh mesh and the background fluid mesh, write them.

Domain: unit box [0, 1]^2 (fluid background, fixed, affine triangles); a straight cilium of
length L = 0.5 and thickness T_c = 0.02 with a semicircular tip, clamped to the floor at
x = 0.5, meshed by gmsh with P2 geometry. Writes ParaView files (VTK ``.pvd``):
``solid.pvd`` (the cilium with its P2 reference coordinates X as a field) and ``fluid.pvd``
(the background mesh with the cell size h), plus ``index.json`` describing the run.

Usage:
    .venv/bin/python demos/quickstart.py [--out DIR] [--n N] [--quick] [--json PATH]

JSON keys: ``solid_cells``, ``fluid_cells``, ``solid_area``, ``solid_area_exact``,
``files`` (list of written ParaView files), ``wall_time_s``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports dolfinx_solver first)
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.geometry import box_mesh, rounded_cilium
from fsi_cutfem.io import FieldWriter, write_json


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="output/quickstart", help="output folder")
    ap.add_argument("--n", type=int, default=128, help="background squares per side")
    ap.add_argument("--quick", action="store_true", help="coarse meshes")
    ap.add_argument("--json", default=None, help="summary JSON (default OUT/index.json)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    comm = MPI.COMM_WORLD
    out = Path(a.out)
    n = 32 if a.quick else a.n
    cil = rounded_cilium(0.5, 0.02, base=(0.5, 0.0), h=0.02 / (2 if a.quick else 3), comm=comm)
    fluid, _ = box_mesh((0.0, 0.0), (1.0, 1.0), (n, n), comm=comm)

    Vs = fem.functionspace(cil.mesh, ("Lagrange", 2, (2,)))
    X = fem.Function(Vs, name="X")
    X.interpolate(lambda x: x[:2])
    Vf = fem.functionspace(fluid, ("DG", 0))
    h = fem.Function(Vf, name="h")
    ncell = fluid.topology.index_map(2).size_local + fluid.topology.index_map(2).num_ghosts
    h.x.array[:] = fluid.h(2, np.arange(ncell, dtype=np.int32))

    files = []
    for name, fields in (("solid", [X]), ("fluid", [h])):
        with FieldWriter(comm, out / name, fields) as w:
            w.write(0.0)
            files.append(str(w.filename))
    area = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=cil.mesh))), MPI.SUM)
    summary = dict(
        solid_cells=cil.mesh.topology.index_map(2).size_global,
        fluid_cells=fluid.topology.index_map(2).size_global,
        solid_area=area, solid_area_exact=cil.exact_area, files=files,
        wall_time_s=time.perf_counter() - t0)
    path = write_json(a.json or out / "index.json", summary, comm)
    if comm.rank == 0:
        print(f"quickstart: cilium with {summary['solid_cells']} P2 cells, background with "
              f"{summary['fluid_cells']} cells; ParaView files: {', '.join(files)}; "
              f"summary: {path}")
    return summary


if __name__ == "__main__":
    main()
