"""Linear vs quadratic Newton predictor on the default cilium scene.

Runs ``scenes/default.toml`` for ``--steps`` steps (adaptive, as the main job) twice: with
the linear predictor (``predictor_order`` 1, the earlier default) and with the quadratic one
(2, the default of :class:`fsi_cutfem.solvers.monolithic.MonolithicFSI`), and records the
Newton iterations, factorisations, phase times and wall time of each, and how far the two
runs' tips and step sequences are apart (both stop at the same Newton tolerance, so they
should agree to about that tolerance).

Usage: [.venv/bin/mpiexec -n 2] .venv/bin/python benchmarks/predictor_order.py
           [--steps 30] [--quick] [--json PATH]

``--quick``: 8 steps (about a minute serial).

JSON keys: ``ranks``, ``steps``, ``cases`` (list of {order, iterations_per_step, wall_time_s,
phase_time_s, t_end, tip}), ``tip_rel_diff`` (|tip_1 - tip_2| / |tip_2|), ``same_t``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
import numpy as np
from mpi4py import MPI

from _default_scene import default_scene_after
from fsi_cutfem.io import write_json
from fsi_cutfem.io.timeseries import read_timeseries

ROOT = Path(__file__).resolve().parents[1]


def run(order: int, steps: int, comm) -> dict:
    _, out, s = default_scene_after(steps, comm, f"predictor{order}_",
                                    lambda sim: setattr(sim.fsi, "predictor_order", order))
    ts = read_timeseries(out / "timeseries.csv")
    return {"order": order, "iterations_per_step": float(np.mean(ts["newton"][1:])),
            "wall_time_s": s["wall_time_s"], "phase_time_s": s["phase_time_s"],
            "t_end": float(ts["t"][-1]), "tip": [float(ts["tip_x"][-1]), float(ts["tip_y"][-1])],
            "t": ts["t"].tolist()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="8 steps")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.quick:
        a.steps = 8
    if a.steps < 3:  # the quadratic start needs three time levels
        ap.error(f"--steps must be at least 3, got {a.steps}")
    comm = MPI.COMM_WORLD
    cases = [run(order, a.steps, comm) for order in (1, 2)]
    tip = [np.array(c["tip"]) for c in cases]
    same_t = cases[0]["t"] == cases[1]["t"]
    for c in cases:
        del c["t"]
    out = {"ranks": comm.size, "steps": a.steps, "cases": cases, "same_t": same_t,
           "tip_rel_diff": float(np.linalg.norm(tip[0] - tip[1]) / np.linalg.norm(tip[1]))}
    write_json(a.json or ROOT / "results" / f"predictor_order_np{comm.size}.json", out)
    if comm.rank == 0:
        for c in cases:
            print(f"order {c['order']}: {c['iterations_per_step']:.2f} Newton iterations per "
                  f"step, {c['wall_time_s']:.1f} s")
        print(f"same steps: {same_t}; tips differ by {out['tip_rel_diff']:.1e} relative")


if __name__ == "__main__":
    main()
