"""Shear-thinning (Carreau) fluids on cut cells and in the cilium FSI (issue 19; thesis 2.1.1,
6.1-6.2, 7.1).

The fluid model is :class:`fsi_cutfem.forms.rheology.Carreau`, eta(gamma_dot) = eta_inf +
(eta_0 - eta_inf) (1 + (lambda gamma_dot)^2)^((n - 1) / 2) (the usual form; the module doc of
``fsi_cutfem.forms.rheology`` says why not eq. 2.6 as printed).

Studies (positional ``STUDY``; default ``all`` = channel, newton, kappa, cost, scaling, ch7):

* ``channel``: pressure-driven plane channel flow (the pressure gradient G as a body force,
  walls no-slip, inflow/outflow the exact profile) against the semi-analytic profile of
  :func:`fsi_cutfem.fluid.analytic.channel_profile`: once on a fitted mesh (walls on the mesh
  boundary, strong no-slip) and once between two parallel walls tilted by 20 degrees that cut
  the background mesh (weak no-slip, modified GW with the local kappa).
  ``CHANNEL_MODEL``: eta_0 = 1 Pa s, eta_inf = 0.01 Pa s, lambda = 1 s, n = 0.5, G = 10 Pa/m
  (the wall shear rate 23 s^-1 of the H = 1 m channel: lambda gamma_dot from 0 at the centre to
  23 at the walls).
* ``newton``: Newton's residuals for eta_0 / eta_inf = 1, 10, 1e3, 7e4 (n = 0.2, the saliva
  index) on the fitted channel (N = 16) and on the first steps of a chapter-7 cilium
  (``CILIUM_STEP_SCENE``, the saliva parameters with eta_inf = eta_0 / ratio; at 7e4 also with
  the monolithic line search); the automatic continuation in eta_0 / eta_inf is reported
  where it ran.
* ``kappa``: the choice of the GW parameter kappa for a shear-rate-dependent viscosity. A
  manufactured cylinder: the velocity and pressure of the Stokes cylinder of thesis eq. 4.57
  (``demos/cylinder.py``) with the body force that makes them a Carreau solution
  (f = -div sigma_carreau(u, p)); eta_0 = 1, n = 0.2, lambda = 100 s, eta_0 / eta_inf = 1e3
  and 7e4 (saliva's ratio): the local viscosity at the cylinder is 1e-3 ... 2e-2 eta_0. For
  each choice (local, zero_shear, infinite_shear) kappa is scaled by 1e-2 ... 1e3 and the
  relative L2 velocity error measured on two meshes.
* ``cost``: the default scene's first ``COST_STEPS`` steps with the Newtonian fluid and with
  ``COST_MODEL`` (a Carreau fluid with the same zero-shear viscosity, thinned ~3x at the
  cilium), run one after the other in this process: time per step and Newton iterations.

* ``scaling``: the step-force start-up (``demos/step_force.py``'s scene and cases) of a
  Carreau cilium (``SCALING_MODEL``) at f0 = 1e3, 4e3, 1.6e4 N m^-3, scaled with the viscosity
  eta_* at the characteristic shear stress f0 L (thesis 7.1), against the Newtonian base case
  (eta = 1 Pa s, f0 = 4e3): the largest difference of the scaled curves over t f0 L / eta_* <=
  1, relative to the base's largest scaled velocity (the step-force study's collapse measure).

* ``ch7``: the chapter-7 two-stroke result (thesis 7.1, figures 7.4, 7.6) collected from the
  run folders ``output/ch7/{newtonian,saliva}_f{F1}_band`` (:func:`study_ch7`; the runs take
  hours each and are made by the command it lists for each missing one).

Usage:
    .venv/bin/python demos/shear_thinning.py [STUDY] [--quick] [--json PATH]

JSON (default ``results/shear_thinning.json``; a run updates the keys of its studies and
keeps the others):

* ``channel``: ``h`` (cell size of the N x N meshes), ``err_u`` (relative L2 velocity error),
  ``rate`` (log2 ratio of the last two), ``newton`` (residual histories), ``tilted`` (the same
  for the cut-wall channel, plus ``angle_deg``), ``model``.
* ``newton``: ``{ratio: [residuals]}`` for the channel, ``quadratic`` ({ratio: r_{k+1} / r_k^2
  of the last iterations}), ``continuation`` ({ratio: stages}), ``cilium`` ({ratio:
  {"iterations" per step, "residuals" [fluid, solid] per iteration and step,
  "retried_iterations" per step (those of a failed first attempt from the predictor's
  extrapolation, see ``MonolithicFSI.step``), "failed" (the message, if a step failed)}}),
  ``cilium_line_search`` (the same at 7e4 with the line search).
* ``kappa``: ``{ratio: {choice: {"factor": [...], "err_u": {h: [...]}, "kappa_range": [min,
  max] of kappa_K over the cut cells}}}``, ``accurate_factor_range`` ({ratio: {choice: [lo,
  hi] of the factors whose error is within 2x of the best of all choices at the finest h}}),
  ``h``.
* ``cost_ratio`` (Carreau / Newtonian time per step), ``newton_ratio``, ``cost`` ({model:
  {"steps", "newton_per_step", "seconds_per_step", "ranks"}}).
* ch7 (top level): ``f1`` (the values with a run), ``q_newtonian``, ``q_carreau`` (the net flow
  [m^2] of the last complete cycle per f1, None without a run), ``efficiency_newtonian``,
  ``efficiency_carreau`` (of that cycle: net flow / flow moved both ways), ``cycles_to_periodic``
  ({run: the run's periodic_after_cycle, None while not periodic}), ``runs`` ({run: per-cycle
  q, efficiency, flow moved both ways (``displaced_per_cycle``, m^2), periodicity change,
  ``eta_range`` (the smallest and largest viscosity of the run, Pa s; None if Newtonian),
  status, cycles, steps, wall time}), ``missing`` (the
  commands of the runs not made yet).
* ``scaling``: ``cases`` (name, eta (the scale eta_*), f0, ``gamma_dot_star``, steps,
  status, ``u0_scaled``, ``eta_cilium``), ``curves`` ({name: {t, tip_u}}),
  ``collapse_vs_newtonian`` ({name: max relative difference}), ``collapse_spread`` (its
  largest value), ``u0_scaled_spread``; the same collapse with the viscosity the cilium sees
  instead of eta_* (``eta_cilium``: the median over the run of the time series' eta_min, the
  viscosity at the most sheared point): ``collapse_vs_newtonian_eta_cilium``,
  ``collapse_spread_eta_cilium``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid import CutStokes
from fsi_cutfem.fluid.analytic import channel_profile
from fsi_cutfem.forms.rheology import Carreau, cauchy_stress
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh
from fsi_cutfem.io import write_json

ROOT = Path(__file__).resolve().parents[1]
CHANNEL_MODEL = Carreau(eta_0=1.0, eta_inf=0.01, lam=1.0, n=0.5)
CHANNEL_G = 10.0
TILT_DEG, TILT_WIDTH = 20.0, 0.5
RATIOS = (1.0, 10.0, 1e3, 7e4)
KAPPA_FACTORS = (1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3)
KAPPA_CHOICES = ("local", "zero_shear", "infinite_shear")
COST_STEPS = 30
#: Carreau of the cost study: eta_0 = the default scene's eta = 1 Pa s; the default scene's
#: shear rates at the cilium, ~1e3 s^-1, thin it ~3x (lambda gamma_dot ~ 1 ... 10)
COST_MODEL = {"eta_0": 1.0, "eta_inf": 0.1, "lambda": 1e-3, "n": 0.5}


def _log(msg):
    if MPI.COMM_WORLD.rank == 0:
        print(msg, flush=True)


def _rel_l2(st, exact) -> float:
    """Relative L2 velocity error over Omega_f against ``exact`` (UFL, or a callable
    interpolated in P6)."""
    if not isinstance(exact, ufl.core.expr.Expr):
        V = fem.functionspace(st.msh, ("Lagrange", 6, (2,)))
        ue = fem.Function(V)
        ue.interpolate(exact)
    else:
        ue = exact
    uh = ufl.split(st.w)[0]
    ci = st.ci
    e2 = ci.form(ufl.inner(uh - ue, uh - ue) * ci.dx, follow=False).assemble_scalar()
    n2 = ci.form(ufl.inner(ue, ue) * ci.dx, follow=False).assemble_scalar()
    return float(np.sqrt(e2 / n2))


# ---------------------------------------------------------------------------- channel
def channel_fitted(N: int, model=CHANNEL_MODEL, G: float = CHANNEL_G, comm=MPI.COMM_WORLD):
    """The fitted channel on [0, 1] x [0, 1]: (error, Newton residuals, continuation)."""
    H = 1.0
    prof = channel_profile(model, G, H)

    def ex(x):
        return np.stack([prof(np.clip(x[1], 0.0, H)), 0 * x[0]])
    msh, ft = box_mesh((0, 0), (1.0, H), (N, N), comm=comm)
    # no solid inside the box: every cell is an uncut fluid cell
    st = CutStokes(msh, SolidBoundary.circle((5.0, 5.0), 0.1), model,
                   dirichlet=(ft, {t: ex for t in (BOTTOM, TOP, LEFT, RIGHT)}),
                   body_force=(G, 0.0), max_newton=40)
    res = st.solve()
    return _rel_l2(st, ex), res.newton, res.continuation


def channel_tilted(N: int, model=CHANNEL_MODEL, G: float = CHANNEL_G, comm=MPI.COMM_WORLD,
                   angle_deg: float = TILT_DEG, width: float = TILT_WIDTH):
    """The channel between two parallel cut walls (solid slabs outside the strip)."""
    th = np.deg2rad(angle_deg)
    t = np.array([np.cos(th), np.sin(th)])
    m = np.array([-np.sin(th), np.cos(th)])
    lo = np.array([0.5, 0.5]) - 0.5 * width * m  # a point on the lower wall
    prof = channel_profile(model, G, width)

    def ex(x):  # the profile across the strip, continued beyond its walls
        xi = (x[0] - lo[0]) * m[0] + (x[1] - lo[1]) * m[1]
        U = prof(np.clip(xi, -0.5 * width, 1.5 * width))
        return np.stack([U * t[0], U * t[1]])

    def slab(off, side):  # the solid beyond the wall line lo + off m (counter-clockwise)
        p0, Lb = lo + off * m, 3.0
        P = np.array([p0 - Lb * t, p0 + Lb * t, p0 + Lb * t + side * Lb * m,
                      p0 - Lb * t + side * Lb * m])
        area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
        return P if area > 0 else P[::-1]
    b = SolidBoundary.merge([SolidBoundary.polygon(slab(0.0, -1)),
                             SolidBoundary.polygon(slab(width, 1))])
    msh, ft = box_mesh((0, 0), (1.0, 1.0), (N, N), comm=comm)
    st = CutStokes(msh, b, model, dirichlet=(ft, {tg: ex for tg in (BOTTOM, TOP, LEFT, RIGHT)}),
                   body_force=(G * t[0], G * t[1]), max_newton=40)
    res = st.solve()
    return _rel_l2(st, ex), res.newton, res.continuation


def study_channel(quick: bool) -> dict:
    Ns = (8, 16) if quick else (8, 16, 32)
    out = {"model": CHANNEL_MODEL.parameters, "G": CHANNEL_G}
    for name, fn, Ns_ in (("fitted", channel_fitted, Ns), ("tilted", channel_tilted, Ns)):
        rows = {"h": [], "err_u": [], "newton": [], "continuation": []}
        for N in Ns_:
            t0 = time.perf_counter()
            e, hist, cont = fn(N)
            rows["h"].append(1.0 / N)
            rows["err_u"].append(e)
            rows["newton"].append(hist)
            rows["continuation"].append(cont)
            _log(f"channel {name} N={N}: err_u {e:.3e}, Newton {len(hist) - 1} its, "
                 f"continuation {cont}, {time.perf_counter() - t0:.1f} s")
        rows["rate"] = float(np.log2(rows["err_u"][-2] / rows["err_u"][-1]))
        if name == "tilted":
            rows["angle_deg"], rows["width"] = TILT_DEG, TILT_WIDTH
            out["tilted"] = rows
        else:
            out.update(rows)
    return out


# ---------------------------------------------------------------------------- newton
def _ratio_model(ratio: float, lam: float) -> Carreau:
    return Carreau(eta_0=1.0, eta_inf=1.0 / ratio, lam=lam, n=0.2)


def _quadratic_constants(hist):
    """r_{k+1} / r_k^2 over the iterations after the first (quadratic convergence: bounded)."""
    h = [v for v in hist if v > 0]
    return [h[k + 1] / h[k] ** 2 for k in range(1, len(h) - 1)]


#: the chapter-7 cilium (L = 0.5 mm, G_s = 1 MPa, two-stroke force f1 = 4e5 N m^-3, dt1 =
#: 0.02 s, dt2 = 0.04 s, periodic 1 mm channel) at twice the thickness, T_c = 20 um, so that
#: the mesh that resolves it (h < T_c / 1.5) has a quarter of the cells of the thesis' case
CILIUM_STEP_SCENE = {
    "scene": {"name": "newton_cilium_step"},
    "domain": {"kind": "channel", "width": 1e-3, "height": 1e-3},
    "mesh": {"n": [76, 54], "band_y": [0.0, 5e-4, 3.0]},
    "cilium": [{"x": 5e-4, "length": 5e-4, "thickness": 2e-5, "model": "neo_hookean",
                "modulus": 1e6}],
    "actuation": {"type": "two_stroke", "f1": 4e5, "dt1": 0.02, "dt2": 0.04},
    "time": {"cycles": 1, "dt": 1e-5, "adaptive": True, "tolerance": 0.75},
    "output": {"plots": False},
}


def _cilium_steps(ratio: float, steps: int, line_search: bool) -> dict:
    """``steps`` steps of 1e-5 s of :data:`CILIUM_STEP_SCENE` in a Carreau fluid with the
    saliva parameters (eta_0 = 70 Pa s, lambda = 100 s, n = 0.2) but eta_inf = eta_0 / ratio:
    the monolithic Newton's iterations and residuals [fluid, solid] of each step."""
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import validate_scene
    sc = json.loads(json.dumps(CILIUM_STEP_SCENE))
    sc["fluid"] = {"model": "carreau", "eta_0": 70.0, "eta_inf": 70.0 / ratio,
                   "lambda": 100.0, "n": 0.2}
    sc["time"]["max_newton"] = 40
    sc = validate_scene(sc)
    comm = MPI.COMM_WORLD
    tmp = comm.bcast(tempfile.mkdtemp(prefix="shear_thinning_newton_") if comm.rank == 0
                     else None, root=0)
    sim = Simulation(sc, out=Path(tmp) / "run", comm=comm, progress=False)
    fsi = sim.fsi
    fsi.line_search = line_search
    out = {"iterations": [], "residuals": [], "retried_iterations": [],
           "line_search": line_search}
    t, dt = 0.0, 1e-5
    for _ in range(steps):
        try:
            rep = fsi.step(t + dt)
        except Exception as exc:  # a failed step is a result of this study
            out["failed"] = str(exc)
            break
        t += dt
        out["iterations"].append(rep.iterations)
        out["retried_iterations"].append(rep.retried_iterations)
        out["residuals"].append(rep.residuals)
    return out


