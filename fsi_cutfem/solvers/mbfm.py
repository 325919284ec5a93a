"""Moving body-fitted mesh (MBFM) ALE solver, thesis section 4.3.1, on any conforming geometry.

The body-fitted reference users compare the cut-cell solver with. Its geometry is a
:class:`~fsi_cutfem.geometry.conforming.ConformingMesh`: a box with rigid obstacles (holes)
and flexible solids clamped to the walls or to obstacles
(:func:`~fsi_cutfem.geometry.conforming.conforming_mesh`), or the beam channel of thesis
section 4.5.2 (:func:`thesis_mesh`). Supported for **small deformations** (the mesh is moved
by a stiffened harmonic extension of the solid displacement; large motion tangles it, which is
detected and reported).

All equations are written on the reference (initial) mesh with coordinates X; the current
configuration is x = X + d. Strong form (inertialess Stokes fluid, quasi-static incompressible
Mooney-Rivlin / neo-Hookean solids):

- fluid, current configuration (eqs. 4.45-4.46 with rho = 0, eq. 2.5):
  ``-div sigma_f = f_f``, ``div u = 0``, ``sigma_f = 2 eta D(u) - p_f I`` or the fluid model's
  stress (:mod:`fsi_cutfem.forms.rheology`: ``2 eta(gamma_dot) D - p_f I`` for Carreau);
- solid i, total Lagrangian (eqs. 4.47-4.48, eq. 2.10):
  ``-Div P(F, p_s) = f_s,i``, ``det F = 1``, F = I + Grad d;
- mesh motion (eq. 4.49): ``div(kappa Grad d) = 0`` in Omega_f (kappa = 1 is the harmonic
  extension; see ``mesh_stiffening``), d = d_solid on Gamma_fs, d = 0 on the box sides and on
  every rigid obstacle (they do not move); F_m = I + Grad d, J_m = det F_m;
- interface (eqs. 2.11-2.12): ``u = (d - d_n) / dt`` (backward Euler, appendix A.1) and
  ``n_f . sigma_f + n_s . sigma_s = 0``; clamp: d = 0, u = 0;
- boundary conditions per box side or obstacle (the ``bcs`` argument): :class:`NoSlip`
  (u = 0, the default of an obstacle), :class:`Velocity` (u = g, e.g.
  :func:`parabolic_inflow`), :class:`Traction` (sigma n = t), :class:`Pressure`
  (sigma n = -p n), :class:`Free` (sigma n = 0, the default of a box side, as in the cut
  solvers' :class:`~fsi_cutfem.fluid.boundary.FluidBoundaryConditions`, also accepted). The
  box sides and obstacles do not move, so the reference and current boundaries coincide
  there.

Discretisation with solids: one mixed space on the whole mesh, ``d`` (P2 vector: solid
displacement in Omega_s, mesh displacement in Omega_f, continuous), ``u`` (P2 vector: fluid
velocity in Omega_f, solid velocity d_dot in Omega_s), ``p_f`` (P1, active on dofs touching
fluid cells), ``p_s`` (P1, active on dofs touching solid cells); the two pressures are
independent, so the pressure is discontinuous across Gamma_fs. Residual rows (test functions
w, v, q_f, q_s):

- ``v``-rows: fluid momentum mapped to the reference mesh (ALE form of eq. 4.45)
  ``(J_m sigma_f F_m^-T, Grad v)_Omega_f - (J_m f_f, v)_Omega_f + (p n - t, v)_natural`` with
  ``sigma_f`` the model's stress of the current velocity gradient ``L = Grad u F_m^-1``, plus
  the solid momentum ``(P(F, p_s), Grad v)_Omega_s - (f_s, v)_Omega_s`` (eq. 4.43 / 4.47). On
  interface nodes the two add up: the same test function tests both, which is the weak form of
  the traction condition 2.12 (no interface integral is needed, and none is approximated).
- ``q_f``-rows: ``-(q_f, J_m tr(Grad u F_m^-1))_Omega_f`` (eq. 4.46), scaled by eta / T
  (eta the model's zero-shear viscosity, T :attr:`ConformingMesh.length_scale`: the smallest
  solid thickness).
- ``q_s``-rows: ``-(q_s, det F - 1)_Omega_s,i`` (eq. 4.44/4.48), scaled by G_i / T_i.
- ``w``-rows: in Omega_s,i the kinematic relation ``(d - d_n - dt u, w)`` scaled by
  G_i / T_i^2 (an L2 projection between identical P2 spaces on the solid cells, hence
  ``u = (d - d_n) / dt`` holds *at every solid node*, including the interface nodes: eq. 2.11
  strongly); in Omega_f the mesh equation ``max G_i (kappa Grad d, Grad w)_Omega_f``
  (eq. 4.49) -- *masked off the interface rows*, so the mesh equation never competes with the
  solid on Gamma_fs (its interface values are the Dirichlet data of eq. 4.49).

The row scalings give every row the units of the momentum rows (N m^-1 per unit depth) and do
not change the solution; they make the Newton stopping test meaningful. The mesh velocity
does not appear (inertialess Stokes, thesis note after eq. 4.50).

Without solids (only rigid obstacles) no solid or mesh-motion unknowns are built: the space is
(u, p) (P2/P1) on the fixed body-fitted mesh and the residual is the Stokes form (eq. 4.19
with the model's stress) ``(sigma(u, p), grad v) - (f_f, v) - (eta / T) (q, div u) + (p n -
t, v)_natural``; a Newtonian fluid takes one Newton iteration (a linear solve).

Viscoelastic fluids (Oldroyd-B, Giesekus of :mod:`fsi_cutfem.forms.viscoelastic`; rigid
obstacles only, the viscoelastic FSI is a later issue): the space is (u, p, G, c) = P2 / P1 /
P1 / P1 (the model's ``field_elements``: the DEVSS-G velocity gradient and the conformation
unknown, c or psi = log c), the stress is the model's ``2 eta_s D - p I + G (c - I)`` and the
residual adds the model's ``extra_residual`` over the fluid (DEVSS-G momentum term, gradient
projection, conformation equation with SUPG, the weak inflow condition c = I on the box sides
where u . n < 0). History: the previous state's conformation unknown (two states for BDF2), the
SUPG direction the previous state's velocity, the SUPG cell size h the largest vertex distance
of a cell (``ufl.CellDiameter`` on affine meshes; on curved ones, where FFCx cannot evaluate
it, the same distance as a DG0 field). :meth:`MBFMSolver.step` advances the model's
time scheme by dt; a model with ``time_scheme="steady"`` is solved by :meth:`MBFMSolver.solve`
(the SUPG direction is then brought to the solution's own velocity by a few re-solves, so the
result does not depend on the state the solve starts from). After every solve the smallest
eigenvalue of c over the nodes must be positive
(:class:`~fsi_cutfem.fluid.models.ConformationError` otherwise). The start state is c = I
(psi = 0).

Dirichlet data are written into the state at each time level; Newton corrections vanish
there (identity rows). Without any natural boundary the pressure is fixed at one node (the
``pressure_point``, default the box's lower-left corner, value 0).

Solution: monolithic Newton (Jacobian = ``ufl.derivative`` of the residual, plus the same row
mask), LU by MUMPS; with solids every iterate is checked for inverted cells (min J_m > 0 over
the P2 nodes of every cell).

Functionals: :meth:`MBFMSolver.forces` (the force of the fluid on every body, by default from
the variational *reaction* of the fluid momentum residual, see there), :meth:`interface_fields`
(fields along any body's boundary), :meth:`tip_displacement` (each solid), :meth:`fluxes`.

Units: SI (m, s, Pa, Pa s); forces per unit depth (N m^-1).
"""

from __future__ import annotations

import inspect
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
import dolfinx.mesh
from fsi_cutfem.fluid.models import (ConformationError, as_model, check_positive_definite,
                                     exp_sym2_values, model_constants,
                                     smallest_eigenvalue_and_place)
from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry.conforming import FLUID, ConformingMesh, channel_with_beam

__all__ = ["MBFMSolver", "MBFMStepReport", "MBFMNewtonError", "MeshInversionError",
           "thesis_mesh", "NoSlip", "Velocity", "Traction", "Pressure", "Free",
           "parabolic_inflow"]

log = logging.getLogger(__name__)


class MBFMNewtonError(RuntimeError):
    """Newton of the MBFM solver diverged or did not converge in ``max_iterations``."""


class MeshInversionError(RuntimeError):
    """A cell of the moved mesh (fluid) or of the solid has J <= 0."""


# --------------------------------------------------------------------- boundary conditions
@dataclass(frozen=True)
class NoSlip:
    """u = 0 on a fixed wall (the default on every obstacle)."""


@dataclass(frozen=True)
class Velocity:
    """u = value (m/s) on a fixed boundary.

    ``value``: a constant 2-vector, or a callable ``g(x)`` or ``g(x, t)`` of the points
    ``x`` (float[3, n], m; dolfinx's interpolation convention) and the time t (s) returning
    float[2, n] (e.g. :func:`parabolic_inflow`). Evaluated at every time level.
    """

    value: object


@dataclass(frozen=True)
class Traction:
    """sigma n = value (Pa) on a fixed boundary (n its outward normal): a constant 2-vector,
    ``g(x)`` or ``g(x, t)`` returning float[2, n]."""

    value: object


@dataclass(frozen=True)
class Pressure:
    """sigma n = -p n (Pa) on a fixed boundary: a number, ``p(x)`` or ``p(x, t)`` returning
    float[n] (or a number)."""

    value: object


@dataclass(frozen=True)
class Free:
    """Stress free, sigma n = 0 (the natural condition; an outflow; the default on every box
    side)."""


_ALIASES = {"noslip": NoSlip(), "no-slip": NoSlip(), "no_slip": NoSlip(), "wall": NoSlip(),
            "free": Free(), "stress-free": Free(), "outflow": Free()}
_BC_TYPES = (NoSlip, Velocity, Traction, Pressure, Free)


