"""Standalone solid (issue 5): the cilium as an incompressible hyperelastic beam, no fluid.

Domain: a straight cilium of length L = 0.5 and thickness T_c = 0.02 (thesis section 5.1 with
H = 1, aspect ratio 25) standing on the floor y = 0, clamped at its base (facet tag CLAMPED),
traction free elsewhere (vacuum).
PDE: total-Lagrangian, plane-strain, incompressible neo-Hookean / Mooney-Rivlin solid (thesis
eqs. 2.3-2.4, 2.10) with a body force f_s; quasi-static unless a study switches inertia on.
Discretisation: P2 displacement / P1 pressure (Taylor-Hood) on the gmsh P2-geometry mesh,
Newton with the UFL Jacobian and MUMPS (``fsi_cutfem.solid.SolidProblem``); inertia by the
Newmark trapezoidal rule.

Studies (positional ``STUDY``; default ``all``):

- ``cantilever``: small uniform body force, tip deflection vs Euler-Bernoulli with the
  plane-strain modulus E' = 4 G over a mesh sequence; P1 penalty variant (locking); det F error.
- ``rotating``: the rotating force of eq. 5.2 (f0 = 8e3, omega = 1, G_s = 1e5) followed
  quasi-statically over one period in vacuum; tip path, tip rotation, Newton histories;
  ParaView output of the deformed solid with stress. In vacuum and without inertia the
  equilibrium path has a limit point (the bent cilium must snap over when the force turns
  left); the study stops there and records its time.
- ``moduli``: Newton for the step force of eq. 5.1 (f0 = 4e3) at G_s = 1e3 ... 1e8.
- ``frequency``: free vibration started with the EB first-mode velocity; first bending
  frequency vs the beam formula for 20/40/80 steps per period.
- ``mooney``: plane-strain uniaxial stress-stretch curves of neo-Hookean and Mooney-Rivlin.
- ``timing``: Newton iterations and wall time per solve on a cilium mesh of ~2000 cells
  (thesis tip: semicircle) under the rotating force.

Usage:
    .venv/bin/python demos/beam.py [STUDY] [--quick] [--json PATH] [--out DIR]
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/beam.py --quick

Outputs in ``--out`` (default ``output/beam``): ``beam.json`` (or ``--json``), PNG plots beside
it, ``rotating.pvd`` / ``cantilever.pvd`` (VTK on the reference configuration; fields
``displacement`` (m), ``pressure`` (Pa), ``cauchy_stress`` (Pa), ``von_mises`` (Pa); apply
*Warp By Vector* with ``displacement``) and ``rotating_current.pvd`` /
``cantilever_current.pvd`` (the same fields on the deformed solid, nodes at X + d).

JSON keys (one object per study run):

- ``cantilever``: ``meshes`` = list of {``h``, ``cells``, ``tip_ratio`` (FE / EB tip
  deflection), ``detF_L2`` (||det F - 1||_L2 / sqrt(area)), ``newton_iterations``,
  ``seconds``}; ``p1_penalty_tip_ratio`` (locking variant, kappa = 1e4 G); ``eb_tip`` (m);
  ``large_bending_detF`` = list of {``h``, ``cells``, ``detF_L2``, ``detF_L2_away_from_base``}
  for a tip deflection of ~0.28 L; ``files`` (ParaView series of the bent beam).
- ``rotating``: ``G``, ``f0``, ``omega``, ``times``, ``tip`` (current tip centre, list of
  [x, y]), ``tip_rotation_deg``, ``iterations`` (per step), ``residual_histories`` (last
  increment per step), ``max_tip_rotation_deg``, ``limit_point_t`` (time at which the
  quasi-static path ends, or null), ``files``.
- ``moduli``: list of {``G``, ``iterations``, ``increments``, ``residuals`` (all increments),
  ``tip`` [x, y] (m), ``seconds``}.
- ``frequency``: ``f_eb`` (Hz), ``rho`` (kg m^-3, El = 1 with t2 = 0.1 s), ``runs`` = list of
  {``steps_per_period``, ``f_num``, ``ratio``}.
- ``mooney``: ``stretch``, ``sigma_nh``, ``sigma_mr`` (Pa, G_I = 1, G_II = 0.5), ``ratio``.
- ``timing``: ``G``, ``f0``, ``cells``, ``dofs``, ``solves`` = list of {``t``,
  ``iterations``, ``seconds``, ``increments``},
  ``mean_seconds_per_solve``, ``mean_seconds_per_iteration``, ``ranks``.
- ``wall_time_s``, ``ranks``, ``quick``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports dolfinx_solver first)
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry import rounded_cilium
from fsi_cutfem.io import FieldWriter, write_json
from fsi_cutfem.solid import SolidNewtonError, SolidProblem, density_from_elasticity_number

# ---- parameters (SI-consistent, thesis section 5.1 with H = 1) -------------------------------
L, T = 0.5, 0.02
G_BEAM = 1e4                 # Pa, cantilever and frequency studies
F0_ROT, OMEGA, G_ROT = 8e3, 1.0, 1e5
F0_STEP = 4e3                # eq. 5.1 force
STUDIES = ("cantilever", "rotating", "moduli", "frequency", "mooney", "timing")


def _root(comm):
    return comm.rank == 0


def _say(comm, *a):
    if _root(comm):
        print(*a, flush=True)


def _plot(path, fn):
    """Draw with matplotlib on rank 0 (skipped if matplotlib is missing)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        return None
    fig, ax = plt.subplots(figsize=(5, 4))
    fn(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)


