# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # A cylinder and a flexible flap in a channel: the body-fitted reference
#
# This demo builds a problem of the user's own with the body-fitted (moving-mesh ALE)
# solver of `fsi_cutfem`, the reference the cut-cell solver is compared with. It shows how
# to
#
# * describe the geometry: a channel with a rigid obstacle and a flexible solid
#   (`conforming_mesh`, `Circle`, `Cilium`),
# * set the boundary conditions per side (`Velocity` with `parabolic_inflow`, `Free`),
# * step the coupled problem and read the results: the force on every body (`forces`), the
#   flap's tip displacement (`tip_displacement`), fields along a body (`interface_fields`).
#
# ## Problem
#
# Domain: the channel $[0, L] \times [0, H]$, $H = 1$ mm, $L = 4H$. A rigid cylinder of
# radius $R = 0.1H$ at $(H, 0.5H)$ is a hole in the mesh (no cells, a fixed wall). Behind
# it, at $x = 2H$, a flexible flap of length $0.3H$ and thickness $T = 0.02H$ stands on the
# floor, clamped there.
#
# Fluid (water, $\eta = 1$ mPa s), inertialess Stokes in the current configuration
# (thesis eqs. 4.45-4.46 with $\rho = 0$, eq. 2.5):
# $-\nabla\cdot\sigma_f = 0$, $\nabla\cdot u = 0$, $\sigma_f = 2\eta D(u) - p I$.
#
# Flap: quasi-static incompressible neo-Hookean solid, total Lagrangian
# (eqs. 4.47-4.48, 2.10), $-\mathrm{Div}\,P(F, p_s) = 0$, $\det F = 1$, shear modulus
# $G_s = 300$ Pa (a soft hydrogel), coupled by $u = \dot d$ and traction continuity
# (eqs. 2.11-2.12).
#
# Boundary conditions: a parabolic inflow $u = (4 U y (H - y) / H^2, 0)$, $U = 1$ mm/s, on
# the left, started smoothly over the first steps; stress-free outflow
# ($\sigma n = 0$) on the right; no slip on the walls and on the cylinder.
#
# Discretisation: one conforming mesh (P2 geometry: curved cells on the cylinder and the
# flap's tip), P2 displacement / P2 velocity / P1 pressures, the fluid mesh moved by a
# stiffened harmonic extension of the flap's displacement (eq. 4.49), backward Euler in
# time, monolithic Newton with MUMPS (`fsi_cutfem.solvers.mbfm`).
#
# Run: `.venv/bin/python demos/mbfm_obstacles.py [--quick] [--json PATH] [--out DIR]`
# (`--quick`: a coarse mesh and 3 steps, what the fast test suite runs; the default also
# repeats the case on a mesh twice as fine and reports the change of every result).
#
# JSON keys (default `results/mbfm_obstacles.json`): `case` (the parameters, SI), `runs`
# (per resolution: `resolution`, `dofs`, `cells_fluid`, `cells_solid`, `steps`, `t_end`,
# `newton_iterations`, `tip` [dx, dy] (m), `tip_history` [[t, dx, dy]], `forces` and
# `forces_traction` {body: [Fx, Fy]} (N/m, reaction and boundary-integral methods),
# `fluxes` {boundary: outward flux} (m^2/s), `cylinder_alone` [Fx, Fy] (N/m, the channel
# without the flap), `min_J_fluid`, `seconds`), `change` (finest vs coarser: relative
# changes of the drags and the tip), `quick`, `wall_time_s`, `ranks`.

# %%
from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports dolfinx_solver first)
import numpy as np
from mpi4py import MPI

from fsi_cutfem.geometry.conforming import Cilium, Circle, conforming_mesh
from fsi_cutfem.io import write_json
from fsi_cutfem.solvers import Free, MBFMSolver, NoSlip, Velocity, parabolic_inflow

# %% [markdown]
# ## Parameters
# All parameters in SI units, named once here.