def parabolic_inflow(u_max: float, y0: float, y1: float, ramp: float | None = None):
    """Parabolic channel profile u = (4 u_max (y - y0)(y1 - y) / (y1 - y0)^2, 0), for
    :class:`Velocity`.

    Args:
        u_max: centre-line velocity (m/s).
        y0, y1: the walls (m), y0 < y1.
        ramp: if given (s, > 0), the profile is multiplied by (1 - cos(pi t / ramp)) / 2 for
            t < ramp (a smooth start from rest), 1 after.

    Returns:
        g(x) (no ramp) or g(x, t), returning float[2, n].
    """
    if not (math.isfinite(u_max) and math.isfinite(y0) and math.isfinite(y1) and y1 > y0):
        raise ValueError(f"parabolic_inflow needs finite u_max and y0 < y1, got {u_max}, {y0}, "
                         f"{y1}")
    if ramp is not None and not (math.isfinite(ramp) and ramp > 0):
        raise ValueError(f"ramp must be > 0 (s) or None, got {ramp!r}")

    def shape(x):
        y = x[1]
        return np.vstack([4.0 * u_max * (y - y0) * (y1 - y) / (y1 - y0) ** 2, 0.0 * y])

    if ramp is None:
        return shape

    def g(x, t):
        f = 0.5 * (1.0 - math.cos(math.pi * t / ramp)) if t < ramp else 1.0
        return f * shape(x)

    return g


def _arity(f) -> int:
    """Number of positional parameters of a callable (1: g(x), 2: g(x, t))."""
    try:
        ps = [p for p in inspect.signature(f).parameters.values()
              if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
              and p.default is p.empty]
    except (TypeError, ValueError):
        return 1
    return len(ps)


class _Data:
    """A boundary datum as a dolfinx object: a Constant (constant value) or a Function
    interpolated from g(x) (once) or g(x, t) (at every time level)."""

    def __init__(self, msh, value, shape: tuple, space, what: str):
        self.what, self.shape = what, shape
        self.g = None
        if callable(value):
            n = _arity(value)
            if n not in (1, 2):
                raise ValueError(f"{what}: a callable must take (x) or (x, t), it takes {n} "
                                 f"arguments")
            self.g, self.timed = value, n == 2
            self.obj = fem.Function(space)
            self.update(0.0, force=True)
        else:
            self.obj = fem.Constant(msh, PETSc.ScalarType(0.0) if shape == () else
                                    np.zeros(shape, dtype=PETSc.ScalarType))
            self.obj.value = self._check(value)
            self.timed = False

    def _check(self, v, n=None):
        a = np.asarray(v, dtype=float)
        want = self.shape if n is None else (self.shape + (n,) if self.shape else (n,))
        try:
            a = np.broadcast_to(a, want)
        except ValueError:
            raise ValueError(f"{self.what}: value of shape {a.shape}, expected {want}") from None
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{self.what}: the value is not finite")
        return a

    def update(self, t: float, force: bool = False) -> None:
        if self.g is None or not (self.timed or force):
            return
        g = self.g
        call = (lambda x: g(x, t)) if self.timed else g
        self.obj.interpolate(lambda x: self._check(call(x), x.shape[1]))
        self.obj.x.scatter_forward()


