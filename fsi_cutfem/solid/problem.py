"""dolfinx side of the incompressible hyperelastic cilium: spaces, BCs, Newton, interface data.

Strong form (thesis eqs. 2.3-2.4, total Lagrangian, plane strain): find d, p_s with
``det F = 1`` and ``rho_s d'' = Div P(F, p_s) + f_s`` in the reference domain, ``d = d_D`` on
the clamped base (facet tag ``CLAMPED``) and a traction on the wet boundary (tag ``WET``):
zero in vacuum, the fluid's in FSI (eq. 4.43). Discretisation: P2 displacement / P1 pressure
(Taylor-Hood, inf-sup stable) on the gmsh P2-geometry mesh, one mixed space; Newton with the
exact UFL Jacobian and MUMPS; quasi-static by default, Newmark (trapezoidal) inertia as an
option. The pressure unknown is scaled by G = G_sI + G_sII so both residual blocks have the
same units (Pa m); :meth:`SolidProblem.pressure` returns p_s in Pa.

A displacement-only variant (``formulation="penalty"``, nearly incompressible neo-Hookean with
bulk modulus ``kappa``) exists only to demonstrate volumetric locking with P1 displacements.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import basix.ufl
import dolfinx.fem as fem
import dolfinx.fem.petsc as fpetsc
import dolfinx.geometry
import dolfinx.mesh
from fsi_cutfem.actuation import ForceProgram, force_program
from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry import CLAMPED, WET

__all__ = ["SolidProblem", "NewtonReport", "SolidNewtonError", "density_from_elasticity_number"]

log = logging.getLogger(__name__)


class SolidNewtonError(RuntimeError):
    """Newton for the solid failed (divergence, NaN or too many iterations)."""


def density_from_elasticity_number(El: float, G: float, L: float, t2: float) -> float:
    """rho_s (kg m^-3) from the elasticity number El = rho_s L^2 / (G_s t_2^2) (table 2.1)."""
    for k, v in dict(El=El, G=G, L=L, t2=t2).items():
        if not (math.isfinite(v) and v >= 0 if k == "El" else v > 0):
            raise ValueError(f"{k} must be {'>= 0' if k == 'El' else '> 0'} and finite, got {v}")
    return El * G * t2**2 / L**2


@dataclass
class NewtonReport:
    """Result of one :meth:`SolidProblem.solve`.

    Attributes:
        converged: always True when returned (failures raise :class:`SolidNewtonError`).
        iterations: Newton iterations summed over load increments.
        residuals: per load increment, the l2 norms of the residual vector (Pa m) at each
            iterate, starting with the initial residual.
        corrections: per load increment, the l2 norms of the Newton corrections (mixed units:
            m for displacement, Pa / G for the scaled pressure).
        increments: load-increment fractions used (1.0 = the whole step at once).
        seconds: wall time of the solve.
    """

    converged: bool = True
    iterations: int = 0
    residuals: list = field(default_factory=list)
    corrections: list = field(default_factory=list)
    increments: list = field(default_factory=list)
    seconds: float = 0.0

    def convergence_orders(self) -> list[float]:
        """Observed orders log(r_{k+1}/r_k)/log(r_k/r_{k-1}) over all increments."""
        out = []
        for r in self.residuals:
            r = np.asarray(r)
            for k in range(1, len(r) - 1):
                if r[k + 1] > 0 and r[k] > 0 and r[k] != r[k - 1]:
                    out.append(math.log(r[k + 1] / r[k]) / math.log(r[k] / r[k - 1]))
        return out


class SolidProblem:
    """Incompressible hyperelastic solid on its own (gmsh) mesh.

    Example:
        >>> sm = rounded_cilium(0.5, 0.02)
        >>> sp = SolidProblem(sm, G_I=1e4, force={"type": "rotating", "f0": 8e3, "omega": 1.0})
        >>> for t in np.linspace(0, 1, 21)[1:]:
        ...     rep = sp.solve(t)

    Args:
        solid: object with ``.mesh`` and ``.facet_tags`` (a ``geometry.SolidMesh``).
        G_I: modulus G_sI (Pa, > 0), or a mapping {cell tag: G_sI} giving each tagged part
            of the mesh its own modulus (e.g. the cilia of :func:`fsi_cutfem.geometry.cilia`,
            tags ``SOLID + i``); every cell tag of ``solid.cell_tags`` must be a key.
        G_II: modulus G_sII (Pa, >= 0; 0 is neo-Hookean), or a mapping like ``G_I``.
        force: force program (dict or :class:`ForceProgram`, see ``fsi_cutfem.actuation``).
        density: rho_s (kg m^-3, >= 0); 0 = quasi-static (the thesis default, inertialess).
        dt: initial time step (s); :meth:`step` sets it to t_new - t (Newmark step for
            density > 0, backward-Euler velocity otherwise).
        newmark: (beta, gamma) of the Newmark scheme; (1/4, 1/2) is unconditionally stable.
        formulation: ``"mixed"`` (P2/P1, default) or ``"penalty"`` (displacement only).
        degree: displacement degree (pressure degree is degree - 1 for ``"mixed"``).
        kappa: penalty bulk modulus (Pa) for ``"penalty"`` (default 1e4 G_I).
        clamped_tag, wet_tag: facet tags of the clamped base and the wet boundary.
        rtol, atol: after at least one iteration, Newton stops when
            ||R|| <= max(rtol ||R_0||, atol) (l2 norms, Pa m; default atol = 1e-13 (G_I + G_II),
            or 1e-13 kappa for ``"penalty"``: above the round-off floor of ~1e-16 G),
        stol: ... or when the last correction is below stol times the solution norm.
        max_iterations: Newton iterations per load increment (a failed increment is halved;
            the default 12 cuts wandering iterations short).
        min_increment: smallest load-increment fraction tried before giving up.
        extra_residual: callable ``(problem) -> ufl.Form`` added to the residual (e.g. an
            applied traction); its Jacobian is included.
        law: ``"neo_hookean"`` (default; Mooney-Rivlin with G_II > 0) or ``"svk"`` (St
            Venant-Kirchhoff, G_I its shear modulus; needs ``poisson_ratio`` < 1/2); mixed
            formulation only (:data:`fsi_cutfem.forms.solid.LAWS`).
        poisson_ratio: nu; 1/2 (default) is the incompressible solid of eq. 2.3. Below 1/2
            the pressure is the volumetric stress p = -lambda (J - 1), lambda = 2 G nu /
            (1 - 2 nu), G = G_I + G_II (:func:`fsi_cutfem.forms.solid.
            compressibility_residual`): a compressible neo-Hookean solid, Hooke's law with
            (lambda, G) at small strain. The body force stays per reference volume.
    """

    def __init__(self, solid, G_I: float, G_II: float = 0.0, *, force=None,
                 density: float = 0.0, dt: float | None = None,
                 newmark: tuple[float, float] = (0.25, 0.5), formulation: str = "mixed",
                 degree: int = 2, kappa: float | None = None, clamped_tag: int = CLAMPED,
                 wet_tag: int = WET, rtol: float = 1e-10, atol: float | None = None,
                 stol: float = 1e-10, max_iterations: int = 12, min_increment: float = 1.0 / 2**14,
                 extra_residual: Callable | None = None, law: str = "neo_hookean",
                 poisson_ratio: float = 0.5):
        GI_tags, GII_tags = self._per_tag(solid, G_I, G_II)
        if GI_tags is not None:  # checks, scales and tolerances use the largest moduli
            G_I = max(GI_tags.values())
            G_II = max(GII_tags.values())
        self._check(G_I=(G_I, 0.0, True), G_II=(G_II, 0.0, False), density=(density, 0.0, False),
                    rtol=(rtol, 0.0, True))
        if atol is None:  # above the round-off floor ~1e-16 x the largest modulus
            big = (kappa or 1e4 * G_I) if formulation == "penalty" else G_I + G_II
            atol = 1e-13 * big
        self._check(atol=(atol, 0.0, False))
        if formulation not in ("mixed", "penalty"):
            raise ValueError(f"formulation must be 'mixed' or 'penalty', got {formulation!r}")
        if degree not in (1, 2, 3) or (formulation == "mixed" and degree < 2):
            raise ValueError(f"degree must be 2 or 3 for 'mixed' (Taylor-Hood) and 1-3 for "
                             f"'penalty', got {degree}")
        beta, gamma = newmark
        if not (gamma >= 0.5 and beta >= 0.25 * (gamma + 0.5) ** 2):
            raise ValueError(f"newmark=(beta, gamma) must satisfy gamma >= 1/2 and beta >= "
                             f"(gamma + 1/2)^2 / 4 (unconditional stability), got {newmark}")
        if density > 0 and dt is not None:
            self._check(dt=(dt, 0.0, True))
        self.mesh = solid.mesh
        self.facet_tags = solid.facet_tags
        self.comm = self.mesh.comm
        self.G_I, self.G_II = float(G_I), float(G_II)  # the largest, with per-tag moduli
        #: {cell tag: (G_I, G_II)} when the moduli differ per tagged part, else None
        self.moduli_by_tag = (None if GI_tags is None else
                              {t: (GI_tags[t], GII_tags[t]) for t in sorted(GI_tags)})
        self.G = self.G_I + self.G_II
        self.model = "neo-hookean" if self.G_II == 0.0 else "mooney-rivlin"
        self.formulation = formulation
        if law not in sf.LAWS:
            raise ValueError(f"law must be one of {sf.LAWS}, got {law!r}")
        if isinstance(poisson_ratio, bool) or not (isinstance(poisson_ratio, (int, float))
                                                   and -1.0 < poisson_ratio <= 0.5):
            raise ValueError(f"poisson_ratio must be in (-1, 1/2], got {poisson_ratio!r}")
        if law == "svk" and poisson_ratio == 0.5:
            raise ValueError("the St Venant-Kirchhoff solid is compressible: give "
                             "poisson_ratio < 1/2")
        if (law != "neo_hookean" or poisson_ratio < 0.5) and formulation != "mixed":
            raise ValueError("a compressible law needs formulation='mixed'")
        if poisson_ratio < 0.5 and self.moduli_by_tag is not None:
            raise ValueError("a compressible solid takes one modulus (per-part moduli are "
                             "for the incompressible law)")
        self.law, self.poisson_ratio = law, float(poisson_ratio)
        #: the solid has a volumetric law (else it is incompressible, eq. 2.3)
        self.compressible = self.poisson_ratio < 0.5
        if self.compressible:
            self.model = "svk" if law == "svk" else (
                "compressible " + ("neo-hookean" if self.G_II == 0.0 else "mooney-rivlin"))
        self.density = float(density)
        self.newmark = (float(beta), float(gamma))
        self.rtol, self.atol, self.max_iterations = rtol, atol, int(max_iterations)
        self.stol = float(stol)
        self.min_increment = float(min_increment)
        self.clamped_tag, self.wet_tag = clamped_tag, wet_tag
        self.program: ForceProgram = force_program(force)
        self.t = 0.0
        m = self.mesh
        gdim = m.geometry.dim
        fdim = m.topology.dim - 1
        cell = m.basix_cell()

        # --- spaces -----------------------------------------------------------------------
        Pd = basix.ufl.element("Lagrange", cell, degree, shape=(gdim,))
        if formulation == "mixed":
            Pp = basix.ufl.element("Lagrange", cell, degree - 1)
            self.W = fem.functionspace(m, basix.ufl.mixed_element([Pd, Pp]))
            self.V, self._V_to_W = self.W.sub(0).collapse()
            self.Q, self._Q_to_W = self.W.sub(1).collapse()
        else:
            self.W = fem.functionspace(m, Pd)
            self.V, self._V_to_W = self.W, np.arange(
                (self.W.dofmap.index_map.size_local + self.W.dofmap.index_map.num_ghosts)
                * self.W.dofmap.index_map_bs, dtype=np.int32)
            self.Q = None
        #: index of each collapsed-V (displacement) / Q (pressure) dof in the mixed space W
        self.displacement_dofs = np.asarray(self._V_to_W, dtype=np.int32)
        self.pressure_dofs = (np.asarray(self._Q_to_W, dtype=np.int32) if self.Q is not None
                              else np.zeros(0, np.int32))
        self.w = fem.Function(self.W, name="solid_state")
        if formulation == "mixed":
            self.d, self._phat = ufl.split(self.w)
            self.w_test, q = ufl.TestFunctions(self.W)
        else:
            self.d, self._phat = self.w, None
            self.w_test, q = ufl.TestFunction(self.W), None
        # material parameters as Constants (one compiled kernel for all values), or DG0
        # fields when the tagged parts of the mesh have their own moduli
        if self.moduli_by_tag is None:
            self.c_GI = fem.Constant(m, self.G_I)
            self.c_GII = fem.Constant(m, self.G_II)
        else:
            self.c_GI, self.c_GII = self._tag_fields(solid)
        self.p_scale = fem.Constant(m, self.G)

        # --- measures, BCs ------------------------------------------------------------------
        self.dx = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 2 * degree + 2})
        self.ds = ufl.Measure("ds", domain=m, subdomain_data=self.facet_tags)
        self.ds_wet = self.ds(wet_tag)
        m.topology.create_connectivity(fdim, m.topology.dim)
        self.clamped_facets = self.facet_tags.find(clamped_tag)
        self.wet_facets = self.facet_tags.find(wet_tag)
        if self.comm.allreduce(len(self.clamped_facets), MPI.SUM) == 0:
            raise ValueError(f"no facets carry clamped_tag={clamped_tag}; the solid would be "
                             f"unconstrained (rigid-body modes)")
        self.d_bc = fem.Function(self.V, name="clamp_displacement")
        if formulation == "mixed":
            dofs = fem.locate_dofs_topological((self.W.sub(0), self.V), fdim,
                                               self.clamped_facets)
            self.bcs = [fem.dirichletbc(self.d_bc, dofs, self.W.sub(0))]
        else:
            dofs = fem.locate_dofs_topological(self.V, fdim, self.clamped_facets)
            self.bcs = [fem.dirichletbc(self.d_bc, dofs)]
        self.wet_dofs = fem.locate_dofs_topological(self.V, fdim, self.wet_facets)

        # --- loads --------------------------------------------------------------------------
        self.f_uniform = fem.Constant(m, np.zeros(gdim))   # N m^-3
        self.k_es = fem.Constant(m, 0.0)                   # N m^-1
        self.X = ufl.SpatialCoordinate(m)
        self.x_current = self.X + self.d
        f = self.f_uniform
        geo = self.program.geometry
        if geo is not None:
            f = f + sf.electrostatic_body_force(self.x_current, self.k_es,
                                                fem.Constant(m, geo.floor_y),
                                                fem.Constant(m, geo.dielectric),
                                                fem.Constant(m, geo.h_min))
        self.body_force = f

        # --- residual -----------------------------------------------------------------------
        w_ = self.w_test
        if formulation == "mixed" and self.compressible:
            p = self.p_scale * self._phat
            self.c_lambda = fem.Constant(m, sf.lame_lambda(self.G, self.poisson_ratio))
            Fv = ufl.variable(sf.deformation_gradient(self.d))
            P = sf.compressible_first_piola(Fv, p, law, self.c_GI, self._GII_ufl(),
                                            self.c_lambda)
            R = ufl.inner(P, ufl.grad(w_)) * self.dx
            R += self.p_scale * sf.compressibility_residual(self.d, p, q, law, self.c_lambda,
                                                            self.p_scale, self.dx)
        elif formulation == "mixed":
            p = self.p_scale * self._phat
            R = sf.elastic_residual(self.d, p, w_, self.c_GI, self._GII_ufl(), self.dx)
            R += self.p_scale * sf.incompressibility_residual(self.d, q, self.dx)
        else:
            kap = 1e4 * self.G_I if kappa is None else float(kappa)
            self.kappa = kap
            Fv = ufl.variable(sf.deformation_gradient(self.d))
            self.c_kappa = fem.Constant(m, kap)
            R = ufl.inner(ufl.diff(sf.penalty_strain_energy(Fv, self.c_GI, self.c_kappa), Fv),
                          ufl.grad(w_)) * self.dx
        R += sf.body_force_residual(f, w_, self.dx)
        self.dt = fem.Constant(m, float(dt) if dt else 1.0)
        self.d_n = fem.Function(self.V, name="d_n")
        self.v_n = fem.Function(self.V, name="velocity")
        self.a_n = fem.Function(self.V, name="acceleration")
        if self.density > 0:
            a, _ = sf.newmark_update(self.d, self.d_n, self.v_n, self.a_n, self.dt, beta, gamma)
            self.c_rho = fem.Constant(m, self.density)
            R += sf.inertia_residual(self.c_rho, a, w_, self.dx)
        if extra_residual is not None:
            R += extra_residual(self)
        self.residual_form = R
        self.jacobian_form = ufl.derivative(R, self.w, ufl.TrialFunction(self.W))
        self.residual = fem.form(R)
        self.jacobian = fem.form(self.jacobian_form)

        # --- linear algebra -----------------------------------------------------------------
        self._A = fpetsc.create_matrix(self.jacobian)
        self._b = fpetsc.create_vector(self.W)
        self._dx = fpetsc.create_vector(self.W)
        self._ksp = PETSc.KSP().create(self.comm)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self._applied = self._loads_now()

    # ------------------------------------------------------------------------------------
    @staticmethod
    def _per_tag(solid, G_I, G_II):
        """(G_I, G_II) per cell tag as dicts when either is a mapping, else (None, None)."""
        from collections.abc import Mapping
        if not isinstance(G_I, Mapping) and not isinstance(G_II, Mapping):
            return None, None
        ct = getattr(solid, "cell_tags", None)
        if ct is None:
            raise ValueError("per-tag moduli need a solid with cell_tags")
        ncell = solid.mesh.topology.index_map(solid.mesh.topology.dim).size_local
        tags = set(np.unique(ct.values[ct.indices < ncell]).tolist())
        tags = set().union(*solid.mesh.comm.allgather(tags))
        out = []
        for name, G, strict in (("G_I", G_I, True), ("G_II", G_II, False)):
            Gm = dict(G) if isinstance(G, Mapping) else dict.fromkeys(tags, G)
            missing = tags - set(Gm)
            if missing:
                raise ValueError(f"{name} has no modulus for the cell tags {sorted(missing)} "
                                 f"(the mesh has tags {sorted(tags)})")
            extra = set(Gm) - tags
            if extra:
                raise ValueError(f"{name} names cell tags {sorted(extra)} that the mesh does "
                                 f"not have (tags {sorted(tags)})")
            for t, v in Gm.items():
                SolidProblem._check(**{f"{name}[{t}]": (v, 0.0, strict)})
            out.append({int(t): float(v) for t, v in Gm.items()})
        if ct.indices[ct.indices < ncell].size != ncell:
            raise ValueError("per-tag moduli need a cell tag on every cell")
        return out[0], out[1]

    def _tag_fields(self, solid):
        """DG0 fields of G_I and G_II from the cell tags."""
        V0 = fem.functionspace(self.mesh, ("DG", 0))
        fields = []
        for k, name in ((0, "G_I"), (1, "G_II")):
            f = fem.Function(V0, name=name)
            ct = solid.cell_tags
            for t, mod in self.moduli_by_tag.items():
                cells = ct.indices[ct.values == t]
                f.x.array[V0.dofmap.list[cells].ravel()] = mod[k]
            f.x.scatter_forward()
            fields.append(f)
        return fields

    def _GII_ufl(self):
        return 0.0 if self.G_II == 0.0 else self.c_GII

    @staticmethod
    def _check(**kw):
        for k, (v, lo, strict) in kw.items():
            ok = isinstance(v, (int, float)) and math.isfinite(v) and (v > lo if strict
                                                                       else v >= lo)
            if not ok:
                raise ValueError(f"{k} must be {'>' if strict else '>='} {lo} and finite, "
                                 f"got {v!r}")

    # --- loads and BCs ----------------------------------------------------------------------
    def set_clamp_displacement(self, value: Callable | None) -> None:
        """Prescribe the base displacement d_D(X) (m) as a callable x -> (2, n) array, or 0."""
        if value is None:
            self.d_bc.x.array[:] = 0.0
        else:
            self.d_bc.interpolate(value)

    def _loads_now(self):
        return (self.f_uniform.value.copy(), float(self.k_es.value), self.d_bc.x.array.copy())

    def _set_loads(self, loads):
        fu, k, dbc = loads
        self.f_uniform.value[:] = fu
        self.k_es.value = k
        self.d_bc.x.array[:] = dbc

    def set_time(self, t: float) -> None:
        """Evaluate the force program at time t (s) into the load constants."""
        fu, k = self.program(t)
        self.f_uniform.value[:] = fu
        self.k_es.value = k
        self.t = float(t)

    # --- Newton --------------------------------------------------------------------------
    def _residual_vector(self):
        b = self._b
        with b.localForm() as bl:
            bl.set(0.0)
        fpetsc.assemble_vector(b, self.residual)
        fpetsc.apply_lifting(b, [self.jacobian], bcs=[self.bcs], x0=[self.w.x.petsc_vec],
                             alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, self.bcs, x0=self.w.x.petsc_vec, alpha=-1.0)
        return b

    def _newton(self, history: list, corrections: list | None = None) -> bool:
        x = self.w.x.petsc_vec
        r0 = None
        for it in range(self.max_iterations + 1):
            b = self._residual_vector()
            r = b.norm()
            history.append(r)
            if not math.isfinite(r):
                return False
            if r0 is None:
                r0 = r
            if (it > 0 or r == 0.0) and r <= max(self.rtol * r0, self.atol):
                return True   # at least one iteration: tiny loads still get solved
            if it > 0 and self._dx.norm() <= self.stol * max(x.norm(), 1e-300):
                return True
            if it == self.max_iterations or r > 1e8 * max(r0, self.atol):
                return False
            self._A.zeroEntries()
            fpetsc.assemble_matrix(self._A, self.jacobian, bcs=self.bcs)
            self._A.assemble()
            self._ksp.setOperators(self._A)
            self._ksp.solve(b, self._dx)
            if self._ksp.getConvergedReason() < 0:
                return False
            x.axpy(-1.0, self._dx)
            self.w.x.scatter_forward()
            if corrections is not None:
                corrections.append(self._dx.norm())
        return False

    def solve(self, t: float | None = None, max_increment: float = 1.0) -> NewtonReport:
        """Solve the (quasi-static or one implicit time step) nonlinear problem at time t.

        If Newton fails from the previous state, the change of loads (force program values and
        prescribed base displacement) is applied in adaptively halved increments.

        Args:
            t: time (s) at which the force program is evaluated; ``None``: the current time.
            max_increment: largest load-increment fraction (0 < . <= 1).

        Raises:
            SolidNewtonError: Newton failed even with increments of ``min_increment``; the
                message names the parameters to change.
        """
        t0 = time.perf_counter()
        old = self._applied
        x_old = self.w.x.array.copy()
        self.set_time(self.t if t is None else t)
        target = self._loads_now()
        rep = NewtonReport()
        s, ds = 0.0, min(1.0, float(max_increment))
        while s < 1.0 - 1e-14:
            ds = min(ds, 1.0 - s)
            s_try = s + ds
            self._set_loads(tuple(o + s_try * (n - o) for o, n in zip(old, target)))
            x_start = self.w.x.array.copy()
            hist: list = []
            corr: list = []
            ok = self._newton(hist, corr)
            if ok:
                rep.residuals.append(hist)
                rep.corrections.append(corr)
                rep.increments.append(ds)
                rep.iterations += len(hist) - 1
                s = s_try
                if len(hist) - 1 <= 4:
                    ds *= 2.0
            else:
                log.info("solid Newton failed at increment %.4g (residuals %s); halving",
                         ds, ["%.2e" % h for h in hist])
                self.w.x.array[:] = x_start
                ds *= 0.5
                if ds < self.min_increment:
                    self.w.x.array[:] = x_old
                    self._set_loads(old)
                    raise SolidNewtonError(
                        f"solid Newton did not converge at t={self.t} (G_I={self.G_I}, "
                        f"last residuals {['%.2e' % h for h in hist]}) even with load "
                        f"increments of {ds * 2:.3g}: reduce the time step / load change per "
                        f"solve, lower min_increment, or raise max_iterations "
                        f"(={self.max_iterations})")
        self._applied = target
        rep.seconds = time.perf_counter() - t0
        return rep

    def step(self, t_new: float) -> NewtonReport:
        """Advance to t_new > t: quasi-static solve or one Newmark step of size t_new - t.

        After convergence the history is updated: d_n = d; the velocity (:meth:`velocity`, the
        solid velocity the kinematic coupling u = d' needs) is the Newmark velocity for
        inertial problems and the backward-Euler difference (d - d_n) / dt otherwise.
        """
        dt = t_new - self.t
        self._check(dt=(dt, 0.0, True))
        self.dt.value = dt
        rep = self.solve(t_new)
        self.accept_step(dt)
        return rep

    def accept_step(self, dt: float) -> None:
        """Update the history after a converged step of size dt (also called by a coupled
        solver that solved the step itself): d_n = d, and the Newmark velocity and
        acceleration (inertial) or the backward-Euler velocity (quasi-static)."""
        d = self.w.x.array[self._V_to_W]
        dn, vn, an = self.d_n.x.array, self.v_n.x.array, self.a_n.x.array
        if self.density > 0:
            beta, gamma = self.newmark
            a = (d - dn - dt * vn) / (beta * dt * dt) - (0.5 / beta - 1.0) * an
            self.v_n.x.array[:] = vn + dt * ((1.0 - gamma) * an + gamma * a)
            self.a_n.x.array[:] = a
        else:
            self.v_n.x.array[:] = (d - dn) / dt
        self.d_n.x.array[:] = d

    def history_state(self) -> dict:
        """d_n, v_n, a_n (copies; checkpoints and step rejection of a coupled solver)."""
        return {"d_n": self.d_n.x.array.copy(), "v_n": self.v_n.x.array.copy(),
                "a_n": self.a_n.x.array.copy()}

    def set_history_state(self, st: dict) -> None:
        for k in ("d_n", "v_n", "a_n"):
            getattr(self, k).x.array[:] = st[k]

    def velocity(self) -> fem.Function:
        """Solid velocity d' (m s^-1) at the current time level on ``V`` (a copy; set by
        :meth:`step`)."""
        v = fem.Function(self.V, name="velocity")
        v.x.array[:] = self.v_n.x.array
        return v

    def set_initial_velocity(self, value: Callable) -> None:
        """Initial velocity v_0(X) (m s^-1) for inertial runs (a_0 is left 0: consistent when
        the initial state is stress free, unloaded and Grad v_0 has zero determinant)."""
        self.v_n.interpolate(value)

    # --- assembled blocks for the coupling -------------------------------------------------
    def assemble_residual(self) -> PETSc.Vec:
        """Residual vector R(w) with BC rows set to the BC mismatch (a new PETSc Vec)."""
        return self._residual_vector().copy()

    def assemble_jacobian(self) -> PETSc.Mat:
        """Jacobian dR/dw with BC rows/columns replaced by identity (a new PETSc Mat)."""
        A = fpetsc.assemble_matrix(self.jacobian, bcs=self.bcs)
        A.assemble()
        return A

    def wet_traction_form(self, traction) -> ufl.Form:
        """UFL residual term +(w, traction)_Gamma_wet of thesis eq. 4.43 on the reference wet
        boundary (``traction``: the weak fluid traction n_f . sigma_f as a nominal traction,
        N m^-2 of reference boundary; see :func:`fsi_cutfem.forms.solid.wet_traction_residual`).
        Pass it through ``extra_residual`` to include it in the solid's residual/Jacobian."""
        return sf.wet_traction_residual(traction, self.w_test, self.ds_wet)

    # --- fields and interface data ---------------------------------------------------------
    def displacement(self) -> fem.Function:
        """Displacement d (m) as a Function on the collapsed P2 space ``V`` (a copy)."""
        u = fem.Function(self.V, name="displacement")
        u.x.array[:] = self.w.x.array[self._V_to_W]
        return u

    def element_quality(self) -> tuple[float, np.ndarray]:
        """Smallest det F = det(dx/dX) of the current geometry over a lattice of points in
        every owned cell (1 undeformed, ~1 incompressible; -> 0 where an element collapses),
        and the current position of that point.

        A tightly folded incompressible cilium can crease on the compressed side of its fold
        (a surface instability of the neo-Hookean material) at the scale of the mesh; the
        element at the crease collapses long before the rest. Used to say so when a run
        stops (raise ``cilium.cells_across``).
        """
        msh = self.mesh
        gdm = msh.geometry.dofmaps[0]
        if getattr(self, "_quality_tab", None) is None:
            deg = msh.geometry.cmaps[0].degree
            el = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, deg,
                                      basix.LagrangeVariant.equispaced)
            pts = basix.create_lattice(basix.CellType.triangle, 6, basix.LatticeType.equispaced,
                                       True)
            tab = el.tabulate(1, pts)[:, :, :, 0]  # (3, npts, ndofs)
            X = msh.geometry.x[:, :2][gdm]
            J0 = np.einsum("dpk,ckj->cpjd", tab[1:], X)
            self._quality_tab = (tab, J0[..., 0, 0] * J0[..., 1, 1] - J0[..., 0, 1] * J0[..., 1, 0])
        tab, det0 = self._quality_tab
        d = self.displacement()
        bs = d.function_space.dofmap.index_map_bs
        x = msh.geometry.x[:, :2].copy()
        dofs = d.function_space.dofmap.list
        x[gdm.ravel()] += d.x.array.reshape(-1, bs)[dofs.ravel(), :2]
        xc = x[gdm]
        J = np.einsum("dpk,ckj->cpjd", tab[1:], xc)
        ratio = (J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]) / det0
        nown = msh.topology.index_map(2).size_local
        ratio = ratio[:nown]
        if ratio.size == 0:
            return math.inf, np.full(2, np.nan)
        c, q = np.unravel_index(np.argmin(ratio), ratio.shape)
        return float(ratio[c, q]), np.einsum("k,kj->j", tab[0, q], xc[c])

    def pressure(self) -> fem.Function:
        """Solid pressure p_s (Pa) on the P1 space ``Q`` (mixed formulation only)."""
        if self.Q is None:
            raise ValueError("pressure() needs formulation='mixed'")
        p = fem.Function(self.Q, name="pressure")
        p.x.array[:] = self.G * self.w.x.array[self._Q_to_W]
        return p

    def stress_expression(self):
        """UFL Cauchy stress sigma_s (Pa) of eq. 2.10 at the current state."""
        F = ufl.variable(sf.deformation_gradient(self.d))
        if self.formulation == "mixed" and self.compressible:
            P = sf.compressible_first_piola(F, self.p_scale * self._phat, self.law, self.c_GI,
                                            self._GII_ufl(), self.c_lambda)
            return P * F.T / ufl.det(F)
        if self.formulation == "mixed":
            return sf.cauchy_stress(F, self.p_scale * self._phat, self.c_GI, self._GII_ufl())
        P = ufl.diff(sf.penalty_strain_energy(F, self.c_GI, self.c_kappa), F)
        return P * F.T / ufl.det(F)

    def stress(self, degree: int = 1) -> fem.Function:
        """Cauchy stress (Pa) interpolated into a DG tensor space of ``degree``."""
        T = fem.functionspace(self.mesh, ("DG", degree, (2, 2)))
        s = fem.Function(T, name="cauchy_stress")
        s.interpolate(fem.Expression(self.stress_expression(), T.element.interpolation_points))
        return s

    def wet_reference_coordinates(self) -> np.ndarray:
        """Reference coordinates X (m) of the displacement dofs on the wet boundary, (n, 2)
        (local dofs incl. ghosts, in the order of ``wet_dofs``)."""
        return self.V.tabulate_dof_coordinates()[self.wet_dofs, :2]

    def wet_current_coordinates(self) -> np.ndarray:
        """Current coordinates X + d (m) of the wet-boundary displacement dofs, (n, 2)."""
        d = self.w.x.array[self._V_to_W].reshape(-1, 2)
        return self.wet_reference_coordinates() + d[self.wet_dofs]

    def evaluate_displacement(self, points: np.ndarray) -> np.ndarray:
        """Displacement (m) at reference points (n, 2), the same on every rank (collective)."""
        pts = np.zeros((len(points), 3))
        pts[:, :2] = np.asarray(points, dtype=float).reshape(-1, 2)
        u = self.displacement()
        tree = dolfinx.geometry.bb_tree(self.mesh, self.mesh.topology.dim)
        cand = dolfinx.geometry.compute_collisions_points(tree, pts)
        coll = dolfinx.geometry.compute_colliding_cells(self.mesh, cand, pts)
        vals = np.zeros((len(pts), 2))
        found = np.zeros(len(pts))
        ncell = self.mesh.topology.index_map(self.mesh.topology.dim).size_local
        for i in range(len(pts)):
            cells = [c for c in coll.links(i) if c < ncell]
            if cells:
                vals[i] = u.eval(pts[i], np.array(cells[:1], dtype=np.int32))
                found[i] = 1.0
        vals = self.comm.allreduce(vals, MPI.SUM)
        found = self.comm.allreduce(found, MPI.SUM)
        if np.any(found == 0):
            raise ValueError(f"points {pts[found == 0, :2]} are outside the solid mesh")
        return vals / found[:, None]

    def detF_error(self) -> tuple[float, float]:
        """(||det F - 1||_L2 (m), the same divided by sqrt(area)), all ranks."""
        J = ufl.det(sf.deformation_gradient(self.d))
        e = fem.assemble_scalar(fem.form((J - 1.0) ** 2 * self.dx))
        a = fem.assemble_scalar(fem.form(fem.Constant(self.mesh, 1.0) * self.dx))
        e, a = self.comm.allreduce(e, MPI.SUM), self.comm.allreduce(a, MPI.SUM)
        return math.sqrt(e), math.sqrt(e / a)

    def num_cells(self) -> int:
        """Global number of cells."""
        return self.mesh.topology.index_map(self.mesh.topology.dim).size_global
