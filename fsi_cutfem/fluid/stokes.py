"""Stokes flow on a cut fluid domain with a weakly imposed interface velocity (section 4.2).

P2/P1 Taylor-Hood on the fixed background triangulation, integrated over the fluid part
only (runtime rules on cut cells). The velocity u = u_fs on Gamma_fs is imposed by one of

* ``gw_modified`` (default): modified Gerstenberger-Wall, eqs (4.27)-(4.33), stabilisation
  viscosity kappa (kappa = eta gives the original scheme for a Newtonian fluid);
* ``gw_original``: original Gerstenberger-Wall with the extra stress (4.23)-(4.26);
* ``nitsche``: symmetric Nitsche with penalty gamma eta / h.

The fictitious-domain Lagrange-multiplier baseline (section 4.2.1) is
:class:`fsi_cutfem.fluid.lagrange.FictitiousDomainLM`. Strong Dirichlet data on tagged outer
boundary facets, the pressure fixed at one point, dofs without fluid in their support
constrained to zero, MUMPS direct solve (or GMRES + ILU as an option).
"""

from __future__ import annotations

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
from fsi_cutfem.coupling.weak_dirichlet import (GWLocal, add_cell_matrices,
                                                pressure_cell_dofs, velocity_cell_dofs)
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.forms.fluid import newtonian_stress, stokes_volume
from fsi_cutfem.forms.interface import consistency_traction, nitsche_terms
from fsi_cutfem.forms.interface import interface_continuity as interface_continuity_form
from fsi_cutfem.forms.stabilization import ghost_penalty as ghost_penalty_form
from fsi_cutfem.forms.stabilization import pressure_ghost_penalty
from fsi_cutfem.solvers.linear import block_values, nest_to_aij, solve_direct

__all__ = ["METHODS", "DEFAULT_GHOST_PENALTY", "GW_MASS_FLOOR", "StokesResult", "CutStokes", "outer_bcs", "taylor_hood_space", "solve_direct"]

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


def taylor_hood_space(msh: dolfinx.mesh.Mesh) -> fem.FunctionSpace:
    """Mixed P2 (vector) / P1 space on the background mesh."""
    el = basix.ufl.mixed_element([basix.ufl.element("Lagrange", msh.basix_cell(), 2, shape=(2,)),
                                  basix.ufl.element("Lagrange", msh.basix_cell(), 1)])
    return fem.functionspace(msh, el)