class _Force:
    """A spatially uniform body force (N m^-3) as a vector Constant: a constant 2-vector, a
    callable f(t), a :class:`~fsi_cutfem.actuation.ForceProgram` or its dict spec."""

    def __init__(self, msh, spec, what: str):
        from fsi_cutfem.actuation import ForceProgram, force_program
        self.what = what
        if isinstance(spec, (dict, ForceProgram)):
            prog = force_program(spec)
            if prog.geometry is not None:
                raise ValueError(f"{what}: electrostatic force programs are not supported by "
                                 f"the MBFM solver (uniform programs only)")
            self.f = prog.uniform
        elif callable(spec):
            self.f = spec
        else:
            v = self._check(spec)
            self.f = lambda t: v
        self.obj = fem.Constant(msh, np.zeros(2, dtype=PETSc.ScalarType))
        self.update(0.0)

    def _check(self, v):
        a = np.asarray(v, dtype=float)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{self.what}: a body force is a finite 2-vector (N m^-3), got "
                             f"{v!r}")
        return a

    def update(self, t: float) -> None:
        self.obj.value = self._check(self.f(t))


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
        min_eigenvalue: a viscoelastic fluid: the smallest eigenvalue of the conformation
            tensor c over the nodes after the step (None otherwise).
        supg_updates: a steady viscoelastic solve: the re-solves with the SUPG direction set
            to the last solution's velocity (``iterations`` counts the Newton iterations of
            all of them; ``residuals`` and ``corrections`` are the last solve's).
        supg_change: ... and ``max|u - u_supg| / max|u|`` of the last solve (u_supg: its SUPG
            direction).
    """

    t: float = 0.0
    iterations: int = 0
    residuals: list = field(default_factory=list)
    corrections: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    min_J_fluid: float = 1.0
    min_J_solid: float = 1.0
    seconds: float = 0.0
    min_eigenvalue: float | None = None
    supg_updates: int = 0
    supg_change: float | None = None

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


def _per_solid(value, solids: list, what: str, check) -> dict:
    """A per-solid parameter: one value for all, or a dict name -> value (all solids)."""
    names = [b.name for b in solids]
    if isinstance(value, dict):
        bad = sorted(set(value) - set(names))
        if bad:
            raise ValueError(f"{what}: unknown solids {bad}; known: {names}")
        miss = sorted(set(names) - set(value))
        if miss:
            raise ValueError(f"{what}: no value for the solids {miss}")
        return {n: check(value[n], f"{what}[{n!r}]") for n in names}
    return {n: check(value, what) for n in names}


class MBFMSolver:
    """Monolithic ALE (moving body-fitted mesh) FSI solver: Stokes fluid, rigid obstacles,
    incompressible hyperelastic solids on one conforming mesh (formulation: module docstring).

    Example (the thesis beam, pressure driven)::

        solver = MBFMSolver(thesis_mesh(1.0))
        solver.run(10)                       # ten backward-Euler steps of 1e-4 s
        dx, dy = solver.tip_displacement()
        f = solver.interface_fields()        # arrays along Gamma_fs

    Example (a cylinder and a flap in a channel, parabolic inflow)::

        geo = conforming_mesh(((0, 0), (L, H)), obstacles=[Circle(c, R, name="cylinder")],
                              solids=[Cilium(l, T, base=(x_f, 0), name="flap")])
        solver = MBFMSolver(geo, fluid=1e-3, G_s=1e5,
                            bcs={"left": Velocity(parabolic_inflow(U, 0, H)),
                                 "right": Free(), "bottom": NoSlip(), "top": NoSlip()})
        solver.run(5)
        solver.forces()                      # {"cylinder": [Fx, Fy], "flap": [Fx, Fy]}

    Args:
        geometry: the conforming mesh (:func:`~fsi_cutfem.geometry.conforming.conforming_mesh`,
            :func:`thesis_mesh` or ``channel_with_beam``).
        fluid: the fluid model (:class:`~fsi_cutfem.forms.rheology.FluidModel`) or a Newtonian
            viscosity (Pa s, > 0); default water, 1e-3 Pa s.
        G_s: neo-Hookean shear modulus G_sI of the solids (Pa, > 0): one value, or a dict
            solid name -> value.
        G_II: Mooney-Rivlin modulus G_sII (Pa, >= 0; 0 = neo-Hookean), one value or a dict.
        bcs: boundary conditions by name (``geometry.tags``: ``"left"``, ``"right"``,
            ``"bottom"``, ``"top"``, obstacle names; or their integer tags):
            :class:`NoSlip`, :class:`Velocity`, :class:`Traction`, :class:`Pressure`,
            :class:`Free` or the strings ``"noslip"``, ``"free"``; or the cut solvers'
            :class:`~fsi_cutfem.fluid.boundary.FluidBoundaryConditions` of
            ``geometry.facet_tags``. As there, an unlisted box side is stress-free (sigma n =
            0); an unlisted obstacle is a no-slip wall. A solid's wet boundary is the FSI
            interface and its clamp is fixed: they take no condition. Where a velocity
            boundary meets a no-slip one, no-slip wins at the shared nodes. Default (None):
            the pressure-driven channel of thesis 4.5.2, ``Pressure(p_right +
            pressure_drop)`` left, ``Pressure(p_right)`` right, no-slip bottom and top.
        pressure_drop: p_1 - p_2 (Pa) of the default ``bcs`` (default 10); only without bcs.
        p_right: outlet pressure p_2 (Pa) of the default ``bcs``.
        fluid_force: body force on the fluid f_f (N m^-3, uniform): a 2-vector, a callable
            f(t), a :class:`~fsi_cutfem.actuation.ForceProgram` or its dict spec.
        solid_force: body force on the solids f_s (N m^-3, per reference volume), the same
            forms; one for all solids or a dict solid name -> force.
        pressure_point: ((x, y), value): fix the fluid pressure at the node nearest (x, y) to
            value (Pa). Default: only when no boundary is natural, at the box's lower-left
            corner, value 0.
        dt: time step (s, > 0).
        quadrature_degree: quadrature degree of all volume integrals.
        rtol, atol: Newton stops when ||R|| <= max(rtol ||R_0||, atol) (l2, N m^-1);
            default atol = 1e-11 ||R_load|| (the residual of the load at rest), above the
            round-off floor.
        stol: ... or when every field's Newton correction is below stol times that field's
            max-norm (then the corrected state is accepted and its residual recorded).
        max_iterations: Newton iterations per step.
        line_search: backtracking on the residual norm after the first Newton update (the
            first is taken whole: from rest it is the Newtonian solution with eta_0). Default:
            on for a nonlinear fluid without solids, off otherwise (with solids the first
            iterates of a step may raise the residual before they converge quadratically).
        mesh_stiffening: exponent chi of the mesh diffusivity kappa = (A_min / A_K)^chi of the
            mesh equation div(kappa Grad d) = 0 (A_K: reference cell area). 0 is the harmonic
            extension of eq. 4.49; the default 1 stiffens the small cells near the solids so
            they move almost rigidly, which keeps the mesh valid for tip deflections of several
            beam thicknesses (the harmonic extension of a thin beam's motion has a sqrt(r)
            boundary layer at the tip that inverts the tip cells at ~3 T_c deflection).
        supg_tol, max_supg_updates: a steady viscoelastic solve (module docstring) re-solves
            with the SUPG direction set to the solution's velocity until
            ``max|u - u_supg| <= supg_tol max|u|``, at most max_supg_updates times.

    A viscoelastic ``fluid`` (:class:`~fsi_cutfem.forms.viscoelastic.OldroydB`,
    :class:`~fsi_cutfem.forms.viscoelastic.Giesekus`) needs a geometry without solids. Its
    parameters are the Constants ``solver.P`` (``"eta_s"``, ``"G"``, ``"lambda"``, ``"alpha"``,
    ``"devss"``); a continuation may change them in place between solves (``"devss"`` is the
    DEVSS-G parameter, eta_p of the model as built: keep G lambda fixed or set it too).
    """

    def __init__(self, geometry: ConformingMesh, *, fluid=1e-3, G_s=1e6, G_II=0.0,
                 bcs: dict | None = None, pressure_drop: float | None = None,
                 p_right: float = 0.0, fluid_force=None, solid_force=None,
                 pressure_point=None, dt: float = 1e-4, quadrature_degree: int = 4,
                 rtol: float = 1e-10, atol: float | None = None, stol: float = 1e-10,
                 max_iterations: int = 15, mesh_stiffening: float = 1.0,
                 line_search: bool | None = None, supg_tol: float = 1e-8,
                 max_supg_updates: int = 10):
        if not isinstance(geometry, ConformingMesh):
            raise TypeError(f"geometry must be a ConformingMesh (conforming_mesh, thesis_mesh),"
                            f" got {type(geometry).__name__}")
        self.model = as_model(fluid)
        #: a viscoelastic model: extra fields (G, c) and their history (module docstring)
        self.viscoelastic = bool(getattr(self.model, "viscoelastic", False))
        if self.viscoelastic and geometry.solids:
            raise ValueError(
                f"MBFM: a viscoelastic fluid ({self.model.name}) with flexible solids "
                f"({[b.name for b in geometry.solids]}) is not supported yet: the viscoelastic "
                "FSI on the moving mesh is a later issue (21); the body-fitted viscoelastic "
                "solver takes rigid obstacles only")
        if not (math.isfinite(supg_tol) and supg_tol > 0):
            raise ValueError(f"supg_tol must be > 0 and finite, got {supg_tol!r}")
        if isinstance(max_supg_updates, bool) or not (isinstance(max_supg_updates, int)
                                                      and max_supg_updates >= 0):
            raise ValueError(f"max_supg_updates must be an integer >= 0, got "
                             f"{max_supg_updates!r}")
        self.supg_tol, self.max_supg_updates = float(supg_tol), int(max_supg_updates)
        eta = self.model.zero_shear_viscosity
        for k, v in dict(dt=dt, rtol=rtol).items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be > 0 and finite, got {v!r}")
        if not (math.isfinite(mesh_stiffening) and 0.0 <= mesh_stiffening <= 3.0):
            raise ValueError(f"mesh_stiffening must be in [0, 3] (0 = harmonic), got "
                             f"{mesh_stiffening!r}")
        t_setup = time.perf_counter()
        self.geometry = geometry
        self.mesh = m = geometry.mesh
        self.comm = m.comm
        self.params = dict(geometry.params)
        self.solids = geometry.solids
        self.has_solids = bool(self.solids)
        self.eta, self.dt = float(eta), float(dt)
        self.rtol, self.stol, self.max_iterations = float(rtol), float(stol), int(max_iterations)
        self.line_search = (bool(line_search) if line_search is not None
                            else (not self.model.linear and not geometry.solids))
        self.t = 0.0
        self.n_steps = 0
        self.reports: list[MBFMStepReport] = []
        self.timings = dict(assemble=0.0, factor=0.0, solve=0.0, check=0.0)
        tdim, fdim = 2, 1
        T = geometry.length_scale

        # --- solid parameters --------------------------------------------------------------
        def positive(v, what):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and v > 0):
                raise ValueError(f"{what} must be > 0 and finite (Pa), got {v!r}")
            return float(v)

        def nonneg(v, what):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and v >= 0):
                raise ValueError(f"{what} must be >= 0 and finite (Pa), got {v!r}")
            return float(v)

        self.G_by_solid = _per_solid(G_s, self.solids, "G_s", positive)
        self.G_II_by_solid = _per_solid(G_II, self.solids, "G_II", nonneg)
        self.G_s = max(self.G_by_solid.values()) if self.has_solids else None

        # --- boundary conditions ------------------------------------------------------------
        self.pressure_drop, self.p_right = None, float(p_right)
        if bcs is None:
            pressure_drop = 10.0 if pressure_drop is None else pressure_drop
            for k, v in dict(pressure_drop=pressure_drop, p_right=p_right).items():
                if not math.isfinite(v):
                    raise ValueError(f"{k} must be finite, got {v!r}")
            self.pressure_drop = float(pressure_drop)
            bcs = {"left": Pressure(self.p_right + self.pressure_drop),
                   "right": Pressure(self.p_right), "bottom": NoSlip(), "top": NoSlip()}
        elif pressure_drop is not None:
            raise ValueError("pressure_drop/p_right set the default bcs; with bcs give the "
                             "Pressure conditions there")
        self.bc_specs = self._resolve_bcs(bcs)

        # --- spaces ------------------------------------------------------------------------------
        cell = m.basix_cell()
        gdeg = m.geometry.cmaps[0].degree
        P2 = basix.ufl.element("Lagrange", cell, 2, shape=(2,))
        P1 = basix.ufl.element("Lagrange", cell, 1)
        if self.has_solids:
            self.W = W = fem.functionspace(m, basix.ufl.mixed_element([P2, P2, P1, P1]))
            self._fields = ("d", "u", "p_f", "p_s")
        elif self.viscoelastic:  # (u, p, G, c): P2 / P1 / P1 / P1
            els = [P2, P1] + list(self.model.field_elements(cell.name))
            self.W = W = fem.functionspace(m, basix.ufl.mixed_element(els))
            self._fields = ("u", "p_f", "G", "c")
        else:
            self.W = W = fem.functionspace(m, basix.ufl.mixed_element([P2, P1]))
            self._fields = ("u", "p_f")
        self._sub = {k: i for i, k in enumerate(self._fields)}
        # collapse() maps (one array per cell type: one here) from the collapsed to W's dofs
        self.sub_maps = [np.asarray(W.sub(i).collapse()[1], dtype=np.int32).ravel()
                         for i in range(len(self._fields))]
        self._map = dict(zip(self._fields, self.sub_maps))
        self.V = W.sub(self._sub["u"]).collapse()[0]
        self.Q = W.sub(self._sub["p_f"]).collapse()[0]
        self.w = fem.Function(W, name="state")
        self.w_n = fem.Function(W, name="state_n")
        parts = ufl.split(self.w)
        tests = ufl.TestFunctions(W)
        if self.has_solids:
            d, u, pf, ps = parts
            d_n = ufl.split(self.w_n)[0]
            wd, v, qf, qs = tests
        else:
            u, pf, *ve_fields = parts
            v, qf, *ve_tests = tests
            d = ps = d_n = wd = qs = None
        #: the viscoelastic model's fields (G, c or psi) as UFL (None otherwise)
        self._ve_fields = ve_fields if self.viscoelastic else None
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
        self.dx_f = dx(FLUID)
        self._dx_solid = {b.name: dx(b.cell_tag) for b in self.solids}
        self.ds = ufl.Measure("ds", domain=m, subdomain_data=geometry.facet_tags)
        self.dS = ufl.Measure("dS", domain=m, subdomain_data=geometry.facet_tags)
        N = ufl.FacetNormal(m)
        self._N = N

        # --- constants and data ---------------------------------------------------------------
        c = lambda val: fem.Constant(m, PETSc.ScalarType(val))  # noqa: E731
        self.P = model_constants(m, self.model)
        self.c_dt = c(dt)
        c_q = c(eta / T)
        Vd = self.V                                                  # vector boundary data
        Qd = fem.functionspace(m, ("Lagrange", max(2, gdeg)))        # scalar boundary data
        self._data: list = []
        for name, spec in self.bc_specs.items():
            if isinstance(spec, (Velocity, Traction)):
                spec_data = _Data(m, spec.value, (2,), Vd, f"bcs[{name!r}]")
            elif isinstance(spec, Pressure):
                spec_data = _Data(m, spec.value, (), Qd, f"bcs[{name!r}]")
            else:
                continue
            self._data.append((name, spec, spec_data))
        self._fluid_force = (None if fluid_force is None
                             else _Force(m, fluid_force, "fluid_force"))
        if solid_force is not None and not self.has_solids:
            raise ValueError("solid_force: the geometry has no solids")
        sforce = {}
        if isinstance(solid_force, dict) and "type" not in solid_force:  # per solid
            names = [b.name for b in self.solids]
            bad = sorted(set(solid_force) - set(names))
            if bad:
                raise ValueError(f"solid_force: unknown solids {bad}; known: {names}")
            sforce = {n: _Force(m, v, f"solid_force[{n!r}]") for n, v in solid_force.items()
                      if v is not None}
        elif solid_force is not None:  # one force (or force program) for every solid
            sforce = {b.name: _Force(m, solid_force, "solid_force") for b in self.solids}
        self._solid_forces = sforce

        # --- kinematics of the ALE map and the fluid residual -----------------------------------
        I2 = ufl.Identity(2)
        if self.has_solids:
            Fm = I2 + ufl.grad(d)
            Jm = ufl.det(Fm)
            Fm_inv = ufl.inv(Fm)
            Lu = ufl.grad(u) * Fm_inv                    # current velocity gradient
        else:
            Fm, Jm, Fm_inv, Lu = I2, 1.0, I2, ufl.grad(u)
        if self.viscoelastic:                            # eq. 6.3
            sigma_f = self.model.stress(Lu, pf, self.P, self._ve_fields)
        else:
            sigma_f = self.model.stress(Lu, pf, self.P)  # eq. 2.5 / 2.6
        self._Fm, self._Jm, self._Lu, self._sigma_f = Fm, Jm, Lu, sigma_f

        R_fluid = (self._fluid_momentum(v)
                   - c_q * qf * (Jm * ufl.tr(Lu) if self.has_solids else ufl.div(u))
                   * self.dx_f)
        if self.viscoelastic:
            ctx = self._viscoelastic_context(md)
            R_fluid = R_fluid + self.model.extra_residual(u, self._ve_fields, v, ve_tests,
                                                          self.P, self.dx_f, ctx)
        # --- solid and mesh residuals -----------------------------------------------------------
        dw = ufl.TrialFunction(W)
        if self.has_solids:
            self.c_G = {n: c(g) for n, g in self.G_by_solid.items()}
            R_solid = R_kin = 0
            for b in self.solids:
                n, dxs, Ti = b.name, self._dx_solid[b.name], b.thickness
                gI, gII = self.G_by_solid[n], self.G_II_by_solid[n]
                R_solid = (R_solid
                           + sf.elastic_residual(d, ps, v, self.c_G[n],
                                                 0.0 if gII == 0.0 else c(gII), dxs)
                           + c(gI / Ti) * sf.incompressibility_residual(d, qs, dxs))
                if n in sforce:
                    R_solid = R_solid + sf.body_force_residual(sforce[n].obj, v, dxs)
                R_kin = R_kin + c(gI / Ti**2) * ufl.inner(d - d_n - self.c_dt * u, wd) * dxs
            # mesh diffusivity kappa_K = (A_min / A_K)^chi on the reference cells (chi = 0: the
            # harmonic extension of eq. 4.49; chi > 0: Jacobian-based stiffening, small cells
            # near the solids move almost rigidly)
            self.mesh_stiffening = float(mesh_stiffening)
            self.kappa_m = fem.Function(DG0, name="mesh_diffusivity")
            self.kappa_m.x.array[:] = 1.0
            if self.mesh_stiffening > 0:
                a = self._cell_areas(DG0)
                amin = self.comm.allreduce(float(np.min(a[self._is_fluid_cell], initial=np.inf)),
                                           MPI.MIN)
                self.kappa_m.x.array[:] = np.minimum((amin / a) ** self.mesh_stiffening, 1.0)
            R_mesh = c(self.G_s) * self.kappa_m * ufl.inner(ufl.grad(d), ufl.grad(wd)) * self.dx_f
            R_main = R_fluid + R_solid + R_kin
            self._R_mesh = fem.form(R_mesh)
            self._J_mesh = fem.form(ufl.derivative(R_mesh, self.w, dw))
        else:
            self.mesh_stiffening = 0.0
            R_main = R_fluid
        self._R_main = fem.form(R_main)
        self._J_main = fem.form(ufl.derivative(R_main, self.w, dw))
        # the fluid's reaction on a test velocity phi (forces by the reaction method)
        self._phi = fem.Function(self.V, name="reaction_test")
        R_react = self._fluid_momentum(self._phi)
        if self.viscoelastic:  # + the DEVSS-G term, the extra residual's part in the v-rows
            from fsi_cutfem.forms.viscoelastic import devss_momentum
            R_react = R_react + devss_momentum(u, self._ve_fields[0], self._phi,
                                               self.P["devss"], self.dx_f)
        self._R_react = fem.form(R_react)

        # --- dof classes (marker sums over ranks: robust to ghost layers) ---------------------
        dm = W.dofmap.list
        mark = fem.Function(W)
        ncl = dm.shape[0]
        if self.has_solids:
            mark.x.array[:] = 0.0
            mark.x.array[dm[self._is_fluid_cell[:ncl]].ravel()] = 1.0
            touch_f = _scatter_marker(mark) > 0.5
            mark.x.array[:] = 0.0
            mark.x.array[dm[~self._is_fluid_cell[:ncl]].ravel()] = 1.0
            touch_s = _scatter_marker(mark) > 0.5
            sd, spf, sps = self._map["d"], self._map["p_f"], self._map["p_s"]
            self.interface_d_dofs = sd[touch_f[sd] & touch_s[sd]]
            inactive_pf = spf[~touch_f[spf]]
            inactive_ps = sps[~touch_s[sps]]
        else:
            self.interface_d_dofs = np.zeros(0, dtype=np.int32)
            inactive_pf = inactive_ps = np.zeros(0, dtype=np.int32)
        self._setup_dirichlet(pressure_point, inactive_pf, inactive_ps)
        self.n_inactive = tuple(self.comm.allreduce(len(a[a < W.dofmap.index_map.size_local]),
                                                    MPI.SUM) for a in (inactive_pf, inactive_ps))
        # row mask of the mesh equation: 0 on the interface d-rows
        if self.has_solids:
            self._mask = fem.Function(W)
            self._mask.x.array[:] = 1.0
            self._mask.x.array[self.interface_d_dofs] = 0.0
            self._mask_vec = self._mask.x.petsc_vec
        self._setup_reaction_weights()

        # --- linear algebra -------------------------------------------------------------------
        self._A = fpetsc.create_matrix(self._J_main)
        self._b = fpetsc.create_vector(W)
        self._dx = fpetsc.create_vector(W)
        if self.has_solids:
            self._B = fpetsc.create_matrix(self._J_mesh)  # pattern: a subset of A's
            self._bm = fpetsc.create_vector(W)
        self._ksp = PETSc.KSP().create(self.comm)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")

        # --- validity check of cells: J at the P2 nodes -------------------------------------
        own = np.arange(ncell_own, dtype=np.int32)
        self._cells_f = own[self._is_fluid_cell[:ncell_own]]
        self._cells_s = own[~self._is_fluid_cell[:ncell_own]]
        if self.has_solids:
            pts = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0]], dtype=float)
            self._J_expr = fem.Expression(Jm, pts)

        # --- load scale for atol --------------------------------------------------------------
        self._apply_dirichlet()
        self._assemble_residual()
        r_load = self._b.norm()
        self.r_load = r_load
        self.atol = (1e-11 * r_load if r_load > 0 else 1e-30) if atol is None else float(atol)
        self.setup_seconds = time.perf_counter() - t_setup
        self._writer = None

    # ------------------------------------------------------------------------------------------
    def _resolve_bcs(self, bcs) -> dict:
        """Validated conditions of every fluid boundary, by name, in the order given: the box
        sides (default stress-free, as :class:`~fsi_cutfem.fluid.boundary.FluidBoundaryConditions`
        of the cut solvers) and the obstacles (default no-slip), the defaults after."""
        from fsi_cutfem.fluid.boundary import FluidBoundaryConditions
        geo = self.geometry
        if isinstance(bcs, FluidBoundaryConditions):  # the cut solvers' object, by tag
            if bcs.periodic:
                raise ValueError("periodic_x: the body-fitted solver has no periodic "
                                 "constraint")
            spec = {}
            if bcs.dirichlet is not None:
                spec.update({t: Velocity(g) for t, g in bcs.dirichlet[1].items()})
            if bcs.pressure_bcs is not None:
                spec.update({t: Pressure(p) for t, p in bcs.pressure_bcs[1].items()})
            bcs = spec
        if not isinstance(bcs, dict):
            raise TypeError(f"bcs must be a dict name -> condition or FluidBoundaryConditions, "
                            f"got {type(bcs).__name__}")
        sides = ["left", "right", "bottom", "top"]
        open_names = sides + [b.name for b in geo.obstacles]
        by_tag = {t: n for n, t in geo.tags.items()}
        out = {}
        for name, spec in bcs.items():
            if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
                if int(name) not in by_tag:
                    raise ValueError(f"bcs: unknown boundary tag {name}; known: {geo.tags}")
                name = by_tag[int(name)]
            if isinstance(spec, str):
                if spec.lower() not in _ALIASES:
                    raise ValueError(f"bcs[{name!r}]: unknown condition {spec!r}; use "
                                     f"{sorted(_ALIASES)} or NoSlip/Velocity/Traction/"
                                     f"Pressure/Free")
                spec = _ALIASES[spec.lower()]
            if not isinstance(spec, _BC_TYPES):
                raise TypeError(f"bcs[{name!r}] must be NoSlip, Velocity, Traction, Pressure "
                                f"or Free, got {spec!r}")
            if name not in open_names:
                solid_names = [b.name for b in geo.solids]
                solid_names += [f"{n}:clamp" for n in solid_names]
                if name in solid_names:
                    raise ValueError(f"bcs[{name!r}]: a solid's wet boundary is the FSI interface "
                                     f"(u = d_dot) and its clamp is fixed; they take no "
                                     f"condition")
                raise ValueError(f"bcs: unknown boundary {name!r}; known: {open_names}")
            if name in out:
                raise ValueError(f"bcs: boundary {name!r} has two conditions")
            out[name] = spec
        for name in sides:
            out.setdefault(name, Free())
        for b in geo.obstacles:
            out.setdefault(b.name, NoSlip())
        return out

    def _facets(self, name: str) -> np.ndarray:
        return self.geometry.facet_tags.find(self.geometry.tags[name])

    def _fluid_momentum(self, v):
        """Fluid momentum residual tested with v: ALE volume term, body force, natural
        boundary terms (the v-rows' fluid part)."""
        Jm, Fm = self._Jm, self._Fm
        if self.has_solids:
            R = ufl.inner(Jm * self._sigma_f * ufl.inv(Fm).T, ufl.grad(v)) * self.dx_f
        else:
            R = ufl.inner(self._sigma_f, ufl.grad(v)) * self.dx_f
        if self._fluid_force is not None:
            R = R - Jm * ufl.inner(self._fluid_force.obj, v) * self.dx_f
        for name, spec, data in self._data:
            tag = self.geometry.tags[name]
            if isinstance(spec, Pressure):
                R = R + data.obj * ufl.inner(self._N, v) * self.ds(tag)
            elif isinstance(spec, Traction):
                R = R - ufl.inner(data.obj, v) * self.ds(tag)
        return R

    def _viscoelastic_context(self, md: dict):
        """History states, SUPG direction and inflow measure of a viscoelastic model
        (:class:`~fsi_cutfem.forms.viscoelastic.ViscoelasticContext`); sets the start state
        c = I (psi = 0)."""
        from fsi_cutfem.forms.viscoelastic import ViscoelasticContext
        m, W = self.mesh, self.W
        # history: w_n (the previous state, also set by every Newton solve), w_n-1 for BDF2
        self._hist = [self.w_n]
        if self.model.time_scheme == "bdf2":
            self._hist.append(fem.Function(W, name="state_nm1"))
        # the state whose velocity is the SUPG direction (the previous step's; a steady solve
        # updates it, see solve())
        self._w_adv = fem.Function(W, name="supg_state")
        Vc, cmap = W.sub(self._sub["c"]).collapse()
        self._cmap = np.asarray(cmap).ravel()
        self._c_bs = Vc.dofmap.index_map_bs  # symmetric 2 x 2: (xx, xy, yy)
        self._c_nodes = (self._cmap.reshape(-1, self._c_bs),
                         Vc.tabulate_dof_coordinates()[:, :2], Vc.dofmap.index_map.size_local)
        for f in [self.w, *self._hist, self._w_adv]:
            self._set_rest_conformation(f)
        self._first_step = fem.Constant(m, PETSc.ScalarType(1.0))
        # inflow term on the box sides (the flow may enter there); obstacles carry u = 0
        sides = tuple(self.geometry.tags[k] for k in ("left", "right", "bottom", "top"))
        ds_in = ufl.Measure("ds", domain=m, subdomain_data=self.geometry.facet_tags,
                            metadata=md)(sides)
        ic = self._sub["c"]
        return ViscoelasticContext(
            dt=self.c_dt, history=tuple(ufl.split(h)[ic] for h in self._hist),
            u_adv=ufl.split(self._w_adv)[self._sub["u"]], h=self._cell_diameter(),
            ds_inflow=ds_in, n_outer=self._N, first_step=self._first_step)

    def _cell_diameter(self):
        """The SUPG cell size h: ``ufl.CellDiameter`` (the largest vertex distance of a cell)
        on an affine mesh; on a curved (P2 geometry) mesh, where FFCx cannot evaluate it, the
        same vertex distance as a DG0 Function (owned and ghost cells)."""
        m = self.mesh
        if m.geometry.cmaps[0].degree == 1:
            return ufl.CellDiameter(m)
        tdim = m.topology.dim
        ncell = m.topology.index_map(tdim).size_local + m.topology.index_map(tdim).num_ghosts
        g = dolfinx.mesh.entities_to_geometry(m, tdim, np.arange(ncell, dtype=np.int32))
        xv = m.geometry.x[g[:, :3]][:, :, :2]  # the vertices are the first 3 geometry nodes
        d = np.max([np.linalg.norm(xv[:, i] - xv[:, j], axis=1)
                    for i, j in ((0, 1), (1, 2), (0, 2))], axis=0)
        DG0 = fem.functionspace(m, ("DG", 0))
        h = fem.Function(DG0, name="cell_diameter")
        h.x.array[DG0.dofmap.list[:ncell, 0]] = d
        return h

    def _set_rest_conformation(self, w: fem.Function) -> None:
        """The conformation unknown at rest in ``w``: c = I (log formulation: psi = 0)."""
        c_rest = 0.0 if self.model.formulation == "log" else 1.0
        vals = np.zeros((self._cmap.size // self._c_bs, self._c_bs))
        vals[:, 0] = vals[:, 2] = c_rest
        w.x.array[self._cmap] = vals.ravel()

    def conformation_nodal(self, owned: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The conformation tensor c at the P1 nodes (a viscoelastic fluid): (components
        float[n, 3] (xx, xy, yy), coordinates float[n, 2]); the log formulation's
        c = exp(psi). ``owned``: only this rank's own nodes."""
        if not self.viscoelastic:
            raise TypeError(f"the {self.model.name} model has no conformation tensor")
        cmap, X, nown = self._c_nodes
        if owned:
            cmap, X = cmap[:nown], X[:nown]
        vals = self.w.x.array[cmap]
        if self.model.formulation == "log":
            vals = exp_sym2_values(vals) if len(vals) else vals
        return vals, X

    def conformation_min_eigenvalue(self) -> tuple[float, np.ndarray]:
        """The smallest eigenvalue of c over the nodes and where (collective; -inf where c
        is not finite)."""
        vals, X = self.conformation_nodal()
        return smallest_eigenvalue_and_place(vals, X, self.comm)

    def _describe_fluid(self) -> str:
        """The model with the current values of its Constants (a continuation changes them)."""
        return self.model.describe({k: float(c.value) for k, c in self.P.items()})

    def _check_conformation(self, what: str) -> float:
        """The smallest eigenvalue of c; ConformationError if it is not positive."""
        return check_positive_definite(*self.conformation_min_eigenvalue(),
                                       f"MBFM, {self._describe_fluid()}, after {what}")

    def _cell_areas(self, DG0) -> np.ndarray:
        """Reference cell areas (m^2), owned + ghost cells (exact for curved cells too)."""
        vec = fem.assemble_vector(fem.form(ufl.TestFunction(DG0) * ufl.dx(domain=self.mesh)))
        vec.scatter_reverse(dolfinx.la.InsertMode.add)
        vec.scatter_forward()
        return vec.array.copy()

    def _setup_dirichlet(self, pressure_point, inactive_pf, inactive_ps) -> None:
        """Dirichlet dofs and their data: (W dofs, V dofs, data) per velocity boundary, the
        homogeneous rest, the pressure pin."""
        W, m, fdim = self.W, self.mesh, 1
        m.topology.create_connectivity(fdim, 2)
        geo = self.geometry
        iu = self._sub["u"]
        self._vel_bcs = []   # (W dofs, V dofs, _Data) in order: velocity first, no-slip later
        zero_u = []
        for name, spec in self.bc_specs.items():
            if isinstance(spec, (NoSlip, Velocity)):
                wd_, vd_ = fem.locate_dofs_topological((W.sub(iu), self.V), fdim,
                                                       self._facets(name))
                if isinstance(spec, Velocity):
                    data = next(dd for n, s, dd in self._data if n == name)
                    self._vel_bcs.append((wd_, vd_, data))
                else:
                    zero_u.append(wd_)
        fixed = []  # boundaries that do not move (d = 0) and clamps (u = 0 too)
        if self.has_solids:
            i_d = self._sub["d"]
            names = list(self.bc_specs) + [f"{b.name}:clamp" for b in self.solids]
            fixed = [fem.locate_dofs_topological(W.sub(i_d), fdim, self._facets(n))
                     for n in names]
            zero_u += [fem.locate_dofs_topological(W.sub(iu), fdim,
                                                   self._facets(f"{b.name}:clamp"))
                       for b in self.solids]
        # the pressure pin
        natural = any(isinstance(s, (Traction, Pressure, Free)) for s in self.bc_specs.values())
        self.pressure_pin = None
        pin = np.zeros(0, dtype=np.int32)
        pin_value = 0.0
        if pressure_point is not None or not natural:
            if pressure_point is None:
                point, pin_value = np.asarray(geo.box[0], dtype=float), 0.0
            else:
                try:
                    (px, py), pin_value = pressure_point
                    point, pin_value = np.array([float(px), float(py)]), float(pin_value)
                except (TypeError, ValueError):
                    raise ValueError(f"pressure_point must be ((x, y), value), got "
                                     f"{pressure_point!r}") from None
            pin, xyz = self._nearest_pressure_dof(point)
            self.pressure_pin = (xyz, pin_value)
            log.info("MBFM: fluid pressure fixed to %g Pa at the node (%.4g, %.4g)", pin_value,
                     *xyz)
        allbc = np.concatenate([np.asarray(a, dtype=np.int32).ravel() for a in
                                [*(b[0] for b in self._vel_bcs), *zero_u, *fixed, inactive_pf,
                                 inactive_ps, pin]] or [np.zeros(0, np.int32)])
        # consistent on every rank that holds a dof (owned or ghost)
        mark = fem.Function(W)
        mark.x.array[allbc] = 1.0
        self.bc_dofs = np.flatnonzero(_scatter_marker(mark) > 0.5).astype(np.int32)
        self._zero_u = np.unique(np.concatenate([np.asarray(z).ravel() for z in zero_u]
                                                or [np.zeros(0, np.int32)])).astype(np.int32)
        self._pin = (pin, pin_value)
        self._zero = fem.Function(W)
        self.bcs = [fem.dirichletbc(self._zero, self.bc_dofs)]

    def _nearest_pressure_dof(self, point) -> tuple[np.ndarray, np.ndarray]:
        """Local W indices (owned or ghost) of the fluid-pressure node nearest ``point`` and
        its coordinates; the node is the same on all ranks (ties: lowest rank)."""
        Q, qmap = self.Q, self._map["p_f"]
        X = Q.tabulate_dof_coordinates()[:, :2]
        nown = Q.dofmap.index_map.size_local
        ok = np.ones(len(X), dtype=bool)
        if self.has_solids:  # an active fluid pressure dof
            mark = np.zeros(len(X), dtype=bool)
            dm = Q.dofmap.list
            mark[dm[self._is_fluid_cell[:dm.shape[0]]].ravel()] = True
            ok = mark
        dist = np.where(ok[:nown], np.linalg.norm(X[:nown] - point, axis=1), np.inf)
        k = int(np.argmin(dist)) if nown else -1
        best = (float(dist[k]) if nown else np.inf, self.comm.rank)
        gbest = self.comm.allreduce(best, MPI.MIN)
        xyz = self.comm.bcast(X[k] if gbest[1] == self.comm.rank else None, root=gbest[1])
        f = fem.Function(self.W)
        if gbest[1] == self.comm.rank:
            f.x.array[qmap[k]] = 1.0
        f.x.scatter_forward()
        return np.flatnonzero(f.x.array > 0.5).astype(np.int32), np.asarray(xyz)

    def _apply_dirichlet(self) -> None:
        """Write the Dirichlet values at the current data into the state."""
        a = self.w.x.array
        for wd_, vd_, data in self._vel_bcs:
            obj = data.obj
            if isinstance(obj, fem.Function):  # data in V itself
                a[wd_] = obj.x.array[vd_]
            else:  # a constant vector: V is blocked, unrolled index = 2 node + component
                a[wd_] = np.asarray(obj.value, dtype=float)[vd_ % 2]
        a[self._zero_u] = 0.0
        pin, val = self._pin
        a[pin] = val
        self.w.x.scatter_forward()

    def _update_data(self, t: float) -> None:
        for _, _, data in self._data:
            data.update(t)
        if self._fluid_force is not None:
            self._fluid_force.update(t)
        for f in self._solid_forces.values():
            f.update(t)
        self._apply_dirichlet()

    def _setup_reaction_weights(self) -> None:
        """Per body, the weight of each velocity node in the reaction test function: 1 on its
        boundary nodes, 1/k on nodes shared with k - 1 other walls (no-slip or velocity
        boundaries, other bodies), so the weights of all walls sum to 1 at every wall node."""
        fdim = 1
        geo = self.geometry
        groups = [n for n, s in self.bc_specs.items() if isinstance(s, (NoSlip, Velocity))]
        groups += [b.name for b in geo.solids]
        f = fem.Function(self.V)
        marks = {}
        for n in dict.fromkeys(groups + list(geo.bodies)):
            f.x.array[:] = 0.0
            nodes = fem.locate_dofs_topological(self.V, fdim, self._facets(n))
            f.x.array[2 * nodes] = 1.0
            marks[n] = _scatter_marker(f)[0::2] > 0.5
        mult = np.sum([marks[n] for n in groups], axis=0) if groups else 0
        self._react_weights = {}
        for b in geo.bodies.values():
            mk = marks[b.name]
            self._react_weights[b.name] = np.where(mk, 1.0 / np.maximum(mult, 1), 0.0)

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
        b = self._b
        with b.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(b, self._R_main)
        b.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        if self.has_solids:
            bm = self._bm
            with bm.localForm() as loc:
                loc.set(0.0)
            fpetsc.assemble_vector(bm, self._R_mesh)
            bm.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
            bm.pointwiseMult(bm, self._mask_vec)
            b.axpy(1.0, bm)
        fpetsc.set_bc(b, self.bcs)  # homogeneous: x[bc] = 0 always

    def _assemble_jacobian(self) -> None:
        A = self._A
        A.zeroEntries()
        fpetsc.assemble_matrix(A, self._J_main, bcs=self.bcs, diag=1.0)
        A.assemble()
        if self.has_solids:
            B = self._B
            B.zeroEntries()
            fpetsc.assemble_matrix(B, self._J_mesh, bcs=self.bcs, diag=0.0)
            B.assemble()
            B.diagonalScale(L=self._mask_vec)
            A.axpy(1.0, B, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)

    def min_jacobians(self) -> tuple[float, float]:
        """Smallest J_m = det(I + Grad d) at the P2 nodes of the (fluid, solid) cells, all
        ranks ((1, 1) without solids: the mesh does not move)."""
        if not self.has_solids:
            return 1.0, 1.0
        out = []
        for cells in (self._cells_f, self._cells_s):
            v = self._J_expr.eval(self.mesh, cells) if len(cells) else np.array([np.inf])
            out.append(self.comm.allreduce(float(np.min(v)) if v.size else np.inf, MPI.MIN))
        return out[0], out[1]

    # ------------------------------------------------------------------------------------------
    def step(self) -> MBFMStepReport:
        """One backward-Euler step t -> t + dt: the data at t + dt, then monolithic Newton from
        the previous state (without solids: the Stokes solve at t + dt). A viscoelastic
        fluid: one step of its ``time_scheme`` (history: the previous state(s); SUPG
        direction: the previous velocity), then the check that c is positive definite; on a
        failure the state of t and the history are kept.

        Raises:
            MBFMNewtonError: divergence or no convergence in ``max_iterations``.
            MeshInversionError: a cell of the moved mesh or of the solid inverts.
            ConformationError: a viscoelastic fluid's c is not positive definite at a node.
            ValueError: a viscoelastic model with ``time_scheme="steady"`` (use solve()).
        """
        if self.viscoelastic:
            rep = self._viscoelastic_step()
        else:
            rep = self._newton(self.t + self.dt)
        self.t = rep.t
        self.n_steps += 1
        self.reports.append(rep)
        log.info("MBFM step %d t=%.4g: %d Newton its, residuals %s", self.n_steps, self.t,
                 rep.iterations, ["%.2e" % q for q in rep.residuals])
        return rep

    def solve(self) -> MBFMStepReport:
        """The steady problem at the current time (no solids only: with solids the problem is
        time dependent through u = d_dot; use :meth:`step`).

        A viscoelastic fluid needs ``time_scheme="steady"`` (ValueError otherwise): Newton
        from the current state with the SUPG direction frozen at its velocity, repeated with
        the direction set to the new solution's velocity until they agree (``supg_tol``, at
        most ``max_supg_updates`` re-solves; the report's ``supg_updates``, ``supg_change``),
        then the check that c is positive definite
        (:class:`~fsi_cutfem.fluid.models.ConformationError` if not). On a failure the start
        state is restored, so a continuation in the Weissenberg number can go on from the
        last converged state."""
        if self.has_solids:
            raise ValueError("solve() is the steady solve of a solid-free problem; with solids "
                             "use step() or run()")
        if self.viscoelastic:
            return self._viscoelastic_steady()
        return self._newton(self.t)

    # --- viscoelastic fluids -----------------------------------------------------------------
    def _viscoelastic_step(self) -> MBFMStepReport:
        """One step of the model's time scheme; on a failure the state of t and the history
        are restored."""
        scheme = self.model.time_scheme
        if scheme == "steady":
            raise ValueError("the fluid model's time_scheme is 'steady': use solve(), or a "
                             "time scheme (implicit, semi_implicit, bdf2) to step in time")
        saved = [h.x.array.copy() for h in self._hist]
        for k in range(len(self._hist) - 1, 0, -1):  # BDF2: w_n-1 <- w_n (w_n <- w in _newton)
            self._hist[k].x.array[:] = self._hist[k - 1].x.array
        self._first_step.value = 1.0 if self.n_steps == 0 else 0.0
        self._w_adv.x.array[:] = self.w.x.array  # SUPG direction: the previous velocity

        def restore():
            self.w.x.array[:] = self.w_n.x.array  # _newton set w_n to the state of t
            for h, a in zip(self._hist, saved):
                h.x.array[:] = a

        try:
            rep = self._newton(self.t + self.dt)
        except MBFMNewtonError:
            restore()
            raise
        try:
            rep.min_eigenvalue = self._check_conformation(
                f"the step to t = {rep.t:.6g} s (step {self.n_steps + 1}, dt = {self.dt:.3g} s)")
        except ConformationError:
            restore()
            raise
        return rep

    def _viscoelastic_steady(self) -> MBFMStepReport:
        """The steady problem of a model with ``time_scheme="steady"``: Newton with the SUPG
        direction of the state the solve starts from, then re-solves with the direction set
        to the last solution's velocity until they agree to ``supg_tol`` (a fixed point
        u_supg = u: the result does not depend on the start state, e.g. on the path of a
        continuation). On a failure the start state is restored."""
        if self.model.time_scheme != "steady":
            raise ValueError(f"the fluid model's time_scheme is {self.model.time_scheme!r}: "
                             "step() advances it in time; solve() is for time_scheme='steady'")
        t0 = time.perf_counter()
        w0 = self.w.x.array.copy()
        iu = self._map["u"]
        nown = self.W.dofmap.index_map.size_local
        iu = iu[iu < nown]
        from fsi_cutfem.fluid.models import supg_fixed_point
        state = {"iterations": 0, "rep": None}
        updates, change = 0, None

        def solve():
            state["rep"] = self._newton(self.t)
            state["iterations"] += state["rep"].iterations

        def take_direction():
            self._w_adv.x.array[:] = self.w.x.array
        try:
            take_direction()
            if self.model.supg:
                updates, change = supg_fixed_point(
                    solve, lambda: self.w.x.array[iu], lambda: self._w_adv.x.array[iu],
                    take_direction, self.comm, self.supg_tol, self.max_supg_updates,
                    what="MBFM steady viscoelastic solve")
            else:
                solve()
            rep = state["rep"]
            iterations = state["iterations"]
            rep.min_eigenvalue = self._check_conformation(
                f"the steady solve at t = {self.t:.6g} s")
        except (MBFMNewtonError, ConformationError):
            self.w.x.array[:] = w0
            self.w_n.x.array[:] = w0
            raise
        rep.iterations, rep.supg_updates, rep.supg_change = iterations, updates, change
        rep.seconds = time.perf_counter() - t0
        return rep

    def _newton(self, t_new: float) -> MBFMStepReport:
        t0 = time.perf_counter()
        rep = MBFMStepReport(t=t_new)
        tim = dict(assemble=0.0, factor=0.0, solve=0.0, check=0.0)
        self.w_n.x.array[:] = self.w.x.array
        self._update_data(t_new)
        x = self.w.x.petsc_vec
        small_step = False
        r = None  # the residual norm at the current iterate, if the line search has it
        for it in range(self.max_iterations + 1):
            if r is None:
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
            rep.iterations += 1
            if self.line_search and it > 0:
                r, step = self._line_search(rep, r, tim)
                rep.corrections.append(step * self._dx.norm())
            else:
                x.axpy(-1.0, self._dx)
                self.w.x.scatter_forward()
                rep.corrections.append(self._dx.norm())
                r = None
            small_step = self._small_correction()
            if self.has_solids:
                tc = time.perf_counter()
                jf, js = self.min_jacobians()
                tim["check"] += time.perf_counter() - tc
                if not (jf > 0 and js > 0):
                    self.w.x.array[:] = self.w_n.x.array
                    raise MeshInversionError(
                        f"MBFM: inverted cells at t={rep.t:.4g} s, Newton iteration "
                        f"{rep.iterations} (min J fluid {jf:.3g}, solid {js:.3g}): the ALE mesh "
                        f"supports small deformations only; reduce the load ({self._load_hint()}"
                        f") or dt (={self.dt} s), raise G_s (={self.G_by_solid} Pa), or refine "
                        f"the mesh near the solids (resolution / h / h_tip).")
        rep.min_J_fluid, rep.min_J_solid = self.min_jacobians()
        rep.timings = tim
        for k, v in tim.items():
            self.timings[k] += v
        rep.seconds = time.perf_counter() - t0
        return rep

    def _line_search(self, rep, r: float, tim: dict) -> tuple[float, float]:
        """Backtracking on the residual norm along the Newton direction -dx: the first step
        length 1, 1/2, ... with ||R|| <= (1 - 1e-4 step) r. Leaves the residual of the accepted
        point in ``_b``; returns (its norm, the step length)."""
        x = self.w.x.petsc_vec
        x0 = self.w.x.array.copy()
        step = 1.0
        for _ in range(12):
            self.w.x.array[:] = x0
            x.axpy(-step, self._dx)
            self.w.x.scatter_forward()
            ta = time.perf_counter()
            self._assemble_residual()
            r_try = self._b.norm()
            tim["assemble"] += time.perf_counter() - ta
            if math.isfinite(r_try) and r_try <= (1.0 - 1e-4 * step) * r:
                return r_try, step
            step *= 0.5
        self._fail(rep, f"the line search found no decrease of the residual {r:.3e} (start "
                        f"from a closer state: a milder model first, a continuation)")

    def _load_hint(self) -> str:
        if self.pressure_drop is not None:
            return f"pressure_drop={self.pressure_drop} Pa"
        return "boundary data in bcs, fluid_force, solid_force"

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
            f"{['%.2e' % q for q in rep.residuals]}, {self.model.describe()}); reduce dt "
            f"(={self.dt} s) or the load ({self._load_hint()}), or raise max_iterations "
            f"(={self.max_iterations})")

    def run(self, n_steps: int, output: str | None = None) -> list[MBFMStepReport]:
        """Take ``n_steps`` steps; with ``output`` (path without extension) write a ParaView
        series (VTK ``.pvd``, reference mesh; the fields of :meth:`fields`; apply *Warp By
        Vector* with ``displacement``) at t = 0 and each step."""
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
        solid_pressure (Pa)] ([velocity, fluid_pressure] without solids; a viscoelastic
        fluid: [velocity, fluid_pressure, velocity_gradient (the DEVSS-G projection, 1/s),
        conformation (c, P1 2 x 2; the log formulation's exp(psi) at the nodes)]), refreshed
        in place if ``out`` is given."""
        names = {"d": "displacement", "u": "velocity", "p_f": "fluid_pressure",
                 "p_s": "solid_pressure", "G": "velocity_gradient", "c": "conformation"}
        if out is None:
            out = []
            for i, k in enumerate(self._fields):
                if k == "c":  # a full (non-symmetric storage) 2 x 2 tensor of c
                    T = fem.functionspace(self.mesh, ("Lagrange", 1, (2, 2)))
                    f = fem.Function(T)
                    self._c_expr = fem.Expression(self.model.conformation(self._ve_fields),
                                                  T.element.interpolation_points)
                else:
                    f = self.w.sub(i).collapse()
                f.name = names[k]
                out.append(f)
        for i, f in enumerate(out):
            if self._fields[i] == "c":
                f.interpolate(self._c_expr)
            else:
                f.x.array[:] = self.w.x.array[self.sub_maps[i]]
        return out

    def tip_displacement(self, solid: str | None = None) -> np.ndarray:
        """Displacement (dx, dy) (m) of a solid's tip point (the only solid's without a name),
        same on all ranks."""
        if not self.has_solids:
            raise ValueError("tip_displacement: the geometry has no solids")
        b = self.geometry.body(solid, solid=True)
        X = self.V.tabulate_dof_coordinates()[:, :2]
        nown = self.V.dofmap.index_map.size_local
        (x0, y0), (x1, y1) = self.geometry.box
        k = np.flatnonzero(np.linalg.norm(X[:nown] - b.tip, axis=1)
                           < 1e-9 * max(x1 - x0, y1 - y0))
        val = np.zeros(2)
        cnt = 0
        if len(k):
            sd = self._map["d"].reshape(-1, 2)
            val = self.w.x.array[sd[k[0]]].copy()
            cnt = 1
        val = self.comm.allreduce(val, MPI.SUM)
        cnt = self.comm.allreduce(cnt, MPI.SUM)
        if cnt != 1:
            raise RuntimeError(f"tip node of {b.name!r} found on {cnt} ranks (expected 1)")
        return val

    def tip_displacements(self) -> dict[str, np.ndarray]:
        """:meth:`tip_displacement` of every solid, by name."""
        return {b.name: self.tip_displacement(b.name) for b in self.solids}

    def _fluid_side(self, expr):
        """An interior-facet expression restricted to the fluid side (chi_f selects it)."""
        chi = self.chi_f
        return chi("+") * expr("+") + chi("-") * expr("-")

    def fluxes(self) -> dict[str, float]:
        """Volume fluxes (m^2 s^-1 per unit depth) *out of the fluid* through every boundary,
        in the current configuration (Nanson: n ds = cof(F_m) N dS): the box sides, each
        obstacle and each solid's wet boundary, by name. Mass conservation (q_f = 1 is a test
        function): they sum to zero."""
        u, N = self._u, self._N
        cof = self._Jm * ufl.inv(self._Fm).T if self.has_solids else ufl.Identity(2)
        geo = self.geometry
        forms = {n: ufl.inner(u, cof * N) * self.ds(geo.tags[n]) for n in self.bc_specs}
        for b in self.solids:  # u is continuous; cof(F_m) N (tangential derivatives of d) too
            forms[b.name] = ufl.inner(u("+"), self._fluid_side(cof * N)) * self.dS(b.facet_tag)
        return {k: self.comm.allreduce(fem.assemble_scalar(fem.form(f)), MPI.SUM)
                for k, f in forms.items()}

    def forces(self, method: str = "reaction") -> dict[str, np.ndarray]:
        """Force of the fluid on every body (N m^-1), by name: the integral of the fluid
        traction sigma_f n over the body's boundary in the current configuration (n out of the
        body, into the fluid).

        ``method="reaction"`` (default): the variational reaction, F_i = -R_f(phi_i), where
        R_f is the fluid part of the momentum residual (the v-rows' fluid terms: volume
        stress term, body force; a viscoelastic fluid: the stress with the polymer part
        G (c - I), and the DEVSS-G term) and phi_i = e_i times the body's weight on each
        velocity node (1 on its boundary, 1/k on nodes shared with k - 1 other walls). For the exact
        solution R_f(phi) = int n_f . sigma phi, so this is the boundary integral weighted by
        the trace of phi, computed from the volume stress: it converges like the energy error
        squared (h^4 for P2/P1), faster than the pointwise traction (h^2); measured on the
        exact Stokes cylinder by ``benchmarks/mbfm_validation.py`` (study ``exact``,
        results/mbfm_validation.json). ``method="traction"``: the boundary integral of
        J sigma F_m^-T N over the body's facets (fluid side), the direct form. The weights
        make the split between bodies that touch (a flap clamped to a cylinder) a convention
        at their shared nodes; the sum over all walls is exact.
        """
        if method not in ("reaction", "traction"):
            raise ValueError(f"method must be 'reaction' or 'traction', got {method!r}")
        out = {}
        if method == "reaction":
            phi = self._phi.x.array
            for name, wts in self._react_weights.items():
                F = np.zeros(2)
                for i in range(2):
                    phi[:] = 0.0
                    phi[i::2] = wts
                    self._phi.x.scatter_forward()
                    F[i] = -self.comm.allreduce(fem.assemble_scalar(self._R_react), MPI.SUM)
                out[name] = F
            phi[:] = 0.0
            return out
        if self.has_solids:
            S = self._Jm * self._sigma_f * ufl.inv(self._Fm).T
        else:
            S = self._sigma_f
        for b in self.geometry.bodies.values():
            if b.is_solid:
                t = self._fluid_side(S * self._N)
                forms = [-t[i] * self.dS(b.facet_tag) for i in range(2)]
            else:
                forms = [-(S * self._N)[i] * self.ds(b.facet_tag) for i in range(2)]
            out[b.name] = np.array([self.comm.allreduce(fem.assemble_scalar(fem.form(f)),
                                                        MPI.SUM) for f in forms])
        return out

    def mesh_residual(self) -> float:
        """Max ``|row|`` of the harmonic mesh equation over the fluid d-rows that carry it
        (not interface, not boundary), relative to max ``|row|`` of its stiffness part
        (a measure of how exactly eq. 4.49 holds; round-off ~1e-12)."""
        if not self.has_solids:
            raise ValueError("mesh_residual: no mesh motion without solids")
        bm = self._bm
        with bm.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(bm, self._R_mesh)
        bm.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        nown = self.W.dofmap.index_map.size_local
        sd = self._map["d"]
        rows = np.setdiff1d(sd[sd < nown], np.concatenate([self.interface_d_dofs,
                                                           self.bc_dofs]))
        a = bm.array_r
        rmax = self.comm.allreduce(float(np.max(np.abs(a[rows]), initial=0.0)), MPI.MAX)
        amax = self.comm.allreduce(float(np.max(np.abs(a), initial=0.0)), MPI.MAX)
        return rmax / amax if amax > 0 else 0.0

    def interface_fields(self, body: str | None = None,
                         points_per_facet: int = 3) -> dict[str, np.ndarray]:
        """Fluid-side fields along a body's boundary at the current time, same arrays on all
        ranks (the only solid's wet boundary Gamma_fs without a name).

        Samples at ``points_per_facet`` Gauss-Legendre points on every facet of the body,
        taken from the adjacent fluid cell, in the order of the facets along the boundary: a
        solid's wet boundary clockwise around the solid, from one clamp corner over the tip to
        the other (for the thesis beam: from the left base corner (x_base - T_c/2, 0) up the
        left side, over the tip, down to the right base corner; thesis figure 4.12 runs the
        other way, s_thesis = s[-1] - s); an obstacle's boundary counter-clockwise, from the
        mesh vertex at angle 0 about its centre (a circle: the point centre + (R, 0)), or, if
        a solid is clamped to it, from the clamp corner.

        Returns:
            dict with ``s`` (arc length along the current boundary from the start point, m),
            ``s_ref`` (along the reference boundary: along the mesh, or the exact curve's
            when the body has an exact ``arclength`` (the beam of ``channel_with_beam``), m),
            ``X``, ``Y`` (reference point, m), ``x``, ``y`` (current point x = X + d, m), ``ux``, ``uy`` (m/s), ``p`` (fluid
            pressure, Pa), ``tau_xy`` (fluid shear stress tau(L)_xy of the model, Pa,
            L = Grad u F_m^-1), ``nx``, ``ny`` (unit normal out of the body, current),
            ``tx``, ``ty`` (traction sigma n of the fluid on the body, Pa), ``weights``
            (quadrature weights of the current boundary, m: sum(t w) is the boundary-integral
            force).
        """
        geo = self.geometry
        b = geo.body(body, solid=body is None and self.has_solids)
        m = self.mesh
        tdim, fdim = 2, 1
        m.topology.create_connectivity(fdim, tdim)
        m.topology.create_connectivity(tdim, fdim)
        f2c, c2f = m.topology.connectivity(fdim, tdim), m.topology.connectivity(tdim, fdim)
        nf_own = m.topology.index_map(fdim).size_local
        facets = geo.facet_tags.find(b.facet_tag)
        facets = facets[facets < nf_own]
        g, gw = np.polynomial.legendre.leggauss(points_per_facet)
        tpar = np.concatenate([[0.0], 0.5 * (g + 1.0), [1.0]])  # edge ends + Gauss points
        # reference-triangle edges: edge j is opposite vertex j; outward reference normals
        Vt = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        edges = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
        n_ref = {0: np.array([1.0, 1.0]) / math.sqrt(2), 1: np.array([-1.0, 0.0]),
                 2: np.array([0.0, -1.0])}
        X = ufl.SpatialCoordinate(m)
        Jg = ufl.Jacobian(m)
        d = self._d if self.has_solids else ufl.as_vector([0.0, 0.0])
        Fm = self._Fm
        if self.viscoelastic:  # the model's stress needs its fields
            sig = self.model.stress(self._Lu, self._pf, self.P, self._ve_fields)
            tau = self.model.viscous_stress(self._Lu, self.P, self._ve_fields)
        else:
            sig = self.model.stress(self._Lu, self._pf, self.P)
            tau = self.model.viscous_stress(self._Lu, self.P)
        cells_by_edge = {0: [], 1: [], 2: []}
        for f in facets:
            cs = f2c.links(f)
            cf = [c for c in cs if self._is_fluid_cell[c]]
            if len(cf) != 1:
                raise RuntimeError(f"boundary facet {f} of {b.name!r} has {len(cf)} fluid "
                                   f"neighbours")
            j = int(np.flatnonzero(c2f.links(cf[0]) == f)[0])
            cells_by_edge[j].append(cf[0])
        nv = 14
        recs = []
        for j, cells in cells_by_edge.items():
            a_, b_ = Vt[edges[j][0]], Vt[edges[j][1]]
            pts = a_[None, :] + tpar[:, None] * (b_ - a_)[None, :]
            e_ref = ufl.as_vector((b_ - a_).tolist())
            tang = Fm * Jg * e_ref                           # current dx/dt along the edge
            tang0 = Jg * e_ref                               # reference dX/dt
            K = ufl.inv(Fm * Jg)
            nn = K.T * ufl.as_vector(n_ref[j].tolist())      # normal out of the fluid cell
            nn = nn / ufl.sqrt(ufl.inner(nn, nn))
            tr = -sig * nn                                   # traction on the body
            expr = ufl.as_vector([X[0], X[1], X[0] + d[0], X[1] + d[1], self._u[0],
                                  self._u[1], self._pf, tau[0, 1], -nn[0], -nn[1], tr[0], tr[1],
                                  ufl.sqrt(ufl.inner(tang, tang)),
                                  ufl.sqrt(ufl.inner(tang0, tang0))])
            e = fem.Expression(expr, pts)  # collective (JIT): create on every rank
            if not cells:
                continue
            vals = e.eval(m, np.asarray(cells, dtype=np.int32)).reshape(len(cells), len(pts), nv)
            recs.append(vals)
        loc = np.concatenate(recs) if recs else np.zeros((0, len(tpar), nv))
        data = np.concatenate(self.comm.allgather(loc))   # (facets, ends + samples, values)
        order, rev, s_chain, start = self._chain(data[:, 0, :2], data[:, -1, :2],
                                                 data[:, 1:-1, 13] * (0.5 * gw)[None, :],
                                                 0.5 * (g + 1.0), ccw=not b.is_solid)
        smp = data[:, 1:-1, :]                            # the Gauss samples
        w_cur = smp[:, :, 12] * (0.5 * gw)[None, :]
        rows = []
        for k, fi in enumerate(order):
            idx = np.arange(points_per_facet)[::-1] if rev[k] else np.arange(points_per_facet)
            rows.append(np.column_stack([smp[fi, idx, :12], w_cur[fi, idx], s_chain[k][idx]]))
        A = np.concatenate(rows) if rows else np.zeros((0, 14))
        s_ref = (A[:, 13] if b.arclength is None
                 else np.asarray(b.arclength(A[:, :2]), dtype=float))
        cur = A[:, 2:4]
        s = np.cumsum(np.linalg.norm(np.diff(np.vstack([start[None, :], cur]), axis=0), axis=1))
        keys = ("X", "Y", "x", "y", "ux", "uy", "p", "tau_xy", "nx", "ny", "tx", "ty")
        out = {k: A[:, i].copy() for i, k in enumerate(keys)}
        out["weights"] = A[:, 12].copy()
        out["s"], out["s_ref"] = s, s_ref
        return out

    def _chain(self, pa, pb, wref, tg, ccw: bool):
        """Order boundary facets along their curve(s).

        Args:
            pa, pb: reference end points of each facet (n, 2).
            wref: reference-length quadrature weights of each facet's samples (n, k).
            tg: the samples' edge parameters in (0, 1) (k,).
            ccw: orientation: counter-clockwise around the body (obstacles) or clockwise
                (solids). An open curve (ends at a clamp) starts at the end that gives this
                orientation (the curve closed by the segment from its end to its start has
                positive / negative signed area); a closed one at the vertex closest to the
                angle 0 about its centroid.

        Returns:
            (facet order, reversed flags, reference arc length (along the mesh) of each ordered
            facet's samples in edge-parameter order, start point (a wall node: d = 0 there)).
        """
        n = len(pa)
        if n == 0:
            raise RuntimeError("the body has no boundary facets")
        (x0, y0), (x1, y1) = self.geometry.box
        tol = 1e-9 * max(x1 - x0, y1 - y0)
        P = np.vstack([pa, pb])
        key = np.round(P / tol).astype(np.int64)
        _, vid = np.unique(key, axis=0, return_inverse=True)
        vid = vid.ravel()
        va, vb = vid[:n], vid[n:]
        nvert = int(vid.max()) + 1
        coords = np.zeros((nvert, 2))
        coords[vid] = P
        inc = [[] for _ in range(nvert)]
        for f in range(n):
            inc[va[f]].append(f)
            inc[vb[f]].append(f)
        deg = np.array([len(x) for x in inc])
        if np.any(deg > 2):
            raise RuntimeError("the body's boundary facets do not form simple curves")
        used = np.zeros(n, dtype=bool)
        chains = []  # (list of (facet, reversed), open)
        ends = [v for v in range(nvert) if deg[v] == 1]
        while not used.all():
            ends = [v for v in ends if any(not used[f] for f in inc[v])]
            is_open = bool(ends)
            v = ends[0] if is_open else int(va[np.flatnonzero(~used)[0]])
            chain = []
            while True:
                nxt = [f for f in inc[v] if not used[f]]
                if not nxt:
                    break
                f = nxt[0]
                used[f] = True
                rev = va[f] != v
                chain.append((f, rev))
                v = va[f] if rev else vb[f]
            chains.append((chain, is_open))
        ordered = []
        for chain, is_open in chains:
            V = np.asarray([coords[vb[f]] if r else coords[va[f]] for f, r in chain]
                           + [coords[va[chain[-1][0]]] if chain[-1][1] else
                              coords[vb[chain[-1][0]]]])
            area = 0.5 * np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1])
            if (area > 0) != ccw:
                chain = [(f, not r) for f, r in reversed(chain)]
                V = V[::-1]
            if not is_open:  # start at the vertex closest to angle 0 about the centroid
                c = V[:-1].mean(axis=0)
                k0 = int(np.argmin(np.abs(np.arctan2(V[:-1, 1] - c[1], V[:-1, 0] - c[0]))))
                chain = chain[k0:] + chain[:k0]
                V = np.vstack([V[k0:-1], V[:k0], V[k0:k0 + 1]])
            ordered.append((chain, V[0]))
        ordered.sort(key=lambda cv: tuple(cv[1]))
        order, revs, s_list = [], [], []
        s0 = 0.0
        for chain, _ in ordered:
            for f, r in chain:
                L = float(wref[f].sum())
                t = (1.0 - tg) if r else tg
                s_list.append(s0 + t * L)
                order.append(f)
                revs.append(r)
                s0 += L
        return order, revs, s_list, ordered[0][1]
