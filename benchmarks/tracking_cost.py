"""Cost of tracking versus the number of tracked points, on the mixing scene's fluid mesh.

Builds ``scenes/mixing_A1.toml`` (66k dofs, the two cilia cut into the 114 x 58 box mesh),
puts a smooth synthetic velocity of 1 m/s into two fluid states (the cost of a point evaluation
does not depend on the values; the speed is that of the mixing flow, so the points move as far
per step as there), and times one tracking step of dt_max = period / 100 (RK4 with the scene's 2 substeps = 8
velocity evaluations, each of two states) for particle sets of N = 1e2 ... 1e5 points
(ParticleSet.advance, with the inside-solid check against the current cilia) and for material
lines of N points (MaterialLine.advance without insertion). The cost per cycle is the cost per
step times the steps per cycle of a finished mixing run (the first of A1, C1, C3, ... in
``output/cilia_mixing``; else the scene's minimum, period / dt_max = 100), whose FSI wall time
per cycle is reported beside it.

Usage: ``.venv/bin/python benchmarks/tracking_cost.py [--json PATH]`` (serial, or with mpiexec:
the points are replicated, the evaluation is split by the owning rank).

JSON keys: ``dofs``, ``steps_per_cycle``, ``fsi_wall_time_per_cycle_s`` (None if no run),
``fsi_case``,
``particles`` / ``line``: lists of {n, step_s, per_point_us, per_cycle_s}, ``ranks``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np
from mpi4py import MPI

from fsi_cutfem.io import write_json
from fsi_cutfem.scenes.runner import Simulation
from fsi_cutfem.scenes.schema import load_scene
from fsi_cutfem.tracking import MaterialLine, ParticleSet, circle

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "results" / "tracking_cost.json"))
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    scene = load_scene(ROOT / "scenes" / "mixing_A1.toml")
    sim = Simulation(scene, out=ROOT / "output" / "tracking_cost", comm=comm, progress=False)
    tr = sim.tracking
    w = sim.fsi.fluid.w
    w.sub(0).interpolate(lambda x: np.stack([np.sin(np.pi * x[1]), -np.sin(np.pi * x[0] / 1.5)]))
    w.x.scatter_forward()
    w0 = w.x.array.copy()
    w1 = 1.1 * w0
    boundary = sim.fsi.fluid.ci.boundary
    sampler = tr.sampler
    box = ((0.0, 1.5), (0.0, 1.0))

    h = float(scene["time"]["dt_max"])  # one step of the mixing run (|u| ~ 1 m/s there too)

    def velocity(x, t):
        return sampler((w0, w1), (1.0 - t / h, t / h), x)

    period = sim.period
    steps = period / float(scene["time"]["dt_max"])
    fsi_cycle, fsi_case = None, None
    for case in ("A1", "C1", "C3", "C2", "B3", "B2"):  # the first finished mixing run
        summ = ROOT / "output" / "cilia_mixing" / case / "summary.json"
        if summ.exists():
            s = json.loads(summ.read_text())
            if s.get("status") == "finished":
                cycles = s["t_end_reached"] / s["period"]
                steps, fsi_cycle, fsi_case = s["steps"] / cycles, s["wall_time_s"] / cycles, case
                break
    rng = np.random.default_rng(0)
    res = {"particles": [], "line": []}
    for n in (100, 1000, 10000, 100000):
        pts = np.column_stack([0.6 + 0.3 * rng.random(n), 0.55 + 0.3 * rng.random(n)])
        ps = ParticleSet(pts, box, comm=comm)
        comm.barrier()
        t0 = time.perf_counter()
        ps.advance(velocity, 0.0, h, method="rk4", n_sub=2,
                   inside_solid=lambda x, t: boundary.contains(x))
        dt = comm.allreduce(time.perf_counter() - t0, MPI.MAX)
        res["particles"].append({"n": n, "step_s": dt, "per_point_us": 1e6 * dt / n,
                                 "per_cycle_s": dt * steps})
        line = MaterialLine(circle((0.75, 0.6), 0.1, n), closed=True)
        comm.barrier()
        t0 = time.perf_counter()
        line.advance(velocity, 0.0, h, method="rk4", n_sub=2, comm=comm)
        dt = comm.allreduce(time.perf_counter() - t0, MPI.MAX)
        res["line"].append({"n": n, "step_s": dt, "per_point_us": 1e6 * dt / n,
                            "per_cycle_s": dt * steps})
        if comm.rank == 0:
            print(n, res["particles"][-1]["step_s"], res["line"][-1]["step_s"], flush=True)
    data = {"dofs": sim.dofs, "steps_per_cycle": steps, "fsi_wall_time_per_cycle_s": fsi_cycle,
            "fsi_case": fsi_case,
            **res, "ranks": comm.size}
    write_json(a.json, data, comm)


if __name__ == "__main__":
    main()
