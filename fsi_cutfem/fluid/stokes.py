"""Stokes flow on a cut fluid domain with a weakly imposed interface velocity (section 4.2).

P2/P1 Taylor-Hood on the fixed background triangulation, integrated over the fluid part
only (runtime rules on cut cells). The fluid is a constitutive model
(:mod:`fsi_cutfem.forms.rheology`: Newtonian, Carreau, ...); a number is shorthand for a
Newtonian viscosity. The velocity u = u_fs on Gamma_fs is imposed by one of

* ``gw_modified`` (default): modified Gerstenberger-Wall, eqs (4.27)-(4.33) / (6.1),
  stabilisation viscosity kappa (kappa = eta gives the original scheme for a Newtonian fluid;
  for a shear-rate-dependent viscosity the model's ``kappa`` choice: local, zero-shear,
  infinite-shear or a number);
* ``gw_original``: original Gerstenberger-Wall with the extra stress (4.23)-(4.26)
  (Newtonian fluids);
* ``nitsche``: symmetric Nitsche with penalty gamma eta / h.

A linear (Newtonian) model is assembled as one linear system per cut; a nonlinear model is
solved by Newton's method with the Jacobian from ``ufl.derivative`` (volume, interface and
ghost-penalty terms) plus the exact derivative of the cell-local GW term, a backtracking line
search, and an automatic continuation in the viscosity ratio when Newton fails from the
Newtonian start (:meth:`CutStokes.solve`).

The fictitious-domain Lagrange-multiplier baseline (section 4.2.1) is
:class:`fsi_cutfem.fluid.lagrange.FictitiousDomainLM`. Strong Dirichlet data on tagged outer
boundary facets, the pressure fixed at one point or by its mean (the mean is fixed at zero
automatically when the velocity is prescribed on the whole outer boundary), dofs without fluid
in their support constrained to zero, MUMPS direct solve (or GMRES + ILU as an option).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import basix.ufl
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
import dolfinx.mesh
from fsi_cutfem.assembly import inactive_dofs
from fsi_cutfem.assembly.integration import CutIntegration
from fsi_cutfem.assembly.gerstenberger_wall import (GWLocal, add_cell_matrices,
                                                pressure_cell_dofs, velocity_cell_dofs)
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid.models import (ConformationError, as_model, check_positive_definite,
                                     exp_sym2_values, interface_kappa, min_eigenvalue_sym2,
                                     model_constants, smallest_eigenvalue_and_place)
from fsi_cutfem.forms.interface import consistency_traction, nitsche_terms, nitsche_traction
from fsi_cutfem.forms.interface import interface_continuity as interface_continuity_form
from fsi_cutfem.forms.stabilization import ghost_penalty as ghost_penalty_form
from fsi_cutfem.forms.stabilization import pressure_ghost_penalty
from fsi_cutfem.forms.rheology import (FluidModel, cauchy_stress, fluid_volume_residual,
                                       rate_of_deformation, shear_rate_squared)
from fsi_cutfem.linalg import block_values, nest_to_aij, solve_direct

__all__ = ["METHODS", "DEFAULT_GHOST_PENALTY", "GW_MASS_FLOOR", "StokesResult", "CutStokes",
           "FluidNewtonError", "ConformationError", "outer_bcs", "taylor_hood_space",
           "solve_direct"]

_log = logging.getLogger(__name__)

METHODS = ("gw_modified", "gw_original", "nitsche")
#: ghost-penalty constants (gamma_u, gamma_p) per method, chosen from the small-cut and
#: convergence studies of demos/cylinder.py
DEFAULT_GHOST_PENALTY = {"gw_modified": (1e-3, 1e-3), "gw_original": (1e-3, 1e-3),
                         "nitsche": (5e-2, 5e-2)}


#: default floor delta of the local GW mass M(K_f) + delta M(K). The E space (discontinuous
#: P2) on a corner sliver of the fluid (fraction 1e-7 ... 1e-5 of the cell) has a nearly
#: singular mass, so with delta = 0 its penalty is O(1) however small the sliver and jumps with
#: the sliver's shape; the geometry-frozen Newton Jacobian cannot follow and stalls (default
#: cilium scene, the step to t = 1/6 s: 8 iterations, residual 1e-2 ... 8e-2 for four of them;
#: repeated from the same state with delta = 1e-6: 3). The scheme stays consistent for any
#: delta; 1e-6 changes the mass of a cut with fraction f by 1e-6 / f (< 0.1% for f > 1e-3).
GW_MASS_FLOOR = 1e-6


def taylor_hood_space(msh: dolfinx.mesh.Mesh, model: FluidModel | None = None
                      ) -> fem.FunctionSpace:
    """Mixed P2 (vector) / P1 space on the background mesh, followed by the extra fields of
    ``model`` if it has any (a viscoelastic model: the DEVSS-G gradient and the conformation
    tensor, P1 each, so (u, p, G, c) is P2 / P1 / P1 / P1, section 6.2.4)."""
    els = [basix.ufl.element("Lagrange", msh.basix_cell(), 2, shape=(2,)),
           basix.ufl.element("Lagrange", msh.basix_cell(), 1)]
    if model is not None and hasattr(model, "field_elements"):
        els += model.field_elements(msh.basix_cell().name)
    return fem.functionspace(msh, basix.ufl.mixed_element(els))


class FluidNewtonError(RuntimeError):
    """Newton's method for a nonlinear fluid model failed (the message says what to change)."""


@dataclass
class StokesResult:
    """A solved Stokes state with its cost breakdown [s] and solver information.

    ``newton`` (nonlinear models): the l2 residual norms of every Newton iteration of the final
    solve; ``continuation``: the viscosity ratios eta_0 / eta_inf solved on the way when the
    automatic continuation was needed (empty otherwise).
    """

    w: fem.Function
    timings: dict = field(default_factory=dict)
    dofs: int = 0
    ksp_reason: int = 0
    newton: list = field(default_factory=list)
    continuation: list = field(default_factory=list)
    supg_updates: int = 0
    supg_change: float | None = None
    newton_total: int | None = None


def outer_bcs(W: fem.FunctionSpace, dirichlet=None, pressure_point=None) -> list:
    """Strong velocity data on tagged outer facets and a pressure point constraint.

    Args:
        W: Taylor-Hood space.
        dirichlet: ``(facet_tags, {tag: callable(x[2, n]) -> values[2, n]})`` or None.
        pressure_point: ``((x, y), value)`` or None.
    """
    bcs = []
    Vu, _ = W.sub(0).collapse()
    if dirichlet is not None:
        ft, data = dirichlet
        for tag, fn in data.items():
            g = fem.Function(Vu)
            g.interpolate(fn)
            dofs = fem.locate_dofs_topological((W.sub(0), Vu), 1, ft.find(tag))
            bcs.append(fem.dirichletbc(g, dofs, W.sub(0)))
    if pressure_point is not None:
        (px, py), pval = pressure_point
        Q, _ = W.sub(1).collapse()
        pg = fem.Function(Q)
        pg.x.array[:] = pval
        dofs = fem.locate_dofs_geometrical(
            (W.sub(1), Q), lambda x: np.isclose(x[0], px) & np.isclose(x[1], py))
        if W.mesh.comm.allreduce(len(dofs[0]), MPI.SUM) == 0:
            raise ValueError(f"pressure_point {pressure_point[0]} is not a mesh vertex")
        bcs.append(fem.dirichletbc(pg, dofs, W.sub(1)))
    return bcs