def study_newton(quick: bool) -> dict:
    out = {"channel": {}, "quadratic": {}, "continuation": {}, "cilium": {}}
    ratios = RATIOS[:2] if quick else RATIOS
    for r in ratios:
        e, hist, cont = channel_fitted(16, model=_ratio_model(r, 1.0))
        out["channel"][f"{r:g}"] = hist
        out["quadratic"][f"{r:g}"] = _quadratic_constants(hist)
        out["continuation"][f"{r:g}"] = cont
        _log(f"newton channel ratio {r:g}: residuals {['%.2e' % v for v in hist]}, "
             f"continuation {cont}")
        t0 = time.perf_counter()
        out["cilium"][f"{r:g}"] = c = _cilium_steps(r, 1 if quick else 3, False)
        _log(f"newton cilium ratio {r:g}: {c['iterations']} {c.get('failed', '')} "
             f"({time.perf_counter() - t0:.0f} s)")
    if not quick:  # the line search at saliva's ratio
        r = RATIOS[-1]
        out["cilium_line_search"] = c = _cilium_steps(r, 3, True)
        _log(f"newton cilium ratio {r:g} with the line search: {c['iterations']} "
             f"{c.get('failed', '')}")
    return out


# ---------------------------------------------------------------------------- kappa
def _cylinder_module():
    spec = importlib.util.spec_from_file_location("cylinder", ROOT / "demos" / "cylinder.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def kappa_case(n: int, ratio: float, kappa, factor: float = 1.0,
               comm=MPI.COMM_WORLD) -> tuple[float, list]:
    """The manufactured Carreau cylinder on an n x n mesh of [-1, 1]^2: (err_u, kappa range)."""
    cyl = _cylinder_module()
    model = Carreau(eta_0=1.0, eta_inf=1.0 / ratio, lam=100.0, n=0.2, kappa=kappa,
                    kappa_factor=factor)
    msh, ft = box_mesh((-1, -1), (1, 1), (n, n), comm=comm)
    x = ufl.SpatialCoordinate(msh)
    ue, pe = cyl.exact_ufl(x)
    f = -ufl.div(cauchy_stress(model, ue, pe, model.parameters))

    def g(X):
        return cyl.exact_np(X)[0]
    st = CutStokes(msh, SolidBoundary.circle((0.0, 0.0), cyl.R), model,
                   dirichlet=(ft, {t: g for t in (LEFT, RIGHT, BOTTOM, TOP)}), body_force=f,
                   max_newton=40)
    st.solve()
    kap, _ = st.gw_kappa()
    lo = comm.allreduce(float(kap.min()) if kap.size else np.inf, MPI.MIN)
    hi = comm.allreduce(float(kap.max()) if kap.size else -np.inf, MPI.MAX)
    return _rel_l2(st, ue), [lo, hi]


