"""Fluid inertia on cut domains: the studies of issue 22 on fixed and moving rigid walls
(thesis eq. 3.2, appendix A; :mod:`fsi_cutfem.forms.inertia`, ``CutStokes(density=...)``).

Studies (positional ``STUDY``):

* ``manufactured``: the steady Navier-Stokes equations around the cut cylinder of
  ``demos/cylinder.py`` (eq. 4.57: an exact Stokes flow in [-1, 1]^2 around a disk of radius
  0.2; with the body force f = rho (grad u) u it is an exact Navier-Stokes flow too), for
  several densities (the Reynolds number Re = rho U L / eta with U = 1, L = 2, eta = 1) with
  the convection CIP on (gamma = 0.01, the default) and off, on n x n meshes. JSON: ``cases``
  ([{rho, Re, cip_gamma, n: [..], h: [..], cell_re: [..], err_u: [..], err_p: [..],
  newton: [..] (summed over the density ramp above rho = 100), seconds: [..], rates_u,
  rates_p (successive halvings), rate_u, rate_p (the two finest meshes), failure}]),
  ``cip_cost`` (the largest relative increase of err_u by the CIP over the cases).
* ``stokes-layer``: Stokes' second problem on a cut wall: the fluid above a wall line tilted
  by 20 degrees through the box [0, 1]^2 (solid below, cut), the wall oscillating along itself
  at U cos(omega t). The exact solution is the Stokes layer u = Re(U e^(i omega t)
  e^(-k eta)) t_wall (eta the distance from the wall) with k^2 = i omega / nu; for a time
  scheme the same form with i omega replaced by the scheme's symbol sigma(omega dt)
  (backward Euler: (1 - e^(-i omega dt)) / dt; BDF2: (3/2 - 2 e^(-i omega dt) + e^(-2 i omega
  dt) / 2) / dt) solves the time-discrete problem exactly, so the error against it is the
  spatial error alone. Runs start from that solution (two states for BDF2), impose it on the
  box sides and run one period. JSON: ``parameters``, ``spatial`` ({scheme: {n: [..], h:
  [..], err_u: [..] (relative L2 at t = T against the time-discrete solution), rates: [..],
  rate}}), ``temporal`` ({scheme: {n, steps_per_period: [..], err_u: [..] (against the
  continuous Stokes layer on the n = 32 mesh), rates}}).

* ``temporal-order``: a rigid disk (:data:`DISK`) crossing a channel with inertia, so cells
  are covered and uncovered every step (the history extended into the solid over an
  extension band): backward Euler and BDF2 with 10, 20, 40 steps against 8x the finest.
  JSON: ``parameters``, ``steps``, ``reference_steps``, ``Re`` (largest disk speed, its
  diameter), ``schemes`` ({scheme: {err_u: [..] (relative L2 at t_end over the fluid),
  rates, rate, newton_per_step, seconds, cut_s, reference_seconds}}), ``rate_be``,
  ``rate_bdf2``.
* ``galilean``: a disk translating with the walls of a periodic channel (:data:`GALILEAN`),
  BDF2 from the body frame's steady flow + U; at t_end the lab-frame flow against the body
  frame's steady flow + U (the steady Navier-Stokes solve on the same cut mesh, disk at its
  end position), RMS over sample points of the fluid. JSON: ``lab_vs_body``,
  ``spatial_error_scale`` (the body frame's n against 2n), ``ratio``, ``points``, ``steps``,
  ``newton_per_step``, ``lab_seconds``, ``reference``.

* ``reynolds``: the default rotating-force scene (``scenes/default.toml``) at Re = 0, 0.1,
  1, 10 (2 cycles) and at the extremes 0.01, 100, 1000 and 1e4 (half a cycle): the density for
  a target Re from the inertialess run's largest tip speed U0 (rho = Re eta / (U0 L)); the
  measured Re is lower where inertia slows the tip. JSON: ``U0``,
  ``cases`` ([{Re_target, density, Re (measured), max_tip_speed, q_per_cycle, q_last,
  q_rel_to_stokes, steps, rejected_steps, newton_mean, newton_max, dt_min, dt_median, dt_max,
  wall_time_s, wall_per_step_s, phase_time_s, status}]), ``extremes`` (the same without q),
  ``active_fluid_dofs`` ({stokes, inertia, band_share}: the extension band's extra dofs at
  t = 0, the cost of the history). Run folders:
  ``output/inertia_reynolds/Re_*``.

Usage:
    .venv/bin/python demos/inertia.py STUDY [--quick] [--json PATH]

JSON default: ``results/inertia_<study>.json`` (``--quick``: ``output/inertia_<study>_quick.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import ufl
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "demos"))

import fsi_cutfem  # noqa: E402,F401  (orders MPI before dolfinx)
import dolfinx.fem as fem  # noqa: E402
from fsi_cutfem.cut import SolidBoundary  # noqa: E402
from fsi_cutfem.fluid import CutStokes  # noqa: E402
from fsi_cutfem.forms.inertia import cell_reynolds_number, reynolds_number  # noqa: E402
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh  # noqa: E402
from fsi_cutfem.io import write_json  # noqa: E402


def _log(msg: str) -> None:
    if MPI.COMM_WORLD.rank == 0:
        print(f"[inertia] {msg}", flush=True)


def _rate(h, e) -> float:
    return float(np.log(e[-2] / e[-1]) / np.log(h[-2] / h[-1]))


# ---------------------------------------------------------------------------- manufactured
def manufactured_run(n: int, rho: float, cip_gamma: float = 0.01, comm=MPI.COMM_WORLD,
                     ramp: float = 100.0) -> dict:
    """The steady Navier-Stokes cylinder flow (module doc) on the n x n mesh: errors, Newton.

    Above rho = ``ramp`` the solve climbs to rho from rho = ramp in steps of sqrt(10),
    each from the previous solution (the manufactured source scales with rho, so the
    solver's own continuation in the density, which keeps the source, does not apply)."""
    import cylinder as cyl  # demos/cylinder.py: the exact flow (4.57)
    msh, ft = box_mesh((-1, -1), (1, 1), (n, n), comm=comm)
    x = ufl.SpatialCoordinate(msh)
    ue, pe = cyl.exact_ufl(x)

    def g(x):
        return cyl.exact_np(x)[0]
    t0 = time.perf_counter()
    rho_f = fem.Constant(msh, float(rho))  # the source's density
    st = CutStokes(msh, SolidBoundary.circle((0.0, 0.0), cyl.R), cyl.ETA,
                   dirichlet=(ft, {t: g for t in (LEFT, RIGHT, BOTTOM, TOP)}), pressure_mean=0.0,
                   density=rho, inertia_scheme="steady", cip_gamma=cip_gamma,
                   body_force=rho_f * ufl.grad(ue) * ue)
    ci = st.ci
    # the mean pressure of the exact solution over Omega_f (the same cut rules)
    st.pressure_mean = (ci.form(pe * ci.dx, follow=False).assemble_scalar()
                        / ci.form(fem.Constant(msh, 1.0) * ci.dx, follow=False).assemble_scalar())
    ladder = [rho]
    while ladder[0] > ramp * (1 + 1e-12):
        ladder.insert(0, max(ladder[0] / np.sqrt(10.0), ramp))
    newton = 0
    for r_k in ladder:
        rho_f.value = st.rho.value = r_k
        res = st.solve()
        newton += len(res.newton) - 1
    eu, ep = st.l2_errors(ue, pe)
    return {"err_u": eu, "err_p": ep, "newton": newton, "ramp": ladder,
            "seconds": time.perf_counter() - t0, "dofs": res.dofs}


def study_manufactured(quick: bool) -> dict:
    ns = [8, 16] if quick else [8, 16, 32, 64]
    rhos = [100.0] if quick else [1.0, 100.0, 1000.0]
    cases = []
    for rho in rhos:
        for gamma in (0.01, 0.0):
            c = {"rho": rho, "Re": reynolds_number(rho, 1.0, 2.0, 1.0), "cip_gamma": gamma,
                 "n": [], "h": [], "cell_re": [], "err_u": [], "err_p": [], "newton": [],
                 "seconds": [], "dofs": [], "failure": None}
            for n in ns:
                h = 2.0 / n
                try:
                    r = manufactured_run(n, rho, gamma)
                except RuntimeError as e:  # FluidNewtonError
                    c["failure"] = f"n = {n}: {e}"
                    _log(f"manufactured rho {rho:g} gamma {gamma:g} n {n}: failed: {e}")
                    break
                for k, v in (("n", n), ("h", h), ("cell_re", cell_reynolds_number(rho, 1.0, h,
                                                                                   1.0)),
                             ("err_u", r["err_u"]), ("err_p", r["err_p"]),
                             ("newton", r["newton"]), ("seconds", r["seconds"]),
                             ("dofs", r["dofs"])):
                    c[k].append(v)
                _log(f"manufactured rho {rho:g} gamma {gamma:g} n {n}: err_u {r['err_u']:.3e} "
                     f"err_p {r['err_p']:.3e} Newton {r['newton']} ({r['seconds']:.1f} s)")
            if len(c["h"]) >= 2:
                for f in ("u", "p"):
                    e = c[f"err_{f}"]
                    c[f"rates_{f}"] = [_rate(c["h"][i:i + 2], e[i:i + 2])
                                       for i in range(len(e) - 1)]
                    c[f"rate_{f}"] = c[f"rates_{f}"][-1]
            cases.append(c)
    incr = []
    for on in (c for c in cases if c["cip_gamma"] > 0):
        off = next(c for c in cases if c["rho"] == on["rho"] and c["cip_gamma"] == 0)
        m = min(len(on["err_u"]), len(off["err_u"]))
        incr += [on["err_u"][i] / off["err_u"][i] - 1.0 for i in range(m)]
    return {"exact": "demos/cylinder.py (4.57), f = rho (grad u) u", "U": 1.0, "L": 2.0,
            "eta": 1.0, "cases": cases, "cip_cost": max(incr) if incr else None}


# ---------------------------------------------------------------------------- stokes layer
#: the oscillating tilted cut wall: angle, a point of the wall line, the layer thickness
#: delta = sqrt(2 nu / omega), the wall speed amplitude, viscosity and density (nu = 1)
LAYER = {"angle_deg": 20.0, "p0": (0.5, 0.3), "delta": 0.25, "U": 1.0, "eta": 1.0, "rho": 1.0,
         "steps_per_period": 20}


def symbol(scheme: str, omega: float, dt: float | None) -> complex:
    """The time derivative of e^(i omega t) under the scheme (None: exact, i omega)."""
    if scheme is None or dt is None:
        return 1j * omega
    z = np.exp(-1j * omega * dt)
    if scheme == "backward_euler":
        return (1.0 - z) / dt
    if scheme == "bdf2":
        return (1.5 - 2.0 * z + 0.5 * z * z) / dt
    raise ValueError(scheme)


class StokesLayer:
    """u(x, t) = Re(U e^(i omega t) e^(-k eta)) t_wall, eta = (x - p0) . m the distance from the
    wall, k = sqrt(sigma / nu) with Re k > 0. Beyond the wall (eta < 0) the same formula
    continues the layer smoothly (the box-side data of cut cells there must be smooth, else
    their interpolation error is O(h)), cut off at eta = -delta, deep in the solid."""

    def __init__(self, p=LAYER, scheme=None, dt=None):
        th = np.deg2rad(p["angle_deg"])
        self.t_wall = np.array([np.cos(th), np.sin(th)])
        self.m = np.array([-np.sin(th), np.cos(th)])
        self.p0 = np.asarray(p["p0"], float)
        nu = p["eta"] / p["rho"]
        self.omega = 2.0 * nu / p["delta"] ** 2
        self.U, self.delta = p["U"], p["delta"]
        k = np.sqrt(symbol(scheme, self.omega, dt) / nu)
        self.k = k if k.real > 0 else -k

    def __call__(self, x, t):
        eta = np.maximum((x[0] - self.p0[0]) * self.m[0] + (x[1] - self.p0[1]) * self.m[1],
                         -self.delta)
        a = np.real(self.U * np.exp(1j * self.omega * t - self.k * eta))
        return np.vstack([a * self.t_wall[0], a * self.t_wall[1]])

    def ufl(self, x, t):
        eta = ufl.max_value((x[0] - self.p0[0]) * self.m[0] + (x[1] - self.p0[1]) * self.m[1],
                            0.0)
        kr, ki = self.k.real, self.k.imag
        a = self.U * ufl.exp(-kr * eta) * ufl.cos(self.omega * t - ki * eta)
        return ufl.as_vector([a * self.t_wall[0], a * self.t_wall[1]])


def _wall_solid(p=LAYER) -> SolidBoundary:
    th = np.deg2rad(p["angle_deg"])
    t = np.array([np.cos(th), np.sin(th)])
    m = np.array([-np.sin(th), np.cos(th)])
    p0, Lb = np.asarray(p["p0"], float), 3.0
    P = np.array([p0 - Lb * t, p0 - Lb * t - Lb * m, p0 + Lb * t - Lb * m, p0 + Lb * t])
    area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    return SolidBoundary.polygon(P if area > 0 else P[::-1])


def stokes_layer_run(n: int, scheme: str, steps: int, p=LAYER, comm=MPI.COMM_WORLD,
                     discrete: bool = True) -> dict:
    """One period of the oscillating wall on the n x n mesh with ``steps`` steps; the error
    at t = T against the time-discrete (``discrete``) or the continuous Stokes layer."""
    msh, ft = box_mesh((0, 0), (1, 1), (n, n), comm=comm)
    probe = StokesLayer(p)
    T = 2.0 * np.pi / probe.omega
    dt = T / steps
    ex = StokesLayer(p, scheme if discrete else None, dt if discrete else None)
    clock = {"t": 0.0}
    wall = ex.t_wall

    def u_fs(x):  # the wall velocity at the current time (GW: read at every assembly)
        a = p["U"] * np.cos(ex.omega * clock["t"])
        return np.broadcast_to(a * wall, np.asarray(x).shape).copy()

    def side(x):
        return ex(x, clock["t"])
    t0 = time.perf_counter()
    st = CutStokes(msh, _wall_solid(p), p["eta"], u_fs=u_fs,
                   dirichlet=(ft, {tg: side for tg in (LEFT, RIGHT, BOTTOM, TOP)}),
                   density=p["rho"], inertia_scheme=scheme)
    st.set_initial_velocity(lambda x: ex(x, 0.0),
                            (lambda x: ex(x, -dt)) if scheme == "bdf2" else None,
                            dt if scheme == "bdf2" else None)
    newton = []
    for k in range(steps):
        clock["t"] = (k + 1) * dt
        st.refresh_boundary_data()
        r = st.step(dt)
        newton.append(len(r.newton) - 1)
    x = ufl.SpatialCoordinate(msh)
    ue = ex.ufl(x, clock["t"])
    uh = ufl.split(st.w)[0]
    ci = st.ci
    num = ci.form(ufl.inner(uh - ue, uh - ue) * ci.dx, follow=False).assemble_scalar()
    den = ci.form(ufl.inner(ue, ue) * ci.dx, follow=False).assemble_scalar()
    return {"err_u": float(np.sqrt(num / den)), "newton_per_step": float(np.mean(newton)),
            "seconds": time.perf_counter() - t0, "dofs": st.W.dofmap.index_map.size_global,
            "T": T, "dt": dt}


def study_stokes_layer(quick: bool) -> dict:
    ns = [8, 16] if quick else [8, 16, 32, 64]
    out = {"parameters": {**LAYER, "omega": StokesLayer().omega}, "spatial": {},
           "temporal": {}}
    for scheme in ("backward_euler", "bdf2"):
        s = {"n": [], "h": [], "err_u": [], "newton_per_step": [], "seconds": []}
        for n in ns:
            r = stokes_layer_run(n, scheme, LAYER["steps_per_period"])
            for k, v in (("n", n), ("h", 1.0 / n), ("err_u", r["err_u"]),
                         ("newton_per_step", r["newton_per_step"]), ("seconds", r["seconds"])):
                s[k].append(v)
            _log(f"stokes layer {scheme} n {n}: err_u {r['err_u']:.3e} ({r['seconds']:.1f} s)")
        s["rates"] = [_rate(s["h"][i:i + 2], s["err_u"][i:i + 2]) for i in range(len(ns) - 1)]
        s["rate"] = s["rates"][-1]
        out["spatial"][scheme] = s
        steps = [10, 20] if quick else [10, 20, 40, 80]
        n_t = ns[-1] if quick else 32  # the temporal errors stay above this mesh's floor
        tm = {"n": n_t, "steps_per_period": [], "err_u": []}
        for m in steps:
            r = stokes_layer_run(n_t, scheme, m, discrete=False)
            tm["steps_per_period"].append(m)
            tm["err_u"].append(r["err_u"])
            _log(f"stokes layer {scheme} continuous, {m} steps: err_u {r['err_u']:.3e}")
        tm["rates"] = [float(np.log2(tm["err_u"][i] / tm["err_u"][i + 1]))
                       for i in range(len(steps) - 1)]
        out["temporal"][scheme] = tm
    return out


# ---------------------------------------------------------------------------- temporal order
#: the rigid disk crossing a channel: box [0, L] x [0, H], disk radius, its centre x0 and its
#: path y_c(t) = y0 + a s(t), s = (1 - cos(omega t))^2 / 4 (at rest with zero acceleration
#: at t = 0, so the flow is smooth in time), viscosity, density, end time (s = 1: across),
#: cells per unit length, extension layers (BDF2's two steps must stay inside the band: at
#: 10 steps on n = 16 the disk moves up to 1 cell per step, and 2 layers were measured too
#: few, the step refused)
DISK = {"L": 2.0, "H": 1.0, "R": 0.15, "x0": 1.0, "y0": 0.35, "a": 0.3, "omega": 2 * np.pi,
        "eta": 1.0, "rho": 10.0, "t_end": 0.5, "n": 16, "extension_layers": 3}


def disk_center(t: float, p=DISK) -> tuple[float, float]:
    s = (1.0 - np.cos(p["omega"] * t)) ** 2 / 4.0
    return p["x0"], p["y0"] + p["a"] * s


def disk_velocity(t: float, p=DISK) -> np.ndarray:
    w = p["omega"]
    ds = (1.0 - np.cos(w * t)) * np.sin(w * t) * w / 2.0
    return np.array([0.0, p["a"] * ds])


def disk_run(scheme: str, steps: int, p=DISK, comm=MPI.COMM_WORLD, msh=None) -> dict:
    """The disk of :data:`DISK` moved along its path to t_end in ``steps`` steps (re-cut
    before every step, the wall velocity the disk's); stress-free ends, no-slip walls."""
    if msh is None:
        msh, ft = box_mesh((0, 0), (p["L"], p["H"]), (int(p["n"] * p["L"]), int(p["n"] * p["H"])),
                           comm=comm)
    else:
        msh, ft = msh
    dt = p["t_end"] / steps
    clock = {"t": 0.0}

    def u_fs(x):
        v = disk_velocity(clock["t"], p)
        return np.broadcast_to(v, np.asarray(x).shape).copy()

    def zero(x):
        return np.zeros((2, x.shape[1]))

    def disk(t):
        return SolidBoundary.circle(disk_center(t, p), p["R"], nseg=32)
    t0 = time.perf_counter()
    st = CutStokes(msh, disk(0.0), p["eta"], u_fs=u_fs, dirichlet=(ft, {BOTTOM: zero, TOP: zero}),
                   density=p["rho"], inertia_scheme=scheme,
                   extension_layers=p["extension_layers"])
    newton, cut_s = [], 0.0
    for k in range(steps):
        clock["t"] = (k + 1) * dt
        tc = time.perf_counter()
        st.recut(disk(clock["t"]))
        cut_s += time.perf_counter() - tc
        r = st.step(dt)
        newton.append(len(r.newton) - 1)
    return {"solver": st, "newton_per_step": float(np.mean(newton)), "cut_s": cut_s,
            "seconds": time.perf_counter() - t0, "dofs": st.W.dofmap.index_map.size_global}


def _disk_speed_max(p=DISK) -> float:
    return float(max(abs(disk_velocity(t, p)[1]) for t in np.linspace(0, p["t_end"], 2001)))


def _velocity_l2_diff(st, ref_array) -> float:
    """||u - u_ref|| / ||u_ref|| over the fluid of st's (the common final) cut."""
    ref = fem.Function(st.W)
    ref.x.array[:] = ref_array
    u, ur = ufl.split(st.w)[0], ufl.split(ref)[0]
    ci = st.ci
    num = ci.form(ufl.inner(u - ur, u - ur) * ci.dx, follow=False).assemble_scalar()
    den = ci.form(ufl.inner(ur, ur) * ci.dx, follow=False).assemble_scalar()
    return float(np.sqrt(num / den))


def study_temporal_order(quick: bool) -> dict:
    p = dict(DISK)
    if quick:
        p["n"] = 8
    steps = [10, 20] if quick else [10, 20, 40]
    ref_factor = 8
    out = {"parameters": p, "steps": steps, "reference_steps": steps[-1] * ref_factor,
           "Re": reynolds_number(p["rho"], _disk_speed_max(p), 2 * p["R"], p["eta"]),
           "schemes": {}}
    msh = box_mesh((0, 0), (p["L"], p["H"]), (int(p["n"] * p["L"]), int(p["n"] * p["H"])))
    for scheme in ("backward_euler", "bdf2"):
        ref = disk_run(scheme, steps[-1] * ref_factor, p, msh=msh)
        ref_arr = ref["solver"].w.x.array.copy()
        _log(f"disk {scheme}: reference {steps[-1] * ref_factor} steps, "
             f"{ref['seconds']:.1f} s")
        rows = {"err_u": [], "newton_per_step": [], "seconds": [], "cut_s": []}
        for m in steps:
            r = disk_run(scheme, m, p, msh=msh)
            e = _velocity_l2_diff(r["solver"], ref_arr)
            for k, v in (("err_u", e), ("newton_per_step", r["newton_per_step"]),
                         ("seconds", r["seconds"]), ("cut_s", r["cut_s"])):
                rows[k].append(v)
            _log(f"disk {scheme} {m} steps: err_u {e:.3e} ({r['seconds']:.1f} s)")
        rows["rates"] = [float(np.log2(rows["err_u"][i] / rows["err_u"][i + 1]))
                         for i in range(len(steps) - 1)]
        rows["rate"] = rows["rates"][-1]
        rows["reference_seconds"] = ref["seconds"]
        out["schemes"][scheme] = rows
    out["rate_be"] = out["schemes"]["backward_euler"]["rate"]
    out["rate_bdf2"] = out["schemes"]["bdf2"]["rate"]
    return out


# ---------------------------------------------------------------------------- galilean
#: a disk translating at U along a periodic channel [0, L] x [0, H] whose walls move at U, the
#: flow driven by a body force G (Poiseuille centre speed G H^2 / (8 eta) = 1 without the
#: disk); in the disk's frame walls and disk rest and the flow is steady. Start x0, travel
#: U t_end (the disk stays off the periodic sides), BDF2 steps dt, n cells per unit length
GALILEAN = {"L": 2.0, "H": 1.0, "R": 0.2, "x0": 0.6, "U": 1.0, "G": 8.0, "eta": 1.0,
            "rho": 10.0, "t_end": 0.5, "dt": 0.02, "n": 16, "extension_layers": 2}


def _channel(p, n, comm):
    return box_mesh((0, 0), (p["L"], p["H"]), (int(n * p["L"]), int(n * p["H"])), comm=comm)


def galilean_body_frame(p, n: int, xc: float, comm=MPI.COMM_WORLD) -> CutStokes:
    """The steady flow in the disk's frame (walls and disk at rest) on the n mesh, the disk
    at x = xc: steady Navier-Stokes on the cut channel, periodic in x."""
    msh, ft = _channel(p, n, comm)

    def zero(x):
        return np.zeros((2, x.shape[1]))
    st = CutStokes(msh, SolidBoundary.circle((xc, 0.5 * p["H"]), p["R"], nseg=32), p["eta"],
                   dirichlet=(ft, {BOTTOM: zero, TOP: zero}), periodic=ft,
                   pressure_point=((0.5 * p["L"], p["H"]), 0.0), body_force=(p["G"], 0.0),
                   density=p["rho"], inertia_scheme="steady")
    st.solve()
    return st


def galilean_lab_frame(p, n: int, comm=MPI.COMM_WORLD) -> dict:
    """The lab frame: walls and disk at U, BDF2 from the body-frame solution + U at t = 0
    (both start states from the steady solutions of the disk at x0 and x0 - U dt), the disk
    re-cut at x0 + U t every step."""
    msh, ft = _channel(p, n, comm)
    U = p["U"]

    def wall(x):
        return np.vstack([np.full(x.shape[1], U), np.zeros(x.shape[1])])

    def u_fs(x):
        return np.broadcast_to(np.array([U, 0.0]), np.asarray(x).shape).copy()

    def disk(t):
        return SolidBoundary.circle((p["x0"] + U * t, 0.5 * p["H"]), p["R"], nseg=32)
    st = CutStokes(msh, disk(0.0), p["eta"], u_fs=u_fs, dirichlet=(ft, {BOTTOM: wall, TOP: wall}),
                   periodic=ft, pressure_point=((0.5 * p["L"], p["H"]), 0.0),
                   body_force=(p["G"], 0.0), density=p["rho"], inertia_scheme="bdf2",
                   extension_layers=p["extension_layers"])
    dt = p["dt"]
    starts = []
    for xc in (p["x0"], p["x0"] - U * dt):
        b = galilean_body_frame(p, n, xc, comm)
        V, vmap = b.W.sub(0).collapse()
        vals = b.w.x.array[np.asarray(vmap).ravel()].copy()
        vals[0::2] += U
        starts.append(vals)
    st.set_initial_velocity(starts[0], starts[1], dt)
    steps = int(round(p["t_end"] / dt))
    t0 = time.perf_counter()
    newton = []
    for k in range(steps):
        st.recut(disk((k + 1) * dt))
        newton.append(len(st.step(dt).newton) - 1)
    return {"solver": st, "steps": steps, "newton_per_step": float(np.mean(newton)),
            "seconds": time.perf_counter() - t0}


def _sample(st, pts) -> np.ndarray:
    """The velocity of a solver at points (serial)."""
    import dolfinx.geometry as geo
    from fsi_cutfem.fluid.sampling import evaluate_taylor_hood, reference_coordinates
    msh = st.msh
    tree = geo.bb_tree(msh, 2)
    coll = geo.compute_colliding_cells(msh, geo.compute_collisions_points(tree, pts), pts)
    cells = np.array([coll.links(i)[0] for i in range(pts.shape[0])], np.int32)
    ref = reference_coordinates(msh, cells, pts[:, :2])
    return evaluate_taylor_hood(st.w, cells, ref)[0]


def study_galilean(quick: bool) -> dict:
    """Lab frame at t_end against the body frame's steady flow + U (disk at the end position),
    at the sample points of the fluid 0.05 away from the disk and the walls; the spatial
    error scale is the body-frame difference between the n and 2n meshes there."""
    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("the galilean study samples points serially: run it on one rank")
    p = dict(GALILEAN)
    if quick:
        p.update(n=8, t_end=0.2, dt=0.04)
    n = p["n"]
    lab = galilean_lab_frame(p, n)
    xe = p["x0"] + p["U"] * p["t_end"]
    body = galilean_body_frame(p, n, xe)
    body2 = galilean_body_frame(p, 2 * n, xe)
    g = np.linspace(0.0, 1.0, 81)
    X, Y = np.meshgrid(g * p["L"], 0.05 + g * (p["H"] - 0.1))
    pts = np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], 1)
    keep = np.hypot(pts[:, 0] - xe, pts[:, 1] - 0.5 * p["H"]) > p["R"] + 0.05
    pts = pts[keep]
    u_lab = _sample(lab["solver"], pts)
    u_body = _sample(body, pts)
    u_body2 = _sample(body2, pts)
    u_body[:, 0] += p["U"]
    u_body2[:, 0] += p["U"]
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a * a, axis=1))))  # noqa: E731
    scale = rms(u_body - np.array([p["U"], 0.0]))  # the body-frame flow's size
    diff = rms(u_lab - u_body) / scale
    spatial = rms(u_body - u_body2) / scale
    return {"parameters": p, "points": int(pts.shape[0]), "lab_vs_body": diff,
            "spatial_error_scale": spatial, "ratio": diff / spatial,
            "newton_per_step": lab["newton_per_step"], "steps": lab["steps"],
            "lab_seconds": lab["seconds"],
            "reference": "the body-frame steady flow on the same cut mesh (CutStokes, "
                         "steady Navier-Stokes) + U; spatial scale: n against 2n"}


