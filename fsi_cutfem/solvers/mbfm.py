"""Moving body-fitted mesh (MBFM) ALE reference solver, thesis section 4.3.1.

Supported for **small deformations** (the mesh is moved by a harmonic extension of the solid
displacement; large motion tangles it, which is detected and reported). It is the reference for
the XFEM solver on the case of thesis section 4.5.2 (pressure drop over a clamped beam).

Domain: one gmsh mesh of the channel (:func:`fsi_cutfem.geometry.conforming.channel_with_beam`)
whose fluid cells Omega_f and solid cells Omega_s share the nodes of Gamma_fs. All equations are
written on this reference (initial) mesh with coordinates X; the current configuration is
x = X + d.

Strong form (inertialess Stokes fluid, quasi-static incompressible neo-Hookean solid):

- fluid, current configuration (eqs. 4.45-4.46 with rho = 0, eq. 2.5):
  ``div sigma_f = 0``, ``div u = 0``, ``sigma_f = 2 eta D(u) - p_f I`` (or the fluid model's
  stress, :mod:`fsi_cutfem.forms.rheology`: ``2 eta(gamma_dot) D - p_f I`` for Carreau);
- solid, total Lagrangian (eqs. 4.47-4.48, eq. 2.10 with G_sII = 0):
  ``Div P(F, p_s) = 0``, ``det F = 1``, ``P = G_s (F - F^-T) - p_s F^-T`` (J = 1), F = I + Grad d;
- mesh motion (eq. 4.49): ``Laplace d = 0`` (or ``div(kappa Grad d) = 0``, see
  ``mesh_stiffening``) in Omega_f, d = d_solid on Gamma_fs, d = 0 on the
  channel walls; the fluid map has F_m = I + Grad d, J_m = det F_m;
- interface (eqs. 2.11-2.12): ``u = (d - d_n) / dt`` (backward Euler, appendix A.1) and
  ``n_f . sigma_f + n_s . sigma_s = 0``;
- walls y = 0, H: u = 0; left/right: traction ``sigma_f n = -p_1 n`` / ``-p_2 n`` (p_2 = 0).
  The mesh displacement is zero there, so the reference and current boundaries coincide.

Discretisation: one mixed space on the whole mesh, ``d`` (P2 vector: solid displacement in
Omega_s, mesh displacement in Omega_f, continuous), ``u`` (P2 vector: fluid velocity in Omega_f,
solid velocity d_dot in Omega_s), ``p_f`` (P1, active on dofs touching fluid cells), ``p_s``
(P1, active on dofs touching solid cells); the two pressures are independent, so the pressure
is discontinuous across Gamma_fs. Residual rows (test functions w, v, q_f, q_s):

- ``v``-rows: fluid momentum mapped to the reference mesh (ALE form of eq. 4.45)
  ``(J_m sigma_f F_m^-T, Grad v)_Omega_f + (p_1 n, v)_left + (p_2 n, v)_right`` with
  ``sigma_f = -p_f I + eta (Grad u F_m^-1 + F_m^-T Grad u^T)`` (the model's stress of the
  current velocity gradient ``L = Grad u F_m^-1``), plus the solid momentum
  ``(P(F, p_s), Grad v)_Omega_s`` (eq. 4.43 / 4.47). On interface nodes the two add up: the
  same test function tests both, which is the weak form of the traction condition 2.12 (no
  interface integral is needed, and none is approximated).
- ``q_f``-rows: ``-(q_f, J_m tr(Grad u F_m^-1))_Omega_f`` (eq. 4.46), scaled by eta / T_c
  (eta the model's zero-shear viscosity).
- ``q_s``-rows: ``-(q_s, det F - 1)_Omega_s`` (eq. 4.44/4.48), scaled by G_s / T_c.
- ``w``-rows: in Omega_s the kinematic relation ``(d - d_n - dt u, w)_Omega_s`` scaled by
  G_s / T_c^2 (an L2 projection between identical P2 spaces on the solid cells, hence
  ``u = (d - d_n) / dt`` holds *at every solid node*, including the interface nodes: eq. 2.11
  strongly); in Omega_f the harmonic mesh equation ``G_s (Grad d, Grad w)_Omega_f`` (eq. 4.49)
  -- *masked off the interface rows*, so the mesh equation never competes with the solid on
  Gamma_fs (its interface values are the Dirichlet data of eq. 4.49).

The row scalings (eta/T_c, G_s/T_c, G_s/T_c^2, G_s) give every row the units of the momentum
rows (N m^-1 per unit depth) and do not change the solution; they make the Newton stopping
test meaningful. The mesh velocity does not appear (inertialess Stokes, thesis note after
eq. 4.50). Dirichlet data are all homogeneous: d = 0 on every channel boundary (walls and
clamp), u = 0 on the top, bottom and clamp, inactive pressure dofs = 0 (identity rows).

Solution: monolithic Newton on the whole system (Jacobian = ``ufl.derivative`` of the residual,
plus the same row mask), LU by MUMPS; every iterate is checked for inverted cells (min J_m > 0
over the P2 nodes of every cell).

Units: SI (m, s, Pa, Pa s).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import basix.ufl
import dolfinx.fem as fem
import dolfinx.fem.petsc as fpetsc
import dolfinx.la
from fsi_cutfem.fluid.models import as_model, model_constants
from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry.conforming import (BOTTOM, CLAMP, FLUID, INTERFACE, LEFT, RIGHT,
                                            SOLID_CELLS, TOP, ConformingMesh, channel_with_beam)

__all__ = ["MBFMSolver", "MBFMStepReport", "MBFMNewtonError", "MeshInversionError",
           "thesis_mesh"]

log = logging.getLogger(__name__)


class MBFMNewtonError(RuntimeError):
    """Newton of the MBFM solver diverged or did not converge in ``max_iterations``."""


class MeshInversionError(RuntimeError):
    """A cell of the moved mesh (fluid) or of the solid has J <= 0."""


@dataclass
class MBFMStepReport:
    """Result of one :meth:`MBFMSolver.step`.

    Attributes:
        t: time reached (s).
        iterations: Newton iterations.
        residuals: l2 norms of the (scaled) residual, initial one first (N m^-1).
        corrections: l2 norms of the Newton corrections (mixed units).
        timings: seconds in ``assemble``, ``factor``, ``solve``, ``check`` (mesh validity).
        min_J_fluid, min_J_solid: smallest J_m / det F at the P2 nodes after the step.
        seconds: wall time of the step.
    """

    t: float = 0.0
    iterations: int = 0
    residuals: list = field(default_factory=list)
    corrections: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    min_J_fluid: float = 1.0
    min_J_solid: float = 1.0
    seconds: float = 0.0

    def convergence_orders(self) -> list[float]:
        """Observed orders log(r_{k+1}/r_k) / log(r_k/r_{k-1})."""
        r = np.asarray(self.residuals)
        return [math.log(r[k + 1] / r[k]) / math.log(r[k] / r[k - 1])
                for k in range(1, len(r) - 1) if r[k + 1] > 0 and r[k] != r[k - 1]]


def thesis_mesh(resolution: float = 1.0, comm: MPI.Comm = MPI.COMM_WORLD,
                H: float = 0.01) -> ConformingMesh:
    """Mesh of the section 4.5.2 case; all sizes divided by ``resolution`` (1 = default sizes
    h_beam = T_c / 4, h_tip = r / 6, h_far = H / 20 of ``channel_with_beam``)."""
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be > 0, got {resolution}")
    T = 0.02 * H
    r = 0.0099 * H
    return channel_with_beam(H=H, h_beam=T / 4 / resolution, h_tip=r / 6 / resolution,
                             h_far=H / 20 / resolution, comm=comm)


def _scatter_marker(f: fem.Function) -> np.ndarray:
    """Sum a local marker over all ranks sharing a dof and return it (owned + ghosts)."""
    f.x.scatter_reverse(dolfinx.la.InsertMode.add)
    f.x.scatter_forward()
    return f.x.array.copy()


class MBFMSolver:
    """Monolithic ALE (moving body-fitted mesh) FSI solver: Stokes fluid + incompressible
    neo-Hookean solid on one conforming mesh (see module docstring for the formulation).

    Example:
        >>> solver = MBFMSolver(thesis_mesh(1.0))
        >>> solver.run(10)                     # ten backward-Euler steps of 1e-4 s
        >>> dx, dy = solver.tip_displacement()
        >>> f = solver.interface_fields()      # arrays along Gamma_fs

    Args:
        geometry: the conforming mesh (:func:`thesis_mesh` or ``channel_with_beam``).
        fluid: the fluid model (:class:`~fsi_cutfem.forms.rheology.FluidModel`) or a Newtonian
            viscosity (Pa s, > 0); default water, 1e-3 Pa s.
        G_s: neo-Hookean shear modulus G_sI of the solid (Pa, > 0).
        pressure_drop: p_1 - p_2 (Pa); p_1 on the left, p_2 = ``p_right`` on the right.
        p_right: outlet pressure p_2 (Pa).
        dt: time step (s, > 0).
        quadrature_degree: quadrature degree of all volume integrals.
        rtol, atol: Newton stops when ||R|| <= max(rtol ||R_0||, atol) (l2, N m^-1);
            default atol = 1e-11 ||R_load|| (the residual of the pressure load at rest), above
            the round-off floor.
        stol: ... or when every field's Newton correction is below stol times that field's
            max-norm (then the corrected state is accepted and its residual recorded).
        max_iterations: Newton iterations per step.
        mesh_stiffening: exponent chi of the mesh diffusivity kappa = (A_min / A_K)^chi of the
            mesh equation div(kappa Grad d) = 0 (A_K: reference cell area). 0 is the harmonic
            extension of eq. 4.49; the default 1 stiffens the small cells near the beam so they
            move almost rigidly, which keeps the mesh valid for tip deflections of several beam
            thicknesses (the harmonic extension of a thin beam's motion has a sqrt(r) boundary
            layer at the tip that inverts the tip cells at ~3 T_c deflection).
    """

    def __init__(self, geometry: ConformingMesh, *, fluid=1e-3, G_s: float = 1e6,
                 pressure_drop: float = 10.0, p_right: float = 0.0, dt: float = 1e-4,
                 quadrature_degree: int = 4, rtol: float = 1e-10, atol: float | None = None,
                 stol: float = 1e-10, max_iterations: int = 15, mesh_stiffening: float = 1.0):
        self.model = as_model(fluid)
        eta = self.model.zero_shear_viscosity
        for k, v in dict(G_s=G_s, dt=dt, rtol=rtol).items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be > 0 and finite, got {v!r}")
        if not (math.isfinite(mesh_stiffening) and 0.0 <= mesh_stiffening <= 3.0):
            raise ValueError(f"mesh_stiffening must be in [0, 3] (0 = harmonic), got "
                             f"{mesh_stiffening!r}")
        for k, v in dict(pressure_drop=pressure_drop, p_right=p_right).items():
            if not math.isfinite(v):
                raise ValueError(f"{k} must be finite, got {v!r}")
        t_setup = time.perf_counter()
        self.geometry = geometry
        self.mesh = m = geometry.mesh
        self.comm = m.comm
        self.params = dict(geometry.params)
        self.eta, self.G_s, self.dt = float(eta), float(G_s), float(dt)
        self.pressure_drop, self.p_right = float(pressure_drop), float(p_right)
        self.rtol, self.stol, self.max_iterations = float(rtol), float(stol), int(max_iterations)
        self.t = 0.0
        self.n_steps = 0
        self.reports: list[MBFMStepReport] = []
        self.timings = dict(assemble=0.0, factor=0.0, solve=0.0, check=0.0)
        tdim, fdim = 2, 1
        T = self.params["thickness"]

        # --- spaces: d, u (P2 vector), p_f, p_s (P1) -----------------------------------------
        cell = m.basix_cell()
        P2 = basix.ufl.element("Lagrange", cell, 2, shape=(2,))
        P1 = basix.ufl.element("Lagrange", cell, 1)
        self.W = W = fem.functionspace(m, basix.ufl.mixed_element([P2, P2, P1, P1]))
        self.sub_maps = [np.asarray(W.sub(i).collapse()[1], dtype=np.int32) for i in range(4)]
        self.V = W.sub(0).collapse()[0]
        self.Q = W.sub(2).collapse()[0]
        self.w = fem.Function(W, name="state")
        self.w_n = fem.Function(W, name="state_n")
        d, u, pf, ps = ufl.split(self.w)
        d_n = ufl.split(self.w_n)[0]
        wd, v, qf, qs = ufl.TestFunctions(W)
        self._d, self._u, self._pf, self._ps = d, u, pf, ps

        # --- cell markers (owned + ghosts, from the tags) --------------------------------------
        DG0 = fem.functionspace(m, ("DG", 0))
        self.chi_f = fem.Function(DG0, name="fluid_indicator")
        ncell_own = m.topology.index_map(tdim).size_local
        fl = geometry.cell_tags.find(FLUID)
        self.chi_f.x.array[fl[fl < ncell_own]] = 1.0
        self.chi_f.x.scatter_forward()
        self._is_fluid_cell = self.chi_f.x.array > 0.5

        # --- measures -------------------------------------------------------------------------
        md = {"quadrature_degree": int(quadrature_degree)}
        dx = ufl.Measure("dx", domain=m, subdomain_data=geometry.cell_tags, metadata=md)
        self.dx_f, self.dx_s = dx(FLUID), dx(SOLID_CELLS)
        self.ds = ufl.Measure("ds", domain=m, subdomain_data=geometry.facet_tags)
        self.dS = ufl.Measure("dS", domain=m, subdomain_data=geometry.facet_tags)
        N = ufl.FacetNormal(m)
        self._N = N

        # --- constants ------------------------------------------------------------------------
        c = lambda val: fem.Constant(m, PETSc.ScalarType(val))  # noqa: E731
        self.P = model_constants(m, self.model)
        self.c_G, self.c_dt = c(G_s), c(dt)
        self.c_p1, self.c_p2 = c(p_right + pressure_drop), c(p_right)
        c_q, c_s, c_k, c_m = c(eta / T), c(G_s / T), c(G_s / T**2), c(G_s)

        # --- kinematics of the ALE map --------------------------------------------------------
        I2 = ufl.Identity(2)
        Fm = I2 + ufl.grad(d)
        Jm = ufl.det(Fm)
        Fm_inv = ufl.inv(Fm)
        Lu = ufl.grad(u) * Fm_inv                        # current velocity gradient
        sigma_f = self.model.stress(Lu, pf, self.P)      # eq. 2.5 / 2.6
        self._Fm, self._Jm, self._Lu, self._sigma_f = Fm, Jm, Lu, sigma_f

        # --- residual ---------------------------------------------------------------------------
        R_fluid = (ufl.inner(Jm * sigma_f * Fm_inv.T, ufl.grad(v)) * self.dx_f
                   - c_q * qf * Jm * ufl.tr(Lu) * self.dx_f
                   + self.c_p1 * ufl.inner(N, v) * self.ds(LEFT)
                   + self.c_p2 * ufl.inner(N, v) * self.ds(RIGHT))
        R_solid = (sf.elastic_residual(d, ps, v, self.c_G, 0.0, self.dx_s)
                   + c_s * sf.incompressibility_residual(d, qs, self.dx_s))
        R_kin = c_k * ufl.inner(d - d_n - self.c_dt * u, wd) * self.dx_s
        # mesh diffusivity kappa_K = (A_min / A_K)^chi on the reference cells (chi = 0: the
        # harmonic extension of eq. 4.49; chi > 0: Jacobian-based stiffening, small cells near
        # the beam move almost rigidly)
        self.mesh_stiffening = float(mesh_stiffening)
        self.kappa_m = fem.Function(DG0, name="mesh_diffusivity")
        self.kappa_m.x.array[:] = 1.0
        if self.mesh_stiffening > 0:
            area = fem.Function(DG0)
            area.interpolate(fem.Expression(ufl.CellVolume(m), DG0.element.interpolation_points))
            a = area.x.array
            amin = self.comm.allreduce(float(np.min(a[self._is_fluid_cell], initial=np.inf)),
                                       MPI.MIN)
            self.kappa_m.x.array[:] = np.minimum((amin / a) ** self.mesh_stiffening, 1.0)
        R_mesh = c_m * self.kappa_m * ufl.inner(ufl.grad(d), ufl.grad(wd)) * self.dx_f
        R_main = R_fluid + R_solid + R_kin
        dw = ufl.TrialFunction(W)
        self._R_main = fem.form(R_main)
        self._R_mesh = fem.form(R_mesh)
        self._J_main = fem.form(ufl.derivative(R_main, self.w, dw))
        self._J_mesh = fem.form(ufl.derivative(R_mesh, self.w, dw))

        # --- dof classes (marker sums over ranks: robust to ghost layers) ---------------------
        dm = W.dofmap.list
        mark = fem.Function(W)
        mark.x.array[:] = 0.0
        mark.x.array[dm[self._is_fluid_cell[:dm.shape[0]]].ravel()] = 1.0
        touch_f = _scatter_marker(mark) > 0.5
        mark.x.array[:] = 0.0
        mark.x.array[dm[~self._is_fluid_cell[:dm.shape[0]]].ravel()] = 1.0
        touch_s = _scatter_marker(mark) > 0.5
        sd, su, spf, sps = self.sub_maps
        self.interface_d_dofs = sd[touch_f[sd] & touch_s[sd]]
        inactive_pf = spf[~touch_f[spf]]
        inactive_ps = sps[~touch_s[sps]]
        ft = geometry.facet_tags
        m.topology.create_connectivity(fdim, tdim)
        walls = np.concatenate([ft.find(t) for t in (LEFT, RIGHT, TOP, BOTTOM, CLAMP)])
        noslip = np.concatenate([ft.find(t) for t in (TOP, BOTTOM, CLAMP)])
        d_bc = fem.locate_dofs_topological(W.sub(0), fdim, walls)
        u_bc = fem.locate_dofs_topological(W.sub(1), fdim, noslip)
        bc_dofs = np.unique(np.concatenate([d_bc, u_bc, inactive_pf, inactive_ps]))
        self.bc_dofs = bc_dofs.astype(np.int32)
        self._zero = fem.Function(W)
        self.bcs = [fem.dirichletbc(self._zero, self.bc_dofs)]
        self.n_inactive = tuple(self.comm.allreduce(len(a[a < W.dofmap.index_map.size_local]),
                                                    MPI.SUM) for a in (inactive_pf, inactive_ps))
        # row mask of the mesh equation: 0 on the interface d-rows
        self._mask = fem.Function(W)
        self._mask.x.array[:] = 1.0
        self._mask.x.array[self.interface_d_dofs] = 0.0
        self._mask_vec = self._mask.x.petsc_vec

        # --- linear algebra -------------------------------------------------------------------
        self._A = fpetsc.create_matrix(self._J_main)
        self._B = fpetsc.create_matrix(self._J_mesh)  # pattern: a subset of A's
        self._b = fpetsc.create_vector(W)
        self._bm = fpetsc.create_vector(W)
        self._dx = fpetsc.create_vector(W)
        self._ksp = PETSc.KSP().create(self.comm)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")

        # --- validity check of cells: J at the P2 nodes -------------------------------------
        pts = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0]], dtype=float)
        self._J_expr = fem.Expression(Jm, pts)
        own = np.arange(ncell_own, dtype=np.int32)
        self._cells_f = own[self._is_fluid_cell[:ncell_own]]
        self._cells_s = own[~self._is_fluid_cell[:ncell_own]]

        # --- load scale for atol --------------------------------------------------------------
        self._assemble_residual()
        r_load = self._b.norm()
        self.r_load = r_load
        self.atol = (1e-11 * r_load if r_load > 0 else 1e-30) if atol is None else float(atol)
        self.setup_seconds = time.perf_counter() - t_setup
        self._writer = None

    # ------------------------------------------------------------------------------------------
    @property
    def num_dofs(self) -> int:
        """Global number of dofs of the mixed space."""
        return self.W.dofmap.index_map.size_global * self.W.dofmap.index_map_bs

    @property
    def num_cells(self) -> tuple[int, int]:
        """Global numbers of (fluid, solid) cells."""
        return (self.comm.allreduce(len(self._cells_f), MPI.SUM),
                self.comm.allreduce(len(self._cells_s), MPI.SUM))

    def _assemble_residual(self) -> None:
        b, bm = self._b, self._bm
        with b.localForm() as loc:
            loc.set(0.0)
        with bm.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(b, self._R_main)
        fpetsc.assemble_vector(bm, self._R_mesh)
        b.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        bm.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        bm.pointwiseMult(bm, self._mask_vec)
        b.axpy(1.0, bm)
        fpetsc.set_bc(b, self.bcs)  # homogeneous: x[bc] = 0 always

    def _assemble_jacobian(self) -> None:
        A, B = self._A, self._B
        A.zeroEntries()
        fpetsc.assemble_matrix(A, self._J_main, bcs=self.bcs, diag=1.0)
        A.assemble()
        B.zeroEntries()
        fpetsc.assemble_matrix(B, self._J_mesh, bcs=self.bcs, diag=0.0)
        B.assemble()
        B.diagonalScale(L=self._mask_vec)
        A.axpy(1.0, B, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)

    def min_jacobians(self) -> tuple[float, float]:
        """Smallest J_m = det(I + Grad d) at the P2 nodes of the (fluid, solid) cells, all
        ranks."""
        out = []
        for cells in (self._cells_f, self._cells_s):
            v = self._J_expr.eval(self.mesh, cells) if len(cells) else np.array([np.inf])
            out.append(self.comm.allreduce(float(np.min(v)) if v.size else np.inf, MPI.MIN))
        return out[0], out[1]

    # ------------------------------------------------------------------------------------------
    def step(self) -> MBFMStepReport:
        """One backward-Euler step t -> t + dt: monolithic Newton from the previous state.

        Raises:
            MBFMNewtonError: divergence or no convergence in ``max_iterations``.
            MeshInversionError: a cell of the moved mesh or of the solid inverts.
        """
        t0 = time.perf_counter()
        rep = MBFMStepReport(t=self.t + self.dt)
        tim = dict(assemble=0.0, factor=0.0, solve=0.0, check=0.0)
        self.w_n.x.array[:] = self.w.x.array
        x = self.w.x.petsc_vec
        small_step = False
        for it in range(self.max_iterations + 1):
            ta = time.perf_counter()
            self._assemble_residual()
            r = self._b.norm()
            tim["assemble"] += time.perf_counter() - ta
            if not math.isfinite(r):
                self._fail(rep, f"residual is {r}")
            rep.residuals.append(r)
            if r <= max(self.rtol * rep.residuals[0], self.atol) or small_step:
                break
            if it == self.max_iterations:
                self._fail(rep, f"no convergence in max_iterations={self.max_iterations}")
            if it >= 3 and r > 1e3 * rep.residuals[0]:
                self._fail(rep, "residual grew by more than 1e3")
            ta = time.perf_counter()
            self._assemble_jacobian()
            tf = time.perf_counter()
            tim["assemble"] += tf - ta
            self._ksp.setOperators(self._A)
            self._ksp.setUp()
            ts = time.perf_counter()
            tim["factor"] += ts - tf
            self._ksp.solve(self._b, self._dx)
            tim["solve"] += time.perf_counter() - ts
            x.axpy(-1.0, self._dx)
            self.w.x.scatter_forward()
            rep.corrections.append(self._dx.norm())
            rep.iterations += 1
            small_step = self._small_correction()
            tc = time.perf_counter()
            jf, js = self.min_jacobians()
            tim["check"] += time.perf_counter() - tc
            if not (jf > 0 and js > 0):
                raise MeshInversionError(
                    f"MBFM: inverted cells at t={rep.t:.4g} s, Newton iteration {rep.iterations}"
                    f" (min J fluid {jf:.3g}, solid {js:.3g}): the ALE mesh supports small "
                    f"deformations only; reduce pressure_drop (={self.pressure_drop} Pa) or dt "
                    f"(={self.dt} s), raise G_s (={self.G_s} Pa), or refine the mesh near the "
                    f"beam (resolution / h_beam / h_tip).")
        rep.min_J_fluid, rep.min_J_solid = self.min_jacobians()
        self.t = rep.t
        self.n_steps += 1
        rep.timings = tim
        for k, v in tim.items():
            self.timings[k] += v
        rep.seconds = time.perf_counter() - t0
        self.reports.append(rep)
        log.info("MBFM step %d t=%.4g: %d Newton its, residuals %s", self.n_steps, self.t,
                 rep.iterations, ["%.2e" % q for q in rep.residuals])
        return rep

    def _small_correction(self) -> bool:
        """True when every field's last Newton correction is below stol times the field's
        max-norm (round-off level; the residual norm has a floor ~1e-16 G_s h sqrt(n) from the
        cancellation in P = G_s (F - F^-T), which the residual test cannot see through)."""
        dx, x = self._dx.array_r, self.w.x.array
        nown = self.W.dofmap.index_map.size_local
        ok = True
        for sm in self.sub_maps:
            sm = sm[sm < nown]
            a = float(np.max(np.abs(dx[sm]), initial=0.0))
            b = float(np.max(np.abs(x[sm]), initial=0.0))
            a, b = self.comm.allreduce(a, MPI.MAX), self.comm.allreduce(b, MPI.MAX)
            ok = ok and a <= self.stol * b
        return ok

    def _fail(self, rep, why):
        self.w.x.array[:] = self.w_n.x.array
        raise MBFMNewtonError(
            f"MBFM Newton failed at t={rep.t:.4g} s: {why} (residuals "
            f"{['%.2e' % q for q in rep.residuals]}); reduce dt (={self.dt} s) or "
            f"pressure_drop (={self.pressure_drop} Pa), or raise max_iterations "
            f"(={self.max_iterations})")

    def run(self, n_steps: int, output: str | None = None) -> list[MBFMStepReport]:
        """Take ``n_steps`` steps; with ``output`` (path without extension) write a ParaView
        series (VTK ``.pvd``, reference mesh; fields displacement, velocity, fluid_pressure,
        solid_pressure; apply *Warp By Vector* with ``displacement``) at t = 0 and each step."""
        if not (isinstance(n_steps, int) and n_steps >= 1):
            raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
        if output is not None and self._writer is None:
            from fsi_cutfem.io import FieldWriter
            self._out_fields = self.fields()
            self._writer = FieldWriter(self.comm, output, self._out_fields)
            self._writer.write(self.t)
        reps = []
        for _ in range(n_steps):
            reps.append(self.step())
            if self._writer is not None:
                self.fields(self._out_fields)
                self._writer.write(self.t)
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        return reps

    # --- outputs --------------------------------------------------------------------------------
    def fields(self, out: list[fem.Function] | None = None) -> list[fem.Function]:
        """Collapsed copies [displacement (m), velocity (m/s), fluid_pressure (Pa),
        solid_pressure (Pa)] (refreshed in place if ``out`` is given)."""
        names = ("displacement", "velocity", "fluid_pressure", "solid_pressure")
        if out is None:
            out = []
            for i, n in enumerate(names):
                f = self.w.sub(i).collapse()
                f.name = n
                out.append(f)
        for i, f in enumerate(out):
            f.x.array[:] = self.w.x.array[self.sub_maps[i]]
        return out

    def tip_displacement(self) -> np.ndarray:
        """Displacement (dx, dy) (m) of the tip point (x_base, length), same on all ranks."""
        X = self.V.tabulate_dof_coordinates()[:, :2]
        nown = self.V.dofmap.index_map.size_local
        k = np.flatnonzero(np.linalg.norm(X[:nown] - self.geometry.tip, axis=1)
                           < 1e-9 * self.params["H"])
        val = np.zeros(2)
        cnt = 0
        if len(k):
            sd = self.sub_maps[0].reshape(-1, 2)
            val = self.w.x.array[sd[k[0]]].copy()
            cnt = 1
        val = self.comm.allreduce(val, MPI.SUM)
        cnt = self.comm.allreduce(cnt, MPI.SUM)
        if cnt != 1:
            raise RuntimeError(f"tip node found on {cnt} ranks (expected 1)")
        return val

    def fluxes(self) -> dict:
        """Volume fluxes (m^2 s^-1 per unit depth) in the current configuration:
        ``left`` = inflow through x = 0, ``right`` = outflow through x = W,
        ``interface`` = outflow of the fluid through Gamma_fs (Nanson: n ds = cof(F_m) N dS).
        Mass conservation (q_f = 1 is a test function): left = right + interface."""
        u, N = self._u, self._N
        cof = self._Jm * ufl.inv(self._Fm).T
        chi = self.chi_f
        nf = chi("+") * N("+") + chi("-") * N("-")  # reference normal out of the fluid
        forms = dict(left=-ufl.inner(u, cof * N) * self.ds(LEFT),
                     right=ufl.inner(u, cof * N) * self.ds(RIGHT),
                     interface=ufl.inner(u("+"), cof("+") * nf) * self.dS(INTERFACE))
        return {k: self.comm.allreduce(fem.assemble_scalar(fem.form(f)), MPI.SUM)
                for k, f in forms.items()}

    def mesh_residual(self) -> float:
        """Max |row| of the harmonic mesh equation over the fluid d-rows that carry it
        (not interface, not boundary), relative to max |row| of its stiffness part
        (a measure of how exactly eq. 4.49 holds; round-off ~1e-12)."""
        bm = self._bm
        with bm.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(bm, self._R_mesh)
        bm.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        nown = self.W.dofmap.index_map.size_local
        sd = self.sub_maps[0]
        rows = np.setdiff1d(sd[sd < nown], np.concatenate([self.interface_d_dofs,
                                                           self.bc_dofs]))
        a = bm.array_r
        rmax = self.comm.allreduce(float(np.max(np.abs(a[rows]), initial=0.0)), MPI.MAX)
        amax = self.comm.allreduce(float(np.max(np.abs(a), initial=0.0)), MPI.MAX)
        return rmax / amax if amax > 0 else 0.0

    def interface_fields(self, points_per_facet: int = 3) -> dict[str, np.ndarray]:
        """Fluid-side fields along Gamma_fs at the current time, same arrays on all ranks.

        Samples at ``points_per_facet`` Gauss-Legendre points on every interface facet, taken
        from the adjacent fluid cell, ordered by arc length from the left base corner
        (x_base - T_c/2, 0) up the left side, over the tip, down to the right base corner.
        (Thesis figure 4.12 runs the other way: s_thesis = s[-1] - s.)

        Returns:
            dict with ``s`` (arc length along the current boundary, m), ``s_ref`` (along the
            exact reference boundary, m), ``X``, ``Y`` (reference point, m), ``x``, ``y``
            (current point x = X + d, m), ``ux``, ``uy`` (m/s), ``p`` (fluid pressure, Pa),
            ``tau_xy`` (fluid shear stress tau(L)_xy of the model, Pa, L = Grad u F_m^-1).
        """
        m = self.mesh
        tdim, fdim = 2, 1
        m.topology.create_connectivity(fdim, tdim)
        m.topology.create_connectivity(tdim, fdim)
        f2c, c2f = m.topology.connectivity(fdim, tdim), m.topology.connectivity(tdim, fdim)
        nf_own = m.topology.index_map(fdim).size_local
        facets = self.geometry.facet_tags.find(INTERFACE)
        facets = facets[facets < nf_own]
        g, gw = np.polynomial.legendre.leggauss(points_per_facet)
        tpar = 0.5 * (g + 1.0)
        # reference-triangle edges: edge j is opposite vertex j
        V = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        edges = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
        X = ufl.SpatialCoordinate(m)
        Lu = self._Lu
        expr_ufl = ufl.as_vector([X[0], X[1], X[0] + self._d[0], X[1] + self._d[1],
                                  self._u[0], self._u[1], self._pf,
                                  self.model.viscous_stress(Lu, self.P)[0, 1]])
        cells_by_edge = {0: [], 1: [], 2: []}
        for f in facets:
            cs = f2c.links(f)
            cf = [c for c in cs if self._is_fluid_cell[c]]
            if len(cf) != 1:
                raise RuntimeError(f"interface facet {f} has {len(cf)} fluid neighbours")
            j = int(np.flatnonzero(c2f.links(cf[0]) == f)[0])
            cells_by_edge[j].append(cf[0])
        rows = []
        for j, cells in cells_by_edge.items():
            a, b = V[edges[j][0]], V[edges[j][1]]
            pts = a[None, :] + tpar[:, None] * (b - a)[None, :]
            e = fem.Expression(expr_ufl, pts)  # collective (JIT): create on every rank
            if not cells:
                continue
            vals = e.eval(m, np.asarray(cells, dtype=np.int32)).reshape(len(cells),
                                                                        len(pts), 8)
            rows.append(vals.reshape(-1, 8))
        loc = np.concatenate(rows) if rows else np.zeros((0, 8))
        allv = self.comm.allgather(loc)
        data = np.concatenate(allv)
        s_ref = self.geometry.reference_arclength(data[:, :2])
        order = np.argsort(s_ref, kind="stable")
        data, s_ref = data[order], s_ref[order]
        xb, T2 = self.params["x_base"], 0.5 * self.params["thickness"]
        cur = data[:, 2:4]
        start = np.array([[xb - T2, 0.0]])  # clamped corner: d = 0 there
        s = np.cumsum(np.linalg.norm(np.diff(np.vstack([start, cur]), axis=0), axis=1))
        keys = ("X", "Y", "x", "y", "ux", "uy", "p", "tau_xy")
        out = {k: data[:, i].copy() for i, k in enumerate(keys)}
        out["s"], out["s_ref"] = s, s_ref
        return out
