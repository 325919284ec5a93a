"""Mixing by two cilia in a closed box: thesis tables 5.1-5.3 (section 5.2, figures 5.11-5.13).

Domain: box 1.5 H x H (H = 1 m), no-slip walls. Two neo-Hookean cilia of length L = 0.5 H
clamped to the floor 0.5 H apart, both driven by the rotating force of eq. 5.2 (f0 = 8e3
N m^-3). The left cilium has modulus 2.5 f0 L and thickness 0.04 L; the right one differs in
modulus (table 5.1, A1-A4) or thickness (tables 5.2 and 5.3, B and C, at R4 = 3e-4 and 1e-3;
R4 = omega eta / G of the left cilium). A blob of radius 0.2 L centred at (0.75 H, 0.6 H) is
tracked as a material line (its points are advected with the velocity interpolated linearly
in time between the steps, and refined as the line stretches); the mixing measure is the
stretch l / l0 (section 2.5).

Discretisation: as every scene (cut-cell Taylor-Hood fluid, P2/P1 solid, monolithic Newton,
adaptive steps), one scene file per case: ``scenes/mixing_<case>.toml``. A1 is also B1.

Questions answered (thesis section 5.2.2): does a larger thickness difference give a larger
stretch (B1 < B2 < B3, C1 < C2 < C3), and is the stretch lower at R4 = 1e-3 (C) than at
3e-4 (B)? Both are read from the stretch at the end of the runs (two cycles at each R4).

Usage:
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/cilia_mixing.py [--cases A1,B3,...]
        [--quick] [--json PATH] [--out DIR]

Finished cases (same scene, status finished) are reused, so the study can be run in pieces.
``--quick`` runs each case for 2 % of a cycle (a smoke test, under 2 minutes per case).

JSON keys: ``cases`` ({case: {table, right_modulus_f0L, right_thickness_L, R4, status,
stretch_final, stretch_max, points_final, exponential_fit, steps, wall_time_s,
wall_time_per_cycle_s, tracking_time_s, dofs, ranks (of that case's run: wall times on
different rank counts do not compare), cycles_run, max_points_in_solid}}),
``trends`` ({"thickness_R4_3e-4": bool or None (A1 < B2 < B3), "thickness_R4_1e-3": ...
(C1 < C2 < C3), "lower_at_1e-3": ... (C_i < B_i, B1 = A1), and the pairs "B3_gt_A1",
"C3_gt_C1", "C1_lt_A1", "C3_lt_B3"}: None while a case is missing), ``not_finished``
({case: {status, t_reached, stretch_at_stop}} of runs that failed or were interrupted; their
curves are drawn up to the stop), ``missing`` (cases not finished), ``wall_time_s``.
Plots: ``stretch_table_5_1.png``, ``..._5_2.png``, ``..._5_3.png`` beside the JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
from mpi4py import MPI

from fsi_cutfem.io import plot_stretch, read_timeseries, write_json
from fsi_cutfem.scenes.runner import Simulation, stored_run
from fsi_cutfem.scenes.schema import load_scene

ROOT = Path(__file__).resolve().parents[1]

#: case -> (thesis table, right modulus [f0 L], right thickness [L], R4)
CASES = {
    "A1": ("5.1", 2.5, 0.04, 3e-4), "A2": ("5.1", 25.0, 0.04, 3e-4),
    "A3": ("5.1", 250.0, 0.04, 3e-4), "A4": ("5.1", 2500.0, 0.04, 3e-4),
    "B2": ("5.2", 2.5, 0.06, 3e-4), "B3": ("5.2", 2.5, 0.08, 3e-4),
    "C1": ("5.3", 2.5, 0.04, 1e-3), "C2": ("5.3", 2.5, 0.06, 1e-3),
    "C3": ("5.3", 2.5, 0.08, 1e-3),
}
#: the cases of each table's figure (B1 = A1)
TABLES = {"5.1": ["A1", "A2", "A3", "A4"], "5.2": ["A1", "B2", "B3"],
          "5.3": ["C1", "C2", "C3", "A1"]}
ORDER = ["A1", "C1", "C3", "B3", "C2", "B2", "A2", "A3", "A4"]  # trend questions, cheap first


_KEYS = ("domain", "mesh", "fluid", "cilium", "actuation", "time", "tracking")


def run_case(case: str, out: Path, quick: bool, comm) -> dict:
    overrides = ["time.cycles=0.02"] if quick else []
    scene = load_scene(ROOT / "scenes" / f"mixing_{case}.toml", overrides)
    folder = out / case
    state, summ, resumable = stored_run(folder, scene, _KEYS, comm=comm)
    if state != "finished":
        # an interrupted or failed run of the same scene continues from its checkpoint
        resume = state in ("stopped", "failed") and resumable
        if comm.rank == 0:
            print(f"[cilia_mixing] {'resuming' if resume else 'running'} {case} -> {folder}",
                  flush=True)
        summ = Simulation(scene, out=folder, comm=comm, progress=comm.rank == 0).run(
            resume=resume, overwrite=not resume)
    elif comm.rank == 0:
        print(f"[cilia_mixing] {case}: reusing the finished run in {folder}", flush=True)
    return summ


def _entry(case: str, summ: dict) -> dict:
    table, m2, t2, R4 = CASES[case]
    tr = summ.get("tracking") or {}
    per = summ.get("period")
    t_end = summ.get("t_end_reached")
    cyc = (t_end / per) if per else None
    return {"table": table, "right_modulus_f0L": m2, "right_thickness_L": t2, "R4": R4,
            "status": summ.get("status"), "stretch_final": tr.get("stretch_final"),
            "stretch_max": tr.get("stretch_max"), "points_final": tr.get("points_final"),
            "exponential_fit": tr.get("exponential_fit"),
            "max_points_in_solid": tr.get("max_points_in_solid"),
            "steps": summ.get("steps"), "wall_time_s": summ.get("wall_time_s"),
            "wall_time_per_cycle_s": (summ["wall_time_s"] / cyc) if cyc else None,
            "tracking_time_s": tr.get("time_s"), "dofs": summ.get("dofs"),
            "ranks": summ.get("ranks"), "cycles_run": cyc}


def _increasing(vals):
    if any(v is None for v in vals):
        return None
    return bool(all(b > a for a, b in zip(vals, vals[1:])))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(ORDER),
                    help="comma-separated cases to run (default all); 'none' only collects")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    quick = a.quick
    out = Path(a.out or (ROOT / "output" / ("cilia_mixing_quick" if quick else "cilia_mixing")))
    js = Path(a.json or (ROOT / "results" / ("cilia_mixing_quick.json" if quick
                                             else "cilia_mixing.json")))
    wanted = [c.strip() for c in a.cases.split(",") if c.strip() and c.strip() != "none"]
    bad = [c for c in wanted if c not in CASES]
    if bad:
        raise SystemExit(f"unknown cases {bad}; choose from {list(CASES)}")
    t0 = time.perf_counter()
    for case in wanted:
        try:
            run_case(case, out, quick, comm)
        except Exception as e:  # keep going: the other cases are independent
            if comm.rank == 0:
                print(f"[cilia_mixing] {case} failed: {type(e).__name__}: {e}", flush=True)
    # collect every finished case (also from earlier invocations)
    res, series = {}, {}
    failed = {}
    for case in CASES:
        overrides = ["time.cycles=0.02"] if quick else []
        scene = load_scene(ROOT / "scenes" / f"mixing_{case}.toml", overrides)
        state, summ, _ = stored_run(out / case, scene, _KEYS)
        if state in ("failed", "stopped"):  # report how far it got (kept results)
            if summ is not None:
                failed[case] = {"status": summ.get("status"),
                                "t_reached": summ.get("t_end_reached"),
                                "stretch_at_stop": (summ.get("tracking") or {}).get(
                                    "stretch_final")}
            summ = None
        if summ is not None:
            res[case] = _entry(case, summ)
        if (summ is not None or case in failed) and comm.rank == 0:
            ts = read_timeseries(out / case / "timeseries.csv")
            series[case] = (ts["t"], ts["line_stretch"])
    fin = {c: (res[c]["stretch_final"] if c in res else None) for c in CASES}

    def greater(a, b):  # stretch of case a > stretch of case b (None while one is missing)
        return None if fin[a] is None or fin[b] is None else bool(fin[a] > fin[b])

    trends = {
        # pairwise, available before the whole table is: thickness 2 T vs T, 1e-3 vs 3e-4
        "B3_gt_A1": greater("B3", "A1"), "C3_gt_C1": greater("C3", "C1"),
        "C1_lt_A1": greater("A1", "C1"), "C3_lt_B3": greater("B3", "C3"),
        "thickness_R4_3e-4": _increasing([fin["A1"], fin["B2"], fin["B3"]]),
        "thickness_R4_1e-3": _increasing([fin["C1"], fin["C2"], fin["C3"]]),
        "lower_at_1e-3": (None if any(fin[c] is None for c in ("A1", "B2", "B3", "C1", "C2", "C3"))
                          else bool(all(fin[c] < fin[b] for c, b in
                                        (("C1", "A1"), ("C2", "B2"), ("C3", "B3"))))),
    }
    data = {"cases": res, "trends": trends, "not_finished": failed,
            "missing": [c for c in CASES if c not in res],
            "quick": quick, "wall_time_s": time.perf_counter() - t0}
    write_json(js, data, comm)
    if comm.rank == 0:
        for table, cases in TABLES.items():
            curves = {}
            for c in cases:
                if c in series:
                    _, m2, t2, R4 = CASES[c]
                    lab = "B1 = A1" if (c == "A1" and table == "5.2") else c
                    if c in failed:
                        lab += f" (stopped at t = {failed[c]['t_reached']:.3g} s)"
                    curves[f"{lab}: G2 = {m2:g} f0L, T2 = {t2:g} L, R4 = {R4:g}"] = series[c]
            if curves:
                plot_stretch(curves, js.parent / f"{js.stem}_table_{table.replace('.', '_')}.png")
        print(json.dumps({"trends": trends, "stretch_final": fin}, indent=1))
    return data


if __name__ == "__main__":
    main()
