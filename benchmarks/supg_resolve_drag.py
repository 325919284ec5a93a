"""How the drag of a steady viscoelastic solve depends on the SUPG re-solve tolerance.

A steady viscoelastic :class:`~fsi_cutfem.fluid.CutStokes` solve takes the SUPG direction from
a fixed velocity and re-solves with the new velocity until the two agree to ``supg_tol``
(relative, max norm). This study records, after every re-solve, the direction's change and the
cylinder drag K (the confined cylinder of ``demos/viscoelastic.py``, Oldroyd-B, a Wi ladder
with continuation), so a tolerance can be chosen by the drag error it leaves: the error of K
at a change c is estimated by |K(c) - K_last| / K_last, K_last the drag after the last
re-solve (at most 20).

Usage:
    .venv/bin/python benchmarks/supg_resolve_drag.py [--quick] [--h 0.2] [--json PATH]

JSON keys:
    h, formulation, wi: the mesh (graded, cells of h R at the cylinder), formulation, ladder.
    runs: [{wi, resolves: [{k, change, K}], contraction (median ratio of successive changes),
        K_err_at_change: {"1e-4", "1e-5", "1e-6"}: the largest |K - K_last| / K_last over the
        re-solves whose change is <= that value (null if none reached it)}].
    seconds: wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "demos"))

import fsi_cutfem  # noqa: E402,F401  (orders MPI before dolfinx)
import viscoelastic as ve  # noqa: E402  (demos/viscoelastic.py)
from fsi_cutfem.fluid.stokes import CutStokes  # noqa: E402
from fsi_cutfem.forms.viscoelastic import OldroydB  # noqa: E402
from fsi_cutfem.io import write_json  # noqa: E402

LEVELS = ("1e-4", "1e-5", "1e-6")


def run(h: float, formulation: str, wis: list[float]) -> dict:
    p = ve.CYLINDER
    msh, ft, _ = ve.cylinder_mesh(h)
    beta = p["beta"]
    lam0 = wis[0] * p["R"] / p["U"]
    model = OldroydB(eta_s=beta, G=(1.0 - beta) / lam0, lam=lam0, time_scheme="steady",
                     formulation=formulation)
    st = CutStokes(msh, ve.cylinder_boundary(p), model, dirichlet=ve._cylinder_bcs(ft, p),
                   supg_tol=1e-12, max_supg_updates=20)
    rec: list[dict] = []
    st.supg_monitor = lambda s, k, change: rec.append(
        {"k": k, "change": change, "K": float(s.interface_force()[0]) / p["U"]})
    runs = []
    for wi in wis:
        lam = wi * p["R"] / p["U"]
        st.P["lambda"].value = lam
        st.P["G"].value = (1.0 - beta) / lam
        rec.clear()
        st.solve()
        K_last = rec[-1]["K"]
        ch = np.array([r["change"] for r in rec])
        ratios = ch[1:] / ch[:-1] if ch.size > 1 else np.zeros(0)
        err = {}
        for lev in LEVELS:
            sel = [abs(r["K"] - K_last) / abs(K_last) for r in rec[:-1]
                   if r["change"] <= float(lev)]
            err[lev] = max(sel) if sel else None
        runs.append({"wi": wi, "resolves": list(rec),
                     "contraction": float(np.median(ratios)) if ratios.size else None,
                     "K_err_at_change": err})
        print(f"[supg] Wi = {wi:g}: {len(rec)} solves, contraction "
              f"{runs[-1]['contraction']}, K error at change 1e-5: {err['1e-5']}", flush=True)
    return {"h": h, "formulation": formulation, "wi": wis, "runs": runs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="Wi = 1e-6, 0.1 only")
    ap.add_argument("--h", type=float, default=0.2, help="cell size at the cylinder [R]")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    wis = [1e-6, 0.1] if a.quick else [1e-6, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
    t0 = time.perf_counter()
    out = run(a.h, "log", wis)
    out["seconds"] = time.perf_counter() - t0
    path = a.json or (ROOT / ("output/supg_resolve_drag_quick.json" if a.quick
                              else "results/supg_resolve_drag.json"))
    write_json(path, out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