# ---------------------------------------------------------------------------- reynolds
#: Reynolds numbers of the default rotating-force scene: the science runs (2 cycles, q of the
#: second) and the extremes (half a cycle: convergence and step sizes only; inertia slows the
#: tip, so the measured Re, in the results, lies below the target)
RE_SCIENCE = (0.1, 1.0, 10.0)
RE_EXTREMES = (0.01, 100.0, 1000.0, 10000.0)


def _scene_run(overrides: list[str], out: Path, collect: bool = False) -> dict:
    """The default scene (scenes/default.toml) with overrides, run to its end; the summary and
    the step sizes the adaptive control chose. A finished run of the same scene in ``out``
    is reused; with ``collect`` nothing new is run (a missing run raises FileNotFoundError)."""
    import json
    from fsi_cutfem.io import read_timeseries
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import load_scene
    scene = load_scene(ROOT / "scenes" / "default.toml",
                       overrides + ["output.plots=false", "output.field_interval=1e3"])
    s = None
    try:
        old = json.loads((out / "summary.json").read_text())
        same = _agree(json.loads((out / "scene.json").read_text()),
                      json.loads(json.dumps(scene)))
        if old.get("status") == "finished" and same:
            s = old
    except (OSError, ValueError):
        pass
    if s is None:
        if collect:
            raise FileNotFoundError(f"no finished run of this case in {out}")
        if out.exists():
            import shutil
            shutil.rmtree(out)
        s = Simulation(scene, out=out, progress=False).run()
        if s.get("status") != "finished":
            raise RuntimeError(f"the run in {out} ended as {s.get('status')!r}")
    ts = read_timeseries(out / "timeseries.csv")
    dt = np.asarray(ts["dt"])[1:]
    return {"summary": s, "dt_min": float(dt.min()), "dt_max": float(dt.max()),
            "dt_median": float(np.median(dt)), "newton_max": int(np.max(ts["newton"]))}


