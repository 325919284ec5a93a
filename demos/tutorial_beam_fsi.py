# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial 3: a flexible beam in a pressure-driven channel (cut-cell FSI)
#
# The coupled problem of this package: an elastic solid on its own Lagrangian mesh, moving
# through a fixed background fluid mesh that it cuts, both solved in one Newton system
# (`fsi_cutfem.solvers.MonolithicFSI`). This tutorial shows how to
#
# * mesh a solid with gmsh (`fsi_cutfem.geometry.rounded_cilium`) and make it an elastic body
#   (`fsi_cutfem.solid.SolidProblem`),
# * drive the fluid by a pressure drop between two traction boundaries
#   (`FluidBoundaryConditions.pressure`),
# * step the coupled problem in time and read the tip displacement,
# * check the fluid volume balance with the conservative section flux
#   (`fsi_cutfem.metrics.SectionFlux`) and the solid's incompressibility,
# * read the force of the fluid on the beam (`MonolithicFSI.interface_force`) and compare it
#   with the force the beam's own stress carries into its clamped base.
#
# ## Problem
#
# Domain: the square channel $[0, H]^2$, $H = 1$ m (Stokes flow has no length scale of its
# own: read the numbers as a scale model). A beam of length $0.5H$ and thickness
# $T = 0.15H$ with a rounded tip stands on the floor at $x = 0.5H$, clamped there.
#
# Fluid: inertialess Stokes, $\eta = 1$ Pa s (thesis eqs. 4.35-4.36),
# $-\nabla\cdot\sigma_f = 0$, $\nabla\cdot u = 0$, $\sigma_f = 2\eta D(u) - pI$; a pressure
# drop $\Delta p = 20$ Pa: tractions $t = -p_1 n$ with $p_1 = 20$ Pa on the left and
# $p_2 = 0$ on the right (section 4.5.2), no slip on the top and bottom walls.
#
# Solid: quasi-static incompressible neo-Hookean, shear modulus $G_s = 1$ kPa, total
# Lagrangian (eqs. 2.10, 4.38-4.39), $-\mathrm{Div}\,P(F, p_s) = 0$, $\det F = 1$.
#
# Coupling on the wet boundary $\Gamma$: the fluid velocity equals the solid velocity
# $\dot d$ (backward Euler, eq. 4.37), imposed weakly by the modified Gerstenberger-Wall
# scheme; the fluid traction (with the GW term $2\kappa\, n\cdot(E - D)$, eq. 4.43) loads the
# solid. By default two consistent additions to the thesis scheme make the fluid volume
# balance exact across the moving solid (`gcl`, `interface_continuity`, see
# `MonolithicFSI`). Time: backward Euler, $\Delta t = 10$ ms.
#
# Units: SI (m, s, Pa, Pa s); forces and flow rates per unit depth (N/m, m$^2$/s).
#
# Run: `.venv/bin/python demos/tutorial_beam_fsi.py [--quick] [--out DIR]`
# (`--quick`: a $24 \times 24$ mesh and 3 steps, what the fast test suite runs; the default
# runs 10 steps on $24 \times 24$ and on $48 \times 48$ and prints the change). With `--out`
# it writes ParaView files of the fluid and of the solid at every step (of the finest run).

# %%
from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports MPI and PETSc in the right order: first)
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem.fluid import FluidBoundaryConditions
from fsi_cutfem.geometry import BOTTOM, CLAMPED, LEFT, RIGHT, TOP, box_mesh, rounded_cilium
from fsi_cutfem.metrics import SectionFlux
from fsi_cutfem.solid import SolidProblem
from fsi_cutfem.solvers import MonolithicFSI

# %% [markdown]
# ## Parameters

# %%
H = 1.0             # channel height and length (m)
BEAM_L = 0.5 * H    # beam length (m)
BEAM_T = 0.15 * H   # beam thickness (m)
BEAM_X = 0.5 * H    # base centre on the floor (m)
ETA = 1.0           # fluid viscosity (Pa s)
G_S = 1e3           # solid shear modulus (Pa)
DP = 20.0           # pressure drop (Pa)
DT = 1e-2           # time step (s)
#: flow rate of the empty channel (plane Poiseuille): dp H^3 / (12 eta L), L = H
Q_EMPTY = DP * H**3 / (12 * ETA * H)
#: flux sections: x positions left and right of the beam (away from its cut cells)
SECTIONS = ["left", 0.2137 * H, 0.8113 * H, "right"]


