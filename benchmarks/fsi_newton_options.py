"""Newton options of the monolithic FSI: extrapolation predictor and chord (reused LU) on/off.

A cilium (L = 0.3, T_c = 0.05, G = 1e4) in a periodic 32 x 32 unit channel under a rotating force
(f0 = 4e3, omega = 3 Hz), 15 steps of 2e-3 s, for each of (predictor, chord) in
{(off, off), (on, off), (on, on)}. These are the measurements behind the defaults of
:class:`fsi_cutfem.solvers.monolithic.MonolithicFSI` (predictor on, chord off).

Usage: .venv/bin/python benchmarks/fsi_newton_options.py [--json PATH]

JSON keys: ``cases`` (list of {predictor, chord, wall_time_s, iterations, factorizations,
tip}), ``steps``, ``dt``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
import numpy as np
from mpi4py import MPI

from fsi_cutfem.solvers.monolithic import MonolithicFSI
from fsi_cutfem.geometry import BOTTOM, TOP, box_mesh, rounded_cilium
from fsi_cutfem.io import write_json
from fsi_cutfem.solid import SolidProblem

ROOT = Path(__file__).resolve().parents[1]
STEPS, DT = 15, 2e-3


def _zero(x):
    return np.zeros((2, x.shape[1]))


def run(predictor: bool, chord: bool) -> dict:
    sm = rounded_cilium(0.3, 0.05, base=(0.5, 0.0), h=0.025, comm=MPI.COMM_SELF)
    sp = SolidProblem(sm, G_I=1e4, force={"type": "rotating", "f0": 4e3, "omega": 3.0})
    msh, ft = box_mesh((0, 0), (1, 1), (32, 32))
    fsi = MonolithicFSI(msh, sp, 1.0, dt=DT, dirichlet=(ft, {BOTTOM: _zero, TOP: _zero}),
                        periodic=ft, pressure_point=((0.5, 1.0), 0.0), predictor=predictor,
                        chord=chord)
    t0 = time.perf_counter()
    its, fac = [], []
    for k in range(STEPS):
        rep = fsi.step((k + 1) * DT)
        its.append(rep.iterations)
        fac.append(rep.factorizations)
    return {"predictor": predictor, "chord": chord, "wall_time_s": time.perf_counter() - t0,
            "iterations": its, "factorizations": fac,
            "tip": fsi.tip_displacement([0.5, 0.29]).tolist()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "results" / "fsi_newton_options.json"))
    a = ap.parse_args(argv)
    cases = [run(p, c) for p, c in ((False, False), (True, False), (True, True))]
    write_json(a.json, {"cases": cases, "steps": STEPS, "dt": DT})
    if MPI.COMM_WORLD.rank == 0:
        for c in cases:
            print(c["predictor"], c["chord"], round(c["wall_time_s"], 2), sum(c["iterations"]),
                  sum(c["factorizations"]), c["tip"])


if __name__ == "__main__":
    main()