def study_kappa(quick: bool) -> dict:
    ns = (32,) if quick else (32, 64)
    ratios = (1e3,) if quick else (1e3, 7e4)
    factors = (1e-1, 1.0, 10.0) if quick else KAPPA_FACTORS
    out = {"h": [2.0 / n for n in ns], "cases": {}, "accurate_factor_range": {}}
    for r in ratios:
        res = {}
        for choice in KAPPA_CHOICES:
            rows = {"factor": list(factors), "err_u": {}, "kappa_range": None}
            # kappa = factor x the choice's viscosity (per cut cell for "local")
            for n in ns:
                errs = []
                for fac in factors:
                    t0 = time.perf_counter()
                    e, krange = kappa_case(n, r, choice, factor=fac)
                    errs.append(e)
                    if fac == 1.0:
                        rows["kappa_range"] = krange
                    _log(f"kappa ratio {r:g} {choice} x{fac:g} n={n}: err_u {e:.3e} "
                         f"kappa {krange[0]:.3g}..{krange[1]:.3g} "
                         f"({time.perf_counter() - t0:.0f} s)")
                rows["err_u"][f"{2.0 / n:g}"] = errs
            res[choice] = rows
        out["cases"][f"{r:g}"] = res
        hf = f"{2.0 / ns[-1]:g}"
        best = min(min(res[c]["err_u"][hf]) for c in KAPPA_CHOICES)
        out["accurate_factor_range"][f"{r:g}"] = {
            c: _range([f for f, e in zip(factors, res[c]["err_u"][hf]) if e <= 2.0 * best])
            for c in KAPPA_CHOICES}
    return out


