# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial 2: your own obstacle in a channel, Newtonian and shear-thinning
#
# A problem of the user's own through the public API of the cut-cell fluid solver: a channel
# with a parabolic inflow and a stress-free outflow, with a tilted elliptic rigid obstacle
# that the background mesh does not fit. This tutorial shows how to
#
# * describe a non-circular rigid body by its boundary curve
#   (`SolidBoundary.from_p2_nodes`, a closed chain of curved quadratic segments;
#   `SolidBoundary.polygon` takes straight-sided shapes),
# * grade the background mesh towards the obstacle (`box_mesh(grading=...)`),
# * set inflow, walls and a stress-free outflow by name (`FluidBoundaryConditions`),
# * read drag and lift (`forces()`), the pressure drop and the flow rate (with dolfinx's
#   boundary measure `ds` on the uncut sides, and the cut measure `ci.dx` over the fluid),
# * check the energy balance: the power of the inflow equals the viscous dissipation,
# * swap the Newtonian fluid for a Carreau fluid (`fsi_cutfem.forms.rheology.Carreau`).
#
# ## Problem
#
# Domain: the channel $[0, L] \times [0, H]$, $H = 1$ mm, $L = 3H$, minus an ellipse of
# semi-axes $a = 0.3H$, $b = 0.12H$ centred at $(H, H/2)$, its major axis tilted by
# $20^\circ$ (so the flow lifts it). Fluid: inertialess Stokes (thesis eqs. 4.45-4.46 with
# $\rho = 0$), $-\nabla\cdot\sigma = 0$, $\nabla\cdot u = 0$, with
#
# * Newtonian: $\sigma = 2\eta D(u) - pI$ (eq. 2.5), $\eta = 1$ mPa s (water);
# * Carreau (section 2.1.1, eqs. 2.6/6.2 in the usual form, see `fsi_cutfem.forms.rheology`):
#   $\sigma = 2\eta(\dot\gamma) D(u) - pI$,
#   $\eta(\dot\gamma) = \eta_\infty + (\eta_0 - \eta_\infty)(1 + (\lambda\dot\gamma)^2)^{(n-1)/2}$,
#   $\dot\gamma = \sqrt{2 D:D}$, with $\eta_0 = 1$ mPa s, $\eta_\infty = 0.1$ mPa s,
#   $\lambda = 10$ s, $n = 0.5$: thinning starts at $\dot\gamma \approx 1/\lambda = 0.1$ s$^{-1}$,
#   the wall shear rate of the channel. (Saliva, `make_model("carreau", preset="saliva")`,
#   has $\eta_0 / \eta_\infty = 7\cdot 10^4$ and needs the automatic continuation of
#   `CutStokes.solve`; this mild fluid converges by plain Newton.)
#
# Boundary conditions: $u = (4U y (H - y)/H^2, 0)$ with $U = 0.1$ mm/s on the left (Reynolds
# number $\rho U H / \eta = 0.1$: Stokes is a fair model); no slip on the walls $y = 0, H$;
# stress-free outflow $\sigma n = 0$ on the right; no slip on the ellipse, imposed weakly by
# the modified Gerstenberger-Wall scheme (eqs. 4.27-4.33, $\kappa = \eta_0$).
#
# Units: SI throughout (m, m/s, Pa, Pa s); forces per unit depth (N/m), flow rates per unit
# depth (m$^2$/s), powers per unit depth (W/m).
#
# Run: `.venv/bin/python demos/tutorial_obstacle.py [--quick] [--out DIR]`
# (`--quick`: one mesh of $48 \times 16$ squares, what the fast test suite runs; the default
# also runs $96 \times 32$ and $144 \times 48$ and prints how much each result changes).
# With `--out` it writes a picture of the speed on the finest mesh, `DIR/obstacle_speed.png`.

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
import dolfinx.mesh
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid import CutStokes, FluidBoundaryConditions
from fsi_cutfem.forms.rheology import (Carreau, cauchy_stress, dissipation_density,
                                       rate_of_deformation, shear_rate_squared)
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh

# %% [markdown]
# ## Parameters