@dataclass
class StokesResult:
    """A solved Stokes state with its cost breakdown [s] and solver information."""

    w: fem.Function
    timings: dict = field(default_factory=dict)
    dofs: int = 0
    ksp_reason: int = 0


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
        eta: viscosity [Pa s].
        method: one of :data:`METHODS`.
        kappa: GW stabilisation viscosity (``gw_modified``); default ``eta``.
        u_fs: interface velocity, callable x[..., 2] -> [..., 2]; default no-slip (0).
        dirichlet: ``(facet_tags, {tag: callable(x[2, n]) -> values[2, n]})`` strong
            velocity data on outer boundary facets.
        pressure_point: (point, value) where the pressure is fixed, or None.
        pressure_mean: mean pressure over Omega_f [Pa] imposed with a Lagrange multiplier
            (alternative to ``pressure_point``; use one of the two when the velocity is
            prescribed on the whole boundary).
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
            small-cuts and convergence.
        gw_mass_floor: delta in M(K_f) + delta M(K) for the local GW mass (see
            :class:`~fsi_cutfem.coupling.weak_dirichlet.GWLocal`); 0 is the thesis' scheme.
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
    """

    def __init__(self, msh, boundary: SolidBoundary, eta: float, method: str = "gw_modified",
                 kappa: float | None = None, u_fs: Callable | None = None,
                 dirichlet=None, pressure_point=None, degree: int = 4,
                 nitsche_gamma: float = 20.0, solver: str = "mumps",
                 ghost_penalty: tuple[float, float] | None | str = "default",
                 pressure_mean: float | None = None, gw_mass_floor: float = GW_MASS_FLOOR,
                 gw_e_degree: int = 2, pressure_bcs=None, interface_continuity: bool = False):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if not (eta > 0 and np.isfinite(eta)):
            raise ValueError(f"eta must be a positive viscosity [Pa s], got {eta}")
        kappa = eta if kappa is None else kappa
        if not (kappa > 0 and np.isfinite(kappa)):
            raise ValueError(f"kappa must be positive (kappa/eta in [0.1, 200] is accurate), "
                             f"got {kappa}")
        self.msh, self.eta, self.kappa, self.method = msh, float(eta), float(kappa), method
        self.solver = solver
        self.u_fs = u_fs
        self.dirichlet = dirichlet
        self.pressure_point = pressure_point
        if pressure_point is not None and pressure_mean is not None:
            raise ValueError("give pressure_point or pressure_mean, not both")
        self.pressure_mean = pressure_mean
        self.gw_mass_floor = float(gw_mass_floor)
        self.gw_e_degree = int(gw_e_degree)
        t0 = time.perf_counter()
        self.ci = CutIntegration(msh, boundary, degree=degree)
        self.timings = {"cut": time.perf_counter() - t0}
        self.W = taylor_hood_space(msh)
        self.w = fem.Function(self.W, name="w")
        W = self.W
        u, p = ufl.TrialFunctions(W)
        v, q = ufl.TestFunctions(W)
        ci = self.ci
        n = ci.n
        self._ufs_pd = ci.point_data((2,), "u_fs", self._ufs_values)
        eta_c = fem.Constant(msh, self.eta)
        a = stokes_volume(u, p, v, q, eta_c, ci.dx)
        L = None
        if method == "gw_modified":
            a = a + consistency_traction(v, u, p, eta_c, n, ci.dGamma)
        elif method == "nitsche":
            h = ufl.CellDiameter(msh)
            an, L = nitsche_terms(u, p, v, q, eta_c, n, ci.dGamma, nitsche_gamma, h,
                                  u_fs=self._ufs_pd)
            a = a + an
        if interface_continuity:
            if method == "nitsche":
                raise ValueError("interface_continuity is for the GW schemes (symmetric "
                                 "Nitsche already has its pressure term)")
            ac, L = interface_continuity_form(q, u, n, ci.dGamma, u_fs=self._ufs_pd)
            a = a + ac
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
            a = a + ghost_penalty_form(u, p, v, q, eta_c, ci.dS_gp, gu, gp)
        self.ghost_penalty = ghost_penalty
        if L is None:
            L = ufl.inner(fem.Constant(msh, np.zeros(2)), v) * ci.dx
        if pressure_bcs is not None:
            ft, data = pressure_bcs
            ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
            nn = ufl.FacetNormal(msh)
            for tag, pv in data.items():
                if not np.isfinite(pv):
                    raise ValueError(f"pressure_bcs[{tag}] must be finite, got {pv}")
                # -(v, t)_{Gamma_N} with t = -p n moves to the right-hand side as -p (v . n)
                L = L - fem.Constant(msh, float(pv)) * ufl.dot(v, nn) * ds(tag)
        self.a = ci.form(a)
        self.L = ci.form(L)
        if pressure_mean is not None:
            self._mean_form = ci.form(q * ci.dx)
            self._area_form = ci.form(fem.Constant(msh, 1.0) * ci.dx)
        self._setup_bcs()
        self._pattern = None  # persistent matrix of assemble(reuse=True), see _reusable_matrix
        self._pattern_compiled = None  # its (data-independent) compiled pattern form
        self._pattern_facets = np.zeros(0, np.int32)
        self.pattern_version = 0

    # ------------------------------------------------------------------------------------
    def _ufs_values(self, x, n, seg, t):
        if self.u_fs is None:
            return np.zeros(x.shape)
        return np.asarray(self.u_fs(x), dtype=np.float64)

    def _setup_bcs(self):
        self._outer_bcs = outer_bcs(self.W, self.dirichlet, self.pressure_point)
        self._refresh_inactive()

    def _refresh_inactive(self):
        self.inactive = inactive_dofs(self.W, self.ci.cell_class)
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
        new = np.setdiff1d(gp, self._pattern_facets)
        if self._pattern is not None and self.msh.comm.allreduce(new.size, MPI.SUM) == 0:
            return self._pattern
        if self._pattern is not None:
            self._pattern.destroy()
        self._pattern_facets = np.union1d(self._pattern_facets, gp).astype(np.int32)
        u, _ = ufl.TrialFunctions(self.W)
        v, _ = ufl.TestFunctions(self.W)
        # a dolfinx sparsity pattern couples all dofs of a cell (facet: of both cells),
        # whatever blocks of the mixed element the integrand uses
        form = ufl.inner(u, v) * ufl.dx
        subdomains = {}  # dx: all owned cells (dolfinx's default for the unmarked integral)
        if self.ghost_penalty is not None:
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
        """Assemble the system matrix and right-hand side (with all constraints).

        Args:
            reuse: assemble into the persistent matrix of :meth:`_reusable_matrix` (same
                object and sparsity from call to call; the caller must not destroy it)
                instead of a new matrix with this cut's sparsity.
        """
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

    def system(self):
        """The matrix and right-hand side actually solved, and a function to store x.

        With ``pressure_mean`` the system is augmented by one multiplier row/column
        [[A, c], [c^T, 0]] [x; mu] = [b; m |Omega_f|], c_i = (q_i, 1)_{Omega_f}, which fixes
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
        comm = self.msh.comm
        cvec = self._mean_form.assemble_vector()
        c = cvec.getArray(readonly=True).copy()
        c[self._bc_mask[: c.size]] = 0.0  # constrained dofs keep their identity rows
        area = self._area_form.assemble_scalar()
        n_loc, N = A.getLocalSize()[0], A.getSize()[0]
        one = 1 if comm.rank == 0 else 0
        C = PETSc.Mat().createAIJ(((n_loc, N), (one, 1)), nnz=(1, 1), comm=comm)
        r0 = A.getOwnershipRange()[0]
        for i in np.flatnonzero(c != 0):
            C.setValue(r0 + int(i), 0, c[i])
        C.assemble()
        Ct = C.copy().transpose()
        Kc, rhs, isr, K = nest_to_aij([[A, C], [Ct, None]],
                                      [b.getArray(readonly=True),
                                       np.full(one, self.pressure_mean * area)], comm)

        def store(x):
            self.w.x.array[: imap.size_local] = block_values(x, isr[0])[: imap.size_local]
            self.w.x.scatter_forward()
        return Kc, rhs, store, [A, b, C, Ct, K, cvec]

    def solve(self) -> StokesResult:
        """Assemble and solve; the solution is in ``self.w`` (u = w.sub(0), p = w.sub(1))."""
        K, rhs, store, extra = self.system()
        x = K.createVecRight()
        reason = solve_direct(K, rhs, x, self.solver, self.timings)
        store(x)
        for m in [K, rhs, x, *extra]:
            m.destroy()
        return StokesResult(self.w, dict(self.timings), self.W.dofmap.index_map.size_global,
                            reason)

    def stabilization_flux_form(self, psi: fem.Function):
        """-j_p(p_h, psi) as a compiled functional (updated on every re-cut), or None without
        a pressure ghost penalty: the stabilisation part of the discrete mass balance tested
        with psi (see :func:`fsi_cutfem.forms.stabilization.pressure_ghost_penalty`), which
        :class:`fsi_cutfem.metrics.SectionFlux` adds to keep its fluxes exactly conservative
        when a section's ramp cells touch ghost-penalty facets."""
        if self.ghost_penalty is None or self.ghost_penalty[1] == 0:
            return None
        ph = ufl.split(self.w)[1]
        eta_c = fem.Constant(self.msh, self.eta)
        return self.ci.form(pressure_ghost_penalty(ph, psi, eta_c, self.ci.dS_gp,
                                                   self.ghost_penalty[1]))

    # ------------------------------------------------------------------------------------
    def l2_errors(self, u_exact, p_exact) -> tuple[float, float]:
        """Relative L2 errors (4.58), (4.59) over Omega_f for UFL exact solutions."""
        uh, ph = ufl.split(self.w)
        ci = self.ci
        vals = []
        for expr in (ufl.inner(uh - u_exact, uh - u_exact), ufl.inner(u_exact, u_exact),
                     (ph - p_exact) ** 2, p_exact ** 2):
            vals.append(ci.form(expr * ci.dx, follow=False).assemble_scalar())
        return float(np.sqrt(vals[0] / vals[1])), float(np.sqrt(vals[2] / vals[3]))

    def interface_force(self) -> np.ndarray:
        """Force of the fluid on the solid, F = -int_Gamma t ds, from the method's weak traction.

        t = n . sigma(u, p) + 2 kappa n . (E - D) (modified GW), n . sigma_hat (original GW),
        n . sigma - gamma eta / h (u - u_fs) (Nitsche); n points out of the fluid.
        """
        uh, ph = ufl.split(self.w)
        ci = self.ci
        sig = newtonian_stress(uh, ph, self.eta)
        F = np.array([ci.form(ufl.dot(sig, ci.n)[i] * ci.dGamma, follow=False).assemble_scalar()
                      for i in range(2)])
        if self.method in ("gw_modified", "gw_original"):
            F += self._gw_traction_correction()
        elif self.method == "nitsche":
            raise NotImplementedError("Nitsche force: use a GW method for interface forces")
        return -F

    def _gw_traction_correction(self) -> np.ndarray:
        """int_Gamma 2 kappa n . (E - D) ds (both GW variants: for kappa = eta they coincide)."""
        cells = self.ci.cut.volume.cells
        kappa = self.kappa if self.method == "gw_modified" else self.eta
        gw = self._gw()
        vd = velocity_cell_dofs(self.W, cells).reshape(cells.size, 12)
        u_loc = self.w.x.array[vd]
        Hu = np.einsum("cei,ci->ce", gw.H, u_loc) - gw.h_of(self._ufs_at_interface())
        e = gw.e_minus_d(Hu).reshape(cells.size, gw.nb, 3)  # (k, s)

        # n . (E - D) at the interface points: sum_k,s e_ks lambda_k (S_s n)
        val = np.einsum("cks,cqk,cqsj,cq->j", e, gw._li, gw._Sn, gw._wi)
        return self.msh.comm.allreduce(2.0 * kappa * val, MPI.SUM)