# %% [markdown]
# ## The solid
#
# `rounded_cilium` meshes the beam with gmsh (P2 geometry: curved cells on the tip); its base
# facets are tagged `CLAMPED` and the rest of its boundary `WET`. `SolidProblem` holds the
# displacement/pressure unknowns (P2/P1) and the material; the clamp ($d = 0$ on `CLAMPED`)
# is built in. The solid mesh is small and lives on `MPI.COMM_SELF` (replicated on every
# rank); its cell size here is $T/2$.
#
# ## The fluid and the coupled solver
#
# The background mesh only needs to resolve the flow: the beam cuts it anywhere. It must be
# fine enough that no cell holds fluid on both sides of the beam along its length
# (`MonolithicFSI` refuses a too thin solid with `ThinSolidError`); here $h = H/24 < T/2.5$.

# %%
def build(n: int, comm=MPI.COMM_WORLD) -> MonolithicFSI:
    beam = rounded_cilium(BEAM_L, BEAM_T, base=(BEAM_X, 0.0), h=BEAM_T / 2, comm=MPI.COMM_SELF)
    solid = SolidProblem(beam, G_I=G_S)
    msh, ft = box_mesh((0.0, 0.0), (H, H), (n, n), comm=comm)
    bcs = (FluidBoundaryConditions(ft).pressure(LEFT, DP).pressure(RIGHT, 0.0)
           .no_slip(TOP, BOTTOM))
    return MonolithicFSI(msh, solid, ETA, dt=DT, bcs=bcs)


# %% [markdown]
# ## What to read after each step
#
# * `fsi.step(t)` advances to time `t` and returns a `StepReport` (Newton iterations, the
#   residual norms of every iteration, timings).
# * `fsi.tip_displacement(X)`: the displacement of the solid point with reference
#   coordinates `X` (here the tip's centre line point $(0.5H, 0.5H)$).
# * `SectionFlux(W, sections)`: the flow rate through vertical sections, computed from the
#   discrete continuity equation so that it is exactly conservative: between two sections with
#   no solid in between the numbers agree to the Newton tolerance. With the default
#   conservative scheme they agree also across the moving beam: the fluid displaced by the
#   beam is accounted for exactly.
# * The solid's incompressibility: `detF_error()` returns $\|\det F - 1\|_{L^2}$ (the mixed
#   P2/P1 formulation imposes $\det F = 1$ weakly).
# * The force of the fluid on the beam: `fsi.interface_force()` integrates the weak traction
#   the solid equation sees, $F = -\int_\Gamma n\cdot(\sigma_f + 2\kappa(E - D))\, ds$
#   (eq. 4.43), with $E - D$ from the fluid velocity relative to the solid's. (Not
#   `fsi.fluid.interface_force()`: that is the rigid-body formula of `CutStokes`, which
#   does not see the solid's velocity.)
# * The same force from the solid side: the beam is in equilibrium (quasi-static), so the
#   fluid's force on its wet boundary balances the force of the floor on its base,
#   $F = -\int_\text{clamp} P N\, dS$, with $P = J\sigma_s F^{-T}$ the first Piola-Kirchhoff
#   stress from `SolidProblem.stress_expression()` and $N = -e_y$ the outward normal of the
#   base. This is a derived quantity, the P2/P1 solid's stress at its base, which converges
#   slowly with the solid's cell size: after the first step, for $h_s = T/2, T/3, T/4$,
#   $F_x = 3.29, 3.50, 3.61$ N/m from the clamp and $4.21, 4.11, 4.03$ N/m from the
#   interface, the gap shrinking like $h_s$ (0.91, 0.61, 0.42 N/m; after the second step
#   1.92, 1.30, 0.92 N/m). The gap is the traction on the wet faces within one solid cell
#   of the base: the clamped nodes' basis functions take it directly, without it passing
#   through the stress in the beam.

# %%
def clamp_force(solid: SolidProblem) -> np.ndarray:
    """Force of the fluid on the solid from the stress at the clamped base (N/m)."""
    Fd = ufl.Identity(2) + ufl.grad(solid.d)
    P = ufl.det(Fd) * solid.stress_expression() * ufl.inv(Fd).T
    N = ufl.as_vector([0.0, -1.0])  # the base's outward normal
    ds = solid.ds(CLAMPED)
    return np.array([-fem.assemble_scalar(fem.form(ufl.dot(P, N)[i] * ds)) for i in range(2)])


