"""Accuracy versus cost of the net flow per cycle q (thesis section 5.1.2): meshes x step tolerances.

The rotating-force cilium of ``scenes/default.toml`` is run for a given R4 on two fluid meshes
(cell size T_c / 1.5, the default scene's, and T_c / 2 wherever the cilium can reach; T_c /
1.2 is refused: cells with fluid on both sides of the thin cilium) and two step tolerances
(largest solid displacement per step 0.75 T_c, the default, and 0.5 T_c), one at a time:
(T/1.5, 0.75), (T/1.5, 0.5), (T/2, 0.75). For each run the flow per cycle of the last
complete cycle, the number of steps, Newton iterations, dofs and wall time are recorded, and
the relative change of q between the two finest settings of each is reported (target <= 5 %).

Usage:
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/cilium_resolution.py [--R4 3e-4] [--cycles 2]
        [--cases T/1.5:0.75,T/2:0.75 | none] [--quick] [--json PATH] [--out DIR]

``--quick``: R4 = 1e-2 (period 0.01 s, small motion), one cycle, (T/1.5, 1.0) only.
A case folder that already holds a finished run of the same scene (up to output settings) is
reused, not re-run (e.g. link the default scene's run as ``DIR/mesh76x58_tol0.75``), so the
cases can be run separately (``--cases``) and collected by a last call.

JSON keys: ``R4``, ``cycles``, ``runs`` (list of {mesh, n, band_y, tolerance, dofs, steps,
newton_mean, wall_time_s, ranks, q_per_cycle, q_last, status, phase_time_s}),
``q_change_finest`` ({"time_step_0.75_vs_0.5": |q(T/1.5, 0.5) - q(T/1.5, 0.75)| / |q(T/1.5,
0.5)|, "mesh_T/1.5_vs_T/2": the same between the meshes at 0.75}), ``ranks``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import fsi_cutfem  # noqa: F401
from mpi4py import MPI

from fsi_cutfem.io import write_json
from fsi_cutfem.scenes.runner import Simulation, stored_run
from fsi_cutfem.scenes.schema import load_scene

ROOT = Path(__file__).resolve().parents[1]

# (name, n, band_y): hx = 1/nx, hy in the band = (0.65 r + 0.35) / (r ny)
MESHES = {"T/1.5": ([76, 58], [0.0, 0.6, 3.0]),   # h = 0.0132 = T/1.5 (the default scene)
          "T/2": ([100, 77], [0.0, 0.6, 3.0])}    # h = 0.0100 = T/2
CASES = [("T/1.5", 0.75), ("T/1.5", 0.5), ("T/2", 0.75)]


#: a stored run counts if these scene sections equal the case's (outputs may differ: lets the
#: study reuse e.g. the default run)
_KEYS = ("domain", "mesh", "fluid", "cilium", "actuation", "time")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--R4", type=float, default=3e-4)
    ap.add_argument("--cycles", type=float, default=2.0)
    ap.add_argument("--cases", default=None, help="MESH:TOL,... (default all)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(ROOT / "results" / "cilium_resolution.json"))
    ap.add_argument("--out", default="output/cilium_resolution")
    a = ap.parse_args(argv)
    R4, cycles = (1e-2, 1.0) if a.quick else (a.R4, a.cycles)
    cases = [("T/1.5", 1.0)] if a.quick else CASES
    if a.cases:  # "none": collect finished runs only
        want = []
        for c in a.cases.split(","):
            c = c.strip()
            if c and c != "none":
                try:
                    mesh, tol = c.split(":")
                    want.append((mesh, float(tol)))
                except ValueError:
                    raise SystemExit(f"--cases: expected MESH:TOLERANCE (e.g. T/2:0.75), got "
                                     f"{c!r}") from None
        bad = [c for c in want if c[0] not in MESHES]
        if bad:
            raise SystemExit(f"unknown meshes {bad}; choose from {list(MESHES)}")
    else:
        want = cases
    runs = []
    for name, tol in cases + [c for c in want if c not in cases]:
        n, band = MESHES[name]
        sets = [f"actuation.R4={R4}", f"time.cycles={cycles}", f"mesh.n={n}",
                f"mesh.band_y={band}", f"time.tolerance={tol}", "output.plots=false",
                "output.fields=['u', 'p']"]
        sc = load_scene(ROOT / "scenes" / "default.toml", sets)
        case = f"mesh{n[0]}x{n[1]}_tol{tol}"
        state, done, _ = stored_run(Path(a.out) / case, sc, _KEYS)
        if state not in ("finished", "failed"):  # finished or failed: both are results
            done = None
        if done is None and (name, tol) not in want:
            continue  # another call runs it
        try:
            s = done if done else Simulation(sc, out=Path(a.out) / case,
                                             progress=False).run(overwrite=True)
        except Exception as e:  # noqa: BLE001  (report and go on)
            summ = Path(a.out) / case / "summary.json"
            s = json.loads(summ.read_text()) if summ.exists() else {"status": str(e)}
        q = s.get("q_per_cycle") or []
        runs.append({"mesh": name, "n": n, "band_y": band, "tolerance": tol,
                     "dofs": s.get("dofs"), "steps": s.get("steps"),
                     "newton_mean": s.get("newton_iterations_mean"),
                     "wall_time_s": s.get("wall_time_s"), "reused": bool(done),
                     "ranks": s.get("ranks"), "q_per_cycle": q,
                     "q_last": q[-1] if q else None, "status": s.get("status"),
                     "phase_time_s": s.get("phase_time_s")})

    def q_of(mesh, tol):
        return next((r["q_last"] for r in runs if r["mesh"] == mesh and r["tolerance"] == tol),
                    None)
    change = {}
    if not a.quick:
        f5, f75, g75 = q_of("T/1.5", 0.5), q_of("T/1.5", 0.75), q_of("T/2", 0.75)
        if f5 and f75:
            change["time_step_0.75_vs_0.5"] = abs(f5 - f75) / abs(f5)
        if f75 and g75:
            change["mesh_T/1.5_vs_T/2"] = abs(g75 - f75) / abs(g75)
    res = {"R4": R4, "cycles": cycles, "runs": runs, "q_change_finest": change,
           "ranks": MPI.COMM_WORLD.size}
    write_json(a.json, res)
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
