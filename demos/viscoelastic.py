"""Viscoelastic fluids (Oldroyd-B, Giesekus) on cut domains: the studies of issue 20 (thesis
sections 2.1.1, 6.2, 6.3.1).

The models are :class:`fsi_cutfem.forms.viscoelastic.OldroydB` / ``Giesekus`` (conformation or
log-conformation, DEVSS-G, SUPG; the module doc has the equations), solved by
:class:`fsi_cutfem.fluid.CutStokes` (fixed cut walls and obstacles; :meth:`CutStokes.step`).

Studies (positional ``STUDY``):

* ``couette``: start-up of plane Couette flow of an Oldroyd-B fluid, periodic in x, the wall
  velocity switched on at t = 0 (``COUETTE``: H = 1, U = 1, lambda = 1, G = 1, eta_s = 0.5, the
  4 x 4 mesh), against tau_xy(t) = eta_p gdot (1 - exp(-t / lambda)) and N1(t) = 2 eta_p lambda
  gdot^2 (1 - (1 + t / lambda) exp(-t / lambda)) for 0 <= t <= 5 lambda. The error of a run is
  the largest of |tau_xy - exact| / tau_xy(inf) and |N1 - exact| / N1(inf) over the steps; for
  every time scheme the steps dt = lambda / 2^k are halved until it is <= 1e-3.
  JSON: ``max_rel_err`` ({scheme: error at the first step that meets 1e-3}), ``dt_named``
  ({scheme: that step}), ``runs`` ({scheme: [{dt, steps, max_rel_err, newton_per_step,
  seconds}]}), ``rates`` ({scheme: log2 error ratios of successive halvings}), also for the log
  formulation (``log_bdf2``), and ``large_step`` (dt = 2.5 lambda: which schemes keep c
  positive definite).
* ``giesekus-shear``: steady simple shear of a Giesekus fluid (alpha = 0.05 and 0.3, lambda
  gdot = 0.1 ... 10, steady scheme, continuation in lambda gdot) against
  :func:`~fsi_cutfem.forms.viscoelastic.steady_shear_giesekus`. JSON: ``max_rel_err`` (over
  all cases, viscosity and N1), ``cases`` ([{alpha, wi, eta_ratio, eta_exact, n1_ratio,
  n1_exact, rel_err_eta, rel_err_n1, newton}]), per formulation (``log``: the same for
  psi = log c).

* ``stability``: the disturbed plane Couette flow of thesis 6.3.1 (figure 6.7), Oldroyd-B at
  Wi = 10, periodic in x (:data:`STABILITY`): c = C + eps Re(c_hat(y) e^(i k x)) with c_hat the
  slowest eigenmode of the linearised problem
  (:func:`fsi_cutfem.fluid.couette_stability.eigenmode`), BDF2 to 30 lambda, on a mesh graded
  towards the resting wall, a band-refined one and a uniform one (:data:`STABILITY_MESHES`).
  JSON: ``decay_rate`` (fitted slope of log |c - C|_L2 on the graded mesh [1/lambda]),
  ``eigen_rate`` (the slowest eigenvalue's real part, computed independently by the 1D
  Chebyshev solver), ``decay_rate_rel_err``; ``runs`` ({mesh: cells, dofs, the norm over
  t / lambda, its fit window and rate, ``decays``, ``growing_steps_after_fit_start`` (a
  shoulder), seconds per step, Newton per step}), ``cost`` (dofs and time per step against a
  Newtonian solve on the graded mesh); the PNG ``viscoelastic_stability.png``.
  ``--refit`` recomputes the rates of a stored study (window, round-off floor).
* ``obstacle``: the confined cylinder (:data:`CYLINDER`: Alves et al. 2001) on cut cells, the
  graded meshes h = 0.2, 0.1, 0.05 R: ``newtonian_K``, ``limits`` (Wi -> 0: G -> 0 against the
  solvent's Newtonian drag, lambda -> 0 at fixed eta_p against the Newtonian drag of eta_0),
  ``ghost_penalty`` (K at Wi = 0.1 for the conformation ghost penalty 0, 1e-3, 1e-2; h = 0.2,
  0.1 R), ``ladders`` ({formulation: {h: supg_tol, wi, K, newton, supg_updates, supg_change,
  seconds, min_eigenvalue, failed_at, failure, wi_max}}), ``convergence`` ({formulation:
  {Wi: K per h, observed order}}),
  ``vs_bodyfitted`` (relative difference to the finest body-fitted mesh of
  ``demos/viscoelastic_bodyfitted.py`` per Wi at the finest h), ``errors_vs_bodyfitted``
  ({formulation: {h, by_wi: {Wi: rel_err per h, rates}}}); ``--refit`` recomputes these
  derived keys from the stored ladders.
* ``refinement``: uniform meshes (h = 0.2, 0.1 R) against meshes refined 1, 2, 3 times in a
  band of 1 R around the cylinder (:func:`cylinder_mesh` ``band``) on the Wi ladder up to 0.3:
  ``cases`` (cells, dofs, wall time, K, ``rel_err`` against the body-fitted reference),
  ``equal_error`` (the time ratio band / uniform at equal drag error).

Usage:
    .venv/bin/python demos/viscoelastic.py STUDY [--quick] [--json PATH]

JSON default: ``results/viscoelastic_<study>.json`` (``--quick``:
``output/viscoelastic_<study>_quick.json``). Every study reports the smallest eigenvalue of c
over its runs (``min_eigenvalue``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fsi_cutfem  # noqa: E402,F401  (orders MPI before dolfinx)
from fsi_cutfem.cut import SolidBoundary  # noqa: E402
from fsi_cutfem.fluid.stokes import ConformationError, CutStokes  # noqa: E402
from fsi_cutfem.forms.rheology import Newtonian  # noqa: E402
from fsi_cutfem.forms.viscoelastic import (Giesekus, OldroydB,  # noqa: E402
                                           steady_shear_giesekus)
from fsi_cutfem.geometry.background import BOTTOM, TOP, box_mesh  # noqa: E402
from fsi_cutfem.io import write_json  # noqa: E402

#: the start-up of Couette flow: gap H, wall speed U, relaxation time, modulus, solvent
#: viscosity, cells across (the flow is homogeneous, so the mesh only carries it)
COUETTE = {"H": 1.0, "U": 1.0, "lam": 1.0, "G": 1.0, "eta_s": 0.5, "n": 4, "T": 5.0}
#: a circle far outside the box: no cut (the studies of uncut flows use the cut solver)
NO_SOLID = SolidBoundary.circle((1e3, 1e3), 1.0)


def _log(msg: str) -> None:
    if MPI.COMM_WORLD.rank == 0:
        print(f"[viscoelastic] {msg}", flush=True)


def couette_solver(model, n: int = 4, H: float = 1.0, length: float = 1.0, U: float = 1.0,
                   comm=MPI.COMM_WORLD, ny: int | None = None) -> CutStokes:
    """Plane Couette flow between y = 0 (at rest) and y = H (speed U), periodic in x with the
    period ``length``, on an n x ny mesh (the pressure fixed at the centre vertex)."""
    ny = n if ny is None else ny
    msh, ft = box_mesh((0.0, 0.0), (length, H), (n, ny), comm=comm)
    wall = {"U": float(U)}

    def top(x):
        return np.vstack([np.full(x.shape[1], wall["U"]), np.zeros(x.shape[1])])

    st = CutStokes(msh, NO_SOLID, model,
                   dirichlet=(ft, {BOTTOM: lambda x: np.zeros((2, x.shape[1])), TOP: top}),
                   periodic=ft, pressure_point=((0.5 * length, 0.5 * H) if n % 2 == 0
                                                and ny % 2 == 0 else (0.0, 0.0), 0.0))
    st.wall = wall  # change wall["U"] and call st._setup_bcs() to move the wall
    return st


def couette_startup(scheme: str, dt: float, formulation: str = "conformation",
                    comm=MPI.COMM_WORLD, p: dict = COUETTE) -> dict:
    """One start-up run; the error measure of the module doc."""
    model = OldroydB(eta_s=p["eta_s"], G=p["G"], lam=p["lam"], time_scheme=scheme,
                     formulation=formulation)
    st = couette_solver(model, p["n"], p["H"], 1.0, p["U"], comm)
    gd, lam, eta_p = p["U"] / p["H"], p["lam"], p["G"] * p["lam"]
    tau_inf, n1_inf = eta_p * gd, 2.0 * eta_p * lam * gd ** 2
    nsteps = int(round(p["T"] / dt))
    err, its, lam_min = 0.0, [], np.inf
    t0 = time.perf_counter()
    for _ in range(nsteps):
        r = st.step(dt)
        its.append(len(r.newton) - 1)
        vals, _ = st.conformation_nodal()
        tau = comm.allreduce(float(vals[:, 1].sum()), MPI.SUM) / comm.allreduce(
            vals.shape[0], MPI.SUM) * p["G"]
        n1 = comm.allreduce(float((vals[:, 0] - vals[:, 2]).sum()), MPI.SUM) / comm.allreduce(
            vals.shape[0], MPI.SUM) * p["G"]
        t = st.t / lam
        tau_ex = tau_inf * (1.0 - math.exp(-t))
        n1_ex = n1_inf * (1.0 - (1.0 + t) * math.exp(-t))
        err = max(err, abs(tau - tau_ex) / tau_inf, abs(n1 - n1_ex) / n1_inf)
        lam_min = min(lam_min, st.min_eigenvalue_history[-1][1])
    return {"dt": dt, "steps": nsteps, "max_rel_err": err,
            "newton_per_step": float(np.mean(its)), "seconds": time.perf_counter() - t0,
            "min_eigenvalue": lam_min}


def study_couette(quick: bool) -> dict:
    p = COUETTE
    out = {"parameters": p, "mesh": f"{p['n']} x {p['n']} right-diagonal triangles, periodic "
           "in x", "runs": {}, "rates": {}, "max_rel_err": {}, "dt_named": {}}
    cases = [("semi_implicit", "conformation"), ("implicit", "conformation"),
             ("bdf2", "conformation"), ("bdf2", "log")]
    kmax = {"semi_implicit": 10, "implicit": 9, "bdf2": 6}
    for scheme, form in cases:
        key = scheme if form == "conformation" else f"{form}_{scheme}"
        runs = []
        for k in range(2, kmax[scheme] + 1):
            if quick and k > 4:
                break
            r = couette_startup(scheme, p["lam"] / 2 ** k, form)
            runs.append(r)
            _log(f"couette {key} dt = lambda/{2 ** k}: err {r['max_rel_err']:.3e}, "
                 f"{r['newton_per_step']:.2f} Newton/step, {r['seconds']:.1f} s")
            if r["max_rel_err"] <= 1e-3:
                break
        out["runs"][key] = runs
        out["rates"][key] = [math.log2(a["max_rel_err"] / b["max_rel_err"])
                             for a, b in zip(runs, runs[1:])]
        met = [r for r in runs if r["max_rel_err"] <= 1e-3]
        out["max_rel_err"][key] = met[0]["max_rel_err"] if met else runs[-1]["max_rel_err"]
        out["dt_named"][key] = met[0]["dt"] if met else None
    # a step beyond the explicit relaxation's limit 2 lambda
    big = {}
    for scheme in ("semi_implicit", "implicit", "bdf2"):
        try:
            r = couette_startup(scheme, 2.5 * p["lam"])
            big[scheme] = {"positive_definite": True, "max_rel_err": r["max_rel_err"]}
        except ConformationError as e:
            big[scheme] = {"positive_definite": False, "error": str(e)}
    out["large_step"] = big
    out["min_eigenvalue"] = min(r["min_eigenvalue"] for rs in out["runs"].values() for r in rs)
    return out


def study_giesekus_shear(quick: bool) -> dict:
    wis = np.geomspace(0.1, 10.0, 3 if quick else 9)
    out = {"wi": wis.tolist(), "alpha": [0.05, 0.3], "eta_s": 0.1, "G": 1.0, "lam": 1.0}
    for form in ("conformation", "log"):
        cases, lam_min = [], np.inf
        for alpha in (0.05, 0.3):
            model = Giesekus(eta_s=0.1, G=1.0, lam=1.0, alpha=alpha, time_scheme="steady",
                             formulation=form)
            st = couette_solver(model, 4)
            for wi in wis:  # continuation: each solve starts from the previous one
                st.wall["U"] = float(wi)
                st._setup_bcs()
                r = st.solve()
                vals, _ = st.conformation_nodal()
                comm = st.msh.comm
                nn = comm.allreduce(vals.shape[0], MPI.SUM)
                eta = comm.allreduce(float(vals[:, 1].sum()), MPI.SUM) / nn / wi
                n1 = comm.allreduce(float((vals[:, 0] - vals[:, 2]).sum()), MPI.SUM) / nn / wi ** 2
                ex = steady_shear_giesekus(float(wi), alpha)
                lam_min = min(lam_min, st.conformation_min_eigenvalue()[0])
                cases.append({"alpha": alpha, "wi": float(wi), "eta_ratio": eta,
                              "eta_exact": ex["eta_ratio"], "n1_ratio": n1,
                              "n1_exact": ex["n1_ratio"],
                              "rel_err_eta": abs(eta / ex["eta_ratio"] - 1.0),
                              "rel_err_n1": abs(n1 / ex["n1_ratio"] - 1.0),
                              "newton": len(r.newton) - 1})
        res = {"cases": cases, "min_eigenvalue": lam_min,
               "max_rel_err": max(max(c["rel_err_eta"], c["rel_err_n1"]) for c in cases)}
        _log(f"giesekus-shear {form}: max rel err {res['max_rel_err']:.2e}")
        if form == "conformation":
            out.update(res)
        else:
            out["log"] = res
    return out


# ------------------------------------------------------------------ the confined cylinder
#: the confined-cylinder benchmark (Alves, Pinho & Oliveira 2001; Hulsen, Fattal & Kupferman
#: 2005): radius R, walls at y = +-y_wall (blockage 1/2), inflow at x0 (parabolic, mean U),
#: stress-free outflow at x1, beta = eta_s / eta_0, eta_0 = 1, Wi = lambda U / R
CYLINDER = {"R": 1.0, "y_wall": 2.0, "x0": -8.0, "x1": 12.0, "beta": 0.59, "U": 1.0,
            "nseg": 32}
#: the Weissenberg ladder of the obstacle study (continuation: each from the previous)
WI_LADDER = [1e-6, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]


def cylinder_boundary(p: dict = CYLINDER) -> SolidBoundary:
    return SolidBoundary.circle((0.0, 0.0), p["R"], nseg=p["nseg"])


def cylinder_mesh(h: float, kind: str = "graded", comm=MPI.COMM_WORLD, levels: int = 2,
                  width: float = 0.5, p: dict = CYLINDER):
    """The background mesh of the cylinder channel with cells of size h near the cylinder.

    ``graded``: :func:`~fsi_cutfem.geometry.sized_box_mesh`, squares of side h for -2R <= x
    <= 5R across the whole height (the wake included), 4 h far up- and downstream.
    ``band``: a uniform mesh of side h 2^levels refined ``levels`` times in a band of
    ``width`` around the cylinder (:func:`~fsi_cutfem.geometry.refinement.band_refined_box`).
    Returns (mesh, facet tags, description)."""
    from fsi_cutfem.geometry.background import sized_box_mesh
    p0, p1 = (p["x0"], -p["y_wall"]), (p["x1"], p["y_wall"])
    R = p["R"]
    if kind == "graded":
        msh, ft = sized_box_mesh(p0, p1, 4 * h, band_x=(-2 * R, 5 * R, h),
                                 band_y=(p0[1], p1[1], h), comm=comm)
        return msh, ft, {"kind": kind, "h": h}
    if kind == "band":
        from fsi_cutfem.geometry.refinement import band_refined_box
        rm = band_refined_box(p0, p1, h * 2 ** levels, cylinder_boundary(p), width, levels,
                              comm=comm)
        return rm.mesh, rm.facet_tags, {"kind": kind, "h": h, "levels": levels,
                                        "width": width, "h_coarse": h * 2 ** levels}
    raise ValueError(f"mesh kind must be 'graded' or 'band', got {kind!r}")


def _cylinder_bcs(ft, p: dict = CYLINDER):
    from fsi_cutfem.geometry.background import LEFT
    ymax, U = p["y_wall"], p["U"]

    def inflow(x):
        return np.vstack([1.5 * U * (1.0 - (x[1] / ymax) ** 2), np.zeros(x.shape[1])])

    def zero(x):
        return np.zeros((2, x.shape[1]))
    return (ft, {LEFT: inflow, BOTTOM: zero, TOP: zero})


def cylinder_drag(msh, ft, model, p: dict = CYLINDER, **kw) -> tuple[CutStokes, float]:
    """A solved cut-cell Stokes problem of the cylinder channel and its drag coefficient
    K = F_x / (eta_0 U) (F the force of the fluid on the cylinder per unit depth); ``kw`` go
    to :class:`CutStokes`."""
    st = CutStokes(msh, cylinder_boundary(p), model, dirichlet=_cylinder_bcs(ft, p), **kw)
    st.solve()
    return st, float(st.interface_force()[0]) / (model.zero_shear_viscosity * p["U"])


def cylinder_wi_ladder(msh, ft, formulation: str, wis=WI_LADDER, p: dict = CYLINDER,
                       supg_tol: float = 1e-8) -> dict:
    """K(Wi) of the Oldroyd-B cylinder by steady solves with continuation in Wi (lambda and G
    = eta_p / lambda changed in place, each solve from the previous state); stops at the first
    Wi where Newton fails or c loses positive definiteness (reported). ``supg_tol``: the
    steady solve's SUPG re-solve tolerance (:class:`CutStokes`; its effect on K is measured
    by ``benchmarks/supg_resolve_drag.py``)."""
    beta, R, U = p["beta"], p["R"], p["U"]
    lam0 = wis[0] * R / U
    model = OldroydB(eta_s=beta, G=(1.0 - beta) / lam0, lam=lam0, time_scheme="steady",
                     formulation=formulation)
    t0 = time.perf_counter()
    st = CutStokes(msh, cylinder_boundary(p), model, dirichlet=_cylinder_bcs(ft, p),
                   supg_tol=supg_tol)
    out = {"formulation": formulation, "supg_tol": supg_tol,
           "setup_s": time.perf_counter() - t0,
           "dofs": st.W.dofmap.index_map.size_global, "wi": [], "K": [], "newton": [],
           "supg_updates": [], "supg_change": [], "seconds": [], "min_eigenvalue": [],
           "failed_at": None, "failure": None}
    for wi in wis:
        lam = wi * R / U
        st.P["lambda"].value = lam
        st.P["G"].value = (1.0 - beta) / lam
        keep = st.w.x.array.copy()
        t0 = time.perf_counter()
        try:
            r = st.solve()
        except (ConformationError, RuntimeError) as e:  # FluidNewtonError is a RuntimeError
            st.w.x.array[:] = keep
            out["failed_at"], out["failure"] = wi, str(e)
            _log(f"cylinder {formulation}: Wi = {wi} failed: {str(e)[:160]}")
            break
        K = float(st.interface_force()[0]) / (1.0 * U)
        lam_min = st.conformation_min_eigenvalue()[0]
        its = r.newton_total if r.newton_total is not None else len(r.newton) - 1
        for k, v in (("wi", wi), ("K", K), ("newton", its), ("supg_updates", r.supg_updates),
                     ("supg_change", r.supg_change), ("seconds", time.perf_counter() - t0),
                     ("min_eigenvalue", lam_min)):
            out[k].append(v)
        _log(f"cylinder {formulation} dofs {out['dofs']}: Wi = {wi:g} K = {K:.4f} "
             f"({out['newton'][-1]} Newton, {out['seconds'][-1]:.1f} s, min eig {lam_min:.3f})")
    out["wi_max"] = out["wi"][-1] if out["wi"] else None
    return out


def _rates(Ks: list[float]) -> float | None:
    """Observed order from three values on meshes halving h: log2(|K1 - K2| / |K2 - K3|)."""
    if len(Ks) < 3 or Ks[1] == Ks[2]:
        return None
    return math.log2(abs(Ks[0] - Ks[1]) / abs(Ks[1] - Ks[2]))


def study_obstacle(quick: bool, save=None, only_h=None, merge_from=None,
                   only_ladders: bool = False) -> dict:
    """The cut-cell confined cylinder (module doc of :data:`CYLINDER`): module doc. ``save``
    (a callable taking the results so far) is called after every ladder, so an interrupted
    study keeps what it computed. ``only_h`` / ``merge_from``: run only these meshes and
    keep the others' results; ``only_ladders``: on them, run the Wi ladders only (their
    Newtonian drag and limits kept from ``merge_from``)."""
    p = CYLINDER
    all_hs = [0.2] if quick else [0.2, 0.1, 0.05]
    hs = all_hs if only_h is None else [h for h in all_hs if f"{h:g}" in only_h]
    wis = WI_LADDER[:3] if quick else WI_LADDER
    # the finest mesh's SUPG re-solves stop at a velocity change of 1e-5 instead of 1e-8:
    # the lagged SUPG direction contracts by only ~0.6 per re-solve at Wi >= 0.6, while K
    # moves by ~1e-7 relative below that change (benchmarks/supg_resolve_drag.py)
    supg_tol = {0.05: 1e-5}
    # the ghost penalty's effect on K is shown on the two coarser meshes (three more steady
    # solves of 3e5 dofs on the finest)
    gp_meshes = (0.2, 0.1)
    out = {"parameters": p, "h": all_hs, "meshes": {}, "newtonian_K": {}, "limits": {}}
    if merge_from is not None:  # the meshes computed before (--h: only some are run now)
        for k in ("meshes", "newtonian_K", "limits", "ghost_penalty", "ladders"):
            if k in merge_from:
                out[k] = merge_from[k]
    for h in hs:
        msh, ft, desc = cylinder_mesh(h)
        key = f"{h:g}"
        if only_ladders and key in out["newtonian_K"] and key in out["limits"]:
            _run_ladders(out, msh, ft, h, wis, supg_tol.get(h, 1e-8), save)
            continue
        t0 = time.perf_counter()
        st, KN = cylinder_drag(msh, ft, Newtonian(1.0))
        out["newtonian_K"][key] = KN
        out["meshes"][key] = {**desc, "cells": msh.topology.index_map(2).size_global,
                              "dofs_newtonian": st.W.dofmap.index_map.size_global,
                              "newtonian_seconds": time.perf_counter() - t0}
        # the Wi -> 0 limits: G -> 0 at fixed lambda (the polymer vanishes: the solvent's
        # Newtonian drag), and lambda -> 0 at fixed eta_p (the Newtonian fluid of eta_0,
        # up to the DEVSS-G projection of the polymer stress: O(h^2))
        _, Ks = cylinder_drag(msh, ft, Newtonian(p["beta"]))
        stg, KG = cylinder_drag(msh, ft, OldroydB(eta_s=p["beta"], G=1e-12, lam=0.1,
                                                  time_scheme="steady"))
        KG = KG * stg.model.zero_shear_viscosity / p["beta"]  # both in units of eta_s U
        out["limits"][key] = {"K_solvent_newtonian": Ks, "K_G_to_0": KG,
                              "rel_diff_G_to_0": abs(KG / Ks - 1.0)}
        # the conformation ghost penalty's effect on the drag (Wi = 0.1)
        gp = {}
        for g in ((0.0, 1e-3, 1e-2) if h in gp_meshes else ()):
            m01 = OldroydB(eta_s=p["beta"], G=(1.0 - p["beta"]) / 0.1, lam=0.1,
                           time_scheme="steady")
            try:
                gp[f"{g:g}"] = cylinder_drag(msh, ft, m01, ghost_penalty_fields=g)[1]
            except (ConformationError, RuntimeError) as e:
                gp[f"{g:g}"] = f"failed: {e}"
        if gp:
            out.setdefault("ghost_penalty", {})[key] = {"wi": 0.1, "K_by_gamma": gp}
        _run_ladders(out, msh, ft, h, wis, supg_tol.get(h, 1e-8), save)
    return obstacle_derived(out, wis)


def obstacle_derived(out: dict, wis=WI_LADDER) -> dict:
    """The obstacle study's derived keys from its ladders (also for a stored study:
    ``--refit``): ``convergence`` (K per mesh where all meshes reached Wi, the observed order
    of three), ``min_eigenvalue``, ``vs_bodyfitted`` (the finest cut mesh against the finest
    body-fitted one) and ``errors_vs_bodyfitted`` (every mesh against it, and the rates of
    those errors)."""
    all_hs = out["h"]
    hs = [h for h in all_hs if all(f"{h:g}" in by_h for by_h in out.get("ladders", {}).values())]
    conv = {}
    for form, by_h in out.get("ladders", {}).items():
        conv[form] = {}
        for i, wi in enumerate(wis):
            Ks = [by_h[f"{h:g}"]["K"][i] for h in hs if len(by_h[f"{h:g}"]["K"]) > i]
            if len(Ks) == len(hs):
                conv[form][f"{wi:g}"] = {"K": Ks, "rate": _rates(Ks)}
        conv[form]["wi_max"] = {f"{h:g}": by_h[f"{h:g}"]["wi_max"] for h in hs}
    out["convergence"] = conv
    lams = [m for lads in out.get("ladders", {}).values() for lad in lads.values()
            for m in lad["min_eigenvalue"]]
    out["min_eigenvalue"] = min(lams) if lams else None
    # against the finest body-fitted mesh (demos/viscoelastic_bodyfitted.py), per formulation
    ref = bodyfitted_reference("log")
    hmin = f"{min(hs):g}"
    for form in ("conformation", "log"):
        by_h = out.get("ladders", {}).get(form, {})
        lad = by_h.get(hmin)
        if ref is None or not lad:
            continue
        cmp_ = {f"{w:g}": abs(K / _ref_K(ref, w) - 1.0) for w, K in zip(lad["wi"], lad["K"])
                if _ref_K(ref, w)}
        out.setdefault("vs_bodyfitted", {})[form] = {
            "reference": ref["source"], "h": float(hmin), "rel_diff": cmp_,
            "max_rel_diff": max(cmp_.values()) if cmp_ else None}
        errs = {}
        for w in ref["wi"]:
            e = []
            for h in hs:
                lh = by_h.get(f"{h:g}", {})
                K = dict(zip(lh.get("wi", []), lh.get("K", []))).get(w)
                e.append(None if K is None else abs(K / _ref_K(ref, w) - 1.0))
            if any(v is not None for v in e):
                rates = [math.log2(a / b) if (a and b) else None for a, b in zip(e, e[1:])]
                errs[f"{w:g}"] = {"rel_err": e, "rates": rates}
        out.setdefault("errors_vs_bodyfitted", {})[form] = {"h": hs, "by_wi": errs}
    return out


def _run_ladders(out: dict, msh, ft, h: float, wis, supg_tol: float, save) -> None:
    """The Wi ladders of both formulations on one mesh into ``out`` (saved after each)."""
    key = f"{h:g}"
    KN = out["newtonian_K"][key]
    for form in ("conformation", "log"):
        lad = cylinder_wi_ladder(msh, ft, form, wis, supg_tol=supg_tol)
        out.setdefault("ladders", {}).setdefault(form, {})[key] = lad
        if lad["K"]:
            out["limits"][key][f"rel_diff_lambda_to_0_{form}"] = abs(lad["K"][0] / KN - 1.0)
        if save is not None:
            save(out)


def bodyfitted_reference(formulation: str = "log") -> dict | None:
    """K(Wi) of the finest body-fitted mesh of ``demos/viscoelastic_bodyfitted.py``
    (results/viscoelastic_bodyfitted.json), or None if it has not been run."""
    import json
    f = ROOT / "results" / "viscoelastic_bodyfitted.json"
    if not f.exists():
        return None
    runs = [r for r in json.loads(f.read_text()).get("runs", [])
            if r.get("formulation") == formulation and r.get("rows")]
    if not runs:
        return None
    r = min(runs, key=lambda r: r["h"])
    rows = [x for x in r["rows"] if x.get("converged") and x["Wi"] > 0]
    return {"source": f"results/viscoelastic_bodyfitted.json, {formulation}, h = {r['h']}",
            "wi": [x["Wi"] for x in rows], "K": [x["K"] for x in rows]}


def _ref_K(ref: dict, wi: float) -> float | None:
    """The reference K at wi (the ladder's 1e-6 is the reference's smallest Wi > 0 only if
    equal; Wi -> 0 is compared with the Newtonian drag instead)."""
    for w, K in zip(ref["wi"], ref["K"]):
        if abs(w - wi) < 1e-9:
            return K
    return None


def study_refinement(quick: bool) -> dict:
    """Uniform meshes against band-refined ones (:func:`cylinder_mesh` ``band``: a coarse
    uniform mesh of side ``REFINE_H0`` refined 1, 2, 3 times within ``REFINE_WIDTH`` of the
    cylinder) on the cylinder's Wi ladder up to ``REFINE_WI``: the drag error against the
    finest body-fitted mesh (:func:`bodyfitted_reference`) and the wall time of the whole
    ladder, and the time ratio at equal error (the cheapest band mesh at least as accurate
    as each uniform one)."""
    import json
    wis = [w for w in WI_LADDER if w <= REFINE_WI]
    if quick:
        wis = wis[:2]
    ref = bodyfitted_reference()
    cases = ([("uniform", 0.2)] if quick else [("uniform", h) for h in (0.2, 0.1)])
    cases += [("band", lv) for lv in ((1,) if quick else (1, 2, 3))]
    out = {"wi": wis, "h0_band": REFINE_H0, "width": REFINE_WIDTH, "reference": ref,
           "cases": []}
    from fsi_cutfem.geometry.background import box_mesh
    p = CYLINDER
    for kind, v in cases:
        t0 = time.perf_counter()
        if kind == "uniform":
            n = (int(round((p["x1"] - p["x0"]) / v)), int(round(2 * p["y_wall"] / v)))
            msh, ft = box_mesh((p["x0"], -p["y_wall"]), (p["x1"], p["y_wall"]), n)
            desc = {"kind": kind, "h": v}
        else:
            msh, ft, desc = cylinder_mesh(REFINE_H0 / 2 ** v, "band", levels=v,
                                          width=REFINE_WIDTH)
        t_mesh = time.perf_counter() - t0
        lad = cylinder_wi_ladder(msh, ft, "conformation", wis)
        case = {**desc, "cells": msh.topology.index_map(2).size_global, "dofs": lad["dofs"],
                "mesh_s": t_mesh, "seconds": t_mesh + lad["setup_s"] + sum(lad["seconds"]),
                "wi": lad["wi"], "K": lad["K"], "failed_at": lad["failed_at"],
                "min_eigenvalue": min(lad["min_eigenvalue"]) if lad["K"] else None}
        if ref is not None:
            case["rel_err"] = [abs(K / _ref_K(ref, w) - 1.0) if _ref_K(ref, w) else None
                               for w, K in zip(lad["wi"], lad["K"])]
        out["cases"].append(case)
        _log(f"refinement {kind} {v}: {case['cells']} cells, {case['seconds']:.1f} s, "
             f"rel err {case.get('rel_err')}")
    # the time ratio at equal error, at the largest Wi every case reached
    if ref is not None:
        full = [c for c in out["cases"] if len(c["K"]) == len(wis) and c["rel_err"][-1]
                is not None]
        ratios = []
        for u in (c for c in full if c["kind"] == "uniform"):
            ok = [b for b in full if b["kind"] == "band" and b["rel_err"][-1] <= u["rel_err"][-1]]
            if ok:
                b = min(ok, key=lambda c: c["seconds"])
                ratios.append({"uniform_h": u["h"], "uniform_err": u["rel_err"][-1],
                               "uniform_s": u["seconds"], "band_levels": b["levels"],
                               "band_err": b["rel_err"][-1], "band_s": b["seconds"],
                               "time_ratio_band_over_uniform": b["seconds"] / u["seconds"]})
        out["equal_error"] = {"wi": wis[-1], "pairs": ratios}
    out["min_eigenvalue"] = min((c["min_eigenvalue"] for c in out["cases"]
                                 if c["min_eigenvalue"] is not None), default=None)
    return out


# ------------------------------------------------------------------ Couette stability
#: the Couette stability study (thesis 6.3.1, figure 6.7): Wi = lambda U / H = 10, the solvent
#: fraction beta = eta_s / eta_0 and the wavenumber k H of the disturbance (period 2 pi / k),
#: chosen where the slowest mode of the linearised problem is discrete and resolvable: its c'
#: is a layer at the resting wall, y = 0.06 ... 0.16 H for (beta, k H) = (0.1, 0.5), against
#: 0.015 ... 0.03 H at k H = pi (fluid/couette_stability.py); the disturbance's amplitude, the
#: step (BDF2), the end time and the window of the decay-rate fit [lambda]
STABILITY = {"Wi": 10.0, "beta": 0.1, "kH": 0.5, "eps": 1e-3, "dt": 0.1, "T": 30.0,
             "fit": (5.0, 30.0)}
#: the meshes: cells along x, and (h far, h in the wall band, band top) of the graded mesh;
#: the band-refined mesh refines a uniform mesh of side h_far ``levels`` times below y_band
STABILITY_MESHES = {"graded": {"nx": 64, "h": 1 / 16, "h_band": 1 / 128, "y_band": 0.3},
                    "band": {"nx": 64, "h": 1 / 16, "levels": 2, "y_band": 0.25},
                    "uniform": {"nx": 64, "h": 1 / 16}}


def stability_mesh(kind: str, length: float, comm=MPI.COMM_WORLD, m: dict | None = None):
    """The periodic Couette mesh of the stability study (``STABILITY_MESHES[kind]``)."""
    from fsi_cutfem.geometry.background import sized_box_mesh
    m = STABILITY_MESHES[kind] if m is None else m
    if kind == "graded":  # nx cells along x; in y cells of h_band below y_band, h above
        from fsi_cutfem.geometry.background import _band_density_integral
        ratio = m["h"] / m["h_band"]
        ny = int(np.ceil(_band_density_integral(0.0, 1.0, 0.0, m["y_band"], ratio)
                         / m["h_band"] / ratio - 1e-9))
        return box_mesh((0.0, 0.0), (length, 1.0), (m["nx"], ny), comm=comm,
                        grading={"y": ("band", 0.0, m["y_band"], ratio)})
    if kind == "uniform":
        return box_mesh((0.0, 0.0), (length, 1.0), (m["nx"], int(round(1.0 / m["h"]))),
                        comm=comm)
    if kind == "band":
        from fsi_cutfem.geometry.refinement import refine_band
        msh, ft = box_mesh((0.0, 0.0), (length, 1.0), (m["nx"], int(round(1.0 / m["h"]))),
                           comm=comm)
        rm = refine_band(msh, ft, lambda x: x[1] <= m["y_band"], levels=m["levels"],
                         periodic=True)
        return rm.mesh, rm.facet_tags
    raise ValueError(f"unknown stability mesh {kind!r}")


def couette_disturbance_run(kind: str, p: dict = STABILITY, comm=MPI.COMM_WORLD,
                            mesh: dict | None = None, quick: bool = False) -> dict:
    """The disturbed Couette flow: c = C + eps Re(c_hat(y) exp(i k x)) with c_hat the slowest
    eigenmode (max |c_hat| = 1), u = U y, stepped by BDF2 to T; the L2 norm of c - C over
    time and the decay rate fitted to log of it over the window (least squares)."""
    import os
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from fsi_cutfem.fluid.couette_stability import eigenmode, slowest_decay_rate
    import ufl
    import dolfinx.fem as fem
    Wi, beta, k = p["Wi"], p["beta"], p["kH"]
    lam = Wi  # H = U = 1
    length = 2.0 * np.pi / k
    sr = slowest_decay_rate(Wi, beta, k)
    mode = eigenmode(Wi, beta, k, s=sr.eigenvalue)
    msh, ft = stability_mesh(kind, length, comm, mesh)
    model = OldroydB(eta_s=beta, G=(1.0 - beta) / lam, lam=lam, time_scheme="bdf2")
    st = CutStokes(msh, NO_SOLID, model,
                   dirichlet=(ft, {BOTTOM: lambda x: np.zeros((2, x.shape[1])),
                                   TOP: lambda x: np.vstack([np.ones(x.shape[1]),
                                                             np.zeros(x.shape[1])])}),
                   periodic=ft, pressure_point=(_interior_vertex(msh), 0.0),
                   newton_atol=1e-13, newton_rtol=1e-10)
    C = np.array([1.0 + 2.0 * Wi ** 2, Wi, 1.0])
    # the start state: the base flow and the disturbed conformation
    W = st.W
    Vu, umap = W.sub(0).collapse()
    uf = fem.Function(Vu)
    uf.interpolate(lambda x: np.vstack([x[1], np.zeros(x.shape[1])]))
    st.w.x.array[np.asarray(umap).ravel()] = uf.x.array
    VG, gmap = W.sub(2).collapse()
    gf = fem.Function(VG)
    gf.interpolate(lambda x: np.vstack([np.zeros(x.shape[1]), np.ones(x.shape[1]),
                                        np.zeros(x.shape[1]), np.zeros(x.shape[1])]))
    st.w.x.array[np.asarray(gmap).ravel()] = gf.x.array
    cmap, X, _, _ = st._conformation_maps()
    ch = mode.at(np.clip(X[:, 1], 0.0, 1.0))  # (3, n)
    dist = p["eps"] * np.real(ch * np.exp(1j * k * X[:, 0]))
    st.w.x.array[cmap] = C[None, :] + dist.T
    st.w.x.scatter_forward()
    Cm = ufl.as_matrix([[C[0], C[1]], [C[1], C[2]]])
    d = ufl.split(st.w)[3] - Cm
    norm_form = fem.form(ufl.inner(d, d) * ufl.dx(domain=msh))

    def norm():
        return math.sqrt(comm.allreduce(fem.assemble_scalar(norm_form), MPI.SUM))

    T = 3.0 * lam if quick else p["T"] * lam
    dt = p["dt"] * lam
    ts, ns, its = [0.0], [norm()], []
    t0 = time.perf_counter()
    nsteps = int(round(T / dt))
    for i in range(nsteps):
        r = st.step(dt)
        its.append(len(r.newton) - 1)
        ts.append(st.t / lam)
        ns.append(norm())
        if (i + 1) % max(1, nsteps // 10) == 0:
            _log(f"stability {kind}: t = {st.t / lam:.1f} lambda, |c - C| = {ns[-1]:.3e}")
    secs = time.perf_counter() - t0
    lam_min = min(v for _, v in st.min_eigenvalue_history)
    res = {"mesh": kind, "mesh_parameters": mesh or STABILITY_MESHES[kind],
            "cells": msh.topology.index_map(2).size_global,
            "dofs": W.dofmap.index_map.size_global, "steps": nsteps, "seconds": secs,
            "seconds_per_step": secs / nsteps, "newton_per_step": float(np.mean(its)),
            "t_over_lambda": ts, "norm": ns,
            "eigen_rate": sr.rate, "eigenvalue": [sr.eigenvalue.real, sr.eigenvalue.imag],
            "min_eigenvalue": lam_min}
    fit_decay(res, (0.3 * T / lam, T / lam) if quick else p["fit"])
    return res


#: the fit leaves out the norms within this factor of the smallest one: the round-off floor
#: of the disturbance (|c - C| ~ 1e-10 against |C| ~ 1e3 here), where the decay flattens
FIT_FLOOR_FACTOR = 100.0


def fit_decay(r: dict, window) -> dict:
    """The decay rate of a run (least squares of log |c - C| over the window, without the
    points near the round-off floor), whether it decays, and the growing steps in the window
    (a shoulder)."""
    t, n = np.array(r["t_over_lambda"]), np.array(r["norm"])
    lo, hi = window
    sel = (t >= lo) & (t <= hi) & (n > FIT_FLOOR_FACTOR * n.min())
    slope = float(np.polyfit(t[sel], np.log(n[sel]), 1)[0]) if sel.sum() >= 2 else float("nan")
    dlog = np.diff(np.log(n))
    r.update({"decay_rate": slope, "fit_window": [float(t[sel].min()), float(t[sel].max())]
              if sel.any() else None,
              "decay_rate_rel_err": abs(slope / r["eigen_rate"] - 1.0),
              "decays": bool(n[-1] < n[0]),
              "growing_steps_after_fit_start": int((dlog[t[1:] > lo] > 0).sum()),
              "max_growth_from_start": float(n.max() / n[0])})
    return r


def refit_stability(path: Path) -> dict:
    """Recompute the decay rates of a stored stability study with the current
    :data:`STABILITY` window and :data:`FIT_FLOOR_FACTOR` (no run is repeated)."""
    import json
    out = json.loads(Path(path).read_text())
    for r in out["runs"].values():
        fit_decay(r, STABILITY["fit"])
    main = out["runs"]["graded"]
    out.update({k: main[k] for k in ("decay_rate", "eigen_rate", "decay_rate_rel_err")})
    out["parameters"]["fit"] = list(STABILITY["fit"])
    out["fit_floor_factor"] = FIT_FLOOR_FACTOR
    return out


def _interior_vertex(msh) -> tuple[float, float]:
    """A mesh vertex near the middle of the box (off the periodic sides): the pressure pin."""
    x = msh.geometry.x[:, :2]
    lo, hi = msh.comm.allreduce(x.min(axis=0), MPI.MIN), msh.comm.allreduce(x.max(axis=0),
                                                                            MPI.MAX)
    mid = 0.5 * (lo + hi)
    d = np.linalg.norm(x - mid, axis=1) if x.size else np.zeros(0)
    i = int(np.argmin(d)) if d.size else -1
    cand = msh.comm.allgather((float(d[i]), tuple(x[i])) if i >= 0 else (np.inf, (0.0, 0.0)))
    return min(cand)[1]


def study_stability(quick: bool) -> dict:
    out = {"parameters": STABILITY, "runs": {}}
    kinds = ["graded"] if quick else ["graded", "band", "uniform"]
    for kind in kinds:
        out["runs"][kind] = couette_disturbance_run(kind, quick=quick)
        r = out["runs"][kind]
        _log(f"stability {kind}: decay rate {r['decay_rate']:.4f} / lambda against the "
             f"eigenvalue's {r['eigen_rate']:.4f} (rel err {r['decay_rate_rel_err']:.3f})")
    main = out["runs"]["graded"]
    out.update({k: main[k] for k in ("decay_rate", "eigen_rate", "decay_rate_rel_err")})
    out["min_eigenvalue"] = min(r["min_eigenvalue"] for r in out["runs"].values())
    # the cost against a Newtonian solve on the same (graded) mesh
    msh, ft = stability_mesh("graded", 2 * np.pi / STABILITY["kH"])
    t0 = time.perf_counter()
    stn = CutStokes(msh, NO_SOLID, Newtonian(1.0),
                    dirichlet=(ft, {BOTTOM: lambda x: np.zeros((2, x.shape[1])),
                                    TOP: lambda x: np.vstack([np.ones(x.shape[1]),
                                                              np.zeros(x.shape[1])])}),
                    periodic=ft, pressure_point=(_interior_vertex(msh), 0.0))
    t1 = time.perf_counter()
    stn.solve()
    t2 = time.perf_counter()
    out["cost"] = {"dofs_viscoelastic": main["dofs"],
                   "dofs_newtonian": stn.W.dofmap.index_map.size_global,
                   "seconds_per_step_viscoelastic": main["seconds_per_step"],
                   "seconds_newtonian_solve": t2 - t1, "seconds_newtonian_setup": t1 - t0,
                   "time_ratio_per_step": main["seconds_per_step"] / (t2 - t1)}
    if MPI.COMM_WORLD.rank == 0:
        _stability_png(out, ROOT / ("output" if quick else "results") /
                       "viscoelastic_stability.png")
    return out


def _stability_png(out: dict, path: Path) -> None:
    """Figure 6.7's analogue: log of the disturbance norm against t / lambda per mesh, with
    the slope of the slowest eigenvalue."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind, r in out["runs"].items():
        ax.semilogy(r["t_over_lambda"], np.array(r["norm"]) / r["norm"][0],
                    label=f"{kind} mesh (rate {r['decay_rate']:.3f} / lambda)")
    r = out["runs"]["graded"]
    t = np.array(r["t_over_lambda"])
    ax.semilogy(t, np.exp(r["eigen_rate"] * t), "k--",
                label=f"slowest eigenvalue, Re s = {r['eigen_rate']:.3f} / lambda")
    ax.set_xlabel("t / lambda [-]")
    ax.set_ylabel("||c - c_s||_L2 / its initial value [-]")
    p = out["parameters"]
    ax.set_title(f"Disturbed Couette flow, Oldroyd-B, Wi = {p['Wi']:g}, beta = {p['beta']:g}, "
                 f"kH = {p['kH']:g}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


#: the refinement study: coarse side, band width around the cylinder, largest Wi
REFINE_H0, REFINE_WIDTH, REFINE_WI = 0.4, 1.0, 0.3

STUDIES = {"couette": study_couette, "giesekus-shear": study_giesekus_shear,
           "stability": study_stability, "obstacle": study_obstacle,
           "refinement": study_refinement}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=list(STUDIES))
    ap.add_argument("--quick", action="store_true", help="fewer and smaller cases")
    ap.add_argument("--json", default=None, help="results file (default results/"
                    "viscoelastic_<study>.json; --quick: output/...)")
    ap.add_argument("--h", default=None, help="obstacle: comma-separated cell sizes to run "
                    "(e.g. 0.05); the other meshes are taken from the existing results file")
    ap.add_argument("--ladders-only", action="store_true", help="obstacle with --h: run the "
                    "Wi ladders only (the Newtonian drag and limits of those meshes are kept)")
    ap.add_argument("--refit", action="store_true", help="stability: recompute the decay "
                    "rates of the stored results with the current fit window; obstacle: the "
                    "derived keys of the stored ladders (no new run)")
    a = ap.parse_args(argv)
    stem = f"viscoelastic_{a.study.replace('-', '_')}"
    path = Path(a.json) if a.json else (ROOT / (f"output/{stem}_quick.json" if a.quick
                                                else f"results/{stem}.json"))
    if a.refit and a.study == "obstacle":  # the derived keys of the stored ladders
        import json
        res = obstacle_derived(json.loads(path.read_text()))
        write_json(path, res)
        _log(f"refitted {path}")
        return res
    if a.refit:
        if a.study != "stability":
            ap.error("--refit is for the stability and obstacle studies")
        res = refit_stability(path)
        write_json(path, res)
        if MPI.COMM_WORLD.rank == 0:
            _stability_png(res, path.with_suffix(".png"))
        _log(f"refitted {path}: rate {res['decay_rate']:.4f} against {res['eigen_rate']:.4f}")
        return res
    t0 = time.perf_counter()
    import inspect

    def save(partial):
        write_json(path, {**partial, "partial": True, "quick": a.quick,
                          "ranks": MPI.COMM_WORLD.size})
    fn = STUDIES[a.study]
    if a.h:  # obstacle: run only these meshes, keep the others from the results file
        import json
        if a.study != "obstacle":
            ap.error("--h is for the obstacle study")
        prev = json.loads(path.read_text()) if path.exists() else None
        res = fn(a.quick, save, only_h=set(a.h.split(",")), merge_from=prev,
                 only_ladders=a.ladders_only)
    else:
        res = fn(a.quick, save) if "save" in inspect.signature(fn).parameters else fn(a.quick)
    res["wall_time_s"] = time.perf_counter() - t0
    res["quick"] = a.quick
    res["ranks"] = MPI.COMM_WORLD.size
    write_json(path, res)
    _log(f"wrote {path}")
    return res


if __name__ == "__main__":
    main()