# %%
H = 1e-3                  # channel height (m)
L = 3 * H                 # channel length (m)
U = 1e-4                  # centre-line inflow velocity (m/s)
ETA = 1e-3                # Newtonian viscosity (Pa s)
A, B = 0.3 * H, 0.12 * H  # ellipse semi-axes (m)
CENTRE = (1.0 * H, 0.5 * H)
TILT = 20.0               # degrees, anticlockwise
CARREAU = Carreau(eta_0=ETA, eta_inf=0.1 * ETA, lam=10.0, n=0.5)
Q_IN = 2.0 / 3.0 * U * H  # flow rate of the parabolic inflow (m^2/s)
DP_EMPTY = 8 * ETA * U * L / H**2  # Poiseuille pressure drop of the empty channel (Pa)


# %% [markdown]
# ## The obstacle: a closed chain of P2 segments
#
# `SolidBoundary.from_p2_nodes(nodes)` takes `nodes[k] = (start, middle, end)` of every
# segment, the end of one segment the start of the next, running counter-clockwise (solid on
# the left). The segment is the quadratic curve through the three points, so $2m$ points on
# the ellipse give $m$ curved segments that approximate it to $O((2\pi/m)^3)$. The cutter
# intersects these curves with the background cells exactly.

# %%
def ellipse(m: int = 32) -> SolidBoundary:
    th = np.linspace(0.0, 2 * np.pi, 2 * m + 1)
    c, s = np.cos(np.radians(TILT)), np.sin(np.radians(TILT))
    x, y = A * np.cos(th), B * np.sin(th)
    pts = np.stack([CENTRE[0] + c * x - s * y, CENTRE[1] + s * x + c * y], axis=1)
    nodes = np.stack([pts[0:-1:2], pts[1::2], pts[2::2]], axis=1)
    nodes[-1, 2] = nodes[0, 0]  # close the chain exactly (2 pi is not exactly 0)
    return SolidBoundary.from_p2_nodes(nodes)


# %% [markdown]
# ## A graded background mesh
#
# `box_mesh` takes a grading per axis: `("band", lo, hi, ratio)` makes the cells `ratio` times
# smaller inside `[lo, hi]` than outside, with smooth ramps, keeping the topology of the
# uniform mesh (same number of cells): the cell size in the band follows from the cell
# counts and the ratio. To give target sizes instead, `sized_box_mesh(p0, p1, h,
# band_x=(lo, hi, h_band), band_y=...)` picks the fewest cells with at most `h` outside and
# `h_band` in the bands (this tutorial keeps the counts, to refine by doubling them).
# The band here covers the ellipse, $x \in [0.6, 1.4]H$, $y \in [0.25, 0.75]H$, with
# ratio 2; `cell_sizes` measures the cell diameters it gives (quick mesh: up to 66 um in
# the band, 132 um outside, against 88 um on the uniform mesh).

# %%
GRADING = {"x": ("band", 0.6 * H, 1.4 * H, 2.0), "y": ("band", 0.25 * H, 0.75 * H, 2.0)}


def mesh(ny: int, comm=MPI.COMM_WORLD):
    return box_mesh((0.0, 0.0), (L, H), (3 * ny, ny), comm=comm, grading=GRADING)


def cell_sizes(msh) -> tuple[float, float]:
    """(largest cell diameter in the band around the ellipse, largest elsewhere) (m)."""
    nc = msh.topology.index_map(2).size_local
    cells = np.arange(nc, dtype=np.int32)
    h = msh.h(2, cells)
    mid = dolfinx.mesh.compute_midpoints(msh, 2, cells)
    inb = ((mid[:, 0] > 0.6 * H) & (mid[:, 0] < 1.4 * H) & (mid[:, 1] > 0.25 * H)
           & (mid[:, 1] < 0.75 * H))
    comm = msh.comm
    return (comm.allreduce(float(h[inb].max(initial=0.0)), MPI.MAX),
            comm.allreduce(float(h[~inb].max(initial=0.0)), MPI.MAX))


# %% [markdown]
# ## Boundary conditions and the solver
#
# The right side gets no condition: it is stress-free ($\sigma n = 0$, the natural condition),
# which also fixes the pressure level. A nonlinear fluid model is solved by Newton's method
# (`CutStokes.solve`; `StokesResult.newton` lists the residuals).

# %%
def inflow(x):
    return np.stack([4 * U * x[1] * (H - x[1]) / H**2, np.zeros_like(x[0])])


def solve(msh, ft, fluid) -> tuple[CutStokes, list]:
    bcs = FluidBoundaryConditions(ft).velocity(LEFT, inflow).no_slip(TOP, BOTTOM)
    stokes = CutStokes(msh, ellipse(), fluid, bcs=bcs)
    res = stokes.solve()
    return stokes, res.newton


