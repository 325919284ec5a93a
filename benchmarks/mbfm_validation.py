"""Validation of the body-fitted (MBFM) solver on rigid obstacles (issue 25).

Studies (all solid-free: the solver builds (u, p) only and solves Stokes on the fixed mesh):

* ``exact``: the cylinder of thesis 4.5.1 with the exact solution (4.57) (box [-1, 1]^2,
  R = 0.2, eta = 1, velocity data from the exact field on the four sides, the pressure fixed
  at (-1, -1) to the exact value; demos/cylinder.py). Meshes ``exact_cylinder(k)``: sizes
  divided by k (h = 0.08 / k on the cylinder, h_far = 0.25 / k, growth 0.3 / k, so the meshes
  are self-similar), curved (P2) and affine cells. Relative L2 errors of u and p (4.58-4.59)
  and of the drag (exact 4 pi eta) by the reaction and the boundary-integral methods.
* ``channel``: an independent computation: the channel [0, 4] x [0, 1] with a cylinder of
  radius 0.15 at (1, 0.5), parabolic inflow u_max = 1, stress-free outflow, no-slip walls,
  eta = 1. MBFM drag on refined meshes against the cut-cell solver
  (:class:`fsi_cutfem.fluid.CutStokes`, modified Gerstenberger-Wall, the same obstacle) on
  uniform background meshes of 4n x n squares.
* ``carreau``: the channel with a Carreau fluid (eta_0 = 1, eta_inf = 0.01, lambda = 1,
  n = 0.5): MBFM drag (and Newton iterations) on the refined meshes, against CutStokes on
  the finest background mesh, and the Newtonian eta_0 / eta_inf drags that bound it.

Usage:
    .venv/bin/python benchmarks/mbfm_validation.py [--quick] [--json PATH]

``--quick``: k = 1, 2, 4 and n = 32, 64 (4 minutes on the shared machine); default k = 1, 2, 4, 8 and
n = 32, 64, 128.

JSON keys (default ``results/mbfm_validation.json``):

- ``exact``: {``order2``, ``order1``: {``k``, ``dofs``, ``err_u``, ``err_p``, ``drag``
  (reaction, [Fx, Fy]), ``drag_traction``, ``err_drag``, ``err_drag_traction`` (relative
  to 4 pi), ``rate_u``, ``rate_p``, ``rate_drag``, ``rate_drag_traction`` (between
  consecutive meshes, log2 of the error ratio)}}.
- ``channel``: {``mbfm``: {``k``, ``dofs``, ``drag``, ``drag_traction``, ``lift``},
  ``mbfm_richardson`` (drag extrapolated from the two finest, order 4), ``cut``: {``n``,
  ``dofs``, ``drag``, ``lift``}, ``cut_vs_mbfm`` (relative difference of each cut drag from
  the extrapolated MBFM drag)}.
- ``carreau``: {``model``, ``mbfm``: {``k``, ``drag``, ``newton_iterations``},
  ``cut``: {``n``, ``drag``}, ``newtonian_eta0``, ``newtonian_eta_inf`` (MBFM, finest k),
  ``cut_vs_mbfm``}.
- ``quick``, ``wall_time_s``, ``ranks``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports dolfinx_solver first)
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.forms.rheology import Carreau
from fsi_cutfem.geometry.conforming import BOX_SIDES, Circle, conforming_mesh
from fsi_cutfem.io import write_json
from fsi_cutfem.solvers import MBFMSolver, Velocity, parabolic_inflow

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos"))
import cylinder as cyl  # noqa: E402  (the exact solution 4.57, R = 0.2)

CHANNEL = ((0.0, 0.0), (4.0, 1.0))
C_CYL, R_CH = (1.0, 0.5), 0.15
CARREAU = Carreau(eta_0=1.0, eta_inf=0.01, lam=1.0, n=0.5)


def _integral(m, form) -> float:
    return m.comm.allreduce(fem.assemble_scalar(fem.form(form)), MPI.SUM)


def exact_cylinder(k: float, comm=MPI.COMM_WORLD, order: int = 2):
    """The MBFM Stokes solve of the exact-solution cylinder on mesh ``k``.

    Returns:
        (solver, step report, relative L2 error of u, of p).
    """
    geo = conforming_mesh(((-1.0, -1.0), (1.0, 1.0)),
                          obstacles=[Circle((0.0, 0.0), cyl.R, name="cylinder", h=0.08 / k)],
                          h_far=0.25 / k, growth=0.3 / k, order=order, comm=comm)
    p_corner = float(cyl.exact_np(np.array([[-1.0], [-1.0]]))[1][0])
    s = MBFMSolver(geo, fluid=cyl.ETA, bcs={n: Velocity(lambda x: cyl.exact_np(x)[0])
                                             for n in BOX_SIDES},
                   pressure_point=((-1.0, -1.0), p_corner))
    rep = s.solve()
    ue, pe = cyl.exact_ufl(ufl.SpatialCoordinate(geo.mesh))
    m = geo.mesh
    dx = ufl.dx(domain=m, metadata={"quadrature_degree": 8})
    eu = math.sqrt(_integral(m, ufl.inner(s._u - ue, s._u - ue) * dx)
                   / _integral(m, ufl.inner(ue, ue) * dx))
    ep = math.sqrt(_integral(m, (s._pf - pe) ** 2 * dx) / _integral(m, pe**2 * dx))
    return s, rep, eu, ep


def channel_mbfm(k: float, fluid=1.0, comm=MPI.COMM_WORLD):
    """MBFM: the channel with the cylinder, mesh ``k`` (sizes divided by k), solved:
    (solver, step report)."""
    geo = conforming_mesh(CHANNEL, obstacles=[Circle(C_CYL, R_CH, name="cyl", h=0.03 / k)],
                          h_far=0.15 / k, growth=0.3 / k, comm=comm)
    s = MBFMSolver(geo, fluid=fluid, bcs={"left": Velocity(parabolic_inflow(1.0, 0.0, 1.0)),
                                          "right": "free", "bottom": "noslip",
                                          "top": "noslip"})
    return s, s.solve()


def channel_cut(n: int, fluid=1.0, comm=MPI.COMM_WORLD):
    """The cut-cell solver on 4n x n squares: (drag, lift, dofs)."""
    from fsi_cutfem.cut import SolidBoundary
    from fsi_cutfem.fluid import CutStokes
    from fsi_cutfem.geometry import BOTTOM, LEFT, TOP, box_mesh
    msh, ft = box_mesh(*CHANNEL, (4 * n, n), comm=comm)
    g = parabolic_inflow(1.0, 0.0, 1.0)
    zero = lambda x: np.zeros((2, x.shape[1]))  # noqa: E731
    st = CutStokes(msh, SolidBoundary.circle(C_CYL, R_CH), fluid,
                   dirichlet=(ft, {LEFT: g, BOTTOM: zero, TOP: zero}))
    res = st.solve()
    F = st.interface_force()
    return float(F[0]), float(F[1]), int(res.dofs)


def _rates(e):
    e = np.asarray(e, dtype=float)
    return (np.log(e[:-1] / e[1:]) / math.log(2.0)).tolist()


def _log(msg):
    if MPI.COMM_WORLD.rank == 0:
        print(msg, flush=True)


def study_exact(ks) -> dict:
    out = {}
    F_exact = 4.0 * math.pi * cyl.ETA
    for order in (2, 1):
        rows = dict(k=[], dofs=[], err_u=[], err_p=[], drag=[], drag_traction=[], err_drag=[],
                    err_drag_traction=[])
        for k in ks:
            s, rep, eu, ep = exact_cylinder(k, order=order)
            Fr, Ft = s.forces()["cylinder"], s.forces("traction")["cylinder"]
            for key, v in (("k", k), ("dofs", s.num_dofs), ("err_u", eu), ("err_p", ep),
                           ("drag", Fr.tolist()), ("drag_traction", Ft.tolist()),
                           ("err_drag", abs(Fr[0] - F_exact) / F_exact),
                           ("err_drag_traction", abs(Ft[0] - F_exact) / F_exact)):
                rows[key].append(v)
            _log(f"exact order {order} k={k}: {s.num_dofs} dofs, err_u {eu:.3e}, err_p {ep:.3e}, "
                 f"drag err {rows['err_drag'][-1]:.3e} (reaction) "
                 f"{rows['err_drag_traction'][-1]:.3e} (traction)")
        for key in ("err_u", "err_p", "err_drag", "err_drag_traction"):
            rows["rate_" + key[4:]] = _rates(rows[key])
        out[f"order{order}"] = rows
    return out


def study_channel(ks, ns) -> dict:
    mb = dict(k=[], dofs=[], drag=[], drag_traction=[], lift=[])
    for k in ks:
        s, _ = channel_mbfm(k)
        F, Ft = s.forces()["cyl"], s.forces("traction")["cyl"]
        for key, v in (("k", k), ("dofs", s.num_dofs), ("drag", float(F[0])),
                       ("drag_traction", float(Ft[0])), ("lift", float(F[1]))):
            mb[key].append(v)
        _log(f"channel MBFM k={k}: {s.num_dofs} dofs, drag {F[0]:.8f} (traction {Ft[0]:.8f})")
    d = mb["drag"]
    rich = d[-1] + (d[-1] - d[-2]) / (2.0**4 - 1.0)  # the reaction drag converges at h^4
    cut = dict(n=[], dofs=[], drag=[], lift=[])
    for n in ns:
        Fx, Fy, dofs = channel_cut(n)
        for key, v in (("n", n), ("dofs", dofs), ("drag", Fx), ("lift", Fy)):
            cut[key].append(v)
        _log(f"channel CutStokes n={n}: {dofs} dofs, drag {Fx:.8f}, rel. to MBFM "
             f"{(Fx - rich) / rich:+.3e}")
    return dict(mbfm=mb, mbfm_richardson=rich, cut=cut,
                cut_vs_mbfm=[(c - rich) / rich for c in cut["drag"]])


def study_carreau(ks, ns) -> dict:
    mb = dict(k=[], drag=[], newton_iterations=[])
    for k in ks:
        s, rep = channel_mbfm(k, fluid=CARREAU)
        mb["k"].append(k)
        mb["drag"].append(float(s.forces()["cyl"][0]))
        mb["newton_iterations"].append(rep.iterations)
        _log(f"carreau MBFM k={k}: drag {mb['drag'][-1]:.8f}, Newton {rep.iterations}")
    eta0 = float(channel_mbfm(ks[-1], fluid=CARREAU.eta_0)[0].forces()["cyl"][0])
    etainf = float(channel_mbfm(ks[-1], fluid=CARREAU.eta_inf)[0].forces()["cyl"][0])
    cut = dict(n=[ns[-1]], drag=[channel_cut(ns[-1], fluid=CARREAU)[0]])
    _log(f"carreau CutStokes n={ns[-1]}: drag {cut['drag'][0]:.8f}; Newtonian eta_0 {eta0:.6f},"
         f" eta_inf {etainf:.6f}")
    return dict(model=CARREAU.describe(), mbfm=mb, cut=cut, newtonian_eta0=eta0,
                newtonian_eta_inf=etainf,
                cut_vs_mbfm=[(c - mb["drag"][-1]) / mb["drag"][-1] for c in cut["drag"]])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default="results/mbfm_validation.json")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    ks = [1, 2, 4] if a.quick else [1, 2, 4, 8]
    ns = [32, 64] if a.quick else [32, 64, 128]
    data = dict(exact=study_exact(ks), channel=study_channel(ks, ns),
                carreau=study_carreau(ks[:3], ns), quick=a.quick,
                wall_time_s=time.perf_counter() - t0, ranks=MPI.COMM_WORLD.size)
    write_json(Path(a.json), data, MPI.COMM_WORLD)
    _log(f"wrote {a.json} in {data['wall_time_s']:.0f} s")
    return data


if __name__ == "__main__":
    main()
