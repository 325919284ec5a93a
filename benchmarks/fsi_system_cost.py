"""Cost of one monolithic Newton system on the default cilium scene: the interface operators
(``MonolithicFSI._coupling``) and the whole Jacobian + residual (``_system``), without
factorisation.

Runs ``scenes/default.toml`` for ``--steps`` steps (the cilium bent, ~140 cut cells), then
times ``_coupling`` ``--repeat`` times and ``_system`` ``--repeat`` times at that state and
reports the minimum and the median (the machine's speed varies; the minimum is the stable
figure). Run it on two versions of the code to compare them.

Usage: [.venv/bin/mpiexec -n 2] .venv/bin/python benchmarks/fsi_system_cost.py
           [--steps 12] [--repeat 10] [--json PATH]

JSON keys: ``ranks``, ``steps``, ``t``, ``cut_cells``, ``coupling_s`` and ``system_s``
({min, median}).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
import numpy as np
from mpi4py import MPI

from _default_scene import default_scene_after
from fsi_cutfem.io import write_json

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, repeat, comm):
    ts = []
    for _ in range(repeat):
        comm.barrier()
        t0 = time.perf_counter()
        out = fn()
        comm.barrier()
        ts.append(time.perf_counter() - t0)
        if isinstance(out, tuple) and hasattr(out[0], "destroy"):  # _system: free its matrices
            J, r, _, extra = out
            for m in [J, r, *extra]:
                m.destroy()
    return {"min": float(min(ts)), "median": float(np.median(ts))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.steps < 1 or a.repeat < 1:
        ap.error(f"--steps and --repeat must be positive, got {a.steps}, {a.repeat}")
    comm = MPI.COMM_WORLD
    f = default_scene_after(a.steps, comm, "fsi_system_cost_")[0].fsi
    out = {"ranks": comm.size, "steps": a.steps, "t": f.t,
           "cut_cells": comm.allreduce(int(f.fluid.ci.cut.volume.cells.size), MPI.SUM),
           "coupling_s": _timed(f._coupling, a.repeat, comm),
           "system_s": _timed(f._system, a.repeat, comm)}
    write_json(a.json or ROOT / "results" / f"fsi_system_cost_np{comm.size}.json", out)
    if comm.rank == 0:
        print(f"{out['cut_cells']} cut cells: _coupling {out['coupling_s']['min']:.4f} s, "
              f"_system {out['system_s']['min']:.4f} s (minimum of {a.repeat})")


if __name__ == "__main__":
    main()