def _agree(a, b) -> bool:
    """Two scenes agree on every key both have (a scene stored before a key with a default
    was added to the schema still matches)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return all(_agree(a[k], b[k]) for k in a.keys() & b.keys())
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_agree(x, y) for x, y in zip(a, b))
    return a == b


def study_reynolds(quick: bool, collect: bool = False, only=None) -> dict:
    """q per cycle of the default scene at Re = 0 and RE_SCIENCE (2 cycles), and the extremes
    RE_EXTREMES (half a cycle). The density of a target Re uses the largest tip speed U0 of the
    inertialess run: rho = Re eta / (U0 L); the measured Re (the run's own largest tip
    speed) is reported beside it."""
    root = ROOT / "output" / ("inertia_reynolds_quick" if quick else "inertia_reynolds")
    cyc = ["time.cycles=0.25"] if quick else []
    eta, L = 1.0, 0.5  # scenes/default.toml
    cases = []

    def case(re_target, rho, cycles_over):
        t0 = time.perf_counter()
        try:
            r = _scene_run(cyc + cycles_over + [f"fluid.density={rho!r}"],
                           root / f"Re_{re_target:g}",
                           collect or (only is not None and re_target not in only))
        except FileNotFoundError as e:  # --collect: not run (yet)
            return {"Re_target": re_target, "density": rho, "status": f"not run: {e}"}
        except Exception as e:  # a failed run is a result of the extremes study
            c = {"Re_target": re_target, "density": rho, "status": f"failed: {e}"}
            _log(f"reynolds {re_target:g}: failed: {e}")
            return c
        sm = r["summary"]
        c = {"Re_target": re_target, "density": rho, "status": sm["status"],
             "Re": sm["reynolds"], "max_tip_speed": sm["max_tip_speed"],
             "q_per_cycle": sm.get("q_per_cycle"), "steps": sm["steps"],
             "rejected_steps": sm["rejected_steps"],
             "newton_mean": sm["newton_iterations_mean"], "newton_max": r["newton_max"],
             "dt_min": r["dt_min"], "dt_median": r["dt_median"], "dt_max": r["dt_max"],
             "wall_time_s": sm["wall_time_s"],
             "wall_per_step_s": sm["wall_time_s"] / max(sm["steps"], 1),
             "phase_time_s": sm.get("phase_time_s")}
        _log(f"reynolds {re_target:g} (rho {rho:.4g}): Re {c['Re']:.4g}, q {c['q_per_cycle']}, "
             f"Newton {c['newton_mean']:.2f}, {c['wall_time_s']:.0f} s")
        return c
    base = case(0.0, 0.0, [])
    cases.append(base)
    U0 = base["max_tip_speed"]
    for re_t in ((1.0,) if quick else RE_SCIENCE):
        cases.append(case(re_t, re_t * eta / (U0 * L), []))
    extremes = []
    if not quick:
        for re_t in RE_EXTREMES:
            extremes.append(case(re_t, re_t * eta / (U0 * L), ["time.cycles=0.5"]))
    q0 = base["q_per_cycle"][-1] if base.get("q_per_cycle") else None
    for c in cases:
        q = c.get("q_per_cycle") or []
        c["q_last"] = q[-1] if q else None
        c["q_rel_to_stokes"] = (c["q_last"] / q0) if (q and q0) else None
    return {"scene": "scenes/default.toml", "U0": U0, "L": L, "eta": eta, "cases": cases,
            "extremes": extremes, "active_fluid_dofs": _band_dofs()}


def _band_dofs() -> dict:
    """Active fluid dofs of the default scene at t = 0 without and with inertia (the cost of
    the history: the extension band's dofs; there is no transport step)."""
    import tempfile
    from mpi4py import MPI as _MPI
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import load_scene
    out = {}
    for key, over in (("stokes", []), ("inertia", ["fluid.density=1.0"])):
        sc = load_scene(ROOT / "scenes" / "default.toml", over + ["output.plots=false"])
        with tempfile.TemporaryDirectory() as d:
            sim = Simulation(sc, out=Path(d) / "x", progress=False)
            fl = sim.fsi.fluid
            nown = fl.W.dofmap.index_map.size_local
            act = int(np.sum(~np.isin(np.arange(nown), fl.inactive)))
            out[key] = _MPI.COMM_WORLD.allreduce(act, _MPI.SUM)
    out["band_share"] = out["inertia"] / out["stokes"] - 1.0
    return out


STUDIES = {"manufactured": study_manufactured, "stokes-layer": study_stokes_layer,
           "temporal-order": study_temporal_order, "galilean": study_galilean,
           "reynolds": study_reynolds}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=sorted(STUDIES))
    ap.add_argument("--quick", action="store_true", help="coarse meshes only (a smoke run)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--collect", action="store_true", help="reynolds: only collect the "
                    "finished runs in output/inertia_reynolds (the others are reported as "
                    "not run)")
    ap.add_argument("--re", default=None, help="reynolds: comma-separated target Re to run "
                    "(the others are collected; two invocations with disjoint lists use two "
                    "cores)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    if (a.collect or a.re) and a.study != "reynolds":
        ap.error("--collect and --re are for the reynolds study")
    if a.study == "reynolds":
        only = None if a.re is None else {float(v) for v in a.re.split(",")}
        out = STUDIES[a.study](a.quick, collect=a.collect, only=only)
    else:
        out = STUDIES[a.study](a.quick)
    out["quick"] = a.quick
    out["ranks"] = MPI.COMM_WORLD.size
    out["seconds"] = time.perf_counter() - t0
    name = a.study.replace("-", "_")
    path = a.json or (ROOT / (f"output/inertia_{name}_quick.json" if a.quick
                              else f"results/inertia_{name}.json"))
    write_json(path, out)
    _log(f"wrote {path}")


if __name__ == "__main__":
    main()