# %%
H = 1e-3               # channel height (m)
L = 4 * H              # channel length (m)
R = 0.1 * H            # cylinder radius (m)
CYL = (1.0 * H, 0.5 * H)
FLAP_X = 2.0 * H       # the flap's base on the floor (m)
FLAP_L = 0.3 * H       # flap length (m)
FLAP_T = 0.02 * H      # flap thickness (m)
ETA = 1e-3             # water (Pa s)
G_S = 300.0            # flap shear modulus (Pa)
U = 1e-3               # centre-line inflow velocity (m/s)
DT = 1e-3              # time step (s)
RAMP = 2 * DT          # the inflow starts over the first two steps


# %% [markdown]
# ## Geometry
#
# `conforming_mesh` fragments the box, the obstacle and the flap with gmsh's OpenCASCADE
# kernel and meshes the fluid and the flap conformingly: they share the nodes of the flap's
# wet boundary. The cylinder is a hole. Each body has a mesh size `h` on its boundary; the
# size grows away from the bodies up to `h_far`. The flap's straight sides start one
# thickness below its base point, inside the floor, so the clamp is exactly the part of its
# boundary on the floor. The returned `tags` name every boundary.

# %%
def build(resolution: float, comm=MPI.COMM_WORLD, flap: bool = True):
    """The channel; all mesh sizes divided by ``resolution``."""
    solids = [Cilium(FLAP_L, FLAP_T, base=(FLAP_X, 0.0), name="flap",
                     h=FLAP_T / (1.5 * resolution))] if flap else []
    return conforming_mesh(((0.0, 0.0), (L, H)),
                           obstacles=[Circle(CYL, R, name="cylinder", h=R / (3 * resolution))],
                           solids=solids, h_far=H / (6 * resolution), growth=0.3, comm=comm)


# %% [markdown]
# ## Solver
#
# Boundary conditions are given per name (`geo.tags`); a box side that is not listed would
# be stress-free (as in the cut solvers' `FluidBoundaryConditions`), an obstacle is a no-slip
# wall. The solver builds the displacement, velocity
# and the two pressures only because the geometry has a flexible solid: without one (the
# cylinder alone, below) it is a Stokes solve on the fixed mesh with (u, p) only.

# %%
BCS = {"left": Velocity(parabolic_inflow(U, 0.0, H, ramp=RAMP)), "right": Free(),
       "bottom": NoSlip(), "top": NoSlip()}


def run(resolution: float, steps: int, comm=MPI.COMM_WORLD, out: str | None = None) -> dict:
    t0 = time.perf_counter()
    geo = build(resolution, comm)
    solver = MBFMSolver(geo, fluid=ETA, G_s=G_S, dt=DT, bcs=BCS)
    history, reps = [], []
    for _ in range(steps):
        reps.append(solver.step())
        history.append([solver.t, *map(float, solver.tip_displacement("flap"))])
    if out is not None:
        from fsi_cutfem.io import FieldWriter
        with FieldWriter(comm, out, solver.fields()) as w:
            w.write(solver.t)
    forces = solver.forces()
    traction = solver.forces("traction")
    # the cylinder alone (no solid unknowns: a Stokes solve on the fixed mesh) at full inflow
    alone = MBFMSolver(build(resolution, comm, flap=False), fluid=ETA, bcs=BCS)
    alone.t = solver.t
    alone.solve()
    nf, ns = solver.num_cells
    return dict(resolution=resolution, dofs=solver.num_dofs, cells_fluid=nf, cells_solid=ns,
                steps=steps, t_end=solver.t, newton_iterations=[r.iterations for r in reps],
                tip=history[-1][1:], tip_history=history,
                forces={k: v.tolist() for k, v in forces.items()},
                forces_traction={k: v.tolist() for k, v in traction.items()},
                fluxes=solver.fluxes(), cylinder_alone=alone.forces()["cylinder"].tolist(),
                min_J_fluid=min(r.min_J_fluid for r in reps),
                dofs_alone=alone.num_dofs, seconds=time.perf_counter() - t0,
                fields=solver.interface_fields("flap"))


