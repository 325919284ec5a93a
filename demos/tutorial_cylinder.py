# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial 1: Stokes flow around a rigid cylinder on a cut mesh
#
# The first steps with the cut-cell fluid solver of `fsi_cutfem`: a rigid body that the
# background mesh does not fit. This tutorial shows how to
#
# * build the fixed background mesh (`fsi_cutfem.geometry.box_mesh`) and the solid boundary
#   that cuts it (`fsi_cutfem.cut.SolidBoundary.circle`),
# * give the outer boundary conditions by name (`fsi_cutfem.fluid.FluidBoundaryConditions`),
# * solve the Stokes problem on the fluid part of the mesh (`fsi_cutfem.fluid.CutStokes`),
# * integrate over the fluid domain with the cut measure `ci.dx` (an L2 error against an exact
#   solution, the fluid area) and compute the force on the body (`interface_force`),
# * compare the two weak no-slip methods, modified Gerstenberger-Wall and Nitsche.
#
# ## Problem
#
# Domain: the box $[-1, 1]^2$ minus a disc of radius $R = 0.2$ at the origin (the rigid
# cylinder). Fluid: inertialess Stokes with viscosity $\eta = 1$ Pa s
# (thesis eqs. 4.45-4.46 with $\rho = 0$, stress eq. 2.5):
#
# $$-\nabla\cdot\sigma = 0, \qquad \nabla\cdot u = 0, \qquad \sigma = 2\eta D(u) - pI.$$
#
# The exact solution used for the errors is the thesis' eq. 4.57: with polar coordinates
# $(r, \theta)$ about the centre,
#
# $$u_x = \frac{(R^2 - r^2)\cos^2\theta + r^2 \ln(r/R) + \tfrac12 (r^2 - R^2)}{r^2}, \quad
#   u_y = \frac{(R^2 - r^2)\cos\theta\sin\theta}{r^2}, \quad p = -\frac{2\cos\theta}{r} + 10,$$
#
# which vanishes on the circle $r = R$. It is prescribed on the four sides of the box
# (strongly); on the circle, which cuts the mesh, the no-slip condition $u = 0$ is imposed
# weakly by the interface method. Units: lengths in m, velocities in m/s, pressures in Pa,
# forces per unit depth in N/m (any consistent set works: the problem is linear).
#
# Discretisation (thesis section 4.2): P2/P1 Taylor-Hood on the background triangles,
# integrated over the fluid parts only (runtime sub-triangle quadrature on cut cells), a ghost
# penalty on the faces of cut cells, MUMPS direct solve. Errors are the relative $L^2$
# norms of eqs. 4.58-4.59 over $\Omega_f$.
#
# Run: `.venv/bin/python demos/tutorial_cylinder.py [--quick] [--out DIR]`
# (`--quick`: meshes of 16 and 32 squares per side, what the fast test suite runs; the
# default adds 64 and 128). With `--out` it writes ParaView files of the finest GW solution
# and a convergence plot (PNG).

# %%
from __future__ import annotations

import argparse
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports MPI and PETSc in the right order: first)
import numpy as np
import ufl
from mpi4py import MPI

from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid import CutStokes, FluidBoundaryConditions
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh

# %% [markdown]
# ## Parameters

# %%
R = 0.2        # cylinder radius (m)
ETA = 1.0      # viscosity (Pa s)
P_MEAN = 10.0  # mean of the exact pressure over the fluid: -2 cos(theta)/r is odd in x


# %% [markdown]
# ## The exact solution (eq. 4.57)
#
# Two versions of the same formula: one on numpy arrays of points `x[2, n]` (the boundary data
# interpolated by dolfinx) and one in UFL (the error integrands).

# %%
def exact_velocity(x):
    """u of eq. 4.57 at points x[2, n] (values [2, n])."""
    r2 = x[0] ** 2 + x[1] ** 2
    r = np.sqrt(r2)
    co, si = x[0] / r, x[1] / r
    ux = ((R**2 - r2) * co**2 + r2 * np.log(r / R) + 0.5 * (r2 - R**2)) / r2
    uy = (R**2 - r2) * co * si / r2
    return np.vstack([ux, uy])


def exact_ufl(x):
    """(u, p) of eq. 4.57 as UFL expressions of the spatial coordinate x."""
    r2 = x[0] ** 2 + x[1] ** 2
    r = ufl.sqrt(r2)
    co, si = x[0] / r, x[1] / r
    u = ufl.as_vector([((R**2 - r2) * co**2 + r2 * ufl.ln(r / R) + 0.5 * (r2 - R**2)) / r2,
                       (R**2 - r2) * co * si / r2])
    return u, -2 * co / r + P_MEAN


