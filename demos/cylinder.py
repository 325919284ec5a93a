"""Stokes flow around a cylinder on a cut mesh: weak no-slip methods compared (thesis 4.5.1).

Domain: box [-1, 1]^2 (background mesh of n x n squares, two triangles each, h = 2/n) with a
rigid cylinder of radius R = 0.2 centred at c (default the origin). PDE: Stokes,
-div sigma = 0, div u = 0, sigma = 2 eta D(u) - p I, eta = 1, in the fluid. Boundary data: the
exact solution (4.57) on the box boundary (strong), no-slip on the cylinder imposed by the
method under study, pressure fixed at the lower-left corner. Discretisation: P2/P1 on the cut
domain (runtime sub-triangle quadrature of degree 4 on cut cells), methods ``gw_modified``
(default, kappa = eta), ``gw_original``, ``nitsche`` and the fictitious-domain
``lagrange_multiplier`` baseline. Errors: relative L2 norms (4.58)-(4.59) over Omega_f.

Usage:
    .venv/bin/python demos/cylinder.py STUDY [--quick] [--json PATH]

STUDY and JSON keys:
    convergence  per method: {"h", "err_u", "err_p", "rate_u", "rate_p" (two finest meshes),
                 "force" [Fx, Fy] at the finest mesh (exact 4 pi eta, 0), "dofs", "time_s"};
                 also writes ParaView files (u, p, cell class) for n = 32 and a PNG.
    kappa        {"h", "kappa_over_eta", "err_u", "err_p", "accurate_range" (errors within 10x
                 of the minimum), "range_within_2x"}.
    small-cuts   per "<method>/<gp|nogp>": {"positions", "min_cut_fraction", "err_u", "err_p",
                 "cond_est", "worst_over_best_u", "worst_over_best_p"} (1-norm condition
                 estimate of the assembled matrix).
    cost         {"rows": [{"n", "h", "degree", "dofs", "err_u", "err_p", "t_cut", "t_assemble",
                 "t_factor", "t_solve", "t_total"}]}, a table and a PNG.
    options      the measurements behind the defaults: {"e_degree": [{e_degree, kappa_over_eta,
                 err_u, err_p}], "pressure_constraint": [{pressure, center, err_u, err_p}],
                 "ghost_penalty": [{method, ghost_penalty, err_u_max, err_p_max, cond_max}]}
                 (tiny-cut positions at h = 0.125), "nitsche_penalty_rates": [{ghost_penalty,
                 h, err_u, err_p, rate_u, rate_p}].
    interface-fields  {"theta", and per method "u_mag", "p", "vorticity", "shear", plus
                 "exact_p", "exact_vorticity", "exact_shear", "err_*"}, PNG like figure 4.1.
The default JSON path is results/cylinder_<study>.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.cut import CUT, SolidBoundary
from fsi_cutfem.fluid import CutStokes
from fsi_cutfem.fluid.lagrange import FictitiousDomainLM
from fsi_cutfem.fluid.sampling import evaluate_taylor_hood, reference_coordinates
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh
from fsi_cutfem.io import FieldWriter, write_json

R, ETA = 0.2, 1.0
METHODS = ("gw_modified", "gw_original", "nitsche", "lagrange_multiplier")
#: ghost penalty when the stabilisation is on: each method's default constants
GP = "default"


def exact_np(x, c=(0.0, 0.0)):
    """(u, p) of (4.57) at points x[2, m] (or x[..., 2] with ``last=True``)."""
    dx, dy = x[0] - c[0], x[1] - c[1]
    r2 = dx * dx + dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):  # r = 0 (inside the solid) unused
        r = np.sqrt(r2)
        co, si = dx / r, dy / r
        ux = ((R**2 - r2) * co**2 + r2 * np.log(r / R) + 0.5 * (r2 - R**2)) / r2
        uy = (R**2 - r2) * co * si / r2
        p = -2 * co / r + 10
    return np.vstack([ux, uy]), p


def exact_ufl(x, c=(0.0, 0.0)):
    dx, dy = x[0] - c[0], x[1] - c[1]
    r2 = dx * dx + dy * dy
    r = ufl.sqrt(r2)
    co, si = dx / r, dy / r
    u = ufl.as_vector([((R**2 - r2) * co**2 + r2 * ufl.ln(r / R) + 0.5 * (r2 - R**2)) / r2,
                       (R**2 - r2) * co * si / r2])
    return u, -2 * co / r + 10


def make(method, n, c=(0.0, 0.0), kappa=ETA, gp=GP, degree=4, comm=MPI.COMM_WORLD,
         pressure="mean", e_degree=2, interface_continuity=False):
    msh, ft = box_mesh((-1, -1), (1, 1), (n, n), comm=comm)
    g = lambda x: exact_np(x, c)[0]  # noqa: E731
    bc = (ft, {t: g for t in (LEFT, RIGHT, BOTTOM, TOP)})
    if method == "lagrange_multiplier":
        p0 = float(exact_np(np.array([[-1.0], [-1.0]]), c)[1][0])
        h = 2.0 / n
        nseg = max(8, int(np.ceil(2 * np.pi * R / (1.5 * h))))  # multiplier spacing ~ 1.5 h
        return FictitiousDomainLM(msh, SolidBoundary.circle(c, R, nseg=nseg), ETA, dirichlet=bc,
                                  pressure_point=((-1.0, -1.0), p0), degree=degree)
    # pressure: mean over Omega_f fixed to the exact mean (computed with the same cut rules),
    # so no pinned pressure dof absorbs the O(h^3) flux mismatch of the interpolated data
    if pressure == "corner":  # the thesis' choice, kept for the "options" study
        p0 = float(exact_np(np.array([[-1.0], [-1.0]]), c)[1][0])
        return CutStokes(msh, SolidBoundary.circle(c, R), ETA, method=method, kappa=kappa,
                         dirichlet=bc, pressure_point=((-1.0, -1.0), p0), degree=degree,
                         ghost_penalty=gp, gw_e_degree=e_degree,
                         interface_continuity=interface_continuity)
    st = CutStokes(msh, SolidBoundary.circle(c, R), ETA, method=method, kappa=kappa,
                   dirichlet=bc, pressure_mean=0.0, degree=degree, ghost_penalty=gp,
                   gw_e_degree=e_degree, interface_continuity=interface_continuity)
    x = ufl.SpatialCoordinate(msh)
    ci = st.ci
    pm = ci.form(exact_ufl(x, c)[1] * ci.dx, follow=False).assemble_scalar() / \
        ci.form(fem.Constant(msh, 1.0) * ci.dx, follow=False).assemble_scalar()
    st.pressure_mean = pm
    return st


def run_one(method, n, c=(0.0, 0.0), **kw):
    t0 = time.perf_counter()
    st = make(method, n, c, **kw)
    res = st.solve()
    x = ufl.SpatialCoordinate(st.msh)
    eu, ep = st.l2_errors(*exact_ufl(x, c))
    wall = time.perf_counter() - t0
    F = st.interface_force()
    return st, dict(err_u=eu, err_p=ep, force=list(map(float, F)), dofs=res.dofs, time_s=wall,
                    timings=res.timings)


def _rate(h, e):
    return float(np.log(e[-2] / e[-1]) / np.log(h[-2] / h[-1]))


def _log(msg):
    if MPI.COMM_WORLD.rank == 0:
        print(msg, flush=True)


# ---------------------------------------------------------------------------------------------
def study_convergence(quick, out):
    ns = [16, 32, 64] if quick else [16, 32, 64, 128, 256]
    comm = MPI.COMM_WORLD
    data = {}
    for m in METHODS:
        if m == "lagrange_multiplier" and comm.size > 1:
            continue
        rows = dict(h=[], err_u=[], err_p=[], dofs=[], time_s=[])
        for n in ns:
            st, r = run_one(m, n)
            for k in ("err_u", "err_p", "dofs", "time_s"):
                rows[k].append(r[k])
            rows["h"].append(2.0 / n)
            rows["force"] = r["force"]
            _log(f"{m:20s} h={2 / n:.5f} err_u={r['err_u']:.3e} err_p={r['err_p']:.3e} "
                 f"F={np.round(r['force'], 5)} dofs={r['dofs']} {r['time_s']:.1f}s")
            if n == 32 and m == "gw_modified":
                _paraview(st, Path("output/cylinder"))
        rows["rate_u"] = _rate(rows["h"], rows["err_u"])
        rows["rate_p"] = _rate(rows["h"], rows["err_p"])
        data[m] = rows
    _plot(out / "cylinder_convergence.png", data, "h", ("err_u", "err_p"), loglog=True)
    return data


def _paraview(st, out):
    u = st.w.sub(0).collapse()
    u.name = "u"
    p = st.w.sub(1).collapse()
    p.name = "p"
    Q0 = fem.functionspace(st.msh, ("DG", 0))
    cc = fem.Function(Q0, name="cell_class")
    cc.x.array[:] = st.ci.cell_class[: cc.x.array.size]
    Vp = fem.functionspace(st.msh, ("Lagrange", 2))
    p2 = fem.Function(Vp, name="p")
    p2.interpolate(p)
    cc2 = fem.Function(fem.functionspace(st.msh, ("DG", 2)), name="cell_class")
    cc2.interpolate(cc)
    with FieldWriter(st.msh.comm, out / "cylinder_n32_fields", [u, p2]) as w:
        w.write(0.0)
    with FieldWriter(st.msh.comm, out / "cylinder_n32_cells", [cc]) as w:
        w.write(0.0)


def study_kappa(quick, out):
    n = 53  # h = 2/53 = 0.0377, the thesis' figure 4.9
    ratios = np.unique(np.concatenate([np.logspace(-3, 4, 8 if quick else 29), [0.1, 200.0]]))
    err_u, err_p = [], []
    for k in ratios:
        _, r = run_one("gw_modified", n, kappa=k * ETA)
        err_u.append(r["err_u"])
        err_p.append(r["err_p"])
        _log(f"kappa/eta={k:9.3e} err_u={r['err_u']:.3e} err_p={r['err_p']:.3e}")
    eu, ep = np.array(err_u), np.array(err_p)

    def contiguous_range(factor):
        ok = (eu <= factor * eu.min()) & (ep <= factor * ep.min())
        i = int(np.argmin(eu))
        if not ok[i]:
            return None
        lo = hi = i
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < ok.size - 1 and ok[hi + 1]:
            hi += 1
        return [float(ratios[lo]), float(ratios[hi])]

    data = dict(h=2.0 / n, kappa_over_eta=ratios.tolist(), err_u=err_u, err_p=err_p,
                accurate_range=contiguous_range(10.0),
                accurate_criterion="contiguous kappa range with both errors within 10x (one "
                                   "decade on figure 4.9's log scale) of their minimum",
                range_within_2x=contiguous_range(2.0))
    _plot(out / "cylinder_kappa.png", {"gw_modified": data}, "kappa_over_eta",
          ("err_u", "err_p"), loglog=True)
    return data


def _cond_est(st):
    """1-norm condition estimate of the matrix that is solved (serial; scipy LU)."""
    A, b, _, extra = st.system()
    ai, aj, av = A.getValuesCSR()
    M = scipy.sparse.csc_matrix(scipy.sparse.csr_matrix((av, aj, ai), shape=A.getSize()))
    for m in [A, b, *extra]:  # the converted matrix first: it shares the nest's blocks
        m.destroy()
    lu = scipy.sparse.linalg.splu(M)
    Ainv = scipy.sparse.linalg.LinearOperator(M.shape, matvec=lu.solve,
                                              rmatvec=lambda y: lu.solve(y, trans="T"))
    return float(scipy.sparse.linalg.onenormest(M) * scipy.sparse.linalg.onenormest(Ainv))


def small_cut_positions(n, quick):
    """Cylinder centres inside one cell, plus positions that make tiny cut fractions."""
    h = 2.0 / n
    k = 5 if quick else 15
    s = (np.arange(k) + 0.5) / k * h
    grid = np.array([(a, b) for a in s for b in s])
    # tiny cuts: a mesh vertex just outside (inside) the circle by eps * h
    v = np.array([h * round(R / h), 0.0])  # vertex nearest the circle on the x axis
    special = []
    for eps in ((1e-3, 1e-6) if quick else (1e-2, 1e-3, 1e-4, 1e-6, 1e-8, 1e-10)):
        for sgn in (1.0, -1.0):
            special.append(v - np.array([R + sgn * eps * h, 0.0]))
    return np.concatenate([grid, np.array(special)])


def study_small_cuts(quick, out):
    if MPI.COMM_WORLD.size > 1:
        raise SystemExit("small-cuts uses serial condition estimates: run it on one rank")
    n = 16
    pos = small_cut_positions(n, quick)
    methods = ("gw_modified",) if quick else ("gw_modified", "gw_original", "nitsche")
    data = {}
    for m in methods:
        for gp_name, gp in (("nogp", None), ("gp", GP)):
            rows = dict(positions=pos.tolist(), min_cut_fraction=[], err_u=[], err_p=[],
                        cond_est=[])
            for c in pos:
                st, r = run_one(m, n, tuple(c), gp=gp)
                rows["err_u"].append(r["err_u"])
                rows["err_p"].append(r["err_p"])
                rows["min_cut_fraction"].append(float(st.ci.cut.fluid_fraction.min()))
                rows["cond_est"].append(_cond_est(st))
            eu, ep = np.array(rows["err_u"]), np.array(rows["err_p"])
            rows["worst_over_best_u"] = float(eu.max() / eu.min())
            rows["worst_over_best_p"] = float(ep.max() / ep.min())
            rows["min_cut_fraction_overall"] = float(min(rows["min_cut_fraction"]))
            rows["cond_max"] = float(max(rows["cond_est"]))
            rows["cond_min"] = float(min(rows["cond_est"]))
            data[f"{m}/{gp_name}"] = rows
            _log(f"{m}/{gp_name}: {len(pos)} positions, min cut fraction "
                 f"{rows['min_cut_fraction_overall']:.2e}, worst/best err_u "
                 f"{rows['worst_over_best_u']:.2f} err_p {rows['worst_over_best_p']:.2f}, "
                 f"cond {rows['cond_min']:.2e}..{rows['cond_max']:.2e}")
    _plot_small_cuts(out / "cylinder_small_cuts.png", data)
    return data


def study_cost(quick, out):
    ns = [16, 32] if quick else [16, 32, 64, 128, 256]
    rows = []
    for deg in (2, 4, 6):
        for n in ns:
            _, r = run_one("gw_modified", n, degree=deg)
            t = r["timings"]
            row = dict(n=n, h=2.0 / n, degree=deg, dofs=r["dofs"], err_u=r["err_u"],
                       err_p=r["err_p"], t_cut=t["cut"], t_assemble=t["assemble"],
                       t_factor=t["factor"], t_solve=t["solve"], t_total=r["time_s"])
            rows.append(row)
            _log(" ".join(f"{k}={v:.3e}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in row.items()))
    _plot_cost(out / "cylinder_cost.png", rows)
    return dict(rows=rows)


def study_interface_fields(quick, out):
    if MPI.COMM_WORLD.size > 1:
        raise SystemExit("interface-fields compares with the serial-only LM baseline")
    n = 32
    theta = np.linspace(0, 2 * np.pi, 181)[:-1] + 1e-3
    data = dict(theta=theta.tolist(), n=n)
    # exact fields by central differences of (4.57)
    xg = np.stack([R * np.cos(theta), R * np.sin(theta)])
    ex = _fields_exact(xg)
    data.update({f"exact_{k}": v.tolist() for k, v in ex.items()})
    for m in ("lagrange_multiplier", "gw_modified"):
        st, _ = run_one(m, n)
        f = _fields_on_circle(st, theta)
        data[m] = {k: v.tolist() for k, v in f.items()}
        for k in ("p", "vorticity", "shear"):
            data[m][f"err_{k}"] = float(np.sqrt(np.mean((f[k] - ex[k]) ** 2))
                                        / np.sqrt(np.mean(ex[k] ** 2)))
        _log(f"{m}: rms rel. error along Gamma: p {data[m]['err_p']:.3e}, vorticity "
             f"{data[m]['err_vorticity']:.3e}, shear {data[m]['err_shear']:.3e}")
    _plot_interface(out / "cylinder_interface_fields.png", data)
    return data


def _fields_exact(xg, d=1e-6):
    def uf(x):
        return exact_np(x)[0]

    gx = (uf(xg + [[d], [0]]) - uf(xg - [[d], [0]])) / (2 * d)
    gy = (uf(xg + [[0], [d]]) - uf(xg - [[0], [d]])) / (2 * d)
    n_out = -xg / R  # out of the fluid (into the cylinder)
    t = np.stack([-n_out[1], n_out[0]])
    vort = gx[1] - gy[0]
    # wall shear stress t . (2 eta D) . n_out
    Dm = np.array([[gx[0], 0.5 * (gy[0] + gx[1])], [0.5 * (gy[0] + gx[1]), gy[1]]])
    shear = 2 * ETA * np.einsum("im,ijm,jm->m", t, Dm, n_out)
    return dict(p=exact_np(xg)[1], vorticity=vort, shear=shear, u_mag=np.zeros(xg.shape[1]))


def _fields_on_circle(st, theta):
    """Fields at points of Gamma evaluated from the fluid-side (cut) cell polynomials."""
    import dolfinx.geometry as dg

    msh = st.msh
    x = np.stack([R * np.cos(theta), R * np.sin(theta), 0 * theta], 1)
    tree = dg.bb_tree(msh, 2)
    coll = dg.compute_colliding_cells(msh, dg.compute_collisions_points(tree, x), x)
    cells = []
    for i in range(x.shape[0]):
        cand = coll.links(i)
        cut = [c for c in cand if st.ci.cell_class[c] == CUT]
        cells.append(cut[0] if cut else cand[0])
    cells = np.array(cells, np.int32)
    ref = reference_coordinates(msh, cells, x[:, :2])
    u, g, p = evaluate_taylor_hood(st.w, cells, ref)
    n_out = -x[:, :2] / R
    t = np.stack([-n_out[:, 1], n_out[:, 0]], 1)
    Dm = 0.5 * (g + g.transpose(0, 2, 1))
    return dict(u_mag=np.linalg.norm(u, axis=1), p=p, vorticity=g[:, 1, 0] - g[:, 0, 1],
                shear=2 * ETA * np.einsum("mi,mij,mj->m", t, Dm, n_out))


# ---------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot(path, data, xkey, ykeys, loglog=False):
    if MPI.COMM_WORLD.rank:
        return
    plt = _plt()
    fig, axs = plt.subplots(1, len(ykeys), figsize=(5 * len(ykeys), 4))
    for ax, yk in zip(np.atleast_1d(axs), ykeys):
        for m, d in data.items():
            ax.plot(d[xkey], d[yk], "o-", label=m)
        if loglog:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(xkey)
        ax.set_ylabel(yk)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_small_cuts(path, data):
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    for k, d in data.items():
        f = np.array(d["min_cut_fraction"])
        for ax, key in zip(axs, ("err_u", "err_p", "cond_est")):
            ax.loglog(f, d[key], ".", label=k)
            ax.set_xlabel("smallest fluid fraction of a cut cell")
            ax.set_ylabel(key)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_cost(path, rows):
    if MPI.COMM_WORLD.rank:
        return
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for deg in sorted({r["degree"] for r in rows}):
        rs = [r for r in rows if r["degree"] == deg]
        for ax, key in zip(axs, ("err_u", "err_p")):
            ax.loglog([r["t_total"] for r in rs], [r[key] for r in rs], "o-",
                      label=f"cut quadrature degree {deg}")
            ax.set_xlabel("wall time [s]")
            ax.set_ylabel(key)
    for ax in axs:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_interface(path, data):
    plt = _plt()
    th = np.degrees(data["theta"])
    fig, axs = plt.subplots(2, 2, figsize=(11, 7))
    for ax, key in zip(axs.ravel(), ("u_mag", "p", "vorticity", "shear")):
        ax.plot(th, data[f"exact_{key}"], "k-", lw=2, label="exact (4.57)")
        for m in ("lagrange_multiplier", "gw_modified"):
            ax.plot(th, data[m][key], ".-", ms=3, label=m)
        ax.set_xlabel("theta [deg]")
        ax.set_ylabel(key)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"fields along the cylinder wall, h = {2 / data['n']:.4f}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def study_options(quick, out):
    """The measurements behind CutStokes' defaults (E degree, pressure constraint, ghost
    penalty constants)."""
    if MPI.COMM_WORLD.size > 1:
        raise SystemExit("options uses serial condition estimates: run it on one rank")
    data = {}
    rows = []
    for ed in (1, 2):
        for k in (0.1, 1.0, 200.0):
            r = run_one("gw_modified", 32, kappa=k * ETA, e_degree=ed)[1]
            rows.append(dict(e_degree=ed, kappa_over_eta=k, err_u=r["err_u"], err_p=r["err_p"]))
            _log(f"E degree {ed}, kappa/eta {k}: err_u {r['err_u']:.3e} err_p {r['err_p']:.3e}")
    data["e_degree"] = rows
    rows = []
    for pres in ("corner", "mean"):
        for c in ((0.0, 0.0), (0.01, 0.0), (0.0, 0.01)):
            r = run_one("gw_modified", 16, c, pressure=pres)[1]
            rows.append(dict(pressure=pres, center=c, err_u=r["err_u"], err_p=r["err_p"]))
            _log(f"pressure {pres}, centre {c}: err_u {r['err_u']:.3e} err_p {r['err_p']:.3e}")
    data["pressure_constraint"] = rows
    rows = []
    pos = small_cut_positions(16, quick=False)[-12:][::3]  # the tiny-cut positions
    for gp in (None, (1e-4, 1e-4), (1e-3, 1e-3), (1e-2, 1e-2), (5e-2, 5e-2)):
        for m in ("gw_modified", "nitsche"):
            if quick and m == "nitsche":
                continue
            eu, ep, cd = [], [], []
            for c in pos:
                st, r = run_one(m, 16, tuple(c), gp=gp)
                eu.append(r["err_u"])
                ep.append(r["err_p"])
                cd.append(_cond_est(st))
            rows.append(dict(method=m, ghost_penalty=gp, err_u_max=max(eu), err_p_max=max(ep),
                             cond_max=max(cd)))
            _log(f"{m} gp={gp}: max err_u {max(eu):.3e} err_p {max(ep):.3e} cond {max(cd):.2e}")
    data["ghost_penalty"] = rows
    rows = []
    for gp in ((1e-3, 1e-3), (5e-2, 5e-2)):  # Nitsche needs the larger penalty on fine meshes
        e = [run_one("nitsche", n, gp=gp)[1] for n in (32, 64, 128)]
        ru = [float(np.log2(e[i]["err_u"] / e[i + 1]["err_u"])) for i in range(2)]
        rp = [float(np.log2(e[i]["err_p"] / e[i + 1]["err_p"])) for i in range(2)]
        rows.append(dict(ghost_penalty=gp, h=[2 / 32, 2 / 64, 2 / 128],
                         err_u=[x["err_u"] for x in e], err_p=[x["err_p"] for x in e],
                         rate_u=ru, rate_p=rp))
        _log(f"nitsche gp={gp}: rates u {np.round(ru, 2)} p {np.round(rp, 2)}")
    data["nitsche_penalty_rates"] = rows
    return data


STUDIES = {"convergence": study_convergence, "options": study_options, "kappa": study_kappa,
           "small-cuts": study_small_cuts, "cost": study_cost,
           "interface-fields": study_interface_fields}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=sorted(STUDIES))
    ap.add_argument("--quick", action="store_true", help="reduced version (< 2 min)")
    ap.add_argument("--json", default=None, help="default results/cylinder_<study>.json")
    a = ap.parse_args(argv)
    path = Path(a.json or f"results/cylinder_{a.study.replace('-', '_')}.json")
    out = path.parent
    if MPI.COMM_WORLD.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = STUDIES[a.study](a.quick, out)
    data = {**data, "meta": dict(study=a.study, quick=a.quick, ranks=MPI.COMM_WORLD.size,
                                 wall_time_s=time.perf_counter() - t0)}
    write_json(path, data)
    _log(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