class _Output:
    """Displacement, pressure, stress of a SolidProblem as two VTK series: ``NAME.pvd`` on the
    reference configuration (warp by ``displacement`` in ParaView) and ``NAME_current.pvd``
    with the mesh nodes moved to X + d (the deformed solid, no filter needed)."""

    def __init__(self, comm, path, sp):
        self.sp = sp
        self.d = fem.Function(sp.V, name="displacement")
        self.p = fem.Function(sp.Q, name="pressure")
        T2 = fem.functionspace(sp.mesh, ("DG", 1, (2, 2)))
        self.s = fem.Function(T2, name="cauchy_stress")
        Q = fem.functionspace(sp.mesh, ("DG", 1))
        self.vm = fem.Function(Q, name="von_mises")
        sig = sp.stress_expression()
        dev = sig - 0.5 * ufl.tr(sig) * ufl.Identity(2)
        self._es = fem.Expression(sig, T2.element.interpolation_points)
        self._evm = fem.Expression(ufl.sqrt(1.5 * ufl.inner(dev, dev)),
                                   Q.element.interpolation_points)
        fields = [self.d, self.p, self.s, self.vm]
        self.w = FieldWriter(comm, path, fields)
        self.wc = FieldWriter(comm, Path(str(path) + "_current"), fields)
        # geometry node k of a cell <-> dof k of the same-degree Lagrange space V
        m = sp.mesh
        if sp.V.element.basix_element.degree != m.geometry.cmaps[0].degree:
            raise ValueError("current-configuration output needs V of the geometry degree")
        self._gnodes = m.geometry.dofmaps[0].ravel()
        self._vdofs = sp.V.dofmap.list.ravel()

    def write(self, t):
        self.d.x.array[:] = self.sp.displacement().x.array
        self.p.x.array[:] = self.sp.pressure().x.array
        self.s.interpolate(self._es)
        self.vm.interpolate(self._evm)
        self.w.write(t)
        x = self.sp.mesh.geometry.x
        x0 = x.copy()
        d = self.d.x.array.reshape(-1, 2)
        x[self._gnodes, :2] = x0[self._gnodes, :2] + d[self._vdofs]
        try:
            self.wc.write(t)        # Lagrange-to-output interpolation is geometry independent
        finally:
            x[:] = x0

    def close(self):
        self.w.close()
        self.wc.close()
        return [str(self.w.filename), str(self.wc.filename)]