def _range(vals):
    return [min(vals), max(vals)] if vals else None


# ---------------------------------------------------------------------------- cost
def study_cost(quick: bool) -> dict:
    from fsi_cutfem.scenes import load_scene
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import validate_scene
    steps = 6 if quick else COST_STEPS
    out = {}
    for name in ("newtonian", "carreau"):
        sc = load_scene(ROOT / "scenes" / "default.toml", ["output.plots=false"])
        if name == "carreau":
            sc["fluid"] = {"model": "carreau", **COST_MODEL,
                           "inertia": False, "interface_scheme": "conservative"}
            sc = validate_scene(sc)
        tmp = tempfile.mkdtemp(prefix=f"shear_thinning_cost_{name}_")
        comm = MPI.COMM_WORLD
        tmp = comm.bcast(tmp, root=0)
        sim = Simulation(sc, out=Path(tmp) / "run", comm=comm, stop_after=steps, progress=False)
        t0 = time.perf_counter()
        sim.run()
        wall = time.perf_counter() - t0
        from fsi_cutfem.io import read_timeseries
        ts = read_timeseries(Path(tmp) / "run" / "timeseries.csv")
        nit = np.asarray(ts["newton"])[1:]
        out[name] = {"steps": int(nit.size), "newton_per_step": float(nit.mean()),
                     "seconds_per_step": wall / max(nit.size, 1), "ranks": comm.size}
        _log(f"cost {name}: {out[name]}")
    return {"cost": out, "cost_ratio": out["carreau"]["seconds_per_step"]
            / out["newtonian"]["seconds_per_step"],
            "newton_ratio": out["carreau"]["newton_per_step"]
            / out["newtonian"]["newton_per_step"]}