# %% [markdown]
# ## Mesh, solid boundary, boundary conditions, solver
#
# `box_mesh` returns the mesh and the tags of its four sides (`LEFT`, `RIGHT`, `BOTTOM`,
# `TOP`). `SolidBoundary.circle` is an exact circle made of circular arcs, oriented with the
# solid on its left (inside); the cutter classifies every background cell as fluid, solid or
# cut and builds the quadrature rules of the cut cells.
#
# `FluidBoundaryConditions` collects one condition per tag; a side without a condition would
# be stress-free. Here all four sides carry the exact velocity, so the pressure is determined
# only up to a constant: `pressure_mean` fixes its mean over $\Omega_f$ (without it the
# solver would fix the mean at 0).
#
# `method` selects the weak no-slip condition: `"gw_modified"` (default, the modified
# Gerstenberger-Wall scheme of eqs. 4.27-4.33 with the stabilisation viscosity
# $\kappa = \eta$) or `"nitsche"` (symmetric Nitsche, penalty $\gamma\eta/h$).

# %%
def solve(n: int, method: str, comm=MPI.COMM_WORLD) -> CutStokes:
    msh, ft = box_mesh((-1.0, -1.0), (1.0, 1.0), (n, n), comm=comm)
    body = SolidBoundary.circle((0.0, 0.0), R)
    bcs = FluidBoundaryConditions(ft)
    for side in (LEFT, RIGHT, BOTTOM, TOP):
        bcs.velocity(side, exact_velocity)
    stokes = CutStokes(msh, body, ETA, method=method, bcs=bcs, pressure_mean=P_MEAN)
    stokes.solve()
    return stokes


# %% [markdown]
# ## Integrals over the fluid: the cut measure
#
# `stokes.ci` is the solver's `CutIntegration`. Its measure `ci.dx` is the fluid domain: the
# standard kernels on uncut fluid cells plus the runtime rules on the fluid parts of cut cells
# (nothing on the solid). A UFL integrand times `ci.dx` is compiled by `ci.form(...)`
# (`follow=False`: a one-off functional, not updated when the solid moves) and evaluated by
# `assemble_scalar()`, which sums over all ranks. `ci.dGamma` is the interface.
#
# The relative $L^2$ errors (eqs. 4.58-4.59) are two such integrals each.
# (`CutStokes.l2_errors` computes the same numbers; spelled out here to show the measure.)

# %%
def errors(stokes: CutStokes) -> dict:
    ci = stokes.ci
    uh, ph = ufl.split(stokes.w)
    x = ufl.SpatialCoordinate(stokes.msh)
    ue, pe = exact_ufl(x)

    def integral(expr):
        return ci.form(expr * ci.dx, follow=False).assemble_scalar()

    one = 1.0 + 0.0 * x[0]
    return dict(
        err_u=float(np.sqrt(integral(ufl.inner(uh - ue, uh - ue)) / integral(ufl.inner(ue, ue)))),
        err_p=float(np.sqrt(integral((ph - pe) ** 2) / integral(pe**2))),
        fluid_area=float(integral(one)),
        interface_length=float(ci.form(one * ci.dGamma, follow=False).assemble_scalar()))


# %% [markdown]
# ## The force on the cylinder
#
# `interface_force()` integrates the method's weak traction over $\Gamma$ and returns the force
# of the fluid on the solid, $F = -\int_\Gamma t\, ds$ [N/m] ($t$ includes the GW term
# $2\kappa\, n\cdot(E - D)$, eq. 4.43, resp. Nitsche's penalty). For several bodies
# `forces()` returns one force per `solid_id`. The exact solution (4.57) exerts
# $F = (4\pi\eta, 0)$ on the cylinder (the Stokeslet strength of its $\ln r$ term).

# %%
F_EXACT = np.array([4 * np.pi * ETA, 0.0])


def run(ns, methods=("gw_modified", "nitsche"), comm=MPI.COMM_WORLD):
    rows = {m: [] for m in methods}
    last = {}
    for m in methods:
        for n in ns:
            t0 = time.perf_counter()
            st = solve(n, m, comm)
            e = errors(st)
            F = st.interface_force()
            rows[m].append(dict(n=n, h=2.0 / n, **e, force=F.tolist(),
                                force_rel_error=float(abs(F[0] - F_EXACT[0]) / F_EXACT[0]),
                                dofs=st.W.dofmap.index_map.size_global
                                * st.W.dofmap.index_map_bs,
                                seconds=time.perf_counter() - t0))
            last[m] = st
    return rows, last