# ---- studies ------------------------------------------------------------------------------------
def study_cantilever(comm, quick, out):
    f = 1e-4 * G_BEAM * T**2 / L**3
    eb = sf.euler_bernoulli_tip_deflection(f, L, T, G_BEAM)
    hs = [T / 2, T / 3] if quick else [T / 2, T / 3, T / 4, T / 6]
    res = {"eb_tip": eb, "meshes": []}
    for h in hs:
        sm = rounded_cilium(L, T, tip_radius=0.0, h=h, comm=comm)
        sp = SolidProblem(sm, G_BEAM, force={"type": "constant", "f": [f, 0.0]})
        rep = sp.solve()
        tip = sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0]
        row = dict(h=h, cells=sp.num_cells(), tip_ratio=tip / eb, detF_L2=sp.detF_error()[1],
                   newton_iterations=rep.iterations, seconds=rep.seconds)
        res["meshes"].append(row)
        _say(comm, f"  cantilever h=T/{T / h:.0f}: cells={row['cells']} FE/EB={tip / eb:.5f}")
    sm = rounded_cilium(L, T, tip_radius=0.0, h=T / 2, comm=comm)
    sp = SolidProblem(sm, G_BEAM, force={"type": "constant", "f": [f, 0.0]},
                      formulation="penalty", degree=1)
    sp.solve()
    res["p1_penalty_tip_ratio"] = sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0] / eb
    _say(comm, f"  P1 penalty (locking) FE/EB = {res['p1_penalty_tip_ratio']:.3e}")
    # large bending: det F error
    fl = 0.3 * 8 * G_BEAM * T**2 / (3 * L**3)
    res["large_bending_detF"] = []
    for h in ([T / 2, T / 4] if quick else [T / 2, T / 4, T / 8]):
        sm = rounded_cilium(L, T, tip_radius=0.0, h=h, comm=comm)
        sp = SolidProblem(sm, G_BEAM, force={"type": "constant", "f": [fl, 0.0]})
        sp.solve()
        J = ufl.det(sf.deformation_gradient(sp.d))
        a = fem.assemble_scalar(fem.form(ufl.conditional(ufl.gt(sp.X[1], 0.05), (J - 1) ** 2, 0)
                                         * sp.dx))
        res["large_bending_detF"].append(dict(h=h, cells=sp.num_cells(),
                                              detF_L2=sp.detF_error()[1],
                                              detF_L2_away_from_base=math.sqrt(
                                                  comm.allreduce(a, MPI.SUM))))
        if h == T / 4:
            o = _Output(comm, out / "cantilever", sp)
            o.write(0.0)
            res["files"] = o.close()
        _say(comm, f"  large bending h=T/{T / h:.0f}: ||detF-1|| = "
                   f"{res['large_bending_detF'][-1]['detF_L2']:.3e}")
    return res


def _tip_angle(sp, P):
    x = P + sp.evaluate_displacement(P)
    return x[0], math.degrees(math.atan2(x[0, 1] - x[1, 1], x[0, 0] - x[1, 0])) - 90.0


