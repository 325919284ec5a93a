"""How far off the progress ETA is along a finished run: the former estimate (elapsed time
extrapolated linearly in simulated time) against :class:`fsi_cutfem.io.progress.EtaEstimator`
(the cost model of ``fsi-cutfem info`` blended with the measurement), both replayed over the
run's ``timeseries.csv``.

The elapsed time after step k is the sum of the steps' wall times (column ``wall``: the
accepted attempt of each step; rejected attempts and frame output are left out, so it is a
little less than the live elapsed time), and the true remaining time is the sum over the steps
after k.

Run:  PYTHONPATH=$PWD .venv/bin/python benchmarks/eta_accuracy.py RUN_DIR [--run "how"]
      (RUN_DIR: a finished run, e.g. ``fsi-cutfem run scenes/default.toml --out RUN_DIR``)
Writes results/eta_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _default_scene import ROOT  # noqa: E402

from mpi4py import MPI  # noqa: E402

from fsi_cutfem.io import read_timeseries, write_json  # noqa: E402
from fsi_cutfem.io.progress import EtaEstimator, model_step  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--run", help="the command that made the run (recorded in the JSON)")
    a = ap.parse_args()
    run = Path(a.run_dir)
    scene = json.loads((run / "scene.json").read_text())
    summ = json.loads((run / "summary.json").read_text())
    if summ["status"] != "finished":
        raise SystemExit(f"{run} is not a finished run (status {summ['status']!r})")
    ts = read_timeseries(run / "timeseries.csv")
    t, newton, wall = ts["t"][1:], ts["newton"][1:], ts["wall"][1:]  # row 0: the initial state
    el = np.cumsum(wall)
    t_end = float(scene["time"]["end"])
    n = t.size
    est = EtaEstimator(0.0, t_end, model_step(scene["time"]))
    rows = []
    marks = sorted({0, 4, 9, n // 10, n // 4, n // 2, (3 * n) // 4} - {n - 1})
    for k in range(n):
        est.update(t[k], int(newton[k]), el[k])
        if k in marks:
            true = el[-1] - el[k]
            old = el[k] * (t_end - t[k]) / t[k]
            new = est.eta()
            rows.append({"step": k + 1, "t_s": float(t[k]), "elapsed_s": float(el[k]),
                         "true_remaining_s": float(true), "eta_before_s": float(old),
                         "eta_now_s": float(new), "before_over_true": float(old / true),
                         "now_over_true": float(new / true)})
    data = {"command": f"PYTHONPATH=$PWD .venv/bin/python benchmarks/eta_accuracy.py {run}",
            "run": a.run,
            "scene": scene["scene"]["name"], "steps": n, "ranks": summ.get("ranks"),
            "total_step_wall_s": float(el[-1]), "wall_time_s": summ.get("wall_time_s"),
            "newton_iterations_mean": float(np.mean(newton)),
            "note": "elapsed = cumulative step wall times (accepted attempts); ETA before = "
                    "elapsed x remaining / done simulated time; now = EtaEstimator",
            "at_steps": rows}
    write_json(ROOT / "results" / "eta_accuracy.json", data, MPI.COMM_SELF)
    for r in rows:
        print(f"step {r['step']:4d}  t = {r['t_s']:.4g} s  true {r['true_remaining_s']:7.0f} s  "
              f"before {r['eta_before_s']:8.0f} s ({r['before_over_true']:5.2f}x)  "
              f"now {r['eta_now_s']:7.0f} s ({r['now_over_true']:4.2f}x)")


if __name__ == "__main__":
    main()
