"""MUMPS fill-reducing orderings on the default cilium scene's monolithic Newton matrix.

Runs the default scene (``scenes/default.toml``) for ``--steps`` steps (the cilium is bent
and cut cells are present), assembles the monolithic Jacobian (u, p | d, p_s) of the next
Newton iteration, and times analysis + factorisation (``DirectSolver`` set-up) and one solve
for each ICNTL(7) ordering, ``--repeat`` times each (the minimum is reported, the machine
has 2 cores). The residual |A x - b| / |b| of every solve is recorded.

Usage: [.venv/bin/mpiexec -n 2] .venv/bin/python benchmarks/mumps_ordering.py
           [--steps 20] [--repeat 3] [--json PATH]

JSON keys: ``ranks``, ``dofs``, ``nonzeros``, ``t``, ``cases`` (list of {ordering,
factor_s, solve_s, residual_rel}), ``fastest``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
from mpi4py import MPI

from _default_scene import default_scene_after
from fsi_cutfem.io import write_json
from fsi_cutfem.linalg import DirectSolver

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    jpath = a.json or str(ROOT / "results" / f"mumps_ordering_np{comm.size}.json")
    sim = default_scene_after(a.steps, comm, "mumps_ordering_")[0]
    J, r, _, extra = sim.fsi._system()
    b = J.createVecLeft()
    b.setArray(r.getArray(readonly=True))
    cases = []
    for name in ("amf", "amd", "pord", "scotch", "metis", "auto"):
        fac, sol, res = [], [], []
        for _ in range(a.repeat):
            tim = {}
            lu = DirectSolver(J, "mumps", tim, ordering=name)
            x = J.createVecRight()
            lu.solve(b, x)
            ax = J.createVecLeft()
            J.mult(x, ax)
            ax.axpy(-1.0, b)
            res.append(ax.norm() / b.norm())
            fac.append(tim["factor"])
            sol.append(lu.timings["solve"])
            for v in (x, ax):
                v.destroy()
            lu.destroy()
        cases.append({"ordering": name, "factor_s": min(fac), "solve_s": min(sol),
                      "residual_rel": max(res)})
        if comm.rank == 0:
            print(f"{name:7s} factor {min(fac):.3f} s  solve {min(sol):.4f} s  "
                  f"residual {max(res):.1e}", flush=True)
    info = J.getInfo()
    out = {"ranks": comm.size, "dofs": J.getSize()[0], "nonzeros": int(info["nz_used"]),
           "t": sim.fsi.t, "steps": a.steps, "repeat": a.repeat, "cases": cases,
           "fastest": min(cases, key=lambda c: c["factor_s"])["ordering"]}
    write_json(jpath, out)
    for m in [J, r, b, *extra]:
        m.destroy()


if __name__ == "__main__":
    main()