def study_rotating(comm, quick, out):
    nsteps = 24 if quick else 72
    sm = rounded_cilium(L, T, tip_radius=0.0 if quick else 0.005, h=T / 2, comm=comm)
    sp = SolidProblem(sm, G_ROT, force={"type": "rotating", "f0": F0_ROT, "omega": OMEGA})
    P = np.array([[0.0, L - T], [0.0, L - T - 0.02]])
    o = _Output(comm, out / "rotating", sp)
    res = dict(G=G_ROT, f0=F0_ROT, omega=OMEGA, times=[], tip=[], tip_rotation_deg=[],
               iterations=[], residual_histories=[])
    prev = None
    res["limit_point_t"] = None
    for t in np.linspace(0.0, 1.0 / OMEGA, nsteps + 1):
        try:
            rep = sp.solve(t)
        except SolidNewtonError as e:   # quasi-static path ends at a limit point (snap-through)
            res["limit_point_t"] = t
            res["limit_point_message"] = str(e)[:200]
            _say(comm, f"  rotating: no quasi-static equilibrium continuation at t = {t:.4f} "
                       f"(snap-through limit point; with fluid or inertia it is dynamic)")
            break
        tip, ang = _tip_angle(sp, P)
        if prev is not None:   # unwrap the angle
            ang += 360.0 * round((prev - ang) / 360.0)
        prev = ang
        o.write(t)
        res["times"].append(t)
        res["tip"].append(tip.tolist())
        res["tip_rotation_deg"].append(ang)
        res["iterations"].append(rep.iterations)
        res["residual_histories"].append(rep.residuals[-1])
    res["files"] = o.close()
    res["max_tip_rotation_deg"] = float(np.max(np.abs(res["tip_rotation_deg"])))
    _say(comm, f"  rotating: max |tip rotation| = {res['max_tip_rotation_deg']:.1f} deg, "
               f"iterations/step = {res['iterations']}")
    if _root(comm):
        tp = np.array(res["tip"])
        res["plot"] = _plot(out / "rotating_tip_path.png", lambda ax: (
            ax.plot(tp[:, 0], tp[:, 1], "o-", ms=3), ax.set_aspect("equal"),
            ax.set_xlabel("x tip"), ax.set_ylabel("y tip"),
            ax.set_title(f"rotating force in vacuum, G={G_ROT:g}, f0={F0_ROT:g}")))
    return res


def study_moduli(comm, quick, out):
    rows = []
    sm = rounded_cilium(L, T, tip_radius=0.0, h=T / 2, comm=comm)
    for G in [1e3, 1e4, 1e5, 1e6, 1e7, 1e8]:
        sp = SolidProblem(sm, G, force={"type": "step", "f0": F0_STEP})
        rep = sp.solve(1.0)
        tip = sp.evaluate_displacement(np.array([[0.0, L]]))[0]
        rows.append(dict(G=G, iterations=rep.iterations, increments=rep.increments,
                         residuals=rep.residuals, tip=tip.tolist(), seconds=rep.seconds))
        _say(comm, f"  G={G:.0e}: {rep.iterations} iterations in {len(rep.increments)} "
                   f"increments; last: " + " ".join("%.1e" % r for r in rep.residuals[-1]))
    return rows


def study_frequency(comm, quick, out):
    G, El, t2 = G_BEAM, 1.0, 0.1
    rho = density_from_elasticity_number(El, G, L, t2)
    f_eb = sf.euler_bernoulli_first_frequency(L, T, G, rho)
    sm = rounded_cilium(L, T, tip_radius=0.0, h=T / 2 if quick else T / 3, comm=comm)
    b = 1.8751040687119611
    s_ = (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))

    def v0(x):
        s = b * x[1] / L
        return np.vstack([1e-4 * (np.cosh(s) - np.cos(s) - s_ * (np.sinh(s) - np.sin(s))),
                          0 * s])

    res = dict(f_eb=f_eb, rho=rho, runs=[])
    for n in ([20, 40] if quick else [20, 40, 80]):
        dt = 1.0 / f_eb / n
        sp = SolidProblem(sm, G, density=rho, dt=dt)
        sp.set_initial_velocity(v0)
        ts, us = [0.0], [0.0]
        for k in range(1, int(1.2 * n) + 1):
            sp.step(k * dt)
            ts.append(sp.t)
            us.append(sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0])
        cr = [ts[i] - us[i] * (ts[i + 1] - ts[i]) / (us[i + 1] - us[i])
              for i in range(1, len(us) - 1) if us[i] * us[i + 1] <= 0 and us[i] != 0]
        f_num = 1.0 / (2.0 * (cr[1] - cr[0]))
        res["runs"].append(dict(steps_per_period=n, f_num=f_num, ratio=f_num / f_eb))
        _say(comm, f"  frequency, {n} steps/period: f/f_EB = {f_num / f_eb:.5f}")
    return res


