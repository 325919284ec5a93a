"""Cost of one ParaView frame on the default scene's mesh: bytes and write time per fluid and
solid frame, the ASCII VTK of before (``dolfinx.io.VTKFile``, every field interpolated to one
DG2 space, as the runner wrote them up to this change) against the binary VTU written now
(:class:`fsi_cutfem.io.FieldWriter`, appended raw zlib data), and the XDMF and VTX formats.

All variants are written in one session, interleaved (variant A frame, variant B frame, ...),
from the same fields: the state of ``scenes/default.toml`` after a few steps (a zero start
field would compress unrealistically well). Times are medians over the repeats; the machine
may be shared, so compare the ratios.

Run:  PYTHONPATH=$PWD .venv/bin/python benchmarks/output_cost.py [--steps 4] [--repeats 5]
Writes results/output_cost.json.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _default_scene import ROOT, default_scene_after  # noqa: E402

from mpi4py import MPI  # noqa: E402

import dolfinx.fem as fem  # noqa: E402
import dolfinx.io  # noqa: E402
from fsi_cutfem.io import fields as io_fields  # noqa: E402
from fsi_cutfem.io import write_json  # noqa: E402


class AsciiFrames:
    """The former writer: one ``dolfinx.io.VTKFile`` per frame, all fields interpolated to one
    space of the highest degree, DG if any field is DG (ASCII VTU with Lagrange cells)."""

    def __init__(self, comm, folder: Path, name: str, fields):
        self.comm, self.folder, self.name, self.fields = comm, folder, name, fields
        msh = fields[0].function_space.mesh
        els = [f.function_space.ufl_element() for f in fields]
        deg = max(max(el.embedded_superdegree for el in els), 1)
        fam = "DG" if any(el.discontinuous for el in els) else "Lagrange"
        self.outs = []
        for f in fields:
            shape = f.function_space.value_shape
            V = fem.functionspace(msh, (fam, deg, shape) if shape else (fam, deg))
            self.outs.append(fem.Function(V, name=f.name))
        self.k = 0

    def write(self, t):
        for f, g in zip(self.fields, self.outs):
            g.interpolate(f)
        with dolfinx.io.VTKFile(self.comm, self.folder / f"{self.name}_{self.k:05d}.pvd",
                                "w") as vf:
            vf.write_function(self.outs, t)
        self.k += 1


class Binary:
    """The writer of today in one format (zlib level as given, VTK only)."""

    def __init__(self, comm, folder: Path, name: str, fields, fmt: str, level: int | None = None):
        self.level = level
        self.w = io_fields.FieldWriter(comm, folder / name, fields, fmt)

    def write(self, t):
        old = io_fields.ZLIB_LEVEL
        if self.level is not None:
            io_fields.ZLIB_LEVEL = self.level
        try:
            self.w.write(t)
        finally:
            io_fields.ZLIB_LEVEL = old


def _frame_bytes(folder: Path, name: str) -> int:
    """Bytes of one frame: everything the variant wrote divided by its frames (the index
    files, a few hundred bytes, included)."""
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4, help="steps of the default scene first")
    ap.add_argument("--repeats", type=int, default=5, help="frames written per variant")
    a = ap.parse_args()
    comm = MPI.COMM_WORLD
    sim, out, _ = default_scene_after(a.steps, comm, "fsi-output-cost-")
    sim._write_frame()  # refresh the output fields from the state (and write one frame)
    series = {"fluid": (comm, sim._fluid_fields), "solid": (MPI.COMM_SELF, sim._solid_fields)}
    variants = {
        "vtk_ascii_before": lambda c, d, n, f: AsciiFrames(c, d, n, f),
        "vtk_binary_zlib1": lambda c, d, n, f: Binary(c, d, n, f, "vtk", 1),
        "vtk_binary_zlib6": lambda c, d, n, f: Binary(c, d, n, f, "vtk", 6),
        "xdmf": lambda c, d, n, f: Binary(c, d, n, f, "xdmf"),
        "vtx": lambda c, d, n, f: Binary(c, d, n, f, "vtx"),
    }
    root = Path(comm.bcast(tempfile.mkdtemp(prefix="fsi-output-cost-w-") if comm.rank == 0
                           else None, root=0))
    res = {}
    for name, (c, flds) in series.items():
        if c is MPI.COMM_SELF and comm.rank != 0:
            continue  # the solid is serial, written by rank 0
        writers, times = {}, {}
        for v, make in variants.items():
            d = root / name / v
            if c.rank == 0:
                d.mkdir(parents=True)
            c.barrier()
            writers[v], times[v] = make(c, d, name, flds), []
        for k in range(a.repeats):  # interleaved: the variants see the same machine load
            for v, w in writers.items():
                c.barrier()
                t0 = time.perf_counter()
                w.write(0.1 * k)
                c.barrier()
                times[v].append(time.perf_counter() - t0)
        for w in writers.values():
            if isinstance(w, Binary):
                w.w.close()
        msh = flds[0].function_space.mesh
        entry = {"cells": msh.topology.index_map(2).size_global,
                 "fields": {f.name: ("DG" if f.function_space.ufl_element().discontinuous
                                     else "P") + str(f.function_space.ufl_element()
                                                     .embedded_superdegree) for f in flds},
                 "variants": {}}
        for v in variants:
            nbytes = _frame_bytes(root / name / v, name) / a.repeats if c.rank == 0 else 0
            entry["variants"][v] = {"bytes_per_frame": nbytes,
                                    "write_time_s_median": statistics.median(times[v]),
                                    "write_time_s_all": times[v]}
        base = entry["variants"]["vtk_ascii_before"]
        for v, e in entry["variants"].items():
            e["bytes_vs_ascii"] = e["bytes_per_frame"] / base["bytes_per_frame"]
            e["time_vs_ascii"] = e["write_time_s_median"] / base["write_time_s_median"]
        res[name] = entry
    if comm.rank == 0:
        data = {"command": "PYTHONPATH=$PWD .venv/bin/python benchmarks/output_cost.py "
                           f"--steps {a.steps} --repeats {a.repeats}",
                "ranks": comm.size, "scene": "scenes/default.toml",
                "state": f"after {a.steps} steps", "repeats": a.repeats,
                "note": "all variants written side by side in one session, interleaved, from "
                        "the same fields; bytes = all files of a variant / frames; the "
                        "machine may be shared: compare ratios",
                **res}
        write_json(ROOT / "results" / "output_cost.json", data, MPI.COMM_SELF)
        for name, e in res.items():
            for v, r in e["variants"].items():
                print(f"{name:5s} {v:18s} {r['bytes_per_frame'] / 1e6:8.3f} MB/frame "
                      f"{r['write_time_s_median']:7.3f} s/frame")
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(out.parent, ignore_errors=True)


if __name__ == "__main__":
    main()