# ---------------------------------------------------------------------------- scaling
#: Carreau fluid of the scaling study: eta_0 = 1 Pa s (the step-force study's Newtonian
#: viscosity), thinning from gamma_dot ~ 1 / lambda = 100 s^-1; the characteristic shear rates
#: f0 L / eta_* of the cases are ~ 1e3 ... 1e5 s^-1
SCALING_MODEL = Carreau(eta_0=1.0, eta_inf=1e-3, lam=1e-2, n=0.5)
SCALING_F0 = (1e3, 4e3, 1.6e4)


def study_scaling(quick: bool) -> dict:
    """Thesis 7.1's scaling: with eta_* = eta(gamma_dot_*) at the characteristic shear stress
    eta_* gamma_dot_* = f0 L, the step-force start-up of a Carreau cilium (scaled velocity
    u eta_* / (f0 L^2) against t f0 L / eta_*) collapses onto the Newtonian one, as the
    Newtonian curves do for changed eta and f0 (demos/step_force.py, whose run_case is used:
    the same scene, G_s = 1e4 Pa, L = 0.5 m)."""
    from fsi_cutfem.fluid.analytic import shear_rate_at_stress
    spec = importlib.util.spec_from_file_location("step_force", ROOT / "demos" / "step_force.py")
    sf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sf)
    out_dir = ROOT / "output" / "shear_thinning_scaling"
    G, L = 1e4, 0.5
    base = sf.run_case("newtonian", G, 1.0, 4e3, L, out_dir)
    cases = [base]
    fl = {"model": "carreau", "eta_0": SCALING_MODEL.eta_0, "eta_inf": SCALING_MODEL.eta_inf,
          "lambda": SCALING_MODEL.lam, "n": SCALING_MODEL.n}
    for f0 in (SCALING_F0[1:2] if quick else SCALING_F0):
        gd = float(shear_rate_at_stress(SCALING_MODEL, np.array([f0 * L]))[0])
        eta_star = f0 * L / gd
        c = sf.run_case(f"carreau_f0={f0:g}", G, eta_star, f0, L, out_dir, fluid=fl)
        c["eta_star"], c["gamma_dot_star"] = eta_star, gd
        cases.append(c)
        _log(f"scaling f0 = {f0:g}: eta_* = {eta_star:.4g} Pa s, {c['status']}")

    def scaled(c):
        return (np.array(c["t"]) / c["t_visc"],
                np.array(c["tip_u"]) / (c["f0"] * c["L"] ** 2 / c["eta"]))
    ok = [c for c in cases[1:] if c["status"] == "finished"]
    collapse = {c["name"]: sf._interp_rel(c, base, scaled, 0.0, 1.0) for c in ok}
    u0 = [c["u0_scaled"] for c in ok]
    # why (not) collapsed: the viscosity the cilium actually sees. eta_min of the time series
    # is the viscosity at the most sheared point (at the cilium); its median over the run is
    # a measured scale, against eta_* read at the stress f0 L
    from fsi_cutfem.io import read_timeseries
    seen = {}
    for c in ok:
        ts = read_timeseries(out_dir / c["name"] / "timeseries.csv")
        eta_c = float(np.median(ts["eta_min"][1:]))
        c["eta_cilium"] = eta_c
        seen[c["name"]] = {**c, "eta": eta_c, "t_visc": eta_c / (c["f0"] * c["L"])}
    collapse_seen = {n: sf._interp_rel(c, base, scaled, 0.0, 1.0) for n, c in seen.items()}
    return {"model": SCALING_MODEL.parameters, "G": G, "L": L,
            "cases": [{k: v for k, v in c.items() if k not in ("t", "tip_u")} for c in cases],
            "curves": {c["name"]: {"t": c["t"], "tip_u": c["tip_u"]} for c in cases},
            "collapse_vs_newtonian": collapse,
            "collapse_spread": max(collapse.values()) if collapse else None,
            "eta_cilium": {n: c["eta"] for n, c in seen.items()},
            "collapse_vs_newtonian_eta_cilium": collapse_seen,
            "collapse_spread_eta_cilium": (max(collapse_seen.values()) if collapse_seen
                                           else None),
            "u0_scaled": {c["name"]: c["u0_scaled"] for c in cases},
            "u0_scaled_spread": (max(u0 + [base["u0_scaled"]]) / min(u0 + [base["u0_scaled"]])
                                 - 1.0) if u0 else None}