def study_mooney(comm, quick, out):
    import dolfinx.mesh
    m = dolfinx.mesh.create_unit_square(MPI.COMM_SELF, 1, 1)
    Fc = fem.Constant(m, np.eye(2))
    lams = np.linspace(0.5, 1.5, 21)
    curves = {}
    for name, GII in (("nh", 0.0), ("mr", 0.5)):
        sig = sf.cauchy_stress(Fc, 0.0, 1.0, GII)
        forms = [fem.form(sig[i, i] * ufl.dx(domain=m)) for i in range(2)]
        vals = []
        for lam in lams:
            Fc.value[:] = np.diag([1 / lam, lam])
            sxx, syy = (fem.assemble_scalar(f) for f in forms)
            vals.append(syy - sxx)
        curves[name] = np.array(vals)
    nz = np.abs(curves["nh"]) > 1e-14                        # lam = 1: both zero
    ratio = np.full(lams.shape, np.nan)
    ratio[nz] = curves["mr"][nz] / curves["nh"][nz]
    res = dict(stretch=lams, sigma_nh=curves["nh"], sigma_mr=curves["mr"], ratio=ratio)
    if _root(comm):
        res["plot"] = _plot(out / "mooney_stress_stretch.png", lambda ax: (
            ax.plot(lams, curves["nh"], label="neo-Hookean G_I=1"),
            ax.plot(lams, curves["mr"], label="Mooney-Rivlin G_I=1, G_II=0.5"),
            ax.axhline(0, color="k", lw=0.5), ax.legend(), ax.set_xlabel("stretch"),
            ax.set_ylabel("uniaxial Cauchy stress (Pa)")))
    _say(comm, f"  Mooney-Rivlin / neo-Hookean in compression: {res['ratio'][0]:.4f}")
    return res


def study_timing(comm, quick, out):
    h = T / 3 if quick else T / 5.5
    sm = rounded_cilium(L, T, tip_radius=0.0 if quick else None, h=h, comm=comm)
    sp = SolidProblem(sm, G_ROT, force={"type": "rotating", "f0": F0_ROT, "omega": OMEGA})
    res = dict(G=G_ROT, f0=F0_ROT, cells=sp.num_cells(), dofs=sp.W.dofmap.index_map.size_global
               * sp.W.dofmap.index_map_bs, solves=[], ranks=comm.size)
    for t in np.linspace(0.0, 0.125, 4):
        comm.barrier()
        rep = sp.solve(t)
        sec = comm.allreduce(rep.seconds, MPI.MAX)
        res["solves"].append(dict(t=t, iterations=rep.iterations, seconds=sec,
                                  increments=len(rep.increments)))
        _say(comm, f"  timing t={t:.4f}: {rep.iterations} iterations, {sec:.3f} s")
    its = sum(s["iterations"] for s in res["solves"])
    secs = sum(s["seconds"] for s in res["solves"])
    res["mean_seconds_per_solve"] = secs / len(res["solves"])
    res["mean_seconds_per_iteration"] = secs / max(its, 1)
    _say(comm, f"  timing: {res['cells']} cells, {res['dofs']} dofs, "
               f"{res['mean_seconds_per_solve']:.3f} s/solve")
    return res


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", default="all", choices=("all",) + STUDIES)
    ap.add_argument("--quick", action="store_true", help="coarse meshes, fewer steps")
    ap.add_argument("--json", default=None, help="summary JSON (default OUT/beam.json)")
    ap.add_argument("--out", default="output/beam", help="output folder")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    out = Path(a.out)
    if _root(comm):
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    funcs = dict(cantilever=study_cantilever, rotating=study_rotating, moduli=study_moduli,
                 frequency=study_frequency, mooney=study_mooney, timing=study_timing)
    todo = STUDIES if a.study == "all" else (a.study,)
    summary = dict(quick=a.quick, ranks=comm.size)
    for s in todo:
        _say(comm, f"[beam] {s}")
        summary[s] = funcs[s](comm, a.quick, out)
    summary["wall_time_s"] = time.perf_counter() - t0
    path = Path(a.json) if a.json else out / "beam.json"
    write_json(path, summary, comm)
    _say(comm, f"[beam] wrote {path} in {summary['wall_time_s']:.1f} s")
    return summary


if __name__ == "__main__":
    main()
