"""MBFM (moving body-fitted mesh ALE) reference solution of thesis section 4.5.2.

Domain: square channel H = W = 1 cm; a beam of length L = 0.5 H and thickness T_c = 0.02 H
clamped on the floor at x = W/2, tip corners rounded with r = 0.0099 H (thesis fig. 4.10);
one gmsh mesh conforming to the beam (``fsi_cutfem.geometry.conforming``).
PDE: inertialess Stokes fluid (eta = 1 mPa s) and quasi-static incompressible neo-Hookean solid
(shear modulus G_s = G_sI = 1 MPa, G_sII = 0: the thesis's "modulus of the cilium is 1 MPa" read
as the modulus G_sI of eq. 2.10, section 2.1.1 calls G_sI, G_sII "the moduli of the solid"),
coupled by u = d_dot and traction continuity (eqs. 2.11-2.12); pressure drop 10 Pa through
traction boundaries (sigma n = -p_1 n left, p_2 = 0 right), no slip top/bottom.
Discretisation: ALE map of the fluid onto the reference mesh (eqs. 4.45-4.50), P2 d / P2 u /
P1 p_f / P1 p_s on the whole mesh, stiffened harmonic mesh motion, ten backward-Euler steps of
1e-4 s to t = 1e-3 s, monolithic Newton + MUMPS (``fsi_cutfem.solvers.MBFMSolver``).
Study: the case on three meshes (sizes divided by ``resolution``), convergence of the tip
displacement at t = 1e-3 s, fields along Gamma_fs on the finest mesh (the XFEM comparison
data, thesis fig. 4.12), and the same case built by the general ``conforming_mesh``.

Usage:
    .venv/bin/python demos/mbfm_beam.py [--quick] [--json PATH] [--out DIR]
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/mbfm_beam.py --quick

``--quick`` uses resolutions (0.25, 0.354, 0.5) (under 2 minutes on 2 cores); the default
(0.5, 1, 2) is the converged study (~10 minutes serial).

Outputs: JSON (default ``results/mbfm_beam.json``), ``mbfm_beam.png`` beside it (u_x, p,
tau_xy along Gamma_fs for every resolution), ParaView series ``OUT/mbfm_beam.pvd`` of the
finest run (reference mesh; fields displacement, velocity, fluid_pressure, solid_pressure;
*Warp By Vector* with displacement shows the current configuration).

JSON keys:

- ``case``: H, W, length, thickness, tip_radius (m), eta (Pa s), G_s (Pa), pressure_drop (Pa),
  dt (s), n_steps, t_end (s), mesh_stiffening, modulus_note.
- ``runs``: list, one per resolution, of {``resolution``, ``h_beam``, ``h_tip``, ``h_far`` (m),
  ``cells_fluid``, ``cells_solid``, ``dofs``, ``tip`` [dx, dy] (m) at t_end, ``tip_history``
  (list of [t, dx, dy]), ``newton_iterations`` (per step), ``residuals`` (per step, l2 of the
  scaled residual, N/m), ``min_J_fluid``, ``min_J_solid`` (over all steps), ``flux_left``
  (inflow through x = 0), ``flux_right`` (outflow through x = W), ``flux_interface`` (out of
  the fluid through Gamma_fs) (m^2/s at t_end), ``timings`` (s: assemble, factor, solve,
  check, setup), ``seconds_per_step``}.
- ``convergence``: ``resolutions``, ``tip_dx``, ``tip_dy`` (m), ``rel_diff_dx`` (|dx_i -
  dx_finest| / dx_finest), ``observed_order`` (from the three dx with the refinement ratios,
  or null), ``richardson_dx`` (extrapolated dx, or null), ``tip_dx_over_H`` (finest).
- ``conforming_builder``: the case on ``conforming_mesh`` (curved P2 cells, the beam a
  ``Cilium``) with the finest resolution's sizes: ``resolution``, ``dofs``, ``tip`` [dx, dy]
  (m) at t_end, ``rel_diff_dx`` (from the thesis mesh's tip), ``seconds``.
- ``interface``: arrays along Gamma_fs on the finest mesh at t_end, ordered from the left base
  corner over the tip to the right base corner: ``s``, ``s_ref``, ``x``, ``y`` (m), ``ux``,
  ``uy`` (m/s), ``p`` (Pa), ``tau_xy`` (Pa).
- ``files``, ``wall_time_s``, ``ranks``, ``quick``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports dolfinx_solver first)
import numpy as np
from mpi4py import MPI

from fsi_cutfem.io import write_json
from fsi_cutfem.solvers import MBFMSolver, thesis_mesh

H = 0.01          # channel height = length (m)
ETA = 1e-3        # Pa s
G_S = 1e6         # Pa, neo-Hookean G_sI
DP = 10.0         # Pa
DT = 1e-4         # s
N_STEPS = 10
STIFFENING = 1.0  # mesh diffusivity exponent (0 = pure harmonic, eq. 4.49)
FULL = (0.5, 1.0, 2.0)
QUICK = (0.25, 0.25 * math.sqrt(2.0), 0.5)


def run_one(res: float, comm: MPI.Comm, output: str | None) -> tuple[dict, MBFMSolver]:
    t0 = time.perf_counter()
    geo = thesis_mesh(res, comm=comm, H=H)
    s = MBFMSolver(geo, fluid=ETA, G_s=G_S, pressure_drop=DP, dt=DT, mesh_stiffening=STIFFENING)
    setup = time.perf_counter() - t0
    hist = []
    reps = []
    for _ in range(N_STEPS):
        reps.append(s.step())
        hist.append([s.t, *map(float, s.tip_displacement())])
    if output is not None:  # one ParaView file of the final state (t_end) of the finest run
        from fsi_cutfem.io import FieldWriter
        with FieldWriter(comm, output, s.fields()) as w:
            w.write(s.t)
    f = s.fluxes()
    nf, ns = s.num_cells
    tim = {k: float(v) for k, v in s.timings.items()}
    tim["setup"] = setup
    rec = dict(resolution=res, h_beam=geo.params["h_beam"], h_tip=geo.params["h_tip"],
               h_far=geo.params["h_far"], cells_fluid=nf, cells_solid=ns, dofs=s.num_dofs,
               tip=list(map(float, s.tip_displacement())), tip_history=hist,
               newton_iterations=[r.iterations for r in reps],
               residuals=[r.residuals for r in reps],
               min_J_fluid=min(r.min_J_fluid for r in reps),
               min_J_solid=min(r.min_J_solid for r in reps),
               flux_left=-f["left"], flux_right=f["right"], flux_interface=f["beam"],
               timings=tim, seconds_per_step=float(np.mean([r.seconds for r in reps])))
    return rec, s


def run_conforming(res: float, comm: MPI.Comm) -> dict:
    """The same case on the general builder (``conforming_mesh``: OpenCASCADE, curved P2
    cells, the beam a ``Cilium`` clamped to the floor) with the sizes of ``thesis_mesh(res)``:
    a check of the builder against the thesis mesh (different triangulations, same physics)."""
    from fsi_cutfem.geometry.conforming import Cilium, conforming_mesh
    t0 = time.perf_counter()
    T, r = 0.02 * H, 0.0099 * H
    geo = conforming_mesh(((0.0, 0.0), (H, H)),
                          solids=[Cilium(0.5 * H, T, tip_radius=r, base=(0.5 * H, 0.0),
                                         name="beam", h=T / 4 / res, h_tip=r / 6 / res)],
                          h_far=H / 20 / res, growth=0.15, comm=comm)
    s = MBFMSolver(geo, fluid=ETA, G_s=G_S, pressure_drop=DP, dt=DT, mesh_stiffening=STIFFENING)
    s.run(N_STEPS)
    return dict(resolution=res, dofs=s.num_dofs, tip=list(map(float, s.tip_displacement())),
                seconds=time.perf_counter() - t0)


def convergence(runs: list[dict]) -> dict:
    res = [r["resolution"] for r in runs]
    dx = [r["tip"][0] for r in runs]
    dy = [r["tip"][1] for r in runs]
    out = dict(resolutions=res, tip_dx=dx, tip_dy=dy,
               rel_diff_dx=[abs(a - dx[-1]) / abs(dx[-1]) for a in dx],
               observed_order=None, richardson_dx=None, tip_dx_over_H=dx[-1] / H)
    if len(dx) == 3:
        e1, e2 = dx[1] - dx[0], dx[2] - dx[1]
        r1, r2 = res[1] / res[0], res[2] / res[1]
        if e1 != 0 and e2 != 0 and e1 * e2 > 0 and abs(r1 - r2) < 1e-9 * r1:
            p = math.log(abs(e1 / e2)) / math.log(r1)
            out["observed_order"] = p
            out["richardson_dx"] = dx[2] + e2 / (r2**p - 1.0)
    return out


def plot(runs_fields: list[tuple[float, dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(7, 9), sharex=True)
    for res, f in runs_fields:
        s = f["s"] / H
        lw = 1.6 if res == runs_fields[-1][0] else 0.8
        ax[0].plot(s, f["ux"], lw=lw, label=f"resolution {res:g}")
        ax[1].plot(s, f["p"], lw=lw)
        ax[2].plot(s, f["tau_xy"], lw=lw)
    ax[0].set_ylabel("u_x (m/s)")
    ax[1].set_ylabel("p (Pa)")
    ax[2].set_ylabel("tau_xy (Pa)")
    ax[2].set_xlabel("arc length s / H along Gamma_fs (left base -> tip -> right base)")
    ax[0].legend(fontsize=8)
    ax[0].set_title("MBFM, t = 1e-3 s (thesis fig. 4.12 runs right -> left)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default="results/mbfm_beam.json")
    ap.add_argument("--out", default="output/mbfm_beam")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    resolutions = QUICK if a.quick else FULL
    runs, fields = [], []
    for i, res in enumerate(resolutions):
        last = i == len(resolutions) - 1
        rec, s = run_one(res, comm, str(Path(a.out) / "mbfm_beam") if last else None)
        runs.append(rec)
        f = s.interface_fields()
        fields.append((res, f))
        if comm.rank == 0:
            print(f"resolution {res:g}: {rec['cells_fluid']}+{rec['cells_solid']} cells, "
                  f"{rec['dofs']} dofs, tip = ({rec['tip'][0]:.6e}, {rec['tip'][1]:.6e}) m, "
                  f"Newton {rec['newton_iterations']}, {rec['seconds_per_step']:.2f} s/step, "
                  f"min J_fluid {rec['min_J_fluid']:.3f}", flush=True)
    conv = convergence(runs)
    builder = run_conforming(resolutions[-1], comm)
    builder["rel_diff_dx"] = abs(builder["tip"][0] - runs[-1]["tip"][0]) / abs(runs[-1]["tip"][0])
    if comm.rank == 0:
        print(f"conforming_mesh (P2, same sizes): {builder['dofs']} dofs, tip dx = "
              f"{builder['tip'][0]:.6e} m, {builder['rel_diff_dx']:.2e} from the thesis mesh",
              flush=True)
    jpath = Path(a.json)
    png = jpath.with_name("mbfm_beam.png")
    fin = fields[-1][1]
    data = dict(
        case=dict(H=H, W=H, length=0.5 * H, thickness=0.02 * H, tip_radius=0.0099 * H, eta=ETA,
                  G_s=G_S, pressure_drop=DP, dt=DT, n_steps=N_STEPS, t_end=N_STEPS * DT,
                  mesh_stiffening=STIFFENING,
                  modulus_note="thesis 'modulus of the cilium 1 MPa' taken as the neo-Hookean "
                               "G_sI (eq. 2.10), G_sII = 0; small-strain E = 3 G_s"),
        runs=runs, convergence=conv, conforming_builder=builder,
        interface={k: fin[k] for k in ("s", "s_ref", "x", "y", "ux", "uy", "p", "tau_xy")},
        files=dict(plot=str(png), paraview=str(Path(a.out) / "mbfm_beam.pvd")),
        wall_time_s=time.perf_counter() - t0, ranks=comm.size, quick=a.quick)
    write_json(jpath, data, comm)
    if comm.rank == 0:
        plot(fields, png)
        print(f"convergence: dx = {conv['tip_dx']}, rel diff to finest {conv['rel_diff_dx']}, "
              f"order {conv['observed_order']}, dx/H = {conv['tip_dx_over_H']:.4f}")
        print(f"wrote {jpath}, {png} in {data['wall_time_s']:.1f} s")
    return data


if __name__ == "__main__":
    main()