# %% [markdown]
# ## Checks
#
# The demo asserts its own result: the inflow drags both bodies downstream and bends the
# flap downstream by a small fraction of its length (small deformation, where the ALE mesh
# is valid); the two ways of computing a body's force agree (the variational reaction and
# the boundary integral of $\sigma n$, see `MBFMSolver.forces`); the incompressible fluid
# conserves volume exactly; the flap's upstream face sees the higher pressure; the flap
# behind the cylinder hardly changes the cylinder's drag (by < 1%: in a channel a Stokes
# disturbance decays over about one channel height).

# %%
def check(r: dict) -> None:
    F, Ft = r["forces"], r["forces_traction"]
    dx, dy = r["tip"]
    assert F["cylinder"][0] > 0 and F["flap"][0] > 0, F
    assert 0 < dx < 0.1 * FLAP_L and dy < 0, r["tip"]  # bent downstream, shortened
    for name in ("cylinder", "flap"):
        assert abs(F[name][0] - Ft[name][0]) < 0.03 * F[name][0], (name, F[name], Ft[name])
    q = r["fluxes"]
    assert abs(sum(q.values())) < 1e-9 * abs(q["left"]), q
    p = np.asarray(r["fields"]["p"])
    n = len(p)
    assert np.mean(p[: n // 3]) > np.mean(p[-n // 3:])  # upstream face (left) first
    alone = r["cylinder_alone"][0]
    assert abs(F["cylinder"][0] - alone) < 0.01 * alone, (F["cylinder"], alone)
    assert r["min_J_fluid"] > 0.5


# %% [markdown]
# ## Run

# %%
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="cylinder and flap in a channel (MBFM)")
    ap.add_argument("--quick", action="store_true", help="coarse mesh, 3 steps")
    ap.add_argument("--json", default="results/mbfm_obstacles.json")
    ap.add_argument("--out", default="output/mbfm_obstacles")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    plan = [(1.0, 3)] if a.quick else [(1.0, 10), (2.0, 10)]
    runs = []
    for k, (res, steps) in enumerate(plan):
        last = k == len(plan) - 1
        r = run(res, steps, comm, str(Path(a.out) / "mbfm_obstacles") if last else None)
        check(r)
        runs.append(r)
        if comm.rank == 0:
            F = r["forces"]
            print(f"resolution {res:g}: {r['dofs']} dofs, {r['steps']} steps to t = "
                  f"{r['t_end']:.3g} s, Newton {r['newton_iterations']}, {r['seconds']:.1f} s")
            for name in ("cylinder", "flap"):
                print(f"  force on the {name}: Fx = {F[name][0]:.5e} N/m, Fy = "
                      f"{F[name][1]:.5e} N/m (boundary integral Fx = "
                      f"{r['forces_traction'][name][0]:.5e})")
            print(f"  flap tip displacement: dx = {r['tip'][0]:.4e} m ({r['tip'][0] / FLAP_T:.3f}"
                  f" T), dy = {r['tip'][1]:.3e} m")
            print(f"  the cylinder alone: Fx = {r['cylinder_alone'][0]:.5e} N/m")
    change = None
    if len(runs) > 1:
        c, f = runs[-2], runs[-1]
        rel = lambda x, y: abs(x - y) / abs(y)  # noqa: E731
        change = dict(drag_cylinder=rel(c["forces"]["cylinder"][0], f["forces"]["cylinder"][0]),
                      drag_flap=rel(c["forces"]["flap"][0], f["forces"]["flap"][0]),
                      tip_dx=rel(c["tip"][0], f["tip"][0]))
        if comm.rank == 0:
            print("change from the coarser mesh: " + ", ".join(f"{k} {v:.2e}"
                                                                for k, v in change.items()))
    for r in runs:
        r.pop("fields")
    data = dict(case=dict(H=H, L=L, R=R, cylinder=CYL, flap_x=FLAP_X, flap_length=FLAP_L,
                          flap_thickness=FLAP_T, eta=ETA, G_s=G_S, U=U, dt=DT, ramp=RAMP),
                runs=runs, change=change, quick=a.quick,
                wall_time_s=time.perf_counter() - t0, ranks=comm.size)
    write_json(Path(a.json), data, comm)
    return data


if __name__ == "__main__":
    main()
