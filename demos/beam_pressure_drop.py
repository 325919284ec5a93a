"""Pressure drop over an elastic beam: XFEM (cut cells, monolithic) vs MBFM (thesis 4.5.2).

Domain: square channel of height H = 1 cm (length W = H), beam of length 0.5 H and thickness
0.02 H clamped to the floor at x = 0.5 H, tip rounded with radius 0.0099 H. Fluid: Stokes,
eta = 1 mPa s, pressure drop 10 Pa through traction boundaries (p1 = 10 Pa left, p2 = 0
right), no-slip top and bottom. Solid: incompressible neo-Hookean, modulus G_s = 1 MPa,
quasi-static. Time: ten backward-Euler steps of 1e-4 s to t = 1e-3 s. XFEM on N x N
background meshes, graded towards the beam (GRADING) or uniform (modified Gerstenberger-Wall,
kappa = eta), against the body-fitted ALE reference (fsi_cutfem.solvers.mbfm) on a converged
mesh; fields compared along Gamma_fs.

Usage:
    .venv/bin/python demos/beam_pressure_drop.py [--quick] [--slow] [--mbfm-convergence]
        [--thesis-scheme] [--mesh graded|uniform] [--mbfm-json PATH] [--json PATH]

JSON keys (default results/beam_pressure_drop.json): ``N`` (XFEM resolutions run),
``diff_ux``, ``diff_p``, ``diff_tau`` (relative L2 differences along Gamma_fs against MBFM,
one per N; u_x on Gamma is the solid velocity, ~0 once the beam has settled, so
``diff_ux_over_U0`` also gives the rms difference over the channel velocity scale U0), ``tip_xfem`` [[dx, dy] per N], ``tip_mbfm`` [dx, dy], ``newton_iterations``
(per N: list per step), ``step_time_s`` (per N: mean wall time per step), ``phase_time_s``
(per N: {cut, assemble, factor, solve} summed over the run), ``dofs`` (per N),
``mesh`` (the grading, default, or ``{"kind": "uniform"}`` with ``--mesh uniform``, whose
default JSON is ``results/beam_pressure_drop_uniform.json``), ``split_cells`` (per N: cells with fluid on both sides of the tip), ``flux_mismatch`` (per N:
max over steps of |Q_left - Q_outlet| / |Q_outlet| and |Q_right - Q_outlet| / |Q_outlet|,
Q_left/Q_right the line fluxes at x = 0.2137 H / 0.7863 H), ``flux_conservative`` (per N,
the same with the conservative section flux of :class:`fsi_cutfem.metrics.SectionFlux`:
``same_side`` = max of |Q(inlet) - Q(0.2137 H)| and |Q(0.7863 H) - Q(outlet)| relative,
which only sees the continuity residual; ``across_beam`` = max |Q(0.2137 H) - Q(outlet)|
relative, which is int_Gamma u_s* . n with the default conservative scheme and the flux
through the weakly imposed interface, int u_h . n, with ``--thesis-scheme``;
``across_beam_per_step`` lists it per step), ``scheme`` (``conservative`` or ``thesis``),
``diff_tau_E`` (per N: the same difference for the GW traction variable 2 eta D + 2 kappa
(E - D), which is the stress the solid equation sees),
``mbfm`` (its dofs, wall time and resolution), ``mbfm_convergence`` (with
``--mbfm-convergence``: per coarser MBFM resolution its dofs, tip and differences from the
reference), ``fields_mbfm`` (its interface fields), ``fields_xfem`` (per N: s, ux, p, tau_xy at the
interface points); PNG ``<json stem>_fields.png`` beside the JSON. ``--reuse`` re-reads the XFEM runs
from the JSON and only runs the MBFM reference and the comparison.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np
from mpi4py import MPI

from fsi_cutfem.solvers.monolithic import MonolithicFSI
from fsi_cutfem.fluid.sampling import evaluate_taylor_hood
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh, rounded_cilium
from fsi_cutfem.io import FieldWriter, write_json
from fsi_cutfem.metrics import SectionFlux, flow_rate_vertical
from fsi_cutfem.solid import SolidProblem

H = 0.01
L, T, R_TIP = 0.5 * H, 0.02 * H, 0.0099 * H
ETA, G_S, DP = 1e-3, 1e6, 10.0
DT, NSTEPS = 1e-4, 10
#: velocity scale: mean Poiseuille velocity of the empty channel, dp H^2 / (12 eta W)
U0 = DP * H**2 / (12 * ETA * H)


def _log(msg):
    if MPI.COMM_WORLD.rank == 0:
        print(msg, flush=True)


def _zero(x):
    return np.zeros((2, x.shape[1]))


#: ``--mesh graded`` (default): the N x N cells of the uniform mesh, 3x finer in x over
#: [0.47, 0.57] H (the beam and its tip excursion, 0.49 ... 0.554 H) and in y over
#: [0.43, 0.55] H (the tip), with ramps of 0.1 H; there h = H / (2.1 N), away from the bands
#: H / (0.7 N). The difference from MBFM sits at the tip (on the uniform meshes all of the
#: tau_xy and p error lies on the 20% of Gamma around it), where the uniform N = 201 mesh has
#: 2 cells per tip radius. Same dofs as uniform; a step costs 1.85x (more cut cells).
GRADING = {"x": ("band", 0.47 * H, 0.57 * H, 3.0), "y": ("band", 0.43 * H, 0.55 * H, 3.0)}


def run_xfem(N, nsteps=NSTEPS, out=None, thesis_scheme=False, graded=False):
    comm = MPI.COMM_WORLD
    sm = rounded_cilium(L, T, tip_radius=R_TIP, base=(0.5 * H, 0.0), h=T / 3, comm=MPI.COMM_SELF)
    sp = SolidProblem(sm, G_I=G_S)
    msh, ft = box_mesh((0, 0), (H, H), (N, N), comm=comm, grading=GRADING if graded else None)
    t0 = time.perf_counter()
    fsi = MonolithicFSI(msh, sp, ETA, dt=DT, dirichlet=(ft, {BOTTOM: _zero, TOP: _zero}),
                        pressure_bcs=(ft, {LEFT: DP, RIGHT: 0.0}),
                        gcl=not thesis_scheme, interface_continuity=not thesis_scheme)
    setup = time.perf_counter() - t0
    iters, times, flux = [], [], []
    sflux = SectionFlux(fsi.fluid.W, ["left", 0.2137 * H, 0.7863 * H, "right"])
    same, across = [], []
    phases = {"cut": 0.0, "assemble": 0.0, "factor": 0.0, "solve": 0.0}
    for k in range(1, nsteps + 1):
        t0 = time.perf_counter()
        rep = fsi.step(k * DT)
        times.append(time.perf_counter() - t0)
        iters.append(rep.iterations)
        for key in phases:
            phases[key] += rep.timings[key]
        u = fsi.fluid.w.sub(0).collapse()
        q = [flow_rate_vertical(u, x) for x in (0.2137 * H, 0.7863 * H, H * (1 - 1e-9))]
        flux.append(max(abs(q[0] - q[2]), abs(q[1] - q[2])) / abs(q[2]))
        Q = sflux(fsi.fluid.w)
        if not all(sflux.valid(fsi.fluid.ci.cell_class)):
            raise RuntimeError("the beam reaches a flux section: move the sections")
        same.append(max(abs(Q[0] - Q[1]), abs(Q[2] - Q[3])) / abs(Q[3]))
        across.append(abs(Q[1] - Q[3]) / abs(Q[3]))
        tip = fsi.tip_displacement([0.5 * H, L])
        _log(f"XFEM N={N} step {k}: {rep.iterations} Newton its, tip ({tip[0]:.4e}, "
             f"{tip[1]:.4e}) m, flux mismatch {flux[-1]:.2e} (line), {same[-1]:.1e} "
             f"(conservative, same side), {across[-1]:.2e} (across the beam), "
             f"{times[-1]:.1f} s")
    if out is not None:
        u = fsi.fluid.w.sub(0).collapse()
        u.name = "u"
        tag = f"xfem_N{N}{'_graded' if graded else ''}"
        with FieldWriter(comm, Path(out) / f"{tag}_fluid", [u]) as w:
            w.write(fsi.t)
        d = sp.displacement()
        d.name = "d"
        if comm.rank == 0:
            with FieldWriter(MPI.COMM_SELF, Path(out) / f"{tag}_solid", [d]) as w:
                w.write(fsi.t)
    return dict(N=N, tip=list(map(float, fsi.tip_displacement([0.5 * H, L]))), iterations=iters,
                step_time=float(np.mean(times)), phases=phases, setup_s=setup,
                dofs=int(fsi.fluid.W.dofmap.index_map.size_global + fsi.ns),
                split_cells=int(fsi.split_cells), flux_mismatch=float(max(flux)),
                flux_conservative={"same_side": float(max(same)),
                                   "across_beam": float(max(across)),
                                   "across_beam_per_step": [float(v) for v in across]},
                fields=interface_fields(fsi))


def interface_fields(fsi):
    """u_x, p, tau_xy at the interface points (fluid side), ordered by reference arc length
    s from the left base corner over the tip to the right base corner."""
    fl = fsi.fluid
    r = fl.ci.cut.interface
    ok = r.weights != 0
    cells = np.repeat(r.cells[:, None], r.weights.shape[1], axis=1)[ok]
    u, g, p = evaluate_taylor_hood(fl.w, cells, r.points[ok])
    tau = ETA * (g[:, 0, 1] + g[:, 1, 0])
    # the GW traction variable: 2 eta D + 2 kappa (E - D) (eq. 4.43; = 2 eta E for kappa = eta)
    tau_e = tau + fsi.interface_gw_stress()[ok][:, 0, 1]
    s = _reference_arclength(fsi, r.segment[ok], r.t[ok])
    data = np.stack([s, u[:, 0], p, tau, tau_e], 1)
    data = np.concatenate(fsi.comm.allgather(data))
    data = data[np.argsort(data[:, 0])]
    return dict(s=data[:, 0], ux=data[:, 1], p=data[:, 2], tau_xy=data[:, 3],
                tau_xy_E=data[:, 4])


def _reference_arclength(fsi, seg, t):
    """Arc length on the reference beam boundary from the left base corner up the left side,
    over the tip, down to the right base corner (the MBFM solver's convention).

    The stored boundary runs counter-clockwise (solid on the left): base left -> right, up the
    right side, over the tip, down the left side; so s = (wet length) - (ccw length from
    the right base corner).
    """
    b0 = type(fsi.fluid.ci.boundary).from_solid_mesh(fsi.solid)  # reference configuration
    _, pos = b0.curve_positions()
    order = np.argsort(pos)
    gl, gw = np.polynomial.legendre.leggauss(8)
    gl, gw = 0.5 * (gl + 1), 0.5 * gw

    def length(sg, t1):  # length of [0, t1] on segments sg
        ss = np.repeat(sg[:, None], gl.size, 1)
        tt = t1[:, None] * gl[None, :]
        return np.sum(np.linalg.norm(b0.deriv(ss, tt), axis=-1) * gw, axis=1) * t1

    seglen = length(order, np.ones(order.size))
    start = np.zeros(b0.num_segments)
    start[order] = np.concatenate([[0.0], np.cumsum(seglen)[:-1]])
    nxt = np.empty(b0.num_segments, np.int64)
    nxt[b0.prev] = np.arange(b0.num_segments)
    base = np.flatnonzero(~b0.wet)
    last = [k for k in base if b0.wet[nxt[k]]]  # the base run ends at the right corner
    if len(last) != 1:
        raise ValueError("expected one contiguous clamped base on the beam")
    k = np.array(last)
    base_end = start[k[0]] + length(k, np.ones(1))[0]
    total = seglen.sum()
    s_ccw = np.mod(start[seg] + length(seg, t) - base_end, total)
    wet_total = total - float(np.sum(length(base, np.ones(base.size))))
    return wet_total - s_ccw


def compare(xf, mb):
    """Relative L2 differences along Gamma_fs (trapezoid in s, MBFM interpolated)."""
    out = {}
    s = xf["s"]
    for key in ("ux", "p", "tau_xy", "tau_xy_E"):
        if key not in xf:
            continue
        ref = np.interp(s, mb["s"], mb["tau_xy" if key == "tau_xy_E" else key])
        num = np.trapezoid((xf[key] - ref) ** 2, s)
        den = np.trapezoid(ref ** 2, s)
        out[key] = float(np.sqrt(num / den))
        if key == "ux":  # at steady state u = d_dot ~ 0 on Gamma: also scale by U0
            out["ux_over_U0"] = float(np.sqrt(num / (s[-1] - s[0])) / U0)
    return out


#: MBFM reference resolution (thesis_mesh sizes divided by it): 3.0 = 562k dofs, h_tip = r / 18.
#: Its own convergence (``--mbfm-convergence``, measured): against it, resolutions 1 and 2
#: differ in tau_xy along Gamma by 6.7% and 3.4%, in p by 0.8% and 0.2%.
MBFM_RESOLUTION = 3.0


def run_mbfm(quick, resolution=MBFM_RESOLUTION):
    from fsi_cutfem.solvers.mbfm import MBFMSolver, thesis_mesh

    t0 = time.perf_counter()
    geo = thesis_mesh(resolution=0.5 if quick else resolution)
    solver = MBFMSolver(geo, fluid=ETA, G_s=G_S, pressure_drop=DP, dt=DT)
    solver.run(2 if quick else NSTEPS)
    f = solver.interface_fields()
    f = dict(f, s=f["s_ref"])  # compare on the reference arc length, as the XFEM fields
    return dict(tip=list(map(float, solver.tip_displacement())), fields=f,
                time_s=time.perf_counter() - t0, dofs=int(solver.num_dofs),
                resolution=0.5 if quick else resolution)


def _plot(path, xfs, mb):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["ux", "p", "tau_xy"] + (["tau_xy_E"] if all("tau_xy_E" in f for f in xfs.values())
                                    else [])
    fig, axs = plt.subplots(len(keys), 2, figsize=(12, 3.4 * len(keys)))
    for row, key in enumerate(keys):
        for col, zoom in enumerate((None, "tip")):
            ax = axs[row, col]
            if mb is not None:
                ax.plot(mb["s"], mb["tau_xy" if key == "tau_xy_E" else key], "k-", lw=2,
                        label="MBFM")
            for N, f in xfs.items():
                ax.plot(f["s"], f[key], ".", ms=2, label=f"XFEM N={N}")
            if zoom:
                smid = 0.5 * (max(f["s"].max() for f in xfs.values()))
                ax.set_xlim(smid - 0.05 * H, smid + 0.05 * H)
                ax.set_title(f"{key} near the tip")
            else:
                ax.set_title(f"{key} along Gamma_fs")
            ax.set_xlabel("reference arc length s [m]")
            ax.legend(fontsize=7)
            ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 51 only, 2 steps (< 2 min)")
    ap.add_argument("--slow", action="store_true", help="also N = 301")
    ap.add_argument("--no-mbfm", action="store_true", help="skip the MBFM reference")
    ap.add_argument("--N", type=int, nargs="*", default=None, help="override the resolutions")
    ap.add_argument("--json", default=None,
                    help="results file (default results/beam_pressure_drop[_thesis_scheme]"
                         "[_uniform].json)")
    ap.add_argument("--mbfm-convergence", action="store_true",
                    help="also run the MBFM reference at resolutions 1 and 2 and report their "
                         "differences from the reference (its own discretisation error)")
    ap.add_argument("--thesis-scheme", action="store_true",
                    help="the thesis' interface velocity d_dot and continuity eq. 4.36 "
                         "(no geometric-conservation correction, no interface term)")
    ap.add_argument("--reuse", action="store_true",
                    help="take the XFEM runs from an existing JSON (only run MBFM and compare)")
    ap.add_argument("--mesh", choices=("graded", "uniform"), default="graded",
                    help="N x N background cells graded towards the beam and its tip "
                         "(GRADING, default) or uniform (the thesis' meshes)")
    ap.add_argument("--mbfm-json", default=None, metavar="PATH",
                    help="take the MBFM reference (tip, interface fields) from this results "
                         "JSON instead of solving it again")
    a = ap.parse_args(argv)
    Ns = a.N or ([51] if a.quick else [51, 101, 201] + ([301] if a.slow else []))
    nsteps = 2 if a.quick else NSTEPS
    graded = a.mesh == "graded"
    if a.mbfm_json and not Path(a.mbfm_json).is_file():  # before the XFEM runs, not after
        raise SystemExit(f"--mbfm-json {a.mbfm_json}: no such file")
    stem = "results/beam_pressure_drop" + ("_thesis_scheme" if a.thesis_scheme else "")
    path = Path(a.json or (stem + ("" if graded else "_uniform") + ".json"))
    if a.reuse:
        import json

        old = json.loads(path.read_text())
        runs = [dict(N=N, tip=tip, iterations=it, step_time=st, phases=ph, dofs=do,
                     split_cells=sc, flux_mismatch=fm, flux_conservative=fc,
                     fields={k: np.asarray(v) for k, v in f.items()})
                for N, tip, it, st, ph, do, sc, fm, fc, f in zip(
                    old["N"], old["tip_xfem"], old["newton_iterations"], old["step_time_s"],
                    old["phase_time_s"], old["dofs"], old["split_cells"], old["flux_mismatch"],
                    old.get("flux_conservative", [None] * len(old["N"])), old["fields_xfem"])]
        Ns, nsteps = old["N"], old["steps"]
    else:
        runs = [run_xfem(N, nsteps, out="output/beam_pressure_drop",
                         thesis_scheme=a.thesis_scheme, graded=graded) for N in Ns]
    if a.no_mbfm:
        mb = None
    elif a.mbfm_json:
        import json

        try:
            ref = json.loads(Path(a.mbfm_json).read_text())
        except (OSError, ValueError) as e:
            raise SystemExit(f"--mbfm-json {a.mbfm_json}: cannot read a results JSON ({e})")
        if "fields_mbfm" not in ref or ref.get("steps") != nsteps:
            raise SystemExit(f"{a.mbfm_json} holds no MBFM reference of {nsteps} steps")
        mb = dict(tip=ref["tip_mbfm"], dofs=ref["mbfm"]["dofs"], time_s=ref["mbfm"]["time_s"],
                  resolution=ref["mbfm"]["resolution"], source=str(a.mbfm_json),
                  fields={k: np.asarray(v) for k, v in ref["fields_mbfm"].items()})
    else:
        mb = run_mbfm(a.quick)
    data = dict(N=Ns, tip_xfem=[r["tip"] for r in runs],
                newton_iterations=[r["iterations"] for r in runs],
                step_time_s=[r["step_time"] for r in runs],
                phase_time_s=[r["phases"] for r in runs], dofs=[r["dofs"] for r in runs],
                split_cells=[r["split_cells"] for r in runs],
                flux_mismatch=[r["flux_mismatch"] for r in runs],
                flux_conservative=[r.get("flux_conservative") for r in runs], steps=nsteps,
                scheme="thesis" if a.thesis_scheme else "conservative",
                mesh=({"kind": "graded", "grading": {k: [g[0], *map(float, g[1:])]
                                                     for k, g in GRADING.items()}}
                      if graded else {"kind": "uniform"}),
                fields_xfem=[{k: np.asarray(v).tolist() for k, v in r["fields"].items()}
                             for r in runs])
    if mb is not None:
        diffs = [compare(r["fields"], mb["fields"]) for r in runs]
        data.update(diff_ux=[d["ux"] for d in diffs],
                    diff_ux_over_U0=[d["ux_over_U0"] for d in diffs],
                    diff_p=[d["p"] for d in diffs],
                    diff_tau=[d["tau_xy"] for d in diffs],
                    diff_tau_E=[d.get("tau_xy_E") for d in diffs], tip_mbfm=mb["tip"],
                    mbfm=dict(dofs=mb["dofs"], time_s=mb["time_s"],
                              resolution=mb["resolution"], source=mb.get("source", "solved")),
                    fields_mbfm={k: np.asarray(v).tolist() for k, v in mb["fields"].items()})
    if mb is not None and a.mbfm_convergence and not a.quick:
        conv = []
        for res in (1.0, 2.0):
            m = run_mbfm(False, res)
            d = compare(m["fields"], mb["fields"])
            conv.append(dict(resolution=res, dofs=m["dofs"], time_s=m["time_s"], tip=m["tip"],
                             diff_tau=d["tau_xy"], diff_p=d["p"]))
            _log(f"MBFM resolution {res}: {m['dofs']} dofs, against the reference: "
                 f"tau_xy {d['tau_xy']:.4f}, p {d['p']:.4f}")
        data["mbfm_convergence"] = conv
    if MPI.COMM_WORLD.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
        _plot(path.with_name(path.stem + "_fields.png"), {r["N"]: r["fields"] for r in runs},
              None if mb is None else mb["fields"])
    write_json(path, data)
    _log(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