class CutStokes:
    """Stokes problem on the fluid part of a cut background mesh.

    Args:
        msh: background mesh (affine triangles).
        boundary: solid boundary (Gamma_fs is its wet part).
        fluid: the fluid model (:class:`~fsi_cutfem.forms.rheology.FluidModel`), or a
            viscosity [Pa s] for a Newtonian fluid.
        method: one of :data:`METHODS`.
        kappa: GW stabilisation viscosity (``gw_modified``): a number [Pa s] or one of
            :data:`~fsi_cutfem.forms.rheology.KAPPA_CHOICES`; default the model's choice
            (eta for a Newtonian fluid).
        u_fs: interface velocity, callable x[..., 2] -> [..., 2]; default no-slip (0).
        bcs: the outer boundary conditions by name
            (:class:`~fsi_cutfem.fluid.boundary.FluidBoundaryConditions`: velocity, no-slip,
            pressure; other tags stress-free); instead of ``dirichlet`` / ``pressure_bcs``.
        dirichlet: ``(facet_tags, {tag: callable(x[2, n]) -> values[2, n]})`` strong
            velocity data on outer boundary facets.
        pressure_point: (point, value) where the pressure is fixed, or None.
        pressure_mean: mean pressure over Omega_f [Pa] imposed with a Lagrange multiplier
            (alternative to ``pressure_point``). When neither is given and the velocity is
            prescribed on every outer facet (no pressure or stress-free boundary fixes the
            pressure level), the mean pressure is fixed at 0.
        degree: polynomial degree integrated exactly on cut sub-triangles.
        nitsche_gamma: Nitsche penalty constant.
        solver: ``mumps`` or ``iterative``.
        ghost_penalty: ``(gamma_u, gamma_p)`` of the ghost penalty on faces of cut cells
            (:func:`fsi_cutfem.forms.stabilization.ghost_penalty`), or None to switch it off.
            ``"default"`` uses :data:`DEFAULT_GHOST_PENALTY` of the method. For the GW
            schemes (1e-3, 1e-3): on the cylinder test it bounds the condition number (<= 3e6
            at h = 0.125 for cut fractions down to 1e-12, against up to 3e25 without) at
            unchanged errors, while 1e-2 and above add visible consistency error (err_u x2.6
            at 1e-2). Nitsche needs (5e-2, 5e-2): with 1e-3 its convergence rates collapse
            on fine meshes (1.5 / 0.7 from h = 1/32 to 1/64). Measured by demos/cylinder.py options,
            small-cuts and convergence. Its viscosity scale is the fluid's viscosity (for a
            shear-rate-dependent one the local viscosity, averaged over the facet).
        gw_mass_floor: delta in M(K_f) + delta M(K) for the local GW mass (see
            :class:`~fsi_cutfem.assembly.gerstenberger_wall.GWLocal`); 0 is the thesis' scheme.
            Default :data:`GW_MASS_FLOOR`.
        gw_e_degree: degree of the discontinuous E space (1 or 2). Default 2: like the
            thesis' Q2-discontinuous E it contains the velocity shape functions, and it keeps
            the error flatter in kappa (h = 1/16: err_u 1.2e-3 vs 2.4e-3 for degree 1 at
            kappa/eta = 0.1, 2.3e-4 vs 2.8e-4 at kappa = eta; degree 1 is slightly better at
            kappa/eta = 200: 3.4e-4 vs 4.1e-4). Measured by demos/cylinder.py options.
        pressure_bcs: ``(facet_tags, {tag: p})`` traction boundaries t = -p n (a pressure
            drop p1 - p2 between inflow and outflow); untagged outer facets without Dirichlet
            data are stress-free outflows (natural condition).
        interface_continuity: add (q, (u - u_fs) . n)_Gamma to the continuity equation
            (:func:`fsi_cutfem.forms.interface.interface_continuity`; GW schemes only). The
            thesis scheme is without (default); with it the fluid volume balance of every
            region uses u_fs on Gamma (exact flux conservation across a moving solid).
        body_force: optional body force on the fluid [N m^-3], a constant vector or a UFL
            expression of the spatial coordinates (a manufactured solution's source).
        newton_rtol, newton_atol, max_newton: Newton stopping test of a nonlinear model,
            ||r|| <= max(newton_rtol ||r_0||, newton_atol) (l2 norm of the residual, r_0 at the
            Newtonian start), and the iteration limit per solve.
        bcs: the outer boundary conditions by name (instead of ``dirichlet``,
            ``pressure_bcs`` and ``periodic``).
        periodic: the box's facet tags to make the fluid periodic in x (LEFT = RIGHT, every
            field: :class:`~fsi_cutfem.assembly.periodic.PeriodicConstraint`); then give
            ``pressure_point`` (a vertex off the periodic sides) unless a pressure boundary
            fixes the pressure level, and keep the solid off the periodic sides.
        supg_tol, max_supg_updates: a steady viscoelastic solve re-solves with the SUPG
            direction set to the new velocity until ``max|u - u_supg| <= supg_tol max|u|`` (at
            most max_supg_updates times; as :class:`~fsi_cutfem.solvers.MBFMSolver`).
        ghost_penalty_fields: gamma of the ghost penalty of a viscoelastic model's
            conformation unknown (:func:`~fsi_cutfem.forms.stabilization.
            field_ghost_penalty`), on the same facets as the velocity's; 0 switches it off.
            Default 1e-3: without it the nodes of a sliver cut cell are barely controlled
            (their values, which the fluid part interpolates, can leave the positive-definite
            cone next to the wall, and Newton can fail from rest on coarse meshes); the
            penalty acts on the faces of the cut cells, where the drag is integrated, so a
            larger gamma costs drag accuracy. The drag per gamma is measured by
            ``demos/viscoelastic.py obstacle`` (``ghost_penalty``).
        density: fluid density rho [kg m^-3] (>= 0). 0 (default): inertialess (Stokes), no
            inertia term is built. > 0: the Navier-Stokes momentum equation (eq. 3.2,
            :mod:`fsi_cutfem.forms.inertia`), solved by Newton, advanced in time by
            :meth:`step` (``inertia_scheme`` ``"steady"``: by :meth:`solve`).
        inertia_scheme: the acceleration's time scheme, one of
            :data:`~fsi_cutfem.forms.inertia.TIME_SCHEMES` (default ``"bdf2"``, variable
            step, backward Euler on the first step unless :meth:`set_initial_velocity`
            gives a previous state).
        cip_gamma: the convection stabilisation's constant gamma
            (:func:`~fsi_cutfem.forms.inertia.convection_cip`, on every interior facet of
            the fluid; 0 switches it off). Its effect on the error is measured by
            ``demos/inertia.py manufactured``.
        extension_layers: layers of solid cells next to the cut cells into which the ghost
            penalty extends the solution (:class:`~fsi_cutfem.assembly.integration.
            CutIntegration`). A time-dependent fluid whose solid moves (:meth:`recut` between
            steps) needs >= 1: a step may only uncover fluid where the previous states
            (one for backward Euler, two for BDF2) were defined, which :meth:`step` checks.

    Viscoelastic models (:mod:`fsi_cutfem.forms.viscoelastic`): the unknowns are (u, p, G,
    c) (P2 / P1 / P1 / P1; c is psi = log c for the log formulation), the fluid starts at
    rest with c = I, :meth:`step` advances it in time (``time_scheme = "steady"``:
    :meth:`solve`), the inflow condition c = I acts on every outer facet where u . n < 0
    (not on the periodic sides), and c is checked positive definite after every solve.
    """

    def __init__(self, msh, boundary: SolidBoundary, fluid, method: str = "gw_modified",
                 kappa=None, u_fs: Callable | None = None,
                 dirichlet=None, pressure_point=None, degree: int = 4,
                 nitsche_gamma: float = 20.0, solver: str = "mumps",
                 ghost_penalty: tuple[float, float] | None | str = "default",
                 pressure_mean: float | None = None, gw_mass_floor: float = GW_MASS_FLOOR,
                 gw_e_degree: int = 2, pressure_bcs=None, interface_continuity: bool = False,
                 body_force=None, newton_rtol: float = 1e-10, newton_atol: float = 1e-12,
                 max_newton: int = 30, bcs=None, periodic=None,
                 ghost_penalty_fields: float = 1e-3, supg_tol: float = 1e-8,
                 max_supg_updates: int = 10, density: float = 0.0,
                 inertia_scheme: str = "bdf2", cip_gamma: float = 0.01,
                 extension_layers: int = 0):
        if bcs is not None:
            if dirichlet is not None or pressure_bcs is not None or periodic is not None:
                raise ValueError("give bcs or dirichlet/pressure_bcs/periodic, not both")
            dirichlet, pressure_bcs = bcs.dirichlet, bcs.pressure_bcs
            periodic = bcs.facet_tags if bcs.periodic else None
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        model = as_model(fluid)
        if kappa is not None:
            model = model.with_kappa(kappa)  # validated by the model
        if method == "gw_original" and not model.linear:
            raise ValueError("gw_original eliminates a Newtonian extra stress: use gw_modified "
                             f"for the {model.name} model")
        self.model: FluidModel = model
        #: a viscoelastic model: extra fields (G, c), a time-dependent problem (:meth:`step`)
        self.viscoelastic = bool(getattr(model, "viscoelastic", False))
        from fsi_cutfem.forms.inertia import TIME_SCHEMES
        if isinstance(density, bool) or not (isinstance(density, (int, float))
                                             and np.isfinite(density) and density >= 0):
            raise ValueError(f"density must be a number >= 0 [kg m^-3], got {density!r}")
        if inertia_scheme not in TIME_SCHEMES:
            raise ValueError(f"inertia_scheme must be one of {TIME_SCHEMES}, got "
                             f"{inertia_scheme!r}")
        if isinstance(cip_gamma, bool) or not (isinstance(cip_gamma, (int, float))
                                               and np.isfinite(cip_gamma) and cip_gamma >= 0):
            raise ValueError(f"cip_gamma must be a number >= 0, got {cip_gamma!r}")
        #: fluid density [kg m^-3]; inertia terms exist only when it is > 0
        self.density = float(density)
        self.inertia = self.density > 0.0
        self.inertia_scheme = inertia_scheme if self.inertia else None
        self.cip_gamma = float(cip_gamma) if self.inertia else 0.0
        #: the discrete problem is linear (one solve): a Newtonian fluid without inertia
        self.linear = model.linear and not self.inertia
        #: the problem has a time derivative (:meth:`step`)
        self.time_dependent = self.viscoelastic or (self.inertia
                                                    and inertia_scheme != "steady")
        self.msh, self.method = msh, method
        self.eta = model.zero_shear_viscosity  # viscosity scale [Pa s] (eta if Newtonian)
        self.kappa = model.kappa_value()  # None: local (per cut cell)
        self.solver = solver
        self.u_fs = u_fs
        self.dirichlet = dirichlet
        self.pressure_point = pressure_point
        if pressure_point is not None and pressure_mean is not None:
            raise ValueError("give pressure_point or pressure_mean, not both")
        if periodic is not None and pressure_point is None and pressure_bcs is None:
            raise ValueError(
                "a periodic channel whose walls carry velocity data has a free pressure level: "
                "give pressure_point (a mesh vertex inside the fluid, off the periodic sides)")
        if (pressure_point is None and pressure_mean is None and pressure_bcs is None
                and self._all_outer_dirichlet(msh, dirichlet)):
            # the velocity is prescribed on the whole outer boundary: the pressure level is
            # free (a null space of the system); fix its mean instead of solving a singular
            # system whose pressure constant is whatever the factorisation returns
            pressure_mean = 0.0
        self.pressure_mean = pressure_mean
        self.gw_mass_floor = float(gw_mass_floor)
        self.gw_e_degree = int(gw_e_degree)
        self.newton_rtol, self.newton_atol = float(newton_rtol), float(newton_atol)
        self.max_newton = int(max_newton)
        self._min_newton = 0  # Newton iterations taken even below the tolerance (step: 1)
        self._newton_ref = 0.0  # a residual scale of the stopping test besides r_0 and loads
        if not (np.isfinite(supg_tol) and supg_tol > 0):
            raise ValueError(f"supg_tol must be a positive number, got {supg_tol!r}")
        if isinstance(max_supg_updates, bool) or not (isinstance(max_supg_updates, int)
                                                      and max_supg_updates >= 0):
            raise ValueError(f"max_supg_updates must be an integer >= 0, got "
                             f"{max_supg_updates!r}")
        if isinstance(ghost_penalty_fields, bool) or not (
                isinstance(ghost_penalty_fields, (int, float))
                and np.isfinite(ghost_penalty_fields) and ghost_penalty_fields >= 0):
            raise ValueError(f"ghost_penalty_fields must be a number >= 0, got "
                             f"{ghost_penalty_fields!r}")
        self.supg_tol, self.max_supg_updates = float(supg_tol), int(max_supg_updates)
        #: called as ``supg_monitor(self, k, change)`` after the k-th solve of a steady
        #: viscoelastic problem (k = 0: the first), ``change`` the SUPG direction's relative
        #: change it left (progress of long solves; ``benchmarks/supg_resolve_drag.py``)
        self.supg_monitor: Callable | None = None
        t0 = time.perf_counter()
        # a nonlinear model's residual and Jacobian must share one quadrature rule on the
        # uncut cells (UFL estimates different degrees for them, and the Jacobian would then
        # be inconsistent by the quadrature error: linear Newton convergence)
        self._std_degree = None if self.linear else degree + 2
        if extension_layers and ghost_penalty is None:
            raise ValueError("extension_layers extends the solution by the ghost penalty: "
                             "it needs ghost_penalty (not None)")
        self.ci = CutIntegration(msh, boundary, degree=degree, std_degree=self._std_degree,
                                 extension_layers=extension_layers)
        self.timings = {"cut": time.perf_counter() - t0}
        self.W = taylor_hood_space(msh, model)
        self.w = fem.Function(self.W, name="w")
        self.P = model_constants(msh, model)
        W = self.W
        v, q, *extra_tests = ufl.TestFunctions(W)
        ci = self.ci
        n = ci.n
        self._ufs_pd = ci.point_data((2,), "u_fs", self._ufs_values)
        self._masks: dict = {}  # point-data masks of the bodies (interface_force)
        # the class name of a solver that couples this fluid to a moving solid (set by it):
        # interface_force then refuses, the coupled solver's own force is the right one
        self.coupled_to: str | None = None
        fields = None
        if self.linear:  # bilinear form a(u, p; v, q) and linear form L(v, q)
            u, p = ufl.TrialFunctions(W)
        else:  # residual F(w; v, q) of the current state
            u, p, *fields = ufl.split(self.w)
        self._u_form = u
        # a nonlinear model's viscosity in the forms: eta(s_theta), s_theta = s(u_lin) +
        # theta (s(u) - s(u_lin)), s = gamma_dot^2, with u_lin a copy of the state made before
        # every assembly. The residual is exact for any theta (s_theta = s(u) there); the
        # Jacobian is Newton's for theta = 1 and the Picard (frozen-viscosity, Kacanov)
        # linearisation for theta = 0 (see :attr:`theta`)
        self.theta = fem.Constant(msh, 1.0)
        eta_nl = None
        self._w_lin = None
        if not model.linear and not self.viscoelastic:
            self._w_lin = fem.Function(W, name="w_lin")
            u_lin = ufl.split(self._w_lin)[0]
            s_lin = shear_rate_squared(rate_of_deformation(ufl.grad(u_lin)))
            s_u = shear_rate_squared(rate_of_deformation(ufl.grad(u)))
            eta_nl = model.viscosity(s_lin + self.theta * (s_u - s_lin), self.P)
        self._eta_nl = eta_nl
        eta_s = self._stabilization_viscosity(u)
        sigma = cauchy_stress(model, u, p, self.P, fields, viscosity=eta_nl)
        if body_force is None or isinstance(body_force, ufl.core.expr.Expr):
            f = body_force
        else:
            f = fem.Constant(msh, np.asarray(body_force, float))
        a = fluid_volume_residual(model, u, p, v, q, self.P, ci.dx, fields=fields,
                                  viscosity=eta_nl)
        if self.viscoelastic:
            a = a + model.extra_residual(u, fields, v, extra_tests, self.P, ci.dx,
                                         self._viscoelastic_context(dirichlet, periodic))
        if self.inertia:
            a = a + self._inertia_forms(u, v)
        L = None
        if method == "gw_modified":
            a = a + consistency_traction(v, sigma, n, ci.dGamma)
        elif method == "nitsche":
            h = ufl.CellDiameter(msh)
            an, L = nitsche_terms(u, v, q, sigma, eta_s, n, ci.dGamma, nitsche_gamma, h,
                                  u_fs=self._ufs_pd)
            a = a + an
        self.nitsche_gamma = float(nitsche_gamma)
        if interface_continuity:
            if method == "nitsche":
                raise ValueError("interface_continuity is for the GW schemes (symmetric "
                                 "Nitsche already has its pressure term)")
            ac, Lc = interface_continuity_form(q, u, n, ci.dGamma, u_fs=self._ufs_pd)
            a = a + ac
            L = Lc if L is None else L + Lc
        self.interface_continuity = bool(interface_continuity)
        if isinstance(ghost_penalty, str):
            if ghost_penalty != "default":
                raise ValueError(f"ghost_penalty must be (gamma_u, gamma_p), None or 'default', "
                                 f"got {ghost_penalty!r}")
            ghost_penalty = DEFAULT_GHOST_PENALTY[method]
        if ghost_penalty is not None:
            gu, gp = ghost_penalty
            if not (gu >= 0 and gp >= 0):
                raise ValueError(f"ghost_penalty constants must be >= 0, got {ghost_penalty}")
            a = a + ghost_penalty_form(u, p, v, q, self._facet_viscosity(eta_s), ci.dS_gp,
                                       gu, gp)
            if self.viscoelastic and ghost_penalty_fields:
                a = a + self._field_ghost_penalty(fields, extra_tests, ghost_penalty_fields)
        self.ghost_penalty = ghost_penalty
        self.ghost_penalty_fields = float(ghost_penalty_fields)
        if L is None:
            L = ufl.inner(fem.Constant(msh, np.zeros(2)), v) * ci.dx
        if f is not None:
            L = L + ufl.inner(f, v) * ci.dx
        if pressure_bcs is not None:
            ft, data = pressure_bcs
            ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
            nn = ufl.FacetNormal(msh)
            for tag, pv in data.items():
                if not np.isfinite(pv):
                    raise ValueError(f"pressure_bcs[{tag}] must be finite, got {pv}")
                # -(v, t)_{Gamma_N} with t = -p n moves to the right-hand side as -p (v . n)
                L = L - fem.Constant(msh, float(pv)) * ufl.dot(v, nn) * ds(tag)
        if self.linear:
            self.a = ci.form(a)
            self.L = ci.form(L)
        else:
            self.F = ci.form(a - L)
            self.J = ci.form(ufl.derivative(a - L, self.w, ufl.TrialFunction(W)))
            self.L = ci.form(L)  # the loads alone: the residual scale of the stopping test
            self.a = self.J  # the bilinear form whose sparsity the system uses
        if pressure_mean is not None:
            self._mean_form = ci.form(q * ci.dx)
            self._area_form = ci.form(fem.Constant(msh, 1.0) * ci.dx)
            self._mu = 0.0  # the mean-pressure multiplier (nonlinear Newton state)
        self.periodic = None
        self._setup_bcs()
        if periodic is not None:
            if pressure_mean is not None:
                raise ValueError("pressure_mean with periodic: fix the pressure level by "
                                 "pressure_point instead")
            from fsi_cutfem.assembly.periodic import PeriodicConstraint
            self.periodic = PeriodicConstraint(self.W, periodic)
            self._check_periodic_bcs()
        self._pattern = None  # persistent matrix of assemble(reuse=True), see _reusable_matrix
        self._pattern_compiled = None  # its (data-independent) compiled pattern form
        self._pattern_facets = np.zeros(0, np.int32)
        self.pattern_version = 0

    def _check_periodic_bcs(self):
        """The periodic reduction P^T A P is exact for constraints that hold on both dofs of
        every periodic pair or on neither (walls on TOP/BOTTOM); a constraint on one side only
        (dofs of a solid or a pressure point on a periodic side) is refused."""
        pc = self.periodic
        pc.set_bcs(self.bcs)  # checks equal values across pairs, finds one-sided constraints
        one_sided = pc._one_sided
        pc.set_bcs(None)
        if one_sided:
            raise ValueError("a constraint acts on only one dof of a periodic pair: keep the "
                             "solid (its inactive dofs) and the pressure point off the periodic "
                             "sides")

    @staticmethod
    def _all_outer_dirichlet(msh, dirichlet) -> bool:
        """True when every outer boundary facet carries Dirichlet velocity data (collective)."""
        tdim = msh.topology.dim
        msh.topology.create_connectivity(tdim - 1, tdim)
        ext = dolfinx.mesh.exterior_facet_indices(msh.topology)
        nown = msh.topology.index_map(tdim - 1).size_local
        ext = ext[ext < nown]
        if dirichlet is None:
            covered = np.zeros(0, np.int32)
        else:
            ft, data = dirichlet
            covered = np.concatenate([ft.find(t) for t in data] or [np.zeros(0, np.int32)])
        free = np.setdiff1d(ext, covered).size
        return msh.comm.allreduce(free, MPI.SUM) == 0 and msh.comm.allreduce(ext.size,
                                                                             MPI.SUM) > 0

    def _viscoelastic_context(self, dirichlet, periodic):
        """History states, step, SUPG data and the inflow measure of a viscoelastic model
        (:class:`~fsi_cutfem.forms.viscoelastic.ViscoelasticContext`); sets the start state
        c = I (psi = 0) and the step counter."""
        from fsi_cutfem.forms.viscoelastic import ViscoelasticContext
        msh, model = self.msh, self.model
        nhist = 2 if model.time_scheme == "bdf2" else 1
        self._hist = [fem.Function(self.W, name=f"w_n{'m' * k}") for k in range(nhist)]
        self._set_rest_conformation(self.w)
        for h in self._hist:
            h.x.array[:] = self.w.x.array
        self.dt = fem.Constant(msh, 1.0)
        self._first_step = fem.Constant(msh, 1.0)
        self.t = 0.0
        self.steps = 0
        self.min_eigenvalue_history: list[tuple[float, float]] = []
        # the outer boundary where the flow may enter: every exterior facet except the
        # periodic sides (interior in the periodic problem)
        tdim = msh.topology.dim
        msh.topology.create_connectivity(tdim - 1, tdim)
        ext = dolfinx.mesh.exterior_facet_indices(msh.topology)
        if periodic is not None:
            from fsi_cutfem.geometry.background import LEFT, RIGHT
            ext = np.setdiff1d(ext, np.concatenate([periodic.find(LEFT), periodic.find(RIGHT)]))
        tags = dolfinx.mesh.meshtags(msh, tdim - 1, ext.astype(np.int32),
                                     np.ones(ext.size, np.int32))
        # one quadrature rule for the residual and the Jacobian (as on the uncut cells: UFL
        # would estimate different degrees for them, e.g. with the log formulation's exp)
        ds_in = ufl.Measure("ds", domain=msh, subdomain_data=tags,
                            metadata={"quadrature_degree": self._std_degree})(1)
        self._ve_ctx = ViscoelasticContext(
            dt=self.dt, history=tuple(ufl.split(h)[3] for h in self._hist),
            u_adv=ufl.split(self._hist[0])[0], h=ufl.CellDiameter(msh), ds_inflow=ds_in,
            n_outer=ufl.FacetNormal(msh), first_step=self._first_step)
        return self._ve_ctx

    def _inertia_forms(self, u, v):
        """rho (du/dt + (grad u) u, v) on the fluid (eq. 3.2) and the convection CIP
        (:mod:`fsi_cutfem.forms.inertia`); sets up the velocity history of the time scheme
        (shared with a viscoelastic model's: one list of past states of the whole mixed
        unknown)."""
        from fsi_cutfem.forms.inertia import convection_cip, inertia_residual
        msh = self.msh
        self.rho = fem.Constant(msh, self.density)
        weights = None
        hist = ()
        if self.inertia_scheme != "steady":
            need = 2 if self.inertia_scheme == "bdf2" else 1
            if not hasattr(self, "_hist"):
                self._hist = []
                self.dt = fem.Constant(msh, 1.0)
                self.t = 0.0
                self.steps = 0
            while len(self._hist) < need:  # (a viscoelastic model may have made some)
                h = fem.Function(self.W, name=f"w_n{'m' * len(self._hist)}")
                h.x.array[:] = self.w.x.array
                self._hist.append(h)
            self._bdf = [fem.Constant(msh, a) for a in (1.0, -1.0, 0.0)]
            self._dt_prev: float | None = None  # the previous step (BDF2's ratio)
            weights = self._bdf
            hist = tuple(ufl.split(h)[0] for h in self._hist[:need])
        form = inertia_residual(self.rho, u, v, self.ci.dx, hist, weights,
                                self.dt if weights is not None else None)
        if self.cip_gamma > 0:
            # |u . n| smoothed at 1e-12 of the velocity unit: a floor far below any flow
            form = form + convection_cip(self.rho, u, u, v, self.ci.dS_active,
                                         self.cip_gamma, 1e-12)
        return form

    def set_initial_velocity(self, u0, u_prev=None, dt_prev: float | None = None) -> None:
        """Start a problem with inertia from the velocity ``u0`` instead of rest: a callable
        x[2, n] -> values[2, n] (interpolated into the P2 space) or an array of the collapsed
        velocity space's values (``W.sub(0).collapse()``: another solution on this mesh).
        With ``u_prev`` (the velocity one step ``dt_prev`` [s] earlier, same forms) the first
        BDF2 step is already second order (otherwise it is backward Euler)."""
        if not (self.inertia and self.inertia_scheme != "steady"):
            raise TypeError("set_initial_velocity is for a fluid with inertia and a time "
                            "scheme (density > 0, inertia_scheme != 'steady')")
        if self.steps:
            raise RuntimeError("set_initial_velocity must come before the first step")
        V, vmap = self.W.sub(0).collapse()
        vmap = np.asarray(vmap).ravel()
        f = fem.Function(V)

        def put(g):
            if callable(g):
                f.interpolate(g)
            else:
                f.x.array[:] = np.asarray(g, float)
        put(u0)
        self.w.x.array[vmap] = f.x.array
        for h in self._hist:
            h.x.array[:] = self.w.x.array
        self._dt_prev = None
        if u_prev is not None:
            if self.inertia_scheme != "bdf2":
                raise ValueError("u_prev is for inertia_scheme='bdf2'")
            if dt_prev is None or not (np.isfinite(dt_prev) and dt_prev > 0):
                raise ValueError(f"u_prev needs dt_prev > 0 [s], got {dt_prev!r}")
            put(u_prev)
            # the step moves _hist[0] to _hist[1]: the earlier state goes there now
            self._hist[0].x.array[vmap] = f.x.array
            self._dt_prev = float(dt_prev)

    def _solve_steady_supg(self) -> StokesResult:
        """A steady viscoelastic solve: Newton with the SUPG direction (and the ghost
        penalty's rate) taken from a fixed velocity, re-solved with the direction set to the
        new solution's velocity until the two agree, ``max|u - u_supg| <= supg_tol max|u|``
        (at most ``max_supg_updates`` re-solves; the result's ``supg_updates``,
        ``supg_change``). Differentiating the direction instead (a full Newton) is singular
        from rest, where tau u = h u / (2 ``|u|``) has no derivative. The first solve takes the
        direction of the start state (none from rest: u = 0 makes tau u vanish)."""
        from fsi_cutfem.fluid.models import supg_fixed_point
        Vu_dofs = self._velocity_dofs()
        nown = self.W.dofmap.index_map.size_local
        Vu_dofs = Vu_dofs[Vu_dofs < nown]
        state = {"total": 0, "res": None}

        def solve():
            res = self.solve_with_continuation()
            state["total"] += len(res.newton) - 1
            if state["res"] is None:
                # the re-solves start close to their solution: their stopping test keeps the
                # first solve's residual scale (relative to their own small r_0 it is below
                # round-off)
                self._newton_ref = res.newton[0] if res.newton else 0.0
            state["res"] = res

        def take_direction():
            self._hist[0].x.array[:] = self.w.x.array
        take_direction()
        monitor = None if self.supg_monitor is None else (
            lambda k, change: self.supg_monitor(self, k, change))
        try:
            updates, change = supg_fixed_point(
                solve, lambda: self.w.x.array[Vu_dofs], lambda: self._hist[0].x.array[Vu_dofs],
                take_direction, self.msh.comm, self.supg_tol, self.max_supg_updates, monitor,
                f"steady {self.describe_model()}")
        finally:
            self._newton_ref = 0.0
        res = state["res"]
        res.supg_updates, res.supg_change, res.newton_total = updates, change, state["total"]
        return res

    def _velocity_dofs(self) -> np.ndarray:
        if getattr(self, "_udofs", None) is None:
            self._udofs = np.asarray(self.W.sub(0).collapse()[1]).ravel()
        return self._udofs

    def _field_ghost_penalty(self, fields, tests, gamma: float):
        """Ghost penalty of the conformation unknown with the conformation equation's rate
        ``|u_n|`` / h + 1 / lambda (+ 1 / dt), :func:`~fsi_cutfem.forms.stabilization.
        field_ghost_penalty`. (The DEVSS-G gradient gets none: its L2 projection needs no
        help, and penalising its jumps on the cut cells' faces perturbs the polymer stress
        exactly where the drag is integrated.)"""
        from fsi_cutfem.forms.stabilization import field_ghost_penalty
        ctx = self._ve_ctx
        h = ufl.avg(ufl.CellDiameter(self.msh))
        ua = ctx.u_adv
        rate = ufl.sqrt(ufl.avg(ufl.inner(ua, ua))) / h + 1.0 / self.P["lambda"]
        if self.model.time_scheme != "steady":
            rate = rate + 1.0 / self.dt
        dS = self.ci.dS_gp
        return field_ghost_penalty(fields[1], tests[1], rate, dS, gamma)

    def _set_rest_conformation(self, w: fem.Function):
        """The conformation unknown of the fluid at rest: c = I (log formulation: psi = 0)."""
        c_rest = 0.0 if self.model.formulation == "log" else 1.0
        Vc, cmap = self.W.sub(3).collapse()
        cmap = np.asarray(cmap).ravel()
        bs = Vc.dofmap.index_map_bs  # symmetric 2 x 2: (xx, xy, yy)
        vals = np.zeros((cmap.size // bs, bs))
        vals[:, 0] = vals[:, 2] = c_rest
        w.x.array[cmap] = vals.ravel()

    def _stabilization_viscosity(self, u):
        """Viscosity scale [Pa s] of the ghost penalty and of Nitsche's adjoint and penalty
        terms: eta for a Newtonian fluid, the local eta(gamma_dot) of the current iterate for
        a shear-rate-dependent one (UFL expression; Newton differentiates it), eta_s + eta_p
        for a viscoelastic one."""
        if self.model.linear:
            return self.P["viscosity"]
        if self.viscoelastic:
            return self.model.stabilization_viscosity(self.P)
        if u is self._u_form and self._eta_nl is not None:
            return self._eta_nl
        D = rate_of_deformation(ufl.grad(u))
        return self.model.viscosity(shear_rate_squared(D), self.P)

    def _facet_viscosity(self, eta_s):
        """The stabilisation viscosity on interior facets (facet average if it varies)."""
        return eta_s if (self.model.linear or self.viscoelastic) else ufl.avg(eta_s)

    # ------------------------------------------------------------------------------------
    def _ufs_values(self, x, n, seg, t):
        if self.u_fs is None:
            return np.zeros(x.shape)
        return np.asarray(self.u_fs(x), dtype=np.float64)

    def refresh_boundary_data(self) -> None:
        """Re-evaluate the ``dirichlet`` callables (time-dependent outer data: call before a
        step whose data changed; collective)."""
        self._setup_bcs()

    def _setup_bcs(self):
        self._outer_bcs = outer_bcs(self.W, self.dirichlet, self.pressure_point)
        self._refresh_inactive()

    def _refresh_inactive(self):
        self.inactive = inactive_dofs(self.W, self.ci.dof_cell_class())
        # the dofs of the cells with fluid (without the extension band): where a time step
        # needs its history
        nl = self.W.dofmap.index_map.size_local + self.W.dofmap.index_map.num_ghosts
        self._fluid_dofs = np.ones(nl, bool)
        self._fluid_dofs[self.inactive if not self.ci.extension_layers
                         else inactive_dofs(self.W, self.ci.cell_class)] = False
        # dofs without fluid take their constrained value 0 now: a dof that the solid covered
        # between two Newton iterations still held its velocity (about the solid's), and its
        # constraint row showed that as a fluid residual of its size (7.5 at one iteration
        # of the default scene's step to t = 1/6 s, against a converged 3e-3). Such values
        # also entered the step's reference residual and so loosened the convergence test:
        # beam demo, graded N = 51, 10 steps: 29 Newton iterations with them, 35 without, the
        # tip the same to 4e-11 relative. The fluid does not see these values (their columns
        # are eliminated), so this changes no solution, only what the residual reports
        self.w.x.array[self.inactive] = 0.0
        zero = fem.Function(self.W)
        self.bcs = self._outer_bcs + [fem.dirichletbc(zero, self.inactive)]
        nloc = self.W.dofmap.index_map.size_local + self.W.dofmap.index_map.num_ghosts
        self._bc_mask = np.zeros(nloc, bool)
        self._bc_vals = np.zeros(nloc)
        g = fem.Function(self.W)
        for bc in self.bcs:
            d = bc.dof_indices()[0]
            self._bc_mask[d] = True
        for bc in self.bcs:
            bc.set(g.x.array)
        self._bc_vals[:] = g.x.array[:nloc]
        if getattr(self, "periodic", None) is not None:
            self._check_periodic_bcs()

    def recut(self, boundary: SolidBoundary):
        """Move the solid: re-cut, update forms and inactive dofs."""
        t0 = time.perf_counter()
        self.ci.recut(boundary)
        self._refresh_inactive()
        self.timings["cut"] = time.perf_counter() - t0

    # ------------------------------------------------------------------------------------
    def _gw(self):
        cut = self.ci.cut
        return GWLocal(self.msh, cut.volume, cut.interface, self.gw_mass_floor, self.gw_e_degree)

    def _ufs_at_interface(self):
        r = self.ci.cut.interface
        v = self._ufs_values(r.x, r.normal, r.segment, r.t)
        v = np.broadcast_to(v, r.x.shape).copy()
        v[r.weights == 0] = 0.0
        return v

    def _reusable_matrix(self) -> PETSc.Mat:
        """The persistent matrix of :meth:`assemble` with ``reuse=True`` (collective).

        Its sparsity holds every coupling any cut can create: all background cells (every
        cut-cell, interface and GW term is cell-local, so a cut only removes couplings; the
        dofs inside the solid keep their unit diagonal) and the ghost-penalty facets of every
        cut seen so far. It grows (a new matrix, ``pattern_version`` + 1) only when a cut has
        ghost-penalty facets outside it, so a Newton loop keeps one sparsity: no pattern is
        rebuilt per iteration and products with it (the periodic P^T A P) can reuse their
        symbolic phase. Pattern entries that a cut does not use are explicit zeros.
        """
        gp = (self.ci.ghost_penalty_facets if self.ghost_penalty is not None
              else np.zeros(0, np.int32))
        if self.cip_gamma > 0:  # the convection CIP couples across every interior facet
            gp = self.ci._int_facets  # (the ghost-penalty facets are among them)
        facet_terms = self.ghost_penalty is not None or self.cip_gamma > 0
        new = np.setdiff1d(gp, self._pattern_facets)
        if self._pattern is not None and self.msh.comm.allreduce(new.size, MPI.SUM) == 0:
            return self._pattern
        if self._pattern is not None:
            self._pattern.destroy()
        self._pattern_facets = np.union1d(self._pattern_facets, gp).astype(np.int32)
        u = ufl.TrialFunctions(self.W)[0]
        v = ufl.TestFunctions(self.W)[0]
        # a dolfinx sparsity pattern couples all dofs of a cell (facet: of both cells),
        # whatever blocks of the mixed element the integrand uses
        form = ufl.inner(u, v) * ufl.dx
        subdomains = {}  # dx: all owned cells (dolfinx's default for the unmarked integral)
        if facet_terms:
            tdim = self.msh.topology.dim
            self.msh.topology.create_connectivity(tdim - 1, tdim)
            ents = fem.compute_integration_domains(fem.IntegralType.interior_facet,
                                                   self.msh.topology, self._pattern_facets)
            form = form + ufl.inner(ufl.jump(u), ufl.jump(v)) * ufl.dS(1)
            subdomains[fem.IntegralType.interior_facet] = [(1, np.asarray(ents, np.int32))]
        if self._pattern_compiled is None:
            self._pattern_compiled = fem.compile_form(self.msh.comm, form)
        pf = fem.create_form(self._pattern_compiled, [self.W, self.W], self.msh, subdomains,
                             {}, {})
        self._pattern = fem.petsc.create_matrix(pf)
        # insert the whole pattern once: PETSc's first final assembly squeezes out
        # preallocated entries that were never set, and a later cut using them would then
        # fail as a new nonzero (the element matrices carry explicit zeros for unused blocks)
        fem.petsc.assemble_matrix(self._pattern, pf)
        self._pattern.assemble()
        self.pattern_version += 1
        return self._pattern

    def assemble(self, reuse: bool = False):
        """Assemble the system matrix and right-hand side (with all constraints) of a linear
        (Newtonian) model.

        Args:
            reuse: assemble into the persistent matrix of :meth:`_reusable_matrix` (same
                object and sparsity from call to call; the caller must not destroy it)
                instead of a new matrix with this cut's sparsity.
        """
        if not self.linear:
            raise TypeError(f"the {self.model.name} model is nonlinear: use linearize() (Newton "
                            "Jacobian and residual) or solve()")
        t0 = time.perf_counter()
        A = self.a.assemble_matrix(bcs=self.bcs, A=self._reusable_matrix() if reuse else None)
        b = self.L.assemble_vector(bcs=self.bcs, a=self.a)
        if self.method in ("gw_modified", "gw_original"):
            gw = self._gw()
            cells = self.ci.cut.volume.cells
            ufs = self._ufs_at_interface()
            vd = velocity_cell_dofs(self.W, cells).reshape(cells.size, 12)
            if self.method == "gw_modified":
                K, f = gw.modified(self.kappa, ufs)
                dofs = vd
            else:
                K, f = gw.original(self.eta, ufs)
                dofs = np.concatenate([vd, pressure_cell_dofs(self.W, cells)], axis=1)
            add_cell_matrices(A, dofs, K, self._bc_mask, b, f, self._bc_vals)
            b.assemble()
            b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        self.timings["assemble"] = time.perf_counter() - t0
        return A, b

    # ------------------------------------------------------------------ Newton (any model)
    def parameter_values(self) -> dict[str, float]:
        """Current values of the model parameters (the Constants, which a continuation moves)."""
        return {k: float(c.value) for k, c in self.P.items()}

    def describe_model(self) -> str:
        """The model with its current parameter values (a continuation moves the Constants
        away from the model's own values)."""
        return self.model.describe(self.parameter_values())

    def gw_kappa(self, gw=None, u_loc=None):
        """The GW viscosity of each cut cell [Pa s] and its derivative with respect to the
        cell's 12 velocity dofs (zero unless kappa is ``"local"``)."""
        gw = self._gw() if gw is None else gw
        nc = gw.cells.size
        if self.kappa is not None:
            return np.full(nc, self.kappa), np.zeros((nc, 12))
        if u_loc is None:
            u_loc = self.w.x.array[velocity_cell_dofs(self.W, gw.cells).reshape(nc, 12)]
        kap, dkap = interface_kappa(self.model, gw, u_loc, self.parameter_values())
        return kap, float(self.theta.value) * dkap

    def _apply_bc_values(self):
        """Put the constrained values into the state (then Newton residuals need no lifting)."""
        a = self.w.x.array
        a[self._bc_mask] = self._bc_vals[self._bc_mask]

    def gw_residual_terms(self, u_fs_pts=None, jacobian: bool = True):
        """The cell-local modified-GW residual 2 kappa_K H^T M^-1 H(u - u_fs) of every cut cell
        and (``jacobian``) its exact derivative with respect to the cell's velocity dofs,
        2 kappa_K H^T M^-1 H + 2 (H^T M^-1 H(u - u_fs)) (x) d kappa_K / du (eq. 4.33 / 6.1).

        Returns (cell velocity dofs int[nc, 12], residuals float[nc, 12], Jacobians float[nc, 12,
        12] or None).
        """
        gw = self._gw()
        cells = gw.cells
        nc = cells.size
        vd = velocity_cell_dofs(self.W, cells).reshape(nc, 12)
        u_loc = self.w.x.array[vd]
        ufs = self._ufs_at_interface() if u_fs_pts is None else u_fs_pts
        kap, dkap = self.gw_kappa(gw, u_loc)
        y = gw._Minv(np.einsum("cei,ci->ce", gw.H, u_loc) - gw.h_of(ufs))  # M^-1 H(u - u_fs)
        Hy = np.einsum("cei,ce->ci", gw.H, y)
        res = 2.0 * kap[:, None] * Hy
        K = None
        if jacobian:
            K, _ = gw.modified(kap)
            K = K + 2.0 * np.einsum("ci,cj->cij", Hy, dkap)
        return vd, res, K

    def jacobian(self, reuse: bool = False) -> PETSc.Mat:
        """Newton Jacobian of a nonlinear model at the current state (constrained rows and
        columns identity)."""
        t0 = time.perf_counter()
        if self._w_lin is not None:
            self._w_lin.x.array[:] = self.w.x.array
        J = self.J.assemble_matrix(bcs=self.bcs, A=self._reusable_matrix() if reuse else None)
        if self.method == "gw_modified":
            vd, _, K = self.gw_residual_terms()
            add_cell_matrices(J, vd, K, self._bc_mask)
        self.timings["assemble"] = self.timings.get("assemble", 0.0) + time.perf_counter() - t0
        return J

    def residual(self) -> PETSc.Vec:
        """Residual of a nonlinear model at the current state; zero in constrained rows (the
        state is first given its constrained values)."""
        t0 = time.perf_counter()
        self._apply_bc_values()
        if self._w_lin is not None:
            self._w_lin.x.array[:] = self.w.x.array
        r = self.F.assemble_vector(bcs=self.bcs, x0=self.w.x.petsc_vec, alpha=-1.0)
        if self.method == "gw_modified":
            vd, res, _ = self.gw_residual_terms(jacobian=False)
            keep = ~self._bc_mask[vd]
            r.setValuesLocal(vd[keep].astype(PETSc.IntType), res[keep],
                             addv=PETSc.InsertMode.ADD_VALUES)
            r.assemble()
            r.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        self.timings["assemble"] = self.timings.get("assemble", 0.0) + time.perf_counter() - t0
        return r

    def load_norm(self) -> float:
        """l2 norm of the load vector (body force, pressure and interface data; collective)."""
        b = self.L.assemble_vector()
        v = b.norm()
        b.destroy()
        return v

    def linearize(self, reuse: bool = False):
        """Jacobian J and residual r at the current state, for a Newton update J dx = -r.

        Linear models: J = A, r = A x - b of :meth:`assemble`. Nonlinear models:
        :meth:`jacobian` and :meth:`residual`. ``self.last_load_norm`` holds the l2 norm of the
        right-hand side (linear) or of the loads (nonlinear, computed once), the residual
        scale of a stopping test.
        """
        if self.linear:
            A, b = self.assemble(reuse)
            r = A.createVecLeft()
            A.mult(self.w.x.petsc_vec, r)
            r.axpy(-1.0, b)
            self.last_load_norm = b.norm()
            b.destroy()
            return A, r
        self.timings["assemble"] = 0.0
        J, r = self.jacobian(reuse), self.residual()
        if getattr(self, "_load_norm", None) is None:
            self._load_norm = self.load_norm()
        self.last_load_norm = self._load_norm
        return J, r

    def system(self):
        """The matrix and right-hand side actually solved (linear models), and a function to
        store x.

        With ``pressure_mean`` the system is augmented by one multiplier row/column
        ``[[A, c], [c^T, 0]] [x; mu] = [b; m |Omega_f|]``, ``c_i = (q_i, 1)_{Omega_f}``, which fixes
        the mean pressure and absorbs the discretisation-level incompatibility of the
        boundary data instead of a pressure spike at a pinned dof.
        """
        A, b = self.assemble()
        imap = self.W.dofmap.index_map
        if self.pressure_mean is None:
            def store(x):
                self.w.x.array[: imap.size_local] = x.getArray(readonly=True)[: imap.size_local]
                self.w.x.scatter_forward()
            return A, b, store, []
        Kc, rhs, isr, extra = self._augment(A, b.getArray(readonly=True),
                                            self.pressure_mean * self._area())

        def store(x):
            self.w.x.array[: imap.size_local] = block_values(x, isr[0])[: imap.size_local]
            self.w.x.scatter_forward()
        return Kc, rhs, store, [A, b, *extra]

    def _area(self) -> float:
        return self._area_form.assemble_scalar()

    def _mean_vector(self) -> np.ndarray:
        """c_i = (q_i, 1)_{Omega_f} (local array; zero in constrained rows)."""
        cvec = self._mean_form.assemble_vector()
        c = cvec.getArray(readonly=True).copy()
        cvec.destroy()
        c[self._bc_mask[: c.size]] = 0.0  # constrained dofs keep their identity rows
        return c

    def _augment(self, A, top: np.ndarray, bottom: float):
        """[[A, c], [c^T, 0]] with right-hand side [top; bottom] (the mean-pressure row)."""
        comm = self.msh.comm
        c = self._mean_vector()
        n_loc, N = A.getLocalSize()[0], A.getSize()[0]
        one = 1 if comm.rank == 0 else 0
        C = PETSc.Mat().createAIJ(((n_loc, N), (one, 1)), nnz=(1, 1), comm=comm)
        r0 = A.getOwnershipRange()[0]
        for i in np.flatnonzero(c != 0):
            C.setValue(r0 + int(i), 0, c[i])
        C.assemble()
        Ct = C.copy().transpose()
        Kc, rhs, isr, K = nest_to_aij([[A, C], [Ct, None]], [top, np.full(one, bottom)], comm)
        return Kc, rhs, isr, [C, Ct, K]

    def solve(self) -> StokesResult:
        """Assemble and solve; the solution is in ``self.w`` (u = w.sub(0), p = w.sub(1)).

        Nonlinear models: Newton's method from the current state (see :meth:`newton`); when it
        fails from a state without flow, an automatic continuation in the viscosity ratio
        eta_0 / eta_inf (:meth:`solve_with_continuation`) is run and reported.
        """
        if not self.linear:
            if not (self.viscoelastic and self.model.time_scheme == "steady"):
                return self.solve_with_continuation()
            w0 = self.w.x.array.copy()
            try:
                res = self._solve_steady_supg()
                check_positive_definite(*self.conformation_min_eigenvalue(),
                                        f"{self.describe_model()}, the steady solve")
            except (FluidNewtonError, ConformationError):
                self.w.x.array[:] = w0  # the start state (a previous converged Wi, or rest)
                raise
            return res
        K, rhs, store, extra = self.system()
        x = K.createVecRight()
        if self.periodic is not None:
            reason = self.periodic.solve(K, rhs, x, self.solver, self.timings)
        else:
            reason = solve_direct(K, rhs, x, self.solver, self.timings)
        store(x)
        for m in [K, rhs, x, *extra]:
            m.destroy()
        return StokesResult(self.w, dict(self.timings), self.W.dofmap.index_map.size_global,
                            reason)

    def _residual_norm(self, r) -> float:
        """||r|| including the mean-pressure constraint residual (collective)."""
        if self.periodic is not None:  # the residual of the reduced (periodic) system
            rr = self.periodic.create_reduced_vector()
            self.periodic.P.multTranspose(r, rr)
            rn = rr.norm() ** 2
            rr.destroy()
        else:
            rn = r.norm() ** 2
        if self.pressure_mean is not None:
            imap = self.W.dofmap.index_map
            c = self._mean_vector()
            ph = self.w.x.array[: imap.size_local]
            g = self.msh.comm.allreduce(float(c @ ph), MPI.SUM) - self.pressure_mean * self._area()
            rn += g * g
        return float(np.sqrt(rn))

    def _with_multiplier(self, r):
        """Add the mean-pressure multiplier's action c mu to the momentum residual."""
        if self.pressure_mean is not None and self._mu != 0.0:
            c = self._mean_vector()
            arr = r.getArray()
            arr[:] += self._mu * c
        return r

    def newton(self) -> list[float]:
        """Newton's method for a nonlinear model from the current state, with a backtracking
        line search on the residual norm after the first update (collective).

        Returns the residual norms of every iteration. Raises :class:`FluidNewtonError` when
        the residual is not finite, the line search finds no decrease, or ``max_newton``
        iterations do not reach ||r|| <= max(newton_rtol max(||r_0||, ||loads||),
        newton_atol).
        """
        imap = self.W.dofmap.index_map
        nloc = imap.size_local
        hist: list[float] = []
        J, r = self.linearize()
        self._with_multiplier(r)
        rn = self._residual_norm(r)
        tol = max(self.newton_rtol * max(rn, self.last_load_norm, self._newton_ref),
                  self.newton_atol)
        for it in range(self.max_newton + 1):
            hist.append(rn)
            if not np.isfinite(rn):
                J.destroy(), r.destroy()
                raise FluidNewtonError(f"non-finite fluid residual at Newton iteration {it} "
                                       f"({self.describe_model()})")
            if rn <= tol and it >= self._min_newton:
                break
            if it == self.max_newton:
                J.destroy(), r.destroy()
                raise FluidNewtonError(
                    f"Newton did not converge in {self.max_newton} iterations "
                    f"({self.describe_model()}; "
                    f"residuals {hist[0]:.3e} -> {hist[-1]:.3e}, tolerance {tol:.3e}): raise "
                    f"max_newton, or start from a closer state ({self._closer_state_hint()})")
            # the Newton direction (with the mean-pressure constraint on the increment)
            if self.pressure_mean is None:
                K, rhs, isr, extra = J, r.copy(), None, []
                rhs.scale(-1.0)
            else:
                c = self._mean_vector()
                g = (self.msh.comm.allreduce(float(c @ self.w.x.array[:nloc]), MPI.SUM)
                     - self.pressure_mean * self._area())
                K, rhs, isr, extra = self._augment(J, -r.getArray(readonly=True), -g)
            dx = K.createVecRight()
            if self.periodic is not None:
                self.periodic.solve(K, rhs, dx, self.solver, self.timings)
            else:
                solve_direct(K, rhs, dx, self.solver, self.timings)
            du = dx.getArray(readonly=True)[:nloc].copy() if isr is None else block_values(
                dx, isr[0])[:nloc]
            dmu = 0.0
            if isr is not None:
                dm = block_values(dx, isr[1])
                dmu = self.msh.comm.bcast(float(dm[0]) if dm.size else None, root=0)
            if isr is not None:
                K.destroy()  # the converted matrix shares the blocks' memory: first
            for m in [dx, rhs, *extra]:
                m.destroy()
            J.destroy()
            r.destroy()
            # backtracking: accept the first step length with a sufficient decrease
            x0 = self.w.x.array[:nloc].copy()
            mu0 = getattr(self, "_mu", 0.0)
            step = 1.0
            for _ in range(12):
                self.w.x.array[:nloc] = x0 + step * du
                self.w.x.scatter_forward()
                if self.pressure_mean is not None:
                    self._mu = mu0 + step * dmu
                r_try = self._with_multiplier(self.residual())
                rn_try = self._residual_norm(r_try)
                r_try.destroy()
                # the first update from the start state is taken whole: it is the solution of
                # the problem linearised there (from rest: the Newtonian fluid of viscosity
                # eta_0), a better start than any fraction of it, even where its residual is
                # larger (a measured merit only after it)
                if np.isfinite(rn_try) and (rn_try <= (1.0 - 1e-4 * step) * rn or it == 0):
                    break
                step *= 0.5
            else:
                self.w.x.array[:nloc] = x0
                self.w.x.scatter_forward()
                raise FluidNewtonError(
                    f"Newton line search found no decrease at iteration {it} "
                    f"({self.describe_model()}, "
                    f"residual {rn:.3e}): start from a closer state (continuation)")
            J, r = self.linearize()
            self._with_multiplier(r)
            rn = self._residual_norm(r)
        J.destroy()
        r.destroy()
        self.newton_history = hist
        return hist

    def solve_with_continuation(self, max_stages: int = 40) -> StokesResult:
        """Newton for a nonlinear problem; if it fails, a continuation in a parameter.

        The parameter is eta_0 / eta_inf for a shear-thinning model (from 1, a Newtonian fluid
        of viscosity eta_inf, to the model's ratio R), else the density of a steady
        Navier-Stokes solve (from 1e-3 of its value: a near-Stokes flow, to the value). The
        stage parameter rises geometrically, each stage started from the solution of the
        previous one; the step in log starts at a quarter of the whole range, doubles after a
        converged stage and halves after a failed one. The ratios to the start value of the
        converged stages are reported in ``StokesResult.continuation`` (empty when plain
        Newton converged).
        """
        start = self.w.x.array.copy()
        stages: list[float] = []
        try:
            hist = self.newton()
        except FluidNewtonError as first:
            if "eta_0" in self.P:
                const, name = self.P["eta_0"], "eta_0/eta_inf"
                lo = float(self.P["eta_inf"].value)
            elif self.inertia and not self.time_dependent:
                const, name = self.rho, "the density"
                lo = 1e-3 * float(self.rho.value)
            else:
                raise
            target = float(const.value)
            R = target / lo
            self.w.x.array[:] = start
            logR = np.log(R)
            done, dlog = 0.0, logR / 4.0
            try:
                for _ in range(max_stages):
                    trial = min(done + dlog, logR)
                    const.value = lo * np.exp(trial)
                    keep = self.w.x.array.copy()
                    try:
                        hist = self.newton()
                    except FluidNewtonError:
                        self.w.x.array[:] = keep
                        dlog *= 0.5
                        if dlog < 1e-3 * logR:
                            raise
                        continue
                    done = trial
                    stages.append(float(np.exp(done)))
                    if done >= logR:
                        break
                    dlog *= 2.0
                else:
                    raise FluidNewtonError(f"continuation in {name} did not reach {R:g} "
                                           f"in {max_stages} stages (reached {np.exp(done):g})")
            except FluidNewtonError as e:
                raise FluidNewtonError(f"{first}; the continuation failed too: {e}") from e
            finally:
                const.value = target
        return StokesResult(self.w, dict(self.timings), self.W.dofmap.index_map.size_global, 0,
                            newton=list(hist), continuation=stages)

    def _closer_state_hint(self) -> str:
        if "eta_0" in self.P:
            return "continuation in eta_0/eta_inf"
        if self.inertia and self.time_dependent:
            return "a smaller time step"
        if self.inertia:
            return "continuation in the density"
        return "continuation"

    # ------------------------------------------------------------------ time stepping
    def step(self, dt: float) -> StokesResult:
        """Advance a time-dependent fluid (viscoelastic, or with inertia) by one step dt [s]
        (collective).

        The history states move back by one step, the time-discrete problem (the model's
        ``time_scheme``, the acceleration's ``inertia_scheme`` with the BDF2 weights of the
        step ratio) is solved by Newton's method from the previous state, and a conformation
        tensor is checked: its smallest eigenvalue over the fluid's nodes must stay positive
        (a conformation tensor is positive definite). On a failure the state of the last
        completed step is restored (``self.w``, ``self.t``) and :class:`FluidNewtonError` or
        :class:`ConformationError` says where and what to change.
        """
        snap = self.begin_step(dt)
        t_new = self.t + float(dt)
        try:
            self.check_history(dt)
        except FluidNewtonError:
            self.abort_step(snap)
            raise
        # a time step always solves once: its start residual (the change over the step) may
        # be below the absolute tolerance while the state still has to move (a decaying
        # disturbance would freeze)
        self._min_newton = 1
        try:
            res = self.solve()
        except FluidNewtonError as e:
            self.abort_step(snap)
            hint = "formulation='log'" if self.viscoelastic else "inertia_scheme='backward_euler'"
            raise FluidNewtonError(
                f"{self.describe_model()}: step {self.steps + 1} to t = {t_new:.6g} s "
                f"(dt = {dt:.3g} s) failed: {e}. Reduce dt, refine the mesh, or use "
                f"{hint}; the state of t = {self.t:.6g} s is kept") from e
        finally:
            self._min_newton = 0
        try:
            self.end_step(dt)
        except ConformationError:
            self.abort_step(snap)
            raise
        return res

    # the pieces of a time step (also driven by a coupled solver that owns the Newton loop)
    def begin_step(self, dt: float, state: np.ndarray | None = None) -> dict:
        """Move the history back by one step (the newest becomes ``state``, default the
        current state) and set the step's dt and BDF weights; returns what
        :meth:`abort_step` needs to undo it."""
        if not self.time_dependent:
            why = ("inertia_scheme is 'steady'" if self.inertia else
                   f"the {self.model.name} model has no time derivative and density is 0")
            raise TypeError(f"this fluid has no time derivative ({why}): use solve()")
        if isinstance(dt, bool) or not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number [s], got {dt!r}")
        snap = {"w": self.w.x.array.copy() if state is None else np.array(state),
                "hist": [h.x.array.copy() for h in self._hist],
                "valid": list(self._history_valid())}
        valid = self._valid
        for k in range(len(self._hist) - 1, 0, -1):
            self._hist[k].x.array[:] = self._hist[k - 1].x.array
            valid[k] = valid[k - 1]
        self._hist[0].x.array[:] = snap["w"]
        valid[0] = self._state_valid
        self.dt.value = float(dt)
        if self.viscoelastic:
            self._first_step.value = 1.0 if self.steps == 0 else 0.0
        if self.inertia and self.inertia_scheme != "steady":
            from fsi_cutfem.forms.inertia import bdf_weights
            for c, a in zip(self._bdf, bdf_weights(self.inertia_scheme, float(dt),
                                                   self._dt_prev)):
                c.value = a
        return snap

    def check_history(self, dt: float) -> None:
        """The history states the step uses hold values on every dof of the current cut's
        fluid (:class:`FluidNewtonError` if the solid uncovered fluid beyond the extension
        band during the step)."""
        self._check_history_covers_fluid(self._valid, float(dt))

    def end_step(self, dt: float) -> None:
        """Accept the solved step: check a conformation tensor (ConformationError), advance
        t and the step count, and note where the new state holds values."""
        t_new = self.t + float(dt)
        if self.viscoelastic:
            lam = check_positive_definite(
                *self.conformation_min_eigenvalue(),
                f"{self.describe_model()}, step {self.steps + 1} to t = {t_new:.6g} s "
                f"(dt = {dt:.3g} s)")
            self.min_eigenvalue_history.append((t_new, lam))
        self.t = t_new
        self.steps += 1
        self._dt_prev = float(dt)
        # the new state holds values on the dofs active in this cut (fluid and band)
        self._state_valid = self._active_mask()

    def abort_step(self, snap: dict, restore_state: bool = True) -> None:
        """Undo :meth:`begin_step`: the history (and, with ``restore_state``, the state) of
        before the step."""
        if restore_state:
            self.w.x.array[:] = snap["w"]
        for h, a in zip(self._hist, snap["hist"]):
            h.x.array[:] = a
        self._valid[:] = snap["valid"]

    def time_state(self) -> dict:
        """The history of a time-dependent fluid as arrays (checkpoints, step rejection):
        ``hist`` (states x dofs), ``valid`` (where each holds values), ``state_valid``,
        ``dt_prev`` (nan: none) and ``steps``."""
        valid = self._history_valid()
        return {"hist": np.array([h.x.array for h in self._hist]),
                "valid": np.array(valid), "state_valid": self._state_valid.copy(),
                "dt_prev": np.nan if getattr(self, "_dt_prev", None) is None else self._dt_prev,
                "steps": self.steps, "t": self.t}

    def set_time_state(self, st: dict) -> None:
        """Restore :meth:`time_state`."""
        self._history_valid()
        for h, a in zip(self._hist, st["hist"]):
            h.x.array[:] = a
        self._valid[:] = [np.asarray(v, bool) for v in st["valid"]]
        self._state_valid = np.asarray(st["state_valid"], bool).copy()
        dtp = float(st["dt_prev"])
        self._dt_prev = None if not np.isfinite(dtp) else dtp
        self.steps, self.t = int(st["steps"]), float(st["t"])

    def _active_mask(self) -> np.ndarray:
        m = np.ones(self.w.x.array.size, bool)
        m[self.inactive] = False
        return m

    def _history_valid(self) -> list:
        """Per history state, the mask of the dofs where it holds values (all, at the start:
        rest or an initial velocity is defined everywhere)."""
        if getattr(self, "_valid", None) is None:
            n = self.w.x.array.size
            self._valid = [np.ones(n, bool) for _ in self._hist]
            self._state_valid = np.ones(n, bool)
        return self._valid

    def _check_history_covers_fluid(self, valid: list, dt: float) -> None:
        """Every dof of the fluid of the new cut must hold a value in every history state the
        step uses: else the solid uncovered fluid there during the step faster than the
        extension band reaches (collective; raises FluidNewtonError)."""
        nown = self.W.dofmap.index_map.size_local
        for k, m in enumerate(valid):
            missing = np.flatnonzero(self._fluid_dofs[:nown] & ~m[:nown])
            nmiss = self.msh.comm.allreduce(int(missing.size), MPI.SUM)
            if nmiss == 0:
                continue
            where = ""
            if missing.size:
                V, vmap = self.W.sub(0).collapse()
                vmap = np.asarray(vmap).ravel()
                X = V.tabulate_dof_coordinates()
                pos = {int(d): j // 2 for j, d in enumerate(vmap)}
                hit = [pos[int(d)] for d in missing if int(d) in pos]
                if hit:
                    x = X[hit[0]]
                    where = f" (e.g. at x = ({x[0]:.6g}, {x[1]:.6g}) on rank {self.msh.comm.rank})"
            raise FluidNewtonError(
                f"step to t = {self.t + dt:.6g} s (dt = {dt:.3g} s): the solid moved off {nmiss} "
                f"fluid dofs{where} where the state {k + 1} step(s) back is not defined: the "
                f"interface moved farther than the extension band (extension_layers = "
                f"{self.ci.extension_layers} cell layers) in the step(s) the time scheme uses. "
                "Reduce dt or raise extension_layers")

    def _conformation_maps(self):
        if getattr(self, "_cnodes", None) is None:
            Vc, cmap = self.W.sub(3).collapse()
            bs = Vc.dofmap.index_map_bs
            self._cnodes = (np.asarray(cmap).ravel().reshape(-1, bs),
                            Vc.tabulate_dof_coordinates()[:, :2],
                            Vc.dofmap.index_map.size_local, Vc.dofmap.list)
        return self._cnodes

    def _to_conformation(self, vals: np.ndarray) -> np.ndarray:
        return exp_sym2_values(vals) if self.model.formulation == "log" else vals

    def conformation_nodal(self):
        """The conformation tensor c at this rank's own P1 nodes of the uncut fluid cells:
        (components float[n, 3] (xx, xy, yy), coordinates float[n, 2]); for the log
        formulation c = exp(psi). (Nodes of cut cells may lie in the solid, where the
        Heaviside-enriched field has no meaning: :meth:`conformation_samples` covers them.)"""
        from fsi_cutfem.cut.cutter import FLUID
        cmap, X, nown, cells = self._conformation_maps()
        nodes = np.unique(cells[np.flatnonzero(self.ci.cell_class == FLUID)])
        nodes = nodes[nodes < nown]
        return self._to_conformation(self.w.x.array[cmap[nodes]]), X[nodes]

    def conformation_samples(self):
        """c where the fluid is: :meth:`conformation_nodal` and, on the cut cells, the points
        of the cut volume rule (c interpolated there; the log formulation exponentiates the
        interpolated psi, as the forms do). Returns (components float[m, 3], points
        float[m, 2])."""
        vals, X = self.conformation_nodal()
        cmap, _, _, cells = self._conformation_maps()
        vol = self.ci.cut.volume
        if vol.cells.size:
            nodes = cells[vol.cells]  # (nc, 3) P1 nodes of the cut cells
            ref = vol.points  # (nc, N, 2)
            lam = np.stack([1.0 - ref[..., 0] - ref[..., 1], ref[..., 0], ref[..., 1]], -1)
            cv = self.w.x.array[cmap[nodes]]  # (nc, 3 nodes, 3 components)
            pts = np.einsum("cqa,cak->cqk", lam, cv)
            geo = self.msh.geometry
            xv = geo.x[geo.dofmaps[0][vol.cells][:, :3], :2]  # affine: the vertices
            xq = np.einsum("cqa,cak->cqk", lam, xv)
            keep = vol.weights > 0
            vals = np.concatenate([vals, self._to_conformation(pts[keep])])
            X = np.concatenate([X, xq[keep]])
        return vals, X

    def viscoelastic_output(self) -> list[fem.Function]:
        """ParaView fields of the viscoelastic state (P1, updated by every call): ``c`` (2 x 2;
        exp(psi) for the log formulation), ``tr_c_minus_2`` (tr c - 2: zero at rest),
        ``polymer_stress`` G (c - I) [Pa] and ``c_min_eigenvalue``. Values at nodes inside the
        solid are the enriched field's extension, without meaning (as for u and p)."""
        if not self.viscoelastic:
            raise TypeError(f"the {self.model.name} model has no conformation tensor")
        if getattr(self, "_ve_out", None) is None:
            T = fem.functionspace(self.msh, ("Lagrange", 1, (2, 2)))
            S = fem.functionspace(self.msh, ("Lagrange", 1))
            c = self.model.conformation(ufl.split(self.w)[2:])
            I = ufl.Identity(2)
            from fsi_cutfem.forms.viscoelastic import smallest_eigenvalue
            exprs = [("c", T, c), ("tr_c_minus_2", S, ufl.tr(c) - 2.0),
                     ("polymer_stress", T, self.P["G"] * (c - I)),
                     ("c_min_eigenvalue", S, smallest_eigenvalue(c))]
            self._ve_out = []
            for name, V, e in exprs:
                f = fem.Function(V, name=name)
                self._ve_out.append((f, fem.Expression(e, V.element.interpolation_points)))
        for f, e in self._ve_out:
            f.interpolate(e)
        return [f for f, _ in self._ve_out]

    def viscoelastic_extrema(self) -> dict[str, list[float]]:
        """[min, max] over the fluid (:meth:`conformation_samples`) of c_xx, c_xy, c_yy,
        tr c - 2, the polymer stress components [Pa] and the smallest eigenvalue of c: the
        time-series columns of a viscoelastic run (collective)."""
        vals, _ = self.conformation_samples()
        G = float(self.P["G"].value)
        cols = {"c_xx": vals[:, 0], "c_xy": vals[:, 1], "c_yy": vals[:, 2],
                "tr_c_minus_2": vals[:, 0] + vals[:, 2] - 2.0,
                "tau_p_xx": G * (vals[:, 0] - 1.0), "tau_p_xy": G * vals[:, 1],
                "tau_p_yy": G * (vals[:, 2] - 1.0), "c_min_eigenvalue": min_eigenvalue_sym2(vals)}
        comm = self.msh.comm
        out = {}
        for k, v in cols.items():
            lo = comm.allreduce(float(v.min()) if v.size else np.inf, MPI.MIN)
            hi = comm.allreduce(float(v.max()) if v.size else -np.inf, MPI.MAX)
            out[k] = [lo, hi]
        return out

    def conformation_min_eigenvalue(self) -> tuple[float, np.ndarray]:
        """The smallest eigenvalue of c where the fluid is (:meth:`conformation_samples`),
        and where (collective)."""
        vals, X = self.conformation_samples()
        return smallest_eigenvalue_and_place(vals, X, self.msh.comm)

    def stabilization_flux_form(self, psi: fem.Function):
        """-j_p(p_h, psi) as a compiled functional (updated on every re-cut), or None without
        a pressure ghost penalty: the stabilisation part of the discrete mass balance tested
        with psi (see :func:`fsi_cutfem.forms.stabilization.pressure_ghost_penalty`), which
        :class:`fsi_cutfem.metrics.SectionFlux` adds to keep its fluxes exactly conservative
        when a section's ramp cells touch ghost-penalty facets."""
        if self.ghost_penalty is None or self.ghost_penalty[1] == 0:
            return None
        uh, ph = ufl.split(self.w)[:2]
        eta_s = self._facet_viscosity(self._stabilization_viscosity(uh))
        return self.ci.form(pressure_ghost_penalty(ph, psi, eta_s, self.ci.dS_gp,
                                                   self.ghost_penalty[1]))

    # ------------------------------------------------------------------------------------
    def l2_errors(self, u_exact, p_exact) -> tuple[float, float]:
        """Relative L2 errors (4.58), (4.59) over Omega_f for UFL exact solutions."""
        uh, ph = ufl.split(self.w)[:2]
        ci = self.ci
        vals = []
        for expr in (ufl.inner(uh - u_exact, uh - u_exact), ufl.inner(u_exact, u_exact),
                     (ph - p_exact) ** 2, p_exact ** 2):
            vals.append(ci.form(expr * ci.dx, follow=False).assemble_scalar())
        return float(np.sqrt(vals[0] / vals[1])), float(np.sqrt(vals[2] / vals[3]))

    def interface_force(self, solid_id: int | None = None, *,
                        assume_rest: bool = False) -> np.ndarray:
        """Force of the fluid on the solid [N per unit depth], F = -int_Gamma t ds, from the
        method's weak traction (collective).

        t = n . sigma(u, p) + 2 kappa n . (E - D) (modified GW), n . sigma_hat (original GW),
        n . sigma - gamma eta / h (u - u_fs) (Nitsche); n points out of the fluid and sigma is
        the model's stress.

        Args:
            solid_id: only the part of Gamma on the boundary segments of this solid
                (``SolidBoundary.solid_id``: give each obstacle its own id when the boundary
                is merged from several); None: all of Gamma.
            assume_rest: for a fluid inside a coupled solver (``coupled_to`` set, e.g. by
                :class:`~fsi_cutfem.solvers.MonolithicFSI`) the call raises, since the
                solid's velocity is not seen here; True computes the force as if the
                solid were at rest (or moved with the given ``u_fs``).
        """
        if self.coupled_to is not None and not assume_rest:
            raise RuntimeError(
                f"this fluid is coupled to a moving solid by {self.coupled_to}: its interface "
                "velocity is the solid's, which CutStokes.interface_force does not see (it "
                "would return the force on a body at rest, wrong by orders of magnitude on a "
                f"moving one); use {self.coupled_to}.interface_force() or .forces()")
        uh, ph, *fields = ufl.split(self.w)
        ci = self.ci
        sig = cauchy_stress(self.model, uh, ph, self.P, fields or None)
        if self.method == "nitsche":
            t = nitsche_traction(sig, uh, self._stabilization_viscosity(uh), ci.n,
                                 self.nitsche_gamma, ufl.CellDiameter(self.msh), self._ufs_pd)
        else:
            t = ufl.dot(sig, ci.n)
        if solid_id is not None:
            solid_id = self.check_solid_id(solid_id)
            t = self._body_mask(solid_id) * t
        F = np.array([ci.form(t[i] * ci.dGamma, follow=False).assemble_scalar()
                      for i in range(2)])
        if self.method in ("gw_modified", "gw_original"):
            F += self._gw_traction_correction(solid_id)
        return -F

    def forces(self) -> dict[int, np.ndarray]:
        """The force on every solid of the boundary, ``{solid_id: F}`` (see
        :meth:`interface_force`; collective)."""
        ids = np.unique(self.ci.boundary.solid_id[self.ci.boundary.wet])
        return {int(i): self.interface_force(int(i)) for i in ids}

    def check_solid_id(self, solid_id) -> int:
        """``solid_id`` as an int if the solid boundary has segments of it; else ValueError
        naming the ids it has (an unknown id would integrate over nothing: a zero force)."""
        ids = np.unique(self.ci.boundary.solid_id)
        if int(solid_id) != solid_id or int(solid_id) not in ids:
            raise ValueError(f"solid_id {solid_id!r} is not a solid of this boundary; its "
                             f"solids are {ids.tolist()}")
        return int(solid_id)

    def _body_mask(self, solid_id: int):
        """Point data: 1 at the interface points on segments of ``solid_id``, else 0."""
        key = ("_body_mask", solid_id)
        if key not in self._masks:
            def values(x, n, seg, t):
                b = self.ci.boundary
                ok = seg >= 0
                return np.where(ok, b.solid_id[np.where(ok, seg, 0)] == solid_id, False).astype(
                    float)
            self._masks[key] = self.ci.point_data((), f"solid {solid_id}", values)
        return self._masks[key]

    def _body_point_mask(self, solid_id: int) -> np.ndarray:
        """(cut cell, interface point) array: True at the points on segments of
        ``solid_id`` (the cut's own interface rule, as the GW arrays are laid out)."""
        seg = self.ci.cut.interface.segment
        ok = seg >= 0
        return np.where(ok, self.ci.boundary.solid_id[np.where(ok, seg, 0)] == solid_id, False)

    def _gw_traction_correction(self, solid_id: int | None = None) -> np.ndarray:
        """int_Gamma 2 kappa n . (E - D) ds (both GW variants: for kappa = eta they coincide),
        over the points of ``solid_id`` only if given."""
        cells = self.ci.cut.volume.cells
        gw = self._gw()
        vd = velocity_cell_dofs(self.W, cells).reshape(cells.size, 12)
        u_loc = self.w.x.array[vd]
        kappa = (self.gw_kappa(gw, u_loc)[0] if self.method == "gw_modified"
                 else np.full(cells.size, self.eta))
        Hu = np.einsum("cei,ci->ce", gw.H, u_loc) - gw.h_of(self._ufs_at_interface())
        e = gw.e_minus_d(Hu).reshape(cells.size, gw.nb, 3)  # (k, s)
        w = gw._wi
        if solid_id is not None:
            w = w * self._body_point_mask(solid_id)
        # n . (E - D) at the interface points: sum_k,s e_ks lambda_k (S_s n)
        val = np.einsum("c,cks,cqk,cqsj,cq->j", kappa, e, gw._li, gw._Sn, w)
        return self.msh.comm.allreduce(2.0 * val, MPI.SUM)