# %% [markdown]
# ## What to measure
#
# * **Drag and lift**: `forces()` returns `{solid_id: [F_x, F_y]}`, the force of the fluid on
#   each body (N/m); our only body has id 0.
# * **Flow rate**: the left and right sides are not cut, so dolfinx's `ds` with the facet tags
#   integrates over them: $Q = \int u_x\, ds$. Over the whole fluid, with `ci.dx`,
#   $\frac1L\int_{\Omega_f} u_x\, dx = \frac1L\int_0^L Q(x)\,dx$ is the same number for a
#   divergence-free flow that does not cross the obstacle ($Q(x)$ is then the same through
#   every section).
# * **Pressure drop**: the mean pressure over the inlet minus the one over the outlet, against
#   the empty channel's $\Delta p_0 = 12\eta\bar u L/H^2 = 8\eta U L/H^2$.
# * **Energy balance**: testing the momentum equation with $u$ itself gives
#   $\int_{\partial\Omega} (\sigma n)\cdot u\, ds = \int_{\Omega_f} \tau(u):D(u)\, dx$: the power
#   of the inflow traction (walls, obstacle and outflow do no work) equals the viscous
#   dissipation (`dissipation_density`, $2\eta(\dot\gamma) D:D$).
# * For the Carreau fluid the mean viscosity $\frac{1}{|\Omega_f|}\int_{\Omega_f}
#   \eta(\dot\gamma)\,dx$.

# %%
def measure(stokes: CutStokes, ft) -> dict:
    msh, ci = stokes.msh, stokes.ci
    uh, ph = ufl.split(stokes.w)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)

    def boundary(expr):  # an integral over uncut outer sides (standard dolfinx)
        return msh.comm.allreduce(fem.assemble_scalar(fem.form(expr)), MPI.SUM)

    def fluid(expr):  # an integral over the fluid part of the cut mesh
        return ci.form(expr * ci.dx, follow=False).assemble_scalar()

    F = stokes.forces()[0]
    sigma = cauchy_stress(stokes.model, uh, ph, stokes.P)  # the model's stress
    n = ufl.FacetNormal(msh)
    area = fluid(1.0 + 0.0 * ph)
    eta = stokes.model.viscosity(shear_rate_squared(rate_of_deformation(ufl.grad(uh))),
                                 stokes.P)
    return dict(
        drag=float(F[0]), lift=float(F[1]),
        Q_in=boundary(uh[0] * ds(LEFT)), Q_out=boundary(uh[0] * ds(RIGHT)),
        Q_volume=fluid(uh[0]) / L,
        dp=(boundary(ph * ds(LEFT)) - boundary(ph * ds(RIGHT))) / H,
        power_in=boundary(ufl.dot(ufl.dot(sigma, n), uh) * ds(LEFT)),
        dissipation=fluid(dissipation_density(stokes.model, uh, stokes.P)),
        fluid_area=area, mean_viscosity=fluid(eta) / area)


# %% [markdown]
# ## Run
#
# Each mesh is solved with both fluids. The printed lines give drag, lift, pressure drop,
# the three flow rates and the two sides of the energy balance.

# %%
def run(ny: int, comm=MPI.COMM_WORLD) -> tuple[dict, CutStokes]:
    """Both fluids on the ny-mesh: the measurements and the Newtonian solver."""
    msh, ft = mesh(ny, comm)
    h_band, h_out = cell_sizes(msh)
    out = dict(ny=ny, h_band=h_band, h_outside=h_out)
    for name, fl in (("newtonian", ETA), ("carreau", CARREAU)):
        t0 = time.perf_counter()
        st, newton = solve(msh, ft, fl)
        if name == "newtonian":
            newtonian = st
        out[name] = dict(measure(st, ft), newton_iterations=max(len(newton) - 1, 0),
                         seconds=time.perf_counter() - t0)
    return out, newtonian