# ---------------------------------------------------------------------------- ch7
#: the f1 values of figure 7.6 [N m^-3] and the run folders the ch7 study reads
CH7_F1 = (2e5, 3e5, 4e5, 5e5)
CH7_FLUIDS = {"newtonian": "ch7_newtonian.toml", "carreau": "ch7_saliva.toml"}


def ch7_folder(fluid: str, f1: float) -> Path:
    name = "saliva" if fluid == "carreau" else fluid
    return ROOT / "output" / "ch7" / f"{name}_f{f1 / 1e5:g}e5_band"


def ch7_command(fluid: str, f1: float, cycles: int = 11) -> str:
    return (f".venv/bin/python benchmarks/ch7_cost.py --run-band-x 0.00035,0.0007,98 "
            f"--run-cycles {cycles} --scene scenes/{CH7_FLUIDS[fluid]} --set actuation.f1={f1:g} "
            f"--out {ch7_folder(fluid, f1).relative_to(ROOT)}")


def _eta_range(path: Path):
    """[min eta_min, max eta_max] over a run's time series [Pa s] (None: Newtonian run)."""
    from fsi_cutfem.io import read_timeseries
    try:
        ts = read_timeseries(path)
    except (OSError, ValueError):
        return None
    if "eta_min" not in ts:
        return None
    return [float(np.min(ts["eta_min"][1:])), float(np.max(ts["eta_max"][1:]))]