def run(n: int, steps: int, comm=MPI.COMM_WORLD, out: Path | None = None) -> dict:
    t0 = time.perf_counter()
    fsi = build(n, comm)
    flux = SectionFlux(fsi.fluid.W, SECTIONS)
    writers = None
    if out is not None:
        from fsi_cutfem.io import FieldWriter
        u = fem.Function(fsi.fluid.W.sub(0).collapse()[0], name="u")
        d = fem.Function(fsi.solid.V, name="displacement")
        writers = (FieldWriter(comm, out / "fluid", [u]),
                   FieldWriter(MPI.COMM_SELF, out / "solid", [d]) if comm.rank == 0 else None)
    hist = []
    for k in range(1, steps + 1):
        rep = fsi.step(k * DT)
        Q = flux(fsi.fluid.w)
        tip = fsi.tip_displacement([BEAM_X, BEAM_L])
        hist.append(dict(t=rep.t, newton=rep.iterations,
                         residual_drop=float(max(rep.residuals[-1])
                                             / max(max(r) for r in rep.residuals)),
                         tip=tip.tolist(), Q=Q.tolist(),
                         sections_valid=flux.valid(fsi.fluid.ci.cell_class),
                         detF_error=fsi.solid.detF_error()[1],
                         force=fsi.interface_force().tolist(),
                         force_clamp=clamp_force(fsi.solid).tolist()))
        if writers is not None:
            writers[0].fields[0].interpolate(fsi.fluid.w.sub(0))
            writers[0].write(rep.t)
            if writers[1] is not None:
                writers[1].fields[0].x.array[:] = fsi.solid.displacement().x.array
                writers[1].write(rep.t)
        if comm.rank == 0:
            h = hist[-1]
            print(f"t = {h['t']:.3f} s: Newton {h['newton']}, tip ({tip[0]:.4e}, {tip[1]:.3e}) m,"
                  f" Q = {Q[-1]:.5f} m^2/s (sections {np.array2string(np.asarray(Q), precision=8)}"
                  f"), force on the beam ({h['force'][0]:.4f}, {h['force'][1]:.4f}) N/m "
                  f"(from the clamp ({h['force_clamp'][0]:.4f}, {h['force_clamp'][1]:.4f})), "
                  f"|det F - 1| {h['detF_error']:.1e}")
    if writers is not None:
        for w in writers:
            if w is not None:
                w.close()
    return dict(n=n, steps=steps, history=hist, seconds=time.perf_counter() - t0,
                dofs_fluid=fsi.fluid.W.dofmap.index_map.size_global)


# %% [markdown]
# ## Run
#
# ParaView: open `fluid.pvd` (the velocity on the background mesh; the part inside the beam
# is not fluid) and `solid.pvd`, then apply *Warp By Vector* (vectors: `displacement`) to the
# solid to see it bent in place.

# %%
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="a flexible beam in a channel (cut-cell FSI)")
    ap.add_argument("--quick", action="store_true", help="24 x 24 mesh, 3 steps")
    ap.add_argument("--out", default=None, help="folder for ParaView files")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    out = Path(a.out) if a.out else None
    if a.quick:
        r = run(24, 3, out=out)
    else:  # the same on a coarser fluid mesh first: how much the mesh changes the results
        coarse = run(24, 10)
        r = run(48, 10, out=out)
        rel = abs(coarse["history"][-1]["tip"][0] / r["history"][-1]["tip"][0] - 1)
        relq = abs(coarse["history"][-1]["Q"][-1] / r["history"][-1]["Q"][-1] - 1)
        r["change_from_24"] = dict(tip_x=rel, Q=relq)
        if MPI.COMM_WORLD.rank == 0:
            print(f"from the 24 x 24 to the 48 x 48 fluid mesh: tip x changes by {rel:.1e}, "
                  f"the flow rate by {relq:.1e}")
    r.update(quick=a.quick, Q_empty=Q_EMPTY, wall_time_s=time.perf_counter() - t0)
    return r


# %% [markdown]
# ## What the output means
#
# * The beam bends downstream: the tip moves in $+x$ and, since the beam keeps its length,
#   slightly down. It has not settled after a few steps: the time scale of the coupled
#   motion is set by the fluid's resistance to the beam's bending, $\eta/G_s$ times a large
#   power of $L/T$; every step moves the tip a little less far than the last.
# * The four section fluxes are one number to about $10^{-9}$: the fluid volume is
#   conserved between the sections and across the moving beam. The flow rate is below the
#   empty channel's $\Delta p H^3/(12\eta H) = 1.67$ m$^2$/s (the beam blocks half the
#   height) and falls as the beam slows down: at first the beam moving downstream carries
#   fluid with it.
# * The force on the beam is downstream and a fraction of the total driving force
#   $\Delta p H = 20$ N/m: the rest is taken by the walls' shear stress. The clamp's value is
#   20-40% lower on this coarse solid mesh (see above: the gap closes as $h_s$ shrinks).
# * Newton converges in 2-5 iterations per step (linearly: its Jacobian holds the cut
#   geometry fixed; the predictor from the previous steps saves iterations later on).
# * The fluid mesh hardly matters here: from $24 \times 24$ to $48 \times 48$ the tip
#   after 10 steps changes by 0.1%, the flow rate by 0.08% (the solid mesh is the same).

# %%
if __name__ == "__main__":
    main()
