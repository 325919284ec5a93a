"""Peak memory and Newton-iteration cost of scene runs versus their size: the data behind the
scene size guard (:func:`fsi_cutfem.scenes.schema.size_estimate`).

Runs ``scenes/default.toml`` (no plots, no fields but u) for ``--steps`` steps with several
fluid meshes ``mesh.n`` (the band grading of the default scene kept) and solid resolutions
``cilium.0.cells_across``, each case in its own ``fsi-cutfem run`` process (so that each peak
resident set size, ``timeseries.csv`` column ``rss_mb``, belongs to one case), serially and
with ``--ranks 2`` on 2 ranks. The monolithic MUMPS factorisation dominates the memory; its
fill grows like N log N in 2D (nested-dissection-like orderings), so the fit is

    peak [MB] = ranks * base_mb + c_mb * (1 + rank_factor * (ranks - 1)) * N * log2(N)
                + point_mb * tracked points,                 N = the system's dofs,

with ``base_mb`` the smallest case's resident size after set-up (before the first
factorisation), ``c_mb`` the largest (peak - base_mb) / (N log2 N) over the serial cases and
``rank_factor`` the largest excess of a parallel case over the serial one of the same scene,
per extra rank: an upper fit, not a least-squares one, so that the guard errs on the side of
refusing. On 2 ranks the ``rss_mb`` column is the larger rank's peak; ``ranks x`` that is
used (an upper bound of the sum). The cost of one Newton iteration (cut + assemble + factor + solve, per iteration of the
run, serial) is fitted as ``s_per_iteration = t0 * (N / 1e5)^alpha`` (least squares in log-log)
for the long-run warning; it is a machine- and load-dependent figure (the fit is only used
to warn about runs of many hours).

Usage: .venv/bin/python benchmarks/memory_model.py [--steps 2] [--quick] [--cases 0,3]
           [--json PATH]

``--quick``: the two smallest cases (about a minute). ``--cases``: run only these entries of
``CASES`` and merge them into the existing JSON (replacing the same cases), then fit again;
``--refit``: run nothing, fit the JSON's cases again.
The tracking case (1e6 particles on the default mesh) gives the memory per tracked point:
its peak minus the default case's, over the points (``fit.point_mb``).

JSON keys: ``cases`` (list of {sets, ranks, dofs, fluid_dofs, solid_dofs, fluid_cells,
solid_cells, rss_setup_mb, rss_peak_mb, newton_iterations, s_per_iteration, estimate}),
``fit`` ({base_mb, c_mb, rank_factor, point_mb, model, alpha, t0_s}), ``ratios`` (measured peak / estimate with the
constants in ``fsi_cutfem.scenes.schema``, per case: >= 1 would mean the estimate is not an
upper bound).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

#: (overrides, ranks)
CASES = [
    ([], 1),
    (["mesh.n=[152,116]"], 1),
    (["cilium.0.cells_across=12"], 1),
    (["mesh.n=[228,174]"], 1),
    (["mesh.n=[304,232]"], 1),
    (["mesh.n=[228,174]"], 2),
    # 1e6 tracer particles (left of the cilium) on the default mesh: the memory per point
    (["tracking.particles=[0.05,0.4,0.55,0.95]", "tracking.particles_n=[1000,1000]"], 1),
]


def run_case(sets: list[str], ranks: int, steps: int) -> dict:
    from fsi_cutfem.io.timeseries import read_timeseries
    from fsi_cutfem.scenes.schema import load_scene, size_estimate
    with tempfile.TemporaryDirectory(prefix="memory_model_") as tmp:
        out = Path(tmp) / "run"
        allsets = sets + ["output.plots=false", "output.fields=['u']"]
        cmd = [str(BIN / "fsi-cutfem"), "run", str(ROOT / "scenes" / "default.toml"),
               "--out", str(out), "--stop-after", str(steps)]
        for s in allsets:
            cmd += ["--set", s]
        if ranks > 1:
            cmd = [str(BIN / "mpiexec"), "-n", str(ranks)] + cmd
        env = dict(os.environ, OMP_NUM_THREADS="1")
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if r.returncode not in (0, 130):
            raise RuntimeError(f"{cmd} failed ({r.returncode}):\n{r.stderr[-3000:]}")
        ts = read_timeseries(out / "timeseries.csv")
        s = json.loads((out / "summary.json").read_text())
        it = int(np.sum(ts["newton"][1:]))
        cost = sum(float(np.sum(ts[f"t_{p}"])) for p in ("cut", "assemble", "factor", "solve"))
        sc = load_scene(ROOT / "scenes" / "default.toml", allsets)
        est = size_estimate(sc, ranks=ranks)
        return {"sets": sets, "ranks": ranks, "dofs": s["dofs"],
                "fluid_dofs": s["dofs_detail"]["fluid"], "solid_dofs": s["dofs_detail"]["solid"],
                "fluid_cells": est["fluid_cells"], "solid_cells_estimate": est["solid_cells"],
                "rss_setup_mb": float(ts["rss_mb"][0]), "rss_peak_mb": float(np.max(ts["rss_mb"])),
                "newton_iterations": it, "s_per_iteration": cost / max(it, 1),
                "estimate": est}


def _points(c: dict) -> int:
    return c["estimate"]["tracking_points"]


def fit(cases: list[dict]) -> dict:
    plain = [c for c in cases if not _points(c)]
    base = min(c["rss_setup_mb"] for c in plain)

    def per_nlogn(c):
        return (c["ranks"] * (c["rss_peak_mb"] - base)) / (c["dofs"] * math.log2(c["dofs"]))
    serial = {tuple(c["sets"]): per_nlogn(c) for c in plain if c["ranks"] == 1}
    c_mb = max(serial.values())
    # several ranks hold more in total (MUMPS' distributed factors and buffers): the factor
    # over the serial run of the same case, per extra rank
    rank_factor = max([(per_nlogn(c) / serial[tuple(c["sets"])] - 1) / (c["ranks"] - 1)
                       for c in plain if c["ranks"] > 1 and tuple(c["sets"]) in serial]
                      or [0.0])
    ref = {c["dofs"]: c["rss_peak_mb"] for c in plain if c["ranks"] == 1}
    point_mb = max([(c["rss_peak_mb"] - ref[c["dofs"]]) / _points(c)
                    for c in cases if _points(c) and c["dofs"] in ref] or [0.0])
    ser = [c for c in plain if c["ranks"] == 1]
    x = np.log([c["dofs"] / 1e5 for c in ser])
    y = np.log([c["s_per_iteration"] for c in ser])
    alpha, lt0 = np.polyfit(x, y, 1) if len(ser) > 1 else (1.0, y[0] - x[0])
    return {"base_mb": base, "c_mb": c_mb, "rank_factor": rank_factor, "point_mb": point_mb,
            "alpha": float(alpha), "t0_s": float(math.exp(lt0)),
            "model": "peak_mb = ranks * base_mb + c_mb * (1 + rank_factor * (ranks - 1)) * N * "
                     "log2(N) + point_mb * points; "
                     "s_per_iteration = t0_s * (N / 1e5)^alpha (serial)"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", default=None, help="indices into CASES, e.g. 0,6 (merged)")
    ap.add_argument("--refit", action="store_true",
                    help="run nothing: fit the stored cases again and compare them with "
                         "today's estimate (after the schema's constants changed)")
    ap.add_argument("--json", default=str(ROOT / "results" / "memory_model.json"))
    a = ap.parse_args(argv)
    cases = CASES[:2] if a.quick else CASES
    old = []
    if a.refit:
        cases, old = [], json.loads(Path(a.json).read_text())["cases"]
    elif a.cases:
        cases = [CASES[int(i)] for i in a.cases.split(",")]
        if Path(a.json).exists():
            old = json.loads(Path(a.json).read_text())["cases"]
    res = []
    for sets, ranks in cases:
        c = run_case(sets, ranks, a.steps)
        print(f"{sets} on {ranks} rank(s): {c['dofs']} dofs, setup {c['rss_setup_mb']:.0f} MB, "
              f"peak {c['rss_peak_mb']:.0f} MB, {c['s_per_iteration']:.3f} s per iteration, "
              f"estimate {c['estimate']['memory_mb']:.0f} MB", flush=True)
        res.append(c)
    new = {(tuple(c["sets"]), c["ranks"]) for c in res}
    res = [c for c in old if (tuple(c["sets"]), c["ranks"]) not in new] + res
    f = fit(res)
    from fsi_cutfem.scenes.schema import load_scene, size_estimate
    for c in res:  # the estimate with today's constants (the fit may have been applied since)
        sc = load_scene(ROOT / "scenes" / "default.toml", c["sets"])
        c["estimate"] = size_estimate(sc, ranks=c["ranks"])
    ratios = [c["ranks"] * c["rss_peak_mb"] / c["estimate"]["memory_mb"] for c in res]
    doc = {"steps": a.steps, "cases": res, "fit": f, "ratios": ratios,
           "note": "measured on a 2-core machine shared with other runs: the memory figures do "
                   "not depend on the load, the iteration times do"}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(f, indent=2))
    print(f"peak / estimate: {', '.join(f'{r:.2f}' for r in ratios)}; wrote {a.json}")


if __name__ == "__main__":
    main()