def report(r: dict) -> None:
    print(f"mesh {3 * r['ny']} x {r['ny']}: cells up to {r['h_band'] * 1e6:.1f} um in the band, "
          f"{r['h_outside'] * 1e6:.1f} um outside")
    for name in ("newtonian", "carreau"):
        m = r[name]
        print(f"  {name:9s}: drag {m['drag']:.4e} N/m, lift {m['lift']:.4e} N/m, "
              f"dp {m['dp']:.4e} Pa ({m['dp'] / DP_EMPTY:.3f} x empty channel); "
              f"Q in/out/volume {m['Q_in']:.6e}/{m['Q_out']:.6e}/{m['Q_volume']:.6e} m^2/s "
              f"(inflow {Q_IN:.6e}); power in {m['power_in']:.5e} W/m, dissipation "
              f"{m['dissipation']:.5e} W/m; mean viscosity {m['mean_viscosity']:.3e} Pa s; "
              f"Newton {m['newton_iterations']}; {m['seconds']:.1f} s")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="an elliptic obstacle in a channel")
    ap.add_argument("--quick", action="store_true", help="one coarse mesh (48 x 16)")
    ap.add_argument("--out", default=None, help="folder for a PNG of the speed")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    runs = []
    for ny in ([16] if a.quick else [16, 32, 48]):
        r, newtonian = run(ny, comm)
        runs.append(r)
        if comm.rank == 0:
            report(runs[-1])
    if len(runs) > 1 and comm.rank == 0:
        c, f = runs[-2], runs[-1]
        for name in ("newtonian", "carreau"):
            print(f"change from the coarser mesh ({name}): drag "
                  f"{abs(c[name]['drag'] / f[name]['drag'] - 1):.1e}, dp "
                  f"{abs(c[name]['dp'] / f[name]['dp'] - 1):.1e}")
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        plot(newtonian, Path(a.out) / "obstacle_speed.png")
    return dict(runs=runs, quick=a.quick, Q_in_exact=Q_IN, dp_empty=DP_EMPTY,
                wall_time_s=time.perf_counter() - t0)


# %% [markdown]
# ## What the output means
#
# * The ellipse roughly triples the pressure drop of the empty channel (quick mesh: 3.1x):
#   most of the resistance is the narrow gaps between the ellipse and the walls.
# * The lift is negative (towards the floor) for this anticlockwise tilt; mirroring the
#   geometry about $y = H/2$ mirrors the tilt and flips the sign of the lift.
# * $Q_\text{out}$ and $\frac1L\int u_x$ equal the inflow to about $10^{-4}$: the discrete
#   velocity is divergence-free only weakly (against P1 test functions) and the no-slip on
#   the ellipse is weak, so the small differences are discretisation errors that shrink
#   with $h$.
# * Power in and dissipation agree to a few $10^{-3}$ (the inflow traction of a Dirichlet
#   boundary is a derived quantity, converging more slowly than the velocity).
# * The Carreau fluid: its viscosity lies between $\eta_\infty$ and $\eta_0$, so at the same
#   inflow its drag and pressure drop lie between those of the Newtonian fluids with
#   $\eta_\infty$ and $\eta_0$ (Stokes drag is proportional to the viscosity). Here the
#   shear rates ($\dot\gamma \sim U/H = 0.1$ s$^{-1}$ and larger in the gaps) are past
#   $1/\lambda$, and the drag falls to about 0.4 of the Newtonian one.

# %% [markdown]
# ## Optional: a picture
#
# The speed on the Newtonian solution, sampled at the mesh vertices of the fluid (matplotlib,
# Agg backend, PNG only). For a closer look write the fields with `fsi_cutfem.io.FieldWriter`
# and open them in ParaView (see tutorial 1).

# %%
def plot(st: CutStokes, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri

    msh = st.msh
    if msh.comm.size > 1:
        return  # the plot reads the local mesh only
    V1 = fem.functionspace(msh, ("Lagrange", 1, (2,)))
    u1 = fem.Function(V1)
    u1.interpolate(st.w.sub(0).collapse())
    x = msh.geometry.x
    speed = np.linalg.norm(u1.x.array.reshape(-1, 2), axis=1)
    tri = mtri.Triangulation(x[:, 0] * 1e3, x[:, 1] * 1e3, msh.geometry.dofmaps[0])
    inside = ellipse().contains(x[:, :2])  # vertices in the obstacle
    tri.set_mask(inside[msh.geometry.dofmaps[0]].any(axis=1))
    fig, ax = plt.subplots(figsize=(9, 3.2))
    cs = ax.tripcolor(tri, speed * 1e3, shading="gouraud")
    fig.colorbar(cs, ax=ax, label="|u| (mm/s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