def rates(rows, key):
    """Observed orders log(e_k / e_{k+1}) / log(h_k / h_{k+1}) between successive meshes."""
    return [float(np.log(a[key] / b[key]) / np.log(a["h"] / b["h"]))
            for a, b in zip(rows[:-1], rows[1:])]


# %% [markdown]
# ## Run and read the output
#
# For each method and mesh the demo prints the velocity and pressure errors, the force and its
# error, and the observed convergence orders. What to expect (thesis 4.5.1): P2/P1 gives
# order 3 for the velocity and about 2 for the pressure in $L^2$ with both methods (the
# quick meshes show 2.8-3.0 and 2.3-2.5). The force of the GW scheme is within 0.3% of
# $4\pi\eta$ on the coarsest mesh ($h = 0.125$, Nitsche 1.3%) and within 0.1% for both at
# $h = 0.0625$; on these meshes GW has the smaller errors (4.4x in the velocity at
# $h = 0.0625$). The fluid area is
# $4 - \pi R^2$ to round-off: the arcs of the boundary are integrated exactly.

# %%
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="Stokes flow around a cylinder on a cut mesh")
    ap.add_argument("--quick", action="store_true", help="meshes n = 16, 32 only")
    ap.add_argument("--out", default=None, help="folder for ParaView files and a PNG")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    ns = [16, 32] if a.quick else [16, 32, 64, 128]
    rows, last = run(ns, comm=comm)
    result = {"rows": rows, "quick": a.quick}
    for m, rs in rows.items():
        result[f"rate_u_{m}"] = rates(rs, "err_u")
        result[f"rate_p_{m}"] = rates(rs, "err_p")
        if comm.rank == 0:
            print(f"{m}:")
            for r in rs:
                print(f"  h = {r['h']:.4f}: err_u = {r['err_u']:.3e}, err_p = {r['err_p']:.3e}, "
                      f"F = ({r['force'][0]:.5f}, {r['force'][1]:.1e}) N/m "
                      f"(exact {F_EXACT[0]:.5f}; error {r['force_rel_error']:.1e}), "
                      f"{r['seconds']:.1f} s")
            print(f"  orders: u {np.round(result[f'rate_u_{m}'], 2).tolist()}, "
                  f"p {np.round(result[f'rate_p_{m}'], 2).tolist()}")
    area = rows["gw_modified"][-1]["fluid_area"]
    if comm.rank == 0:
        print(f"fluid area {area:.15f} m^2 (exact 4 - pi R^2 = {4 - np.pi * R**2:.15f})")
    if a.out is not None:
        write_outputs(last["gw_modified"], rows, Path(a.out))
    result["wall_time_s"] = time.perf_counter() - t0
    return result


# %% [markdown]
# ## Optional output: ParaView files and a plot
#
# `FieldWriter` writes dolfinx Functions as a ParaView time series (`.pvd`). Open
# `cylinder.pvd` in ParaView; the velocity inside the cylinder is not part of the solution
# (the dofs there are inactive), so clip it away with a *Clip* by a cylinder of radius R.

# %%
def write_outputs(stokes: CutStokes, rows: dict, out: Path) -> None:
    import dolfinx.fem as fem
    from fsi_cutfem.io import FieldWriter

    u = stokes.w.sub(0).collapse()
    u.name = "u"
    p1 = stokes.w.sub(1).collapse()
    p = fem.Function(fem.functionspace(stokes.msh, ("Lagrange", 2)), name="p")
    p.interpolate(p1)  # same degree as u: one file
    with FieldWriter(stokes.msh.comm, out / "cylinder", [u, p]) as w:
        w.write(0.0)
    if stokes.msh.comm.rank == 0:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 4))
        for m, rs in rows.items():
            h = [r["h"] for r in rs]
            ax.loglog(h, [r["err_u"] for r in rs], "o-", label=f"{m}: u")
            ax.loglog(h, [r["err_p"] for r in rs], "s--", label=f"{m}: p")
        ax.set_xlabel("h (m)")
        ax.set_ylabel("relative L2 error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "cylinder_convergence.png", dpi=120)
        plt.close(fig)


if __name__ == "__main__":
    main()
