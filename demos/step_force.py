"""Step-force scaling study (thesis section 5.1.1, figures 5.2-5.3).

A cilium (eta = 1, L = 0.5 H, T_c = 0.02 H, f0 = 4e3) in the periodic channel is loaded at t = 0
by a uniform body force f0 e_x (eq. 5.1), with G_s = 1e3 ... 1e8. The tip velocity is scaled by
f0 L^2 / eta and time by eta / (f0 L) (figure 5.2) and by t3 = eta / G_s (figure 5.3). Checks:

* the initial scaled tip velocity (at t = t_ref / 100, t_ref = min(t3, eta / (f0 L))) is
  independent of G_s within 10 %;
* for 2x changes of eta, f0 and L (G_s = 1e4 throughout) the scaled start-up curves
  (t f0 L / eta <= 1) collapse onto the base case within 10 %. L is halved with the scene's
  geometry, L = 0.5 H and T_c = 0.02 H: H, W and T_c halve with it. ``L_half_fixed_T_H``
  halves L alone (H = 1, T_c = 0.02 m), which changes the aspect ratios L/T_c and H/L; it is
  reported (``aspect_ratio_change``), not checked: a slender cilium's drag balances the
  force per length f0 T_c, so there u ~ f0 T_c L / eta and u eta / (f0 L^2) ~ T_c / L
  doubles, less the weak (logarithmic) dependence of the drag on the aspect ratio;
* for G_s >= 1e6 the velocity decay u(t / t3) / u0 collapses within 15 %.

Each case runs to 10 t_ref with adaptive steps (first step t_ref / 100) through
:class:`fsi_cutfem.scenes.runner.Simulation` on ``scenes/step_force.toml``.

Usage:
    .venv/bin/python demos/step_force.py [--quick] [--json PATH] [--out DIR]
    (parallel: .venv/bin/mpiexec -n 2 .venv/bin/python demos/step_force.py)

JSON keys: ``cases`` (list of {name, G, eta, f0, L, t3, t_visc, t_ref, steps, wall_time_s,
t, tip_u, u0_scaled}), ``u0_scaled_spread`` (max/min - 1 over the moduli),
``failed`` (names and messages of cases that failed), ``collapse_eta_f0_L`` ({name: max
relative difference of the scaled curve from the base}), ``aspect_ratio_change`` (the same
for ``L_half_fixed_T_H``),
``decay_collapse_stiff`` (max difference of u/u0 on the t/t3 axis for G >= 1e6, relative to
u0), ``checks`` ({name: bool}), ``wall_time_s``.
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
from fsi_cutfem.scenes.runner import Simulation
from fsi_cutfem.scenes.schema import load_scene

ROOT = Path(__file__).resolve().parents[1]


def _finished(folder: Path, scene: dict):
    try:
        old = json.loads((folder / "scene.json").read_text())
        summ = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    keys = ("domain", "mesh", "fluid", "cilium", "actuation", "time")
    ok = summ.get("status") == "finished" and all(old[k] == scene[k] for k in keys)
    return summ if ok else None


def run_case(name, G, eta, f0, L, out, ncyc_ref=10.0, geometry=(), fluid=None):
    """One step-force run (reused when finished). ``eta`` is the viscosity of the time and
    velocity scales; ``fluid`` (a validated-scene [fluid] table) replaces the Newtonian fluid
    of viscosity ``eta`` (demos/shear_thinning.py scaling: a Carreau fluid with ``eta`` its
    viscosity at the characteristic stress f0 L)."""
    t3 = eta / G
    t_visc = eta / (f0 * L)
    t_ref = min(t3, t_visc)
    end = ncyc_ref * t_ref
    sets = [f"cilium.0.modulus={G}", f"actuation.f0={f0}",
            f"cilium.0.length={L}", f"time.end={end}", f"time.dt={t_ref / 100}",
            f"time.dt_min={t_ref / 1e5}", f"time.dt_max={end / 40}",
            f"output.field_interval={end / 4}", f"output.checkpoint_interval={end / 2}",
            "output.plots=false", "output.fields=['u']", *geometry]
    if fluid is None:
        sets.append(f"fluid.viscosity={eta}")
    sc = load_scene(ROOT / "scenes" / "step_force.toml", sets)
    if fluid is not None:
        from fsi_cutfem.scenes.schema import validate_scene
        sc["fluid"] = dict(fluid)
        sc = validate_scene({k: v for k, v in sc.items()})
    t0 = time.perf_counter()
    s = _finished(out / name, sc)  # reuse a finished run of the same scene
    if s is None:
        try:
            s = Simulation(sc, out=out / name, progress=False).run(overwrite=True)
        except Exception as e:  # noqa: BLE001  (a failed case is reported, the study goes on)
            return {"name": name, "G": G, "eta": eta, "f0": f0, "L": L, "t3": t3,
                    "t_visc": t_visc, "t_ref": t_ref, "status": f"failed: {e}",
                    "t": [], "tip_u": [], "u0_scaled": None}
    ts = read_timeseries(out / name / "timeseries.csv")
    t, u = ts["t"][1:], ts["tip_u"][1:]
    # tip_u is the backward difference over each step: assign it to the step midpoint
    tm = t - 0.5 * ts["dt"][1:]
    scale = f0 * L * L / eta
    return {"name": name, "G": G, "eta": eta, "f0": f0, "L": L, "t3": t3, "t_visc": t_visc,
            "t_ref": t_ref, "steps": s["steps"], "status": s["status"],
            "wall_time_s": s.get("wall_time_s", time.perf_counter() - t0), "t": tm.tolist(),
            "tip_u": u.tolist(),
            "u0_scaled": float(u[0] / scale)}


#: L halved with the geometry of the scene (L = 0.5 H, T_c = 0.02 H, W = H): H, W and T_c
#: halve with it, the mesh keeps its cells per H (so per L and per T_c)
SIMILAR_HALF = ("domain.width=0.5", "domain.height=0.5", "cilium.0.x=0.25",
                "cilium.0.thickness=0.01", "mesh.band_y=[0.0,0.3,3.0]")


def _interp_rel(a, b, x_of, lo, hi):
    """max |ya - yb| over the common scaled-time window [lo, hi], relative to max |yb|."""
    xa, ya = x_of(a)
    xb, yb = x_of(b)
    x = np.linspace(max(lo, xa[0], xb[0]), min(hi, xa[-1], xb[-1]), 200)
    return float(np.max(np.abs(np.interp(x, xa, ya) - np.interp(x, xb, yb))) / np.max(np.abs(yb)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three moduli, no eta/f0/L variants")
    ap.add_argument("--json", default=str(ROOT / "results" / "step_force.json"))
    ap.add_argument("--out", default="output/step_force")
    a = ap.parse_args(argv)
    out = Path(a.out)
    t0 = time.perf_counter()
    moduli = [1e3, 1e4, 1e6] if a.quick else [1e3, 1e4, 1e5, 1e6, 1e7, 1e8]
    base = dict(eta=1.0, f0=4e3, L=0.5)
    cases = [run_case(f"G{G:.0e}", G, out=out, **base) for G in moduli]
    variants = {}
    if not a.quick:
        for nm, over in (("eta2", {"eta": 2.0}), ("f0x2", {"f0": 8e3}),
                         ("L_half", {"L": 0.25, "geometry": SIMILAR_HALF}),
                         ("L_half_fixed_T_H", {"L": 0.25})):
            p = {**base, **over}
            variants[nm] = run_case(nm, 1e4, out=out, **p)  # one parameter changed at a time
            cases.append(variants[nm])
    ok = [c for c in cases if c["status"] == "finished"]
    u0 = [c["u0_scaled"] for c in ok if c["name"].startswith("G")]
    spread = max(u0) / min(u0) - 1.0

    def scaled_visc(c):
        x = np.array(c["t"]) / c["t_visc"]
        return x, np.array(c["tip_u"]) / (c["f0"] * c["L"] ** 2 / c["eta"])

    def scaled_t3(c):
        u = np.array(c["tip_u"])
        return np.array(c["t"]) / c["t3"], u / u[0]

    base_c = next(c for c in ok if c["name"] == "G1e+04")
    collapse, aspect = {}, {}
    for nm, c in variants.items():
        # compare on the scaled viscous time axis over the window both resolve
        if c["status"] != "finished":
            continue
        # (exact similarity needs the same G/(f0 L), T/L, H/L; the claim is for the start-up,
        # where the force is balanced by drag alone: scaled times t f0 L / eta <= 1)
        (aspect if nm == "L_half_fixed_T_H" else collapse)[nm] = _interp_rel(
            c, base_c, scaled_visc, 0.0, 1.0)
    stiff = [c for c in ok if c["name"].startswith("G") and c["G"] >= 1e6]
    decay = max((_interp_rel(c, stiff[0], scaled_t3, 0.0, 10.0) for c in stiff[1:]),
                default=None)
    checks = {"u0_independent_of_G_10pct": spread <= 0.10}
    if collapse:
        checks["eta_f0_L_collapse_10pct"] = max(collapse.values()) <= 0.10
    if decay is not None and len(stiff) > 1:
        checks["stiff_decay_collapse_15pct"] = decay <= 0.15
    res = {"cases": cases, "failed": {c["name"]: c["status"] for c in cases
                                       if c["status"] != "finished"},
           "u0_scaled_spread": spread, "collapse_eta_f0_L": collapse,
           "aspect_ratio_change": aspect,
           "decay_collapse_stiff": decay, "checks": checks,
           "wall_time_s": time.perf_counter() - t0, "ranks": MPI.COMM_WORLD.size}
    write_json(a.json, res)
    if MPI.COMM_WORLD.rank == 0:
        try:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure
            fig = Figure(figsize=(11, 4))
            FigureCanvasAgg(fig)
            ax1, ax2 = fig.subplots(1, 2)
            for c in ok:
                x, y = scaled_visc(c)
                ax1.plot(x, y, label=c["name"])
                x, y = scaled_t3(c)
                ax2.plot(x, y, label=c["name"])
            ax1.set_xlabel("t f0 L / eta")
            ax1.set_ylabel("u_tip eta / (f0 L^2)")
            ax2.set_xlabel("t / t3")
            ax2.set_ylabel("u_tip / u_tip(0)")
            ax2.set_xlim(0, 10)
            ax1.legend(fontsize=7)
            fig.tight_layout()
            fig.savefig(Path(a.json).with_suffix(".png"), dpi=120)
        except Exception as e:  # noqa: BLE001
            print("plot failed:", e)
        print(json.dumps({k: v for k, v in res.items() if k != "cases"}, indent=1))
    return res


if __name__ == "__main__":
    main()
