"""Error and cost of replaying a stored cycle instead of re-solving (issue: cyclic reuse).

A small closed-box scene with two cilia (L = 0.3 m, T = 0.05 m; G = 1e4 and 1e5 Pa) under the
rotating force (f0 = 4e3 N m^-3, omega = 10 Hz, period T = 0.1 s; t3 = eta / G = 1e-4 s << T,
so the beat becomes periodic after a start-up cycle) on a 48 x 32 mesh, with a blob and a
block of 400 tracers of two species, is solved for 4 cycles, storing every step from T on.
Then the tracking is replayed from the frame at t = kT through the stored cycle [jT, (j+1)T]
and compared with the solved tracking at the same times:

* ``replay_cycle2_from_2T``: cycle 2 replayed twice (to 3T and 4T);
* ``replay_cycle3_from_3T``: cycle 3 replayed once (to 4T);
* ``replay_cycle2_from_T``: cycle 2 replayed from T to 2T: the solved cycle itself, which must
  reproduce the run to round-off (the control).

Errors: relative stretch difference |lambda_replay / lambda_solved - 1| and the same relative
to the stretch gained since the replay's start, particle position
difference (max and mean over the 400 tracers, m), and the flow's non-periodicity, the
relative change of the fluid state over one cycle ||w(t + T) - w(t)|| / ||w(t)|| at t = T, 2T,
3T (the source of the replay error). Cost: wall time per cycle solved versus replayed.

Usage: ``.venv/bin/mpiexec -n 2 .venv/bin/python benchmarks/replay_error.py [--json PATH]``
(default ``results/replay_error.json``; about 5 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np
from mpi4py import MPI

from fsi_cutfem.io import read_timeseries, write_json
from fsi_cutfem.scenes.replay import StoredHistory, replay
from fsi_cutfem.scenes.runner import Simulation
from fsi_cutfem.scenes.schema import load_scene

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.1
SCENE = {
    "scene": {"name": "replay_error"},
    "domain": {"kind": "box", "width": 1.5, "height": 1.0},
    "mesh": {"n": [48, 32]},
    "fluid": {"viscosity": 1.0},
    "cilium": [{"x": 0.5, "length": 0.3, "thickness": 0.05, "modulus": 1e4, "cells_across": 2},
               {"x": 1.0, "length": 0.3, "thickness": 0.05, "modulus": 1e5, "cells_across": 2}],
    "actuation": {"type": "rotating", "f0": 4e3, "omega": 1 / PERIOD},
    "time": {"cycles": 4, "dt": 1e-3, "adaptive": True, "tolerance": 0.5,
             "dt_max": PERIOD / 40},
    "output": {"field_interval": PERIOD / 10, "checkpoint_interval": PERIOD, "plots": False},
    "metrics": {"sections": [0.75]},
    "tracking": {"blob": [0.75, 0.6, 0.1], "points": 128, "particles": [0.6, 0.9, 0.5, 0.7],
                 "particles_n": [20, 20], "store_velocity_from": PERIOD},
}


def _frame_at(run: Path, t: float):
    for f in sorted((run / "frames").glob("tracking_*.npz")):
        d = np.load(f)
        if abs(float(d["t"]) - t) < 1e-9 * PERIOD:
            return d
    raise KeyError(t)


def _stretch_at(run_ts, t):
    i = int(np.argmin(np.abs(run_ts["t"] - t)))
    return float(run_ts["line_stretch"][i])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "results" / "replay_error.json"))
    ap.add_argument("--out", default=str(ROOT / "output" / "replay_error"))
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    run = Path(a.out) / "run"
    t0 = time.perf_counter()
    s = Simulation(load_scene(SCENE), out=run, comm=comm, progress=False).run(overwrite=True)
    solve_wall = time.perf_counter() - t0
    ts = read_timeseries(run / "timeseries.csv") if comm.rank == 0 else None
    # non-periodicity of the flow: relative change of the fluid state over one cycle
    hist = StoredHistory(run, comm)
    nonper = {}
    for k in (1, 2, 3):
        try:
            i, j = hist.index(k * PERIOD, 1e-9), hist.index((k + 1) * PERIOD, 1e-9)
        except ValueError:
            continue
        (wi, _), (wj, _) = hist.state(i), hist.state(j)
        num = comm.allreduce(float(np.sum((wj - wi) ** 2)), MPI.SUM)
        den = comm.allreduce(float(np.sum(wi ** 2)), MPI.SUM)
        nonper[f"{k}T_to_{k + 1}T"] = float(np.sqrt(num / den))
    cases = {"replay_cycle2_from_T": (PERIOD, PERIOD, 1),
             "replay_cycle2_from_2T": (PERIOD, 2 * PERIOD, 2),
             "replay_cycle3_from_3T": (2 * PERIOD, 3 * PERIOD, 1)}
    res = {}
    for name, (A, start, ncyc) in cases.items():
        out = Path(a.out) / name
        r = replay(run, ncyc, cycle_start=A, start_time=start, out=out, comm=comm)
        entry = {"cycle_start": A, "start_time": start, "cycles": ncyc,
                 "wall_time_per_cycle_s": r["wall_time_s"] / ncyc}
        if comm.rank == 0:
            rts = read_timeseries(out / "replay.csv")
            errs = []
            for k in range(1, ncyc + 1):
                t = start + k * PERIOD
                solved = _frame_at(run, t)
                i = int(np.argmin(np.abs(rts["t"] - t)))
                # the replay's particles at t: only the final file holds points; compare the
                # stretch at every cycle end and the points at the end
                lam_r, lam_s = float(rts["line_stretch"][i]), _stretch_at(ts, t)
                lam_0 = _stretch_at(ts, start)  # the stretch where the replay starts
                e = {"t": t, "stretch_solved": lam_s, "stretch_replayed": lam_r,
                     "stretch_rel_error": abs(lam_r / lam_s - 1.0),
                     # the stretch gained since the start, replayed vs solved
                     "stretch_increment_rel_error": abs(lam_r - lam_s) / max(abs(lam_s - lam_0),
                                                                           1e-300)}
                if k == ncyc:
                    fin = np.load(out / "tracking_final.npz")
                    dp = np.linalg.norm(fin["particles"] - solved["particles"], axis=1)
                    e.update(particles_max_error_m=float(dp.max()),
                             particles_mean_error_m=float(dp.mean()))
                errs.append(e)
            entry["errors"] = errs
        res[name] = entry
    data = {"scene": SCENE, "solved": {"wall_time_s": solve_wall, "steps": s["steps"],
                                       "wall_time_per_cycle_s": solve_wall / 4,
                                       "tracking_time_s": s["tracking"]["time_s"]},
            "nonperiodicity": nonper, "replays": res, "ranks": comm.size}
    if comm.rank == 0:
        print(json.dumps({"nonperiodicity": nonper,
                          "replays": {k: v.get("errors") for k, v in res.items()}}, indent=1))
    write_json(a.json, data, comm)


if __name__ == "__main__":
    main()