def study_ch7(quick: bool) -> dict:
    """Thesis 7.1, figures 7.4 and 7.6: net flow per cycle and efficiency of the two-stroke
    cilium in the Newtonian fluid and in saliva, read from the run folders that
    :func:`ch7_command` makes (``benchmarks/ch7_cost.py --run-band-x``: the chapter-7 scene on
    a mesh 3x finer only over the x range the cilium sweeps, measured equal to the shipped
    mesh to 4e-5 in q over the first cycle: ``results/ch7_cost.json``). A run takes hours
    (that file), so this study collects, it does not run: a missing or short run is listed
    with its command. ``quick`` changes nothing."""
    runs, missing = {}, []
    for fluid in CH7_FLUIDS:
        for f1 in CH7_F1:
            d = ch7_folder(fluid, f1)
            try:
                sm = json.loads((d / "summary.json").read_text())
            except (OSError, ValueError):
                missing.append(ch7_command(fluid, f1))
                continue
            runs[f"{fluid}_f1={f1:g}"] = {
                "fluid": fluid, "f1": f1, "dir": str(d.relative_to(ROOT)),
                "status": sm.get("status"), "cycles": sm.get("cycles"),
                # the backward-Euler steps' reading (the scene file says why: the
                # trapezoidal one carries an O(dt) remainder of the size of the net flow)
                "q_per_cycle": sm.get("q_per_cycle_steps", sm.get("q_per_cycle")),
                "efficiency_per_cycle": sm.get("efficiency_steps", sm.get("efficiency")),
                "q_per_cycle_trapezoidal": sm.get("q_per_cycle"),
                "displaced_per_cycle": sm.get("displaced_per_cycle_steps",
                                              sm.get("displaced_per_cycle")),
                "eta_range": _eta_range(d / "timeseries.csv"),
                "periodicity_change": sm.get("periodicity_change"),
                "periodic_after_cycle": sm.get("periodic_after_cycle"),
                "steps": sm.get("steps"), "newton_mean": sm.get("newton_iterations_mean"),
                "wall_time_s": sm.get("wall_time_s"), "dofs": sm.get("dofs")}
    f1s = sorted({r["f1"] for r in runs.values()})

    def last(fluid, key):
        out = []
        for f1 in f1s:
            r = runs.get(f"{fluid}_f1={f1:g}")
            out.append(r[key][-1] if r and r.get(key) else None)
        return out
    return {"runs": runs, "f1": f1s,
            "q_newtonian": last("newtonian", "q_per_cycle"),
            "q_carreau": last("carreau", "q_per_cycle"),
            "efficiency_newtonian": last("newtonian", "efficiency_per_cycle"),
            "efficiency_carreau": last("carreau", "efficiency_per_cycle"),
            "cycles_to_periodic": {n: r["periodic_after_cycle"] for n, r in runs.items()},
            "missing": missing}


STUDIES = {"channel": study_channel, "newton": study_newton, "kappa": study_kappa,
           "cost": study_cost, "scaling": study_scaling, "ch7": study_ch7}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", default="all", choices=[*STUDIES, "all"])
    ap.add_argument("--quick", action="store_true", help="small meshes and few cases (< 2 min)")
    ap.add_argument("--json", default=None, help="results file (default results/"
                    "shear_thinning.json; --quick: output/shear_thinning_quick.json)")
    a = ap.parse_args(argv)
    path = Path(a.json) if a.json else (ROOT / ("output/shear_thinning_quick.json" if a.quick
                                                else "results/shear_thinning.json"))
    names = list(STUDIES) if a.study == "all" else [a.study]
    data = {}
    if path.exists():
        data = json.loads(path.read_text())
    for name in names:
        t0 = time.perf_counter()
        res = STUDIES[name](a.quick)
        if name == "channel":
            data["channel"] = res
        elif name in ("cost", "ch7"):  # their keys at the top level (issue 19's names)
            data.update(res)
        else:
            data[name] = res
        data.setdefault("wall_time_s", {})[name] = time.perf_counter() - t0
        data["quick"] = a.quick
        if MPI.COMM_WORLD.rank == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, data)
    _log(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
