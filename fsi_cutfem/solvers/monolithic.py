"""Monolithic inertialess FSI on cut cells (thesis 4.2.4, eqs 4.35-4.44; 4.4; 6.1).

Unknowns: fluid velocity/pressure (u, p_f) on the fixed background mesh (P2/P1, cut by the
current solid boundary) and solid displacement/pressure (d, p_s) on the solid's own mesh
(P2/P1, total Lagrangian). With n the normal out of the fluid and the solid velocity
d_dot = (d - d_n) / dt (backward Euler, 4.37), the residuals are

  fluid   (D(v), sigma_f) - (q, div u) - (v, n . sigma_f)_Gamma
          + 2 kappa H(v)^T M^-1 H(u - d_dot)                             (4.40-4.42, 4.33)
  solid   R_s(d, p_s; w, r) + (w, t_f)_Gamma,  t_f = n . sigma_f + 2 kappa n . (E - D)
          = ... + (w, n . sigma_f)_Gamma - 2 kappa H(w)^T M^-1 H(u - d_dot)   (4.43)

(see :mod:`fsi_cutfem.forms.interface` for the sign of the kappa term), sigma_f the fluid
model's stress (:mod:`fsi_cutfem.forms.rheology`; eq. 6.1 for a generalised Newtonian fluid,
whose traction and its derivative at the interface points come from
:func:`fsi_cutfem.fluid.models.stress_and_tangent`, and whose kappa may be the local viscosity
per cut cell, differentiated exactly). By default two
consistent additions to the thesis scheme make the fluid volume balance exact across the
moving solid: d_dot is replaced by the geometrically conservative u_s* = d_dot + alpha n
(:meth:`MonolithicFSI._interface_velocity_terms`), and the continuity equation gains
(q, (u - u_s*) . n)_Gamma (:func:`fsi_cutfem.forms.interface.interface_continuity`); the
thesis scheme is ``gcl=False, interface_continuity=False``. The fluid traction
enters the solid equation, so the dynamic condition holds weakly and the tractions cancel for
rigid test motions (momentum conservation). All Gamma integrals use the interface rule of the
current cut: each interface point carries its solid facet and parameter, i.e. its reference
coordinates on the solid mesh, so the solid basis is evaluated there exactly
("evaluation matrix" Q: point values x solid dofs).

Jacobian and interface motion: every Newton iteration re-cuts the fluid mesh with the current
solid boundary X + d and rebuilds all blocks; the Jacobian holds the geometry (cut cells,
points, normals) fixed at the current iterate and differentiates only through the field
values. The neglected shape derivative makes Newton converge linearly, with a contraction
rate set by how much the interface moves per iteration (small here: the coupling residual
is dominated by the field terms); the residual is recomputed on the new geometry, so the
converged solution is exact for the discrete problem.

Parallel layout: the fluid is distributed; the solid mesh is small and replicated on every
rank (COMM_SELF), its unknowns owned by rank 0 in the global system. Blocks are assembled
as PETSc AIJ matrices (off-process rows go through PETSc's stash), combined in a MatNest
and factorised by MUMPS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import basix
import numpy as np
import scipy.sparse
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc as fpetsc
from fsi_cutfem.assembly.gerstenberger_wall import (SYM_BASIS, GWLocal, add_cell_matrices,
                                                     pressure_cell_dofs,
                                                velocity_cell_dofs)
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.cut.cutter import DegenerateCutError
from fsi_cutfem.fluid.models import as_model, stress_and_tangent
from fsi_cutfem.fluid.stokes import CutStokes, FluidNewtonError
from fsi_cutfem.linalg import DirectSolver, block_values, nest_to_aij
from fsi_cutfem.logging import get_logger

_log = get_logger(__name__)

__all__ = ["ThinSolidError", "FSINewtonError", "MonolithicFSI", "StepReport"]


class ThinSolidError(ValueError):
    """A fluid cell holds fluid on two sides of the solid (needs a finer fluid mesh)."""


class FSINewtonError(RuntimeError):
    """The monolithic Newton iteration failed (the message names what to change)."""


@dataclass
class StepReport:
    t: float
    iterations: int
    residuals: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    max_move: float = 0.0  # largest solid node displacement in the step [m]
    factorizations: int = 0
    # Newton iterations of the starts that failed before the one that converged (the
    # predicted one, the last state: see MonolithicFSI.step); 0 when the first start held
    retried_iterations: int = 0


_P2 = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, 2,
                           basix.LagrangeVariant.gll_warped)


@dataclass
class _Coupling:
    """The interface operators of one cut (per-rank scipy matrices on local fluid dofs).

    Hv, Hs: H of the fluid velocity and of the solid velocity dofs (rows (cut cell, E index));
    Minv: block-diagonal M^-1, times kappa_K per cell when kappa is local; c2: the factor in
    front of the GW terms (2 kappa for a constant kappa, else 2); Tsf: tangent of the traction
    tested by the solid basis; Hc, hc, Ps, ps: the interface-velocity terms
    (:meth:`MonolithicFSI._interface_velocity_terms`); t_res: the traction residual at the
    solid dofs for a nonlinear model (None: it is Tsf x); Minv0: M^-1 without kappa; kap,
    dkap: the local kappa per cut cell and its derivative (None for a constant kappa); vd: the
    cut cells' velocity dofs; gw: the cut's GW cell matrices.
    """

    Hv: object
    Hs: object
    Minv: object
    Tsf: object
    Hc: object
    hc: np.ndarray
    Ps: object
    ps: np.ndarray
    c2: float
    t_res: np.ndarray | None
    Minv0: object
    kap: np.ndarray | None
    dkap: np.ndarray | None
    vd: np.ndarray
    gw: object


def _sum_groups(agg, v: np.ndarray) -> np.ndarray:
    """Per-point values v[point, ...] summed over the point groups of ``agg``."""
    rest = v.shape[1:]
    return (agg @ v.reshape(v.shape[0], int(np.prod(rest)))).reshape(agg.shape[0], *rest)


class MonolithicFSI:
    """FSI: cut-cell fluid (Stokes, or Navier-Stokes with ``fluid_density`` > 0) +
    incompressible hyperelastic solid, one Newton system per step.

    Args:
        fluid_mesh: background mesh (affine triangles, distributed).
        solid: a :class:`fsi_cutfem.solid.SolidProblem` on ``MPI.COMM_SELF`` (replicated).
        fluid: the fluid model (:class:`~fsi_cutfem.forms.rheology.FluidModel`), or a
            viscosity [Pa s] for a Newtonian fluid.
        dt: time step [s].
        kappa: GW stabilisation viscosity, a number [Pa s] or one of
            :data:`~fsi_cutfem.forms.rheology.KAPPA_CHOICES` (default: the model's choice,
            eta for a Newtonian fluid).
        dirichlet, pressure_bcs: outer fluid boundary data (see :class:`CutStokes`).
        bcs: the outer boundary conditions by name
            (:class:`~fsi_cutfem.fluid.boundary.FluidBoundaryConditions`), instead of
            ``dirichlet``, ``pressure_bcs`` and ``periodic``.
        degree: cut-cell quadrature degree.
        rtol, max_iterations: Newton tolerance on the residual relative to its largest value
            in the step, and the iteration limit.
            Default 1e-6: re-cutting moves the quadrature points with the interface, so the
            residual carries a quadrature-noise floor (observed ~1e-7 relative) below which
            iterations only wander.
        max_split_cells: accepted number of cells with fluid on both sides of the solid
            (tip cells), see :meth:`_check_thin`.
        periodic: ``facet_tags`` of the box (LEFT/RIGHT tags) to make the fluid periodic in x
            (a transport channel): the fluid blocks are reduced with the constraint operator P
            of :class:`~fsi_cutfem.assembly.periodic.PeriodicConstraint`
            (J_ff -> P^T J_ff P, J_fs -> P^T J_fs, J_sf -> J_sf P, r_f -> P^T r_f) and the
            fluid increment is P dx_r. Outer Dirichlet data must be pair-consistent (no-slip
            on TOP/BOTTOM is) and the solid must not reach the periodic sides.
        pressure_point: ``((x, y), value)``: a mesh vertex where the pressure is fixed (needed
            when no pressure boundary makes it unique, e.g. a periodic channel). Choose an
            interior vertex away from the solid: a pin on a periodic side is one-sided.
        predictor: start each step's Newton iteration from the extrapolation of the last
            time levels (default True): quadratic through the last three once they exist
            (``predictor_order`` 2), else linear through the last two.
        predictor_order: 2 (default) or 1 (linear only). Default scene, first 30 steps
            (serial, benchmarks/predictor_order.py -> results/predictor_order_np1.json):
            3.13 -> 2.17 Newton iterations per step and 86 -> 60 s with 2 instead of 1, the
            same step sequence, the tips 2.7e-8 apart (the Newton tolerance): a linear
            predictor's O(dt^2) error needs a third Newton update at rtol = 1e-6, the
            quadratic one's O(dt^3) does not.
        chord, chord_ratio: reuse the LU factors of the step's first iteration as long as the
            fluid residual drops by at least ``chord_ratio`` per iteration. Off by default:
            measured by benchmarks/fsi_newton_options.py (2k-cell channel, 15 steps of
            2e-3 s) it cuts the factorisations from 53 to 38 but raises the iterations from
            53 to 79, and the wall time from 10.5 to 11.9 s; worth it only where factorising
            dominates. The (linear) predictor alone saves 9 of 62 iterations there.
        final_correction: after the convergence test passes, apply one more update with
            the factors at hand (a back-substitution; default True): the state's Newton
            stopping error, which differs between rank counts, drops by the iteration's
            contraction (see :meth:`_final_correction`).
        line_search: backtracking on the residual norm when an update raised it
            (:meth:`_backtrack`); default off: it helps the strongly shear-thinning saliva
            steps but slows moderately thinning ones, as the frozen-geometry Jacobian's update
            is not always a descent direction of the residual norm (measured by
            ``demos/shear_thinning.py newton``, results/shear_thinning.json ``newton.cilium``).
        gcl: geometrically conservative interface velocity u_s* = d_dot + alpha n (see
            :meth:`_interface_velocity_terms`): its flux through the current boundary is
            the area swept in the step. Default True; False is the thesis' d_dot.
        interface_continuity: add (q, (u - u_s*) . n)_Gamma to the continuity equation
            (:func:`fsi_cutfem.forms.interface.interface_continuity`), so the fluid volume
            balance uses u_s* instead of the weakly imposed trace. Default True; False is
            the thesis' eq. 4.36. With both, the fluid flux through sections on either side
            of an incompressible solid agrees to the Newton tolerance at every step.
        fluid_density: rho_f [kg m^-3] (default 0: inertialess, no inertia term is built).
            > 0: the fluid's acceleration rho (du/dt + u . grad u) (eq. 3.2) with the
            ``inertia_scheme`` of :class:`CutStokes` (``"bdf2"``, variable step, or
            ``"backward_euler"``). The previous fluid states live on the fixed background
            mesh, extended into the solid by the ghost penalty over ``extension_layers``
            cell layers (default 2: BDF2 looks two steps back); a step whose solid uncovers
            fluid beyond that band fails (reduce dt: the adaptive control does).
    """

    def __init__(self, fluid_mesh, solid, fluid, dt: float, kappa=None,
                 dirichlet=None, pressure_bcs=None, degree: int = 4, rtol: float = 1e-6,
                 max_iterations: int = 25, ghost_penalty="default",
                 max_split_cells: int = 4, periodic=None, pressure_point=None,
                 predictor: bool = True, predictor_order: int = 2, chord: bool = False,
                 chord_ratio: float = 0.2,
                 final_correction: bool = True,
                 gcl: bool = True, interface_continuity: bool = True, bcs=None,
                 line_search: bool = False, fluid_density: float = 0.0,
                 inertia_scheme: str = "bdf2", extension_layers: int | None = None):
        if bcs is not None:
            if dirichlet is not None or pressure_bcs is not None or periodic is not None:
                raise ValueError("give bcs or dirichlet/pressure_bcs/periodic, not both")
            dirichlet, pressure_bcs = bcs.dirichlet, bcs.pressure_bcs
            periodic = bcs.facet_tags if bcs.periodic else None
        if solid.mesh.comm.size != 1:
            raise ValueError("the solid must live on MPI.COMM_SELF (it is replicated on every "
                             "rank and owned by rank 0 in the monolithic system)")
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"dt must be a positive time step [s], got {dt}")
        self.comm = fluid_mesh.comm
        self.solid = solid
        model = as_model(fluid)
        if getattr(model, "viscoelastic", False):
            raise ValueError(f"the {model.name} fluid is not available in the monolithic FSI "
                             "yet (the polymer stress is not in the coupled interface traction "
                             "and its tangent); CutStokes solves it with fixed walls and "
                             "obstacles")
        self.dt = float(dt)
        self.rtol, self.max_iterations = float(rtol), int(max_iterations)
        self.max_split_cells = int(max_split_cells)
        self._split_reported = 0  # the largest split-cell count logged so far (rank 0)
        self.t = 0.0
        self.gcl, self.interface_continuity = bool(gcl), bool(interface_continuity)
        self.solid.dt.value = self.dt
        self._cell_of = np.argsort(np.asarray(solid.mesh.topology.original_cell_index))
        t0 = time.perf_counter()
        b = self._boundary()
        if isinstance(fluid_density, bool) or not (isinstance(fluid_density, (int, float))
                                                   and np.isfinite(fluid_density)
                                                   and fluid_density >= 0):
            raise ValueError(f"fluid_density must be a number >= 0 [kg m^-3], got "
                             f"{fluid_density!r}")
        if fluid_density and inertia_scheme == "steady":
            raise ValueError("the coupled problem is time-dependent: inertia_scheme must be "
                             "'bdf2' or 'backward_euler'")
        if extension_layers is None:
            extension_layers = 2 if fluid_density else 0
        self.fluid = CutStokes(fluid_mesh, b, model, method="gw_modified", kappa=kappa,
                               dirichlet=dirichlet, pressure_bcs=pressure_bcs, degree=degree,
                               ghost_penalty=ghost_penalty, pressure_point=pressure_point,
                               interface_continuity=self.interface_continuity,
                               density=fluid_density, inertia_scheme=inertia_scheme,
                               extension_layers=extension_layers)
        self.fluid.coupled_to = "MonolithicFSI"
        self.model = self.fluid.model
        # the backtracking line search: off by default (plain Newton, as the thesis); see
        # the ``line_search`` argument for what it does and does not help
        self.line_search = bool(line_search)
        self.line_search_steps = 0  # trial states taken by the line search over the run
        self.eta = self.fluid.eta  # the viscosity scale (eta of a Newtonian fluid) [Pa s]
        self.kappa = self.fluid.kappa  # constant GW viscosity, None when local per cut cell
        self.periodic = None
        if periodic is not None:
            from fsi_cutfem.assembly.periodic import PeriodicConstraint
            self.periodic = PeriodicConstraint(self.fluid.W, periodic)
            imap = self.fluid.W.dofmap.index_map
            self._side_dofs_local = self._local_side_mask(imap)
        self._check_thin()
        self._check_periodic_sides()
        self.timings = {"cut": time.perf_counter() - t0}
        Ws = solid.W
        self.ns = Ws.dofmap.index_map.size_local * Ws.dofmap.index_map_bs
        self._solid_vd = np.stack([Ws.sub(0).sub(a).dofmap.list for a in range(2)], axis=-1)
        self._sbc = np.zeros(self.ns, bool)
        for bc in solid.bcs:
            self._sbc[bc.dof_indices()[0]] = True
        self.d_n = np.zeros(self.ns)  # solid state at the previous time (W-vector)
        self.predictor = bool(predictor)
        if predictor_order not in (1, 2):
            raise ValueError(f"predictor_order must be 1 or 2, got {predictor_order}")
        self.predictor_order = int(predictor_order)
        self.chord, self.chord_ratio = bool(chord), float(chord_ratio)
        self.final_correction = bool(final_correction)
        self._rate = None  # (fluid, solid) rate of the last step for the predictor
        self._iterations_tried = 0  # Newton updates of the last attempt (see step)
        self._rate_prev = None  # ... and of the step before (quadratic predictor)
        self._h = self._h_prev = None  # their step sizes
        self._run_ref = [0.0, 0.0]  # largest residual per block over the run (convergence)
        self._ptap, self._ptap_version = None, -1  # persistent P^T A_ff P (periodic)

    # ------------------------------------------------------------------------ geometry
    def _boundary(self) -> SolidBoundary:
        """Current solid boundary X + d (the SolidProblem has the mesh and facet tags)."""
        return SolidBoundary.from_solid_mesh(self.solid, self.solid.displacement())

    def _local_side_mask(self, imap):
        """Mask of local (owned + ghost) fluid dofs that lie on a periodic side."""
        nW = imap.size_local + imap.num_ghosts
        g = imap.local_to_global(np.arange(nW, dtype=np.int32)).astype(np.int64)
        pc = self.periodic
        return np.isin(g, pc.slaves) | np.isin(g, pc.masters)

    def _check_periodic_sides(self):
        """The solid (its inactive dofs, its cut cells) must stay off the periodic sides."""
        if self.periodic is None:
            return
        fl = self.fluid
        cut_side = self._side_dofs_local[velocity_cell_dofs(fl.W, fl.ci.cut.volume.cells)
                                         .ravel()].any() if fl.ci.cut.volume.cells.size else False
        inact = np.zeros_like(self._side_dofs_local)
        inact[np.asarray(fl.inactive)] = True
        bad = self.comm.allreduce(bool(cut_side or (inact & self._side_dofs_local).any()),
                                  MPI.LOR)
        if bad:
            raise ValueError("the solid reaches a periodic side of the channel: place the "
                             "cilium further from x = 0 and x = width, or widen the channel")

    def _check_thin(self):
        """Detect cells with fluid on two sides of the solid (components >= 2).

        Near a rounded tip a few such cells always exist when h is comparable to the tip
        radius: the two fluid parts meet just outside the cell, and sharing their dofs smears
        the jump across the tip locally. Up to ``max_split_cells`` (default 4 per solid: the
        cap of a tip of radius r ~ h / 1.3 lies in at most a 2 x 2 block of cell squares; 3
        were seen on the default mesh at R4 = 1e-2, which 2 refused) are accepted with a
        warning; more mean the solid is thinner than the cells along its length (tens of
        cells on a slender cilium) and the run is refused.
        """
        comp = self.fluid.ci.cut.components
        bad = self.comm.allreduce(int(np.sum(comp >= 2)) if comp is not None else 0, MPI.SUM)
        self.split_cells = bad
        if bad > self.max_split_cells:
            cells = self.fluid.ci.cut.volume.cells
            h = float(self.fluid.msh.h(2, cells).max()) if cells.size else 0.0
            h = self.comm.allreduce(h, MPI.MAX)
            raise ThinSolidError(
                f"{bad} fluid cells hold fluid on two sides of the solid (cell size h = {h:.3g}"
                "): one set of velocity dofs per node would couple both sides through the "
                "solid. Refine the fluid mesh so h < thickness / 1.5 near the solid (a graded "
                "mesh is enough).")

    def _interface_points(self):
        """For interface points: solid cell (local), reference coordinates on it."""
        r = self.fluid.ci.cut.interface
        b = self.fluid.ci.boundary
        ok = r.weights != 0
        seg = np.where(ok, r.segment, 0)
        cell = self._cell_of[b.solid_cell[seg]]
        lf = b.local_facet[seg].astype(np.int64)
        s = np.where(b.flip[seg], 1.0 - r.t, r.t)
        R = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        X = (1 - s)[..., None] * R[(lf + 1) % 3] + s[..., None] * R[(lf + 2) % 3]
        return ok, cell, X

    def _point_groups(self, ok, scell):
        """Interface points grouped by (fluid cut cell, solid cell): the points of a group
        share the 12 solid velocity dofs, so operators with solid rows or columns are summed
        over a group's points before they become sparse entries (about 6x fewer entries,
        the Gauss points of an interface piece, than one per point).

        Returns (agg, gc, gdofs): the aggregation matrix (groups x valid points, the points
        in ``ok.ravel()`` order), the cut-cell index of each group and its solid dofs
        int[G, 6, 2].
        """
        pts = np.flatnonzero(ok.ravel())
        nsc = self._solid_vd.shape[0]
        key = (pts // ok.shape[1]) * nsc + scell.ravel()[pts]
        uk, g = np.unique(key, return_inverse=True)
        agg = scipy.sparse.csr_matrix((np.ones(pts.size), (g.ravel(), np.arange(pts.size))),
                                      shape=(uk.size, pts.size))
        return agg, uk // nsc, self._solid_vd[uk % nsc]

    # ------------------------------------------------------------------------ operators
    def _coupling(self):
        """Per-rank sparse operators on this rank's cut cells (scipy, local fluid dofs)."""
        fl = self.fluid
        cut = fl.ci.cut
        gw = GWLocal(fl.msh, cut.volume, cut.interface, fl.gw_mass_floor, fl.gw_e_degree)
        cells = cut.volume.cells
        nc, nq = cut.interface.weights.shape
        ne = gw.ne
        ok, scell, X = self._interface_points()
        W = fl.W
        nW = W.dofmap.index_map.size_local + W.dofmap.index_map.num_ghosts
        # evaluation of the solid displacement basis at the points: Q[(c,q,alpha), solid dof]
        phi = _P2.tabulate(0, X.reshape(-1, 2))[0, :, :, 0].reshape(nc, nq, 6)
        sdofs = self._solid_vd[scell]  # (nc, nq, 6, 2)
        agg, gc, gdofs = self._point_groups(ok, scell)
        # H_pts[(c,e), (c,q,alpha)] = w lambda_e (S n)_alpha  -> H_s = H_pts Q, summed over
        # the points of each (cut cell, solid cell) group
        Hq = np.einsum("cq,cqk,cqsj->cksqj", gw._wi, gw._li, gw._Sn).reshape(nc, ne, nq, 2)
        vals = np.einsum("ceqj,cqa->cqeaj", Hq, phi)[ok]  # (valid point, e, a, j)
        vals = _sum_groups(agg, vals)
        rows = np.broadcast_to((gc[:, None] * ne + np.arange(ne))[:, :, None, None], vals.shape)
        cols = np.broadcast_to(gdofs[:, None], vals.shape)
        Hs = scipy.sparse.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())),
                                     shape=(nc * ne, self.ns))
        vd = velocity_cell_dofs(W, cells).reshape(nc, 12)
        rows = np.broadcast_to((np.arange(nc)[:, None] * ne + np.arange(ne))[:, :, None],
                               (nc, ne, 12))
        Hv = scipy.sparse.csr_matrix((gw.H.ravel(), (rows.ravel(),
                                      np.broadcast_to(vd[:, None], (nc, ne, 12)).ravel())),
                                     shape=(nc * ne, nW))
        # block-diagonal M^-1 = m^-1 (x) I_3
        minv = np.linalg.inv(gw.m)  # (nc, nb, nb)
        Mi = np.zeros((nc, ne, ne))
        for s3 in range(3):
            Mi[:, s3::3, s3::3] = minv
        bi = np.broadcast_to((np.arange(nc)[:, None, None] * ne + np.arange(ne)[:, None]),
                             (nc, ne, ne))
        bj = np.broadcast_to((np.arange(nc)[:, None, None] * ne + np.arange(ne)[None, :]),
                             (nc, ne, ne))
        Minv = scipy.sparse.csr_matrix((Mi.ravel(), (bi.ravel(), bj.ravel())),
                                       shape=(nc * ne, nc * ne))
        # GW viscosity: a constant (c2 = 2 kappa) or the local one per cut cell, kappa_K in
        # front of the cell's block of M^-1 (then c2 = 2)
        kap = dkap = None
        Minv_k, c2 = Minv, 2.0 * (fl.kappa if fl.kappa is not None else 1.0)
        if fl.kappa is None:
            kap, dkap = fl.gw_kappa(gw)
            Minv_k = scipy.sparse.diags(np.repeat(kap, ne)) @ Minv
        # traction n . sigma(u, p) at the points as a map of fluid dofs: T[(c,q,alpha), dof]
        ref = cut.interface.points
        tab = _P2.tabulate(1, ref.reshape(-1, 2))[..., 0].reshape(3, nc, nq, 6)
        grad = np.einsum("rcqa,cri->cqai", tab[1:3], gw.Jinv)  # physical grad of psi_a
        n = cut.interface.normal
        gn = np.einsum("cqai,cqi->cqa", grad, n)
        eye = np.eye(2)
        u_loc = fl.w.x.array[vd]
        t_visc = None  # viscous traction tau n at the points (nonlinear models)
        if self.model.linear:
            # d(sigma n)_alpha / d u_(a,gamma) = eta (delta_alpha,gamma grad psi_a . n
            #                                        + d_alpha psi_a n_gamma)
            Tu = self.eta * (eye[None, None, None, :, :] * gn[..., None, None]
                             + grad[:, :, :, :, None] * n[:, :, None, None, :])  # (c,q,a,al,ga)
            Tu = Tu.transpose(0, 1, 3, 2, 4).reshape(nc, nq, 2, 12)  # dof index (a, gamma)
        else:
            # the model's viscous stress tau(G) and its tangent at the points (eq. 6.1):
            # d(tau n)_alpha / d u_(a,gamma) = sum_j,l d tau_alpha,j / d G_gamma,l d_l psi_a n_j
            G = np.einsum("cai,cqaj->cqij", u_loc.reshape(nc, 6, 2), grad)
            tau, dtau, _ = stress_and_tangent(self.model, G, fl.parameter_values(),
                                              float(fl.theta.value))
            Tu = np.einsum("cqijkl,cqal,cqj->cqiak", dtau, grad, n).reshape(nc, nq, 2, 12)
            t_visc = np.einsum("cqij,cqj->cqi", tau, n)
        lam = np.stack([1 - ref[..., 0] - ref[..., 1], ref[..., 0], ref[..., 1]], -1)
        Tp = -n[..., :, None] * lam[..., None, :]  # (c,q,alpha,3)
        pd = pressure_cell_dofs(W, cells)
        wq = gw._wi * ok
        # solid rows: sum_q w_q phi_(b,alpha)(X_q) T[q, alpha, :]
        S_rows, S_cols, S_vals = [], [], []
        for blk, dofs in ((Tu, vd), (Tp, pd)):
            v = np.einsum("cq,cqb,cqjk->cqbjk", wq, phi, blk)[ok]  # (valid point, 6, 2, k)
            v = _sum_groups(agg, v)
            S_rows.append(np.broadcast_to(gdofs[..., None], v.shape).ravel())
            S_cols.append(np.broadcast_to(dofs[gc][:, None, None, :], v.shape).ravel())
            S_vals.append(v.ravel())
        Tsf = scipy.sparse.csr_matrix((np.concatenate(S_vals), (np.concatenate(S_rows),
                                       np.concatenate(S_cols))), shape=(self.ns, nW))
        Hc, hc, Ps, ps = self._interface_velocity_terms(gw, ok, X, phi, sdofs, Hq, lam, pd, nW,
                                                        (agg, gc, gdofs))
        t_res = None
        if t_visc is not None:  # solid-row residual of the traction, sum_q w phi_b t(u, p)
            p_pts = np.einsum("cqi,ci->cq", lam, fl.w.x.array[pd])
            t = t_visc - p_pts[..., None] * n
            v = _sum_groups(agg, np.einsum("cq,cqb,cqj->cqbj", wq, phi, t)[ok])  # (G, 6, 2)
            t_res = np.zeros(self.ns)
            np.add.at(t_res, gdofs.ravel(), v.ravel())
        return _Coupling(Hv, Hs, Minv_k, Tsf, Hc, hc, Ps, ps, c2, t_res, Minv, kap, dkap, vd,
                         gw)

    def _interface_velocity_terms(self, gw, ok, X, phi, sdofs, Hq, lam, pd, nW, groups):
        """Geometric-conservation correction of the interface velocity and the continuity
        coupling (switched by ``gcl`` and ``interface_continuity``).

        Backward Euler gives the solid velocity d_dot = (d - d_n) / dt, but the fluid sees
        it on the *current* boundary, so int_Gamma d_dot . n ds differs from the area the
        boundary swept in the step by O(|d - d_n|^2) (2e-3 of the flow rate in the first
        step of the thesis beam, for both XFEM and MBFM). The swept area of a boundary moving
        linearly from x_n to x_n + Dd is exactly int (Dd / dt) . N(x_t^{n-1/2}) dt along its
        parameter t (the area is quadratic in the path parameter, so the midpoint rule is
        exact), N the rotation taking the tangent to the outward normal. The interface
        velocity becomes u_s* = Dd / dt + alpha n with

            alpha = -(1 / (2 dt)) Dd . N(Dd_t) / |x_t|,

        whose flux through the current boundary is that swept area: for an incompressible
        solid (area conserved exactly by the P1 pressure constraint) int_Gamma u_s* . n = 0.
        alpha is O(dt |d_dot|^2 / L): consistent, first order like the time scheme.

        Returns (Hc, hc, Ps, ps): the Jacobian of H(alpha n) with respect to the solid dofs
        (rows (cell, E index)) and H(alpha n) itself; the Jacobian of the continuity
        coupling -(q, u_s* . n)_Gamma (pressure rows, solid columns) and its value.
        """
        nc, nq = ok.shape
        ne = gw.ne
        shp_e, shp_p = (nc * ne, self.ns), (nW, self.ns)
        if not (self.gcl or self.interface_continuity) or nc == 0:
            z = scipy.sparse.csr_matrix
            return z(shp_e), np.zeros(nc * ne), z(shp_p), np.zeros(nW)
        n = self.fluid.ci.cut.interface.normal
        dd = (self.solid.w.x.array - self.d_n)[sdofs]  # (nc, nq, 6, 2) increment at dofs
        Dd = np.einsum("cqa,cqaj->cqj", phi, dd)
        alpha = np.zeros((nc, nq))
        dalpha = np.zeros((nc, nq, 6, 2))  # d alpha / d (solid dof (a, beta))
        if self.gcl:
            b = self.fluid.ci.boundary
            r = self.fluid.ci.cut.interface
            seg = np.where(ok, r.segment, 0)
            lf = b.local_facet[seg].astype(np.int64)
            R = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            dXdt = (R[(lf + 2) % 3] - R[(lf + 1) % 3]) * np.where(b.flip[seg], -1.0, 1.0)[
                ..., None]
            dphi = _P2.tabulate(1, X.reshape(-1, 2))[1:3, :, :, 0].reshape(2, nc, nq, 6)
            phit = np.einsum("rcqa,cqr->cqa", dphi, dXdt)  # d phi_a / dt along the segment
            Ddt = np.einsum("cqa,cqaj->cqj", phit, dd)
            xt = b.deriv(seg, np.where(ok, r.t, 0.0))  # current tangent dx/dt
            lt = np.maximum(np.linalg.norm(xt, axis=-1), 1e-300)
            tau = xt / lt[..., None]

            def N(v):  # rotation tau -> n, n -> -tau
                return (np.einsum("cqj,cqj->cq", v, tau)[..., None] * n
                        - np.einsum("cqj,cqj->cq", v, n)[..., None] * tau)

            f = np.where(ok, -0.5 / (self.dt * lt), 0.0)
            alpha = f * np.einsum("cqj,cqj->cq", Dd, N(Ddt))
            # alpha = f Dd . N(Ddt); Dd . N(Ddt) = -N(Dd) . Ddt
            dalpha = f[..., None, None] * (phi[..., None] * N(Ddt)[:, :, None, :]
                                           - phit[..., None] * N(Dd)[:, :, None, :])
        agg, gc, gdofs = groups  # see _point_groups
        hn = np.einsum("ceqj,cqj->ceq", Hq, n)  # H_pts applied to the normal
        hc = np.einsum("ceq,cq->ce", hn, alpha).reshape(-1)
        vals = np.einsum("ceq,cqaj->cqeaj", hn, dalpha)[ok]
        vals = _sum_groups(agg, vals)
        rows_e = np.broadcast_to((gc[:, None] * ne + np.arange(ne))[:, :, None, None], vals.shape)
        cols_e = np.broadcast_to(gdofs[:, None], vals.shape)
        Hc = scipy.sparse.csr_matrix((vals.ravel(), (rows_e.ravel(), cols_e.ravel())),
                                     shape=shp_e)
        if not self.interface_continuity:
            return Hc, hc, scipy.sparse.csr_matrix(shp_p), np.zeros(nW)
        wq = gw._wi * ok
        # -(q_i, u_s* . n): u_s* . n = Dd . n / dt + alpha
        un = np.einsum("cqj,cqj->cq", Dd, n) / self.dt + alpha
        ps = np.zeros(nW)
        np.add.at(ps, pd.ravel(), -np.einsum("cq,cqi,cq->ci", wq, lam, un).ravel())
        dun = phi[..., None] * n[:, :, None, :] / self.dt + dalpha  # (c, q, 6, 2)
        v = -np.einsum("cq,cqi,cqaj->cqiaj", wq, lam, dun)[ok]
        v = _sum_groups(agg, v)
        Ps = scipy.sparse.csr_matrix(
            (v.ravel(), (np.broadcast_to(pd[gc][:, :, None, None], v.shape).ravel(),
                         np.broadcast_to(gdofs[:, None], v.shape).ravel())), shape=shp_p)
        return Hc, hc, Ps, ps

    def _mat(self, S, row_l2g, col_l2g, rsizes, csizes, row_keep=None):
        """scipy block (local indices) -> PETSc AIJ on the world communicator (entries added
        with global indices; off-process rows travel through PETSc)."""
        S = S.tocoo()
        keep = np.ones(S.nnz, bool) if row_keep is None else row_keep[S.row]
        r = row_l2g[S.row[keep]].astype(PETSc.IntType)
        c = col_l2g[S.col[keep]].astype(PETSc.IntType)
        M = PETSc.Mat().create(comm=self.comm)
        M.setSizes((rsizes, csizes))
        M.setType("aij")
        M.setPreallocationCOO(r, c)
        M.setValuesCOO(S.data[keep].astype(PETSc.ScalarType), addv=PETSc.InsertMode.ADD_VALUES)
        M.assemble()
        return M

    def _layouts(self):
        W = self.fluid.W
        imap = W.dofmap.index_map
        nW = imap.size_local + imap.num_ghosts
        f_l2g = imap.local_to_global(np.arange(nW, dtype=np.int32)).astype(np.int64)
        s_l2g = np.arange(self.ns, dtype=np.int64)
        fs = (imap.size_local, imap.size_global)
        ss = (self.ns if self.comm.rank == 0 else 0, self.ns)
        return f_l2g, s_l2g, fs, ss

    def _solid_residual_and_jacobian(self):
        sp = self.solid
        J = fpetsc.assemble_matrix(sp.jacobian, bcs=sp.bcs)
        J.assemble()
        R = fpetsc.assemble_vector(sp.residual)
        fpetsc.apply_lifting(R, [sp.jacobian], bcs=[sp.bcs], x0=[sp.w.x.petsc_vec], alpha=-1.0)
        R.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(R, sp.bcs, sp.w.x.petsc_vec, -1.0)
        return J, R

    # ------------------------------------------------------------------------ Newton step
    def step(self, t_new: float, start: str = "auto") -> StepReport:
        """Advance from ``self.t`` to ``t_new`` by one backward-Euler step (loads at t_new).

        The step size dt = t_new - t may change from step to step (adaptive stepping).

        Args:
            t_new: the time to step to [s].
            start: the Newton iteration's first iterate, and what is tried when Newton fails
                from it (each start at most once, in this order, before the step counts as
                failed):

                * ``"auto"``: the extrapolation of the last time levels (predictor: quadratic
                  through three levels with ``predictor_order=2``, the default; linear
                  through two with 1; the interface re-cut there), which saves one to two
                  iterations when the motion is smooth; then the last state; then, for a
                  nonlinear fluid, the fluid at rest (velocity and pressure 0) beside the
                  solid's last state;
                * ``"rest"``: the fluid at rest, then the last state: for the step after a
                  jump of the load with a nonlinear fluid (the scene runner passes it there).
                  Inertialess flow answers a reversed force at once; from the last state's
                  velocity field, now pointing the wrong way, Newton with a strongly
                  shear-thinning fluid diverges at any dt, from rest it converges in a few
                  iterations, as at the start of a run (the saliva cilium at a stroke
                  switch: ``tests/test_rheology.py``);
                * ``"last"``: the last state only.

        The report's ``retried_iterations`` counts the iterations of failed starts. On
        :class:`FSINewtonError` or :class:`ThinSolidError` the state is left at the failed
        iterate: restore it with :meth:`set_state`.
        """
        nonlinear = not self.model.linear
        if start == "auto":
            starts = (["predicted"] if self.predictor and self._rate is not None else []) \
                + ["last"] + (["rest"] if nonlinear else [])
        elif start == "rest":
            starts = ["rest", "last"]
        elif start == "last":
            starts = ["last"]
        else:
            raise ValueError(f"start must be 'auto', 'rest' or 'last', got {start!r}")
        if len(starts) == 1:
            return self._advance(t_new, predict=False)
        state0 = self.get_state()
        wasted = 0
        for k, how in enumerate(starts):
            if k > 0:
                try:
                    self.set_state(state0)  # re-cuts at the last state
                except Exception:  # (collective) the last state does not cut either: the
                    raise failure from None  # failure stands as it was
            fluid_n = None
            if how == "rest":
                fluid_n = self.fluid.w.x.array.copy()
                self.fluid.w.x.array[:] = 0.0
            try:
                rep = self._advance(t_new, predict=how == "predicted", fluid_n=fluid_n)
            except FSINewtonError as e:
                if k == len(starts) - 1:
                    raise
                failure = e
                wasted += self._iterations_tried
                if self.comm.rank == 0:
                    _log.info("t = %.6g s: Newton from the %s state failed (%s); the step is "
                              "retried from the %s state", t_new,
                              "extrapolated" if how == "predicted" else how, e, starts[k + 1])
                continue
            rep.retried_iterations = wasted
            if how == "rest":
                # the step's rate holds the jump (the flow reversed within one step): no
                # extrapolation through it (measured: the next two predicted starts failed)
                self._rate = self._rate_prev = None
            return rep

    def _advance(self, t_new: float, predict: bool, fluid_n=None) -> StepReport:
        """One Newton solve of the step to ``t_new`` (:meth:`_newton_step`); a fluid with a
        time derivative first moves its history back by one step (undone if the step fails),
        and the step is accepted only if that history covers the new fluid domain."""
        fl = self.fluid
        dt = float(t_new - self.t)
        if not fl.time_dependent:
            rep = self._newton_step(t_new, predict, fluid_n)
            self.solid.accept_step(dt)  # the solid's history (Newmark for a dense solid)
            return rep
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"step must advance in time: t = {self.t}, t_new = {t_new}")
        snap = fl.begin_step(dt, state=fl.w.x.array.copy() if fluid_n is None else fluid_n)
        try:
            rep = self._newton_step(t_new, predict, fluid_n)
            fl.check_history(dt)
        except FluidNewtonError as e:
            fl.abort_step(snap, restore_state=False)
            raise FSINewtonError(str(e)) from e
        except BaseException:
            fl.abort_step(snap, restore_state=False)
            raise
        fl.end_step(dt)
        self.solid.accept_step(dt)
        return rep

    def _newton_step(self, t_new: float, predict: bool, fluid_n=None) -> StepReport:
        """One Newton solve of the step to ``t_new``, from the extrapolated state when
        ``predict`` (see :meth:`step`), else from the current one; ``fluid_n``: the last
        fluid state when the current one is not it (the rest start), for the step's rate."""
        dt = float(t_new - self.t)
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"step must advance in time: t = {self.t}, t_new = {t_new}")
        self.dt = dt
        self.solid.dt.value = dt
        self.solid.set_time(t_new)
        self.d_n = self.solid.w.x.array.copy()
        xf_n = self.fluid.w.x.array.copy() if fluid_n is None else fluid_n
        rep = StepReport(t=t_new, iterations=0)
        tim = {"cut": 0.0, "assemble": 0.0, "factor": 0.0, "solve": 0.0}
        if predict:
            rate_f, rate_s = self._predictor_rates(dt)
            self.solid.w.x.array[:] += dt * rate_s
            self.fluid.w.x.array[:] += dt * rate_f
        ref = None
        split = 0
        lu, kept = None, []
        rep.factorizations = 0
        prev = None  # (state before the last update, the update, its merit) for the search
        for it in range(self.max_iterations + 1):
            self._iterations_tried = it  # updates made so far (for the retry report)
            t0 = time.perf_counter()
            if it > 0 or predict:
                self._recut_current(it, t_new, lu, kept)
            split = max(split, self.split_cells)
            t1 = time.perf_counter()
            J, r, store, extra = self._system_or_fail(it, t_new, lu, kept)
            t2 = time.perf_counter()
            tim["cut"] += t1 - t0
            tim["assemble"] += t2 - t1
            rn = [float(v) for v in self._block_norms]
            # backtracking (nonlinear fluids only; a Newtonian fluid's iteration is unchanged):
            # when the update raised the residual, take a fraction of it. From the second
            # update on: the first one brings the fluid traction into the solid residual
            # (~0 before), whose rise is no sign of overshoot
            if self.line_search and prev is not None and it >= 2:
                merit = sum(v * v for v in rn)
                if not np.isfinite(merit) or merit > prev[2]:
                    J, r, store, extra, rn = self._backtrack(prev, J, r, store, extra, rn, it,
                                                             t_new, lu, kept, tim)
            rep.residuals.append(rn)
            _log.debug("t = %g, iteration %d: residuals fluid %.3e solid %.3e, %d cut cells",
                       t_new, it, rn[0], rn[1], self.comm.allreduce(
                           self.fluid.ci.cut.volume.cells.size, MPI.SUM))
            # reference per block: the largest residual seen in this step (the solid one is
            # ~0 before the first update brings in the fluid traction) or the load scale
            ref = [max(v, r0) for v, r0 in zip(rn, ref or [0.0, 0.0])]
            if not all(np.isfinite(rn)):
                for m in [J, r, *extra]:
                    m.destroy()
                self._release(lu, kept)
                raise FSINewtonError(f"non-finite residual at t = {t_new}: reduce dt or check "
                                     "the loads")
            # converged: each block below rtol x its reference, or at its round-off floor
            # (the solid's absolute tolerance scales with its modulus)
            # The reference also includes the largest residual of the run so far: a short
            # step (e.g. after rejections) has a tiny residual of its own, and 1e-6 of it lies
            # below the quadrature noise that re-cutting adds (~1e-6 of the run's residual
            # scale when the interface enters new cells; measured on the step-force scene)
            # Fluid floor: both blocks are forces per unit depth [N/m]; when a very stiff
            # solid moves a fluid that has no load of its own (the cilia scenes), the fluid
            # one stalls at ~1e-11 of the solid's (load) scale (measured 2.3e-11 on the
            # step-force scene at G = 1e8 Pa, eta = 1 Pa s, for every dt from 1e-10 down to
            # 4e-13 s), which can lie above rtol x its own largest value
            floors = (max(1e-14 * self._scales[0], 1e-10 * max(ref[1], self._run_ref[1])),
                      self.solid.atol)
            if it > 0 and all(v <= max(self.rtol * max(rf, sc, rr), fl) for v, rf, sc, fl, rr
                              in zip(rn, ref, self._scales, floors, self._run_ref)):
                if self.final_correction and lu is not None:
                    self._final_correction(lu, r, store, tim)
                for m in [J, r, *extra]:
                    m.destroy()
                break
            if it == self.max_iterations:
                for m in [J, r, *extra]:
                    m.destroy()
                self._release(lu, kept)
                raise FSINewtonError(
                    f"Newton did not converge in {self.max_iterations} iterations at t = "
                    f"{t_new} (residuals fluid/solid {rn}); reduce dt, or increase "
                    "max_iterations")
            # chord Newton: keep the factorisation of the step's first iteration while the
            # residual contracts fast (the Jacobian is a frozen-geometry approximation anyway);
            # refactorise on the current iterate when the contraction is slower than
            # chord_ratio
            ratio = (rep.residuals[-1][0] / max(rep.residuals[-2][0], 1e-300)
                     if len(rep.residuals) > 1 else 1.0)
            if lu is None or not self.chord or ratio > self.chord_ratio:
                if lu is not None:
                    lu.destroy()
                    for m in kept:
                        m.destroy()
                lu = DirectSolver(J, "mumps", tim2 := {})
                kept = [J, *extra]
                rep.factorizations += 1
                tim["factor"] += tim2["factor"]
                fresh = True
            else:
                fresh = False
            dx = lu.A.createVecRight()
            r.scale(-1.0)
            lu.solve(r, dx)
            tim["solve"] += lu.timings["solve"]
            x_before = (self.fluid.w.x.array.copy(), self.solid.w.x.array.copy())
            store(dx)
            prev = (x_before, (self.fluid.w.x.array - x_before[0],
                               self.solid.w.x.array - x_before[1]), sum(v * v for v in rn))
            dx.destroy()
            r.destroy()
            if not fresh:
                for m in [J, *extra]:
                    m.destroy()
            rep.iterations = it + 1
        if lu is not None:
            lu.destroy()
            for m in kept:
                m.destroy()
        self._run_ref = [max(a, b) for a, b in zip(self._run_ref, ref)]
        if split and self.comm.rank == 0:
            if split > self._split_reported:  # the first time, or more cells than so far
                _log.info("t = %.6g s: %d cut cell(s) at a cilium tip hold fluid on both sides "
                          "of the solid. This is expected while the fluid cell size is "
                          "comparable to the tip radius, and accepted up to max_split_cells = "
                          "%d (more stop the run); the shared velocity dofs of those cells "
                          "smooth the velocity jump across the tip within about one cell "
                          "(refine the fluid mesh at the tip to remove it). Steps with at most "
                          "this many such cells are logged at DEBUG level.", t_new, split,
                          self.max_split_cells)
                self._split_reported = split
            else:
                _log.debug("t = %.6g s: %d tip cell(s) with fluid on both sides", t_new, split)
        self.split_cells = split
        # parallel petsc4py objects that Python collected are destroyed only here (collective)
        PETSc.garbage_cleanup(self.comm)
        self._rate_prev, self._h_prev = self._rate, self._h
        self._rate = ((self.fluid.w.x.array - xf_n) / dt, (self.solid.w.x.array - self.d_n) / dt)
        self._h = dt
        dd = (self.solid.w.x.array - self.d_n)[self._solid_vd.reshape(-1, 2)]
        rep.max_move = float(np.sqrt((dd ** 2).sum(axis=1)).max())
        self.t = t_new
        rep.timings = tim
        return rep

    def _recut_current(self, it: int, t_new: float, lu, kept) -> None:
        """Re-cut the fluid mesh with the current solid boundary (collective); a geometry
        failure of the iterate is an :class:`FSINewtonError` (a failed step)."""
        try:
            b = self._boundary()
        except ValueError as e:  # boundary facets inverted by an overshooting iterate
            self._release(lu, kept)
            raise FSINewtonError(
                f"iterate {it} at t = {t_new} inverts solid boundary elements ({e}); "
                "reduce dt (the step is retried with half the step)") from e
        try:
            self.fluid.recut(b)
        except DegenerateCutError as e:  # collective: raised on every rank
            self._release(lu, kept)
            raise FSINewtonError(
                f"iterate {it} at t = {t_new}: the solid cannot be cut into the fluid "
                f"mesh ({e}); a smaller step helps when an overshooting iterate "
                "caused it; if the cilium really closes a fluid gap narrower than a "
                "cell (self-contact, contact with another cilium or a wall), refine "
                "the fluid mesh there") from e
        self._check_thin()
        self._check_periodic_sides()

    def _system_or_fail(self, it: int, t_new: float, lu, kept):
        try:
            return self._system()
        except DegenerateCutError as e:  # collective (a singular cut-cell matrix)
            self._release(lu, kept)
            raise FSINewtonError(f"iterate {it} at t = {t_new}: {e}") from e

    def _backtrack(self, prev, J, r, store, extra, rn, it: int, t_new: float, lu, kept, tim):
        """The last update raised the residual (the sum of the squared block norms, both in
        N/m): try half of it, a quarter, ... (up to 4 trials) and take the first trial below
        the residual before the update. If none is, keep the trial (the full update included)
        with the smallest residual: with a frozen-geometry Jacobian the update need not be a
        descent direction, and a step that first raises the residual may still converge (a
        beam in a moderately shear-thinning fluid rises 50x at its second update and
        converges in 11), so failing to find a decrease must not stall the iteration."""
        (xf0, xs0), (dxf, dxs), merit0 = prev
        best = (sum(v * v for v in rn), 1.0, (J, r, store, extra, rn))
        alpha = 1.0
        for _ in range(4):
            alpha *= 0.5
            self.fluid.w.x.array[:] = xf0 + alpha * dxf
            self.solid.w.x.array[:] = xs0 + alpha * dxs
            t0 = time.perf_counter()
            self._recut_current(it, t_new, lu, kept)
            t1 = time.perf_counter()
            sysm = self._system_or_fail(it, t_new, lu, kept)
            tim["cut"] += t1 - t0
            tim["assemble"] += time.perf_counter() - t1
            trn = [float(v) for v in self._block_norms]
            self.line_search_steps += 1
            merit = sum(v * v for v in trn) if all(np.isfinite(trn)) else np.inf
            if merit < best[0]:
                for m in [best[2][0], best[2][1], *best[2][3]]:
                    m.destroy()
                best = (merit, alpha, (*sysm, trn))
            else:
                for m in [sysm[0], sysm[1], *sysm[3]]:
                    m.destroy()
            if merit <= (1 - 1e-4 * alpha) * merit0:
                break
        a = best[1]
        if a != alpha:  # the state of the chosen trial (its system is the one kept)
            self.fluid.w.x.array[:] = xf0 + a * dxf
            self.solid.w.x.array[:] = xs0 + a * dxs
            self._recut_current(it, t_new, lu, kept)
        _log.debug("t = %g, iteration %d: line search took %.3g of the update", t_new, it, a)
        J, r, store, extra, rn = best[2]
        return J, r, store, extra, rn

    def _predictor_rates(self, dt: float):
        """Mean rates over the coming step of the extrapolated state (fluid, solid).

        Linear: the last step's rate r. Quadratic through the last three levels (steps h_prev,
        h; rates r_prev, r): x(t_n + dt) = x_n + dt (r + (r - r_prev) (h + dt) / (h + h_prev)).
        """
        r = self._rate
        if self.predictor_order == 1 or self._rate_prev is None or self._h_prev is None:
            return r
        c = (self._h + dt) / (self._h + self._h_prev)
        return tuple(a + c * (a - b) for a, b in zip(r, self._rate_prev))

    @staticmethod
    def _final_correction(lu, r, store, tim):
        """One more Newton update with the factors at hand (a back-substitution, no
        assembly): the converged residual is reduced by the iteration's contraction once
        more, so the state's Newton stopping error (what differs between rank counts) drops
        with it. Skipped if that solve fails its check (a residual at round-off)."""
        dx = lu.A.createVecRight()
        r.scale(-1.0)
        try:
            lu.solve(r, dx)
        except (RuntimeError, FloatingPointError) as e:
            _log.debug("final correction skipped: %s", e)
        else:
            tim["solve"] += lu.timings["solve"]
            store(dx)
        finally:
            dx.destroy()

    @staticmethod
    def _release(lu, kept):
        if lu is not None:
            lu.destroy()
            for m in kept:
                m.destroy()

    # ------------------------------------------------------------------------ state
    def get_state(self) -> dict:
        """Copy of everything a step depends on (for step rejection and checkpoints)."""
        return {"t": self.t, "dt": self.dt, "run_ref": list(self._run_ref),
                "fluid": self.fluid.w.x.array.copy(),
                "solid": self.solid.w.x.array.copy(),
                "rate_fluid": None if self._rate is None else self._rate[0].copy(),
                "rate_solid": None if self._rate is None else self._rate[1].copy(),
                "rate_prev_fluid": None if self._rate_prev is None else self._rate_prev[0].copy(),
                "rate_prev_solid": None if self._rate_prev is None else self._rate_prev[1].copy(),
                "h": self._h, "h_prev": self._h_prev,
                **({f"fluid_{k}": np.asarray(v) for k, v in self.fluid.time_state().items()}
                   if self.fluid.time_dependent else {}),
                **{f"solid_{k}": v for k, v in self.solid.history_state().items()}}

    def set_state(self, st: dict) -> None:
        """Restore a state from :meth:`get_state` (re-cuts the fluid mesh)."""
        self.t, self.dt = float(st["t"]), float(st["dt"])
        self._run_ref = list(st.get("run_ref", self._run_ref))
        self.fluid.w.x.array[:] = st["fluid"]
        self.solid.w.x.array[:] = st["solid"]
        self._rate = None if st["rate_fluid"] is None else (st["rate_fluid"].copy(),
                                                           st["rate_solid"].copy())
        # states without the previous rate (older checkpoints) continue with a linear
        # predictor for one step
        prev = st.get("rate_prev_fluid")
        self._rate_prev = None if prev is None else (prev.copy(), st["rate_prev_solid"].copy())
        self._h, self._h_prev = st.get("h", self.dt), st.get("h_prev")
        self.solid.set_time(self.t)
        if "solid_d_n" in st:
            self.solid.set_history_state({k: st[f"solid_{k}"] for k in ("d_n", "v_n", "a_n")})
        else:  # a state without the solid's history (older checkpoints): quasi-static one
            self.solid.d_n.x.array[:] = st["solid"][self.solid._V_to_W]
        if self.fluid.time_dependent and "fluid_hist" in st:
            self.fluid.set_time_state({k: st[f"fluid_{k}"] for k in
                                       ("hist", "valid", "state_valid", "dt_prev", "steps",
                                        "t")})
        self.fluid.recut(self._boundary())
        self._check_thin()

    def _local_kappa_terms(self, cp: "_Coupling", A_ff, Hus: np.ndarray, xf: np.ndarray):
        """The derivative of kappa_K(u) in the GW terms (local kappa only).

        The fluid's own cell matrices (:meth:`CutStokes.gw_residual_terms`) differentiate
        kappa_K in 2 kappa_K H^T M^-1 H u; with the solid's interface velocity the term is
        2 kappa_K H^T M^-1 (H u - H(u_s*)), so the fluid block gets -2 (H^T M^-1 H(u_s*)) (x)
        d kappa_K / du per cut cell (added to ``A_ff`` here), and the solid rows, which carry
        -2 kappa_K H_s^T M^-1 (H u - H(u_s*)), get -2 H_s^T M^-1 (H u - H(u_s*)) (x)
        d kappa_K / du (returned, solid rows x local fluid dofs).
        """
        gw, vd, dkap = cp.gw, cp.vd, cp.dkap
        nc, ne = vd.shape[0], gw.ne
        hus = Hus.reshape(nc, ne)
        a = np.einsum("cei,ce->ci", gw.H, gw._Minv(hus))
        add_cell_matrices(A_ff, vd, -2.0 * np.einsum("ci,cj->cij", a, dkap), self.fluid._bc_mask)
        y = cp.Minv0 @ (cp.Hv @ xf - Hus)
        nW = cp.Hv.shape[1]
        Y = scipy.sparse.csr_matrix((y, (np.arange(nc * ne), np.repeat(np.arange(nc), ne))),
                                    shape=(nc * ne, nc))
        Dk = scipy.sparse.csr_matrix((dkap.ravel(), (np.repeat(np.arange(nc), 12), vd.ravel())),
                                     shape=(nc, nW))
        return -2.0 * (cp.Hs.T @ Y @ Dk)

    def _system(self):
        """Jacobian (MatNest -> AIJ) and residual at the current state and cut."""
        fl, sp = self.fluid, self.solid
        # the fluid's persistent matrix (one sparsity over the Newton loop; not destroyed here)
        # and its residual (A x - b for a Newtonian fluid)
        A_ff, r_f = fl.linearize(reuse=True)
        cp = self._coupling()
        Hv, Hs, Minv, Tsf, Hc, hc, Ps, ps, c2 = (cp.Hv, cp.Hs, cp.Minv, cp.Tsf, cp.Hc, cp.hc,
                                                 cp.Ps, cp.ps, cp.c2)
        f_l2g, s_l2g, fs, ss = self._layouts()
        fbc = fl._bc_mask
        sbc = self._sbc
        xf = fl.w.x.array
        xs = sp.w.x.array
        vel_s = (xs - self.d_n) / self.dt
        Hus = Hs @ vel_s + hc  # H(u_s*)
        # H(u_s*) = Hs d_dot + H(alpha n) and its derivative Hs / dt + Hc
        Hs_d = Hs / self.dt + Hc
        K_fs = -c2 * (Hv.T @ Minv @ Hs_d) + Ps
        K_sf = Tsf - c2 * (Hs.T @ Minv @ Hv)
        K_ss = c2 * (Hs.T @ Minv @ Hs_d)
        if cp.dkap is not None:
            K_sf = K_sf + self._local_kappa_terms(cp, A_ff, Hus, xf)
        A_fs = self._mat(K_fs, f_l2g, s_l2g, fs, ss, row_keep=~fbc)
        A_sf = self._mat(K_sf, s_l2g, f_l2g, ss, fs, row_keep=~sbc)
        J_s, R_s = self._solid_residual_and_jacobian()
        # solid block: the solid Jacobian (rank 0's copy) plus the GW solid-solid block
        Sd = J_s.getValuesCSR()
        Jss = scipy.sparse.csr_matrix((Sd[2], Sd[1], Sd[0]), shape=(self.ns, self.ns))
        if self.comm.rank != 0:
            Jss = scipy.sparse.csr_matrix((self.ns, self.ns))
        A_ss = self._mat(Jss.tocoo() + K_ss.multiply(~sbc[:, None]).tocoo(), s_l2g, s_l2g,
                         ss, ss)
        # residuals: fluid (A x - b, or the model's residual) + coupling; solid R_s + coupling
        # (non-bc rows)
        cf = -(c2 * (Hv.T @ (Minv @ Hus))) + ps
        cf[fbc] = 0.0
        r_f.setValues(f_l2g.astype(PETSc.IntType), cf, addv=PETSc.InsertMode.ADD_VALUES)
        r_f.assemble()
        traction = Tsf @ xf if cp.t_res is None else cp.t_res
        cs = traction - c2 * (Hs.T @ (Minv @ (Hv @ xf - Hus)))
        cs[sbc] = 0.0
        cs = self.comm.allreduce(cs, MPI.SUM)
        rs_loc = (R_s.getArray(readonly=True) + cs) if self.comm.rank == 0 else np.zeros(0)
        self._block_norms = (r_f.norm(), float(np.linalg.norm(
            self.comm.bcast(rs_loc if self.comm.rank == 0 else None, root=0))))
        if not hasattr(self, "_scales"):
            self._scales = (max(fl.last_load_norm, 1e-300), 0.0)
        pc = self.periodic
        if pc is not None:  # reduce the fluid blocks with the periodic constraint operator
            full = [A_fs, A_sf, r_f]
            # P^T A_ff P into a persistent product: its symbolic phase (the larger part of its
            # cost) is redone only when the fluid's sparsity grows
            if self._ptap is None or self._ptap_version != fl.pattern_version:
                if self._ptap is not None:
                    self._ptap.destroy()
                self._ptap = A_ff.ptap(pc.P)
                self._ptap_version = fl.pattern_version
            else:
                A_ff.ptap(pc.P, result=self._ptap)
            A_ff, A_fs, A_sf = self._ptap, pc.P.transposeMatMult(A_fs), A_sf.matMult(pc.P)
            r_f = pc.reduce_vector(full[2])
            self._block_norms = (r_f.norm(), self._block_norms[1])
        Kc, rhs, isr, K = nest_to_aij([[A_ff, A_fs], [A_sf, A_ss]],
                                      [r_f.getArray(readonly=True), rs_loc], self.comm)
        nfl = fl.W.dofmap.index_map.size_local

        def store(dx):
            dxf = block_values(dx, isr[0])
            if pc is not None:
                xr = pc.create_reduced_vector()
                xr.array[:] = dxf
                xf_full = pc.P.createVecLeft()
                pc.P.mult(xr, xf_full)
                dxf = xf_full.getArray(readonly=True).copy()
                xr.destroy()
                xf_full.destroy()
            fl.w.x.array[:nfl] += dxf
            fl.w.x.scatter_forward()
            ds = block_values(dx, isr[1])  # collective; only rank 0 holds solid entries
            ds = self.comm.bcast(ds if self.comm.rank == 0 else None, root=0)
            sp.w.x.array[: self.ns] += ds
            sp.w.x.scatter_forward()
        extra = [A_fs, A_sf, A_ss, J_s, R_s, r_f, K]  # A_ff is persistent
        if pc is not None:
            extra += full
        return Kc, rhs, store, extra

    # ------------------------------------------------------------------------ outputs
    def interface_e_minus_d(self) -> np.ndarray:
        """E - D(u_h) of the modified GW scheme at the interface points, float[nc, nq, 2, 2]
        (zero at padding points): the weak traction is t = n . (sigma(u_h, p) + 2 kappa
        (E - D)) (eq. 4.43), so 2 eta D + 2 kappa (E - D) is the stress the solid sees."""
        fl = self.fluid
        cut = fl.ci.cut
        cells = cut.volume.cells
        cp = self._coupling()
        gw = cp.gw
        vel_s = (self.solid.w.x.array - self.d_n) / self.dt
        Hu = (cp.Hv @ fl.w.x.array - cp.Hs @ vel_s - cp.hc).reshape(cells.size, gw.ne)
        e = gw.e_minus_d(Hu).reshape(cells.size, gw.nb, 3)
        return np.einsum("cks,cqk,sij->cqij", e, gw._li, SYM_BASIS)

    def interface_gw_stress(self) -> np.ndarray:
        """2 kappa_K (E - D(u_h)) at the interface points, float[nc, nq, 2, 2] [Pa]: what the
        GW scheme adds to the fluid stress in the traction the solid sees (kappa_K the cut
        cell's GW viscosity, constant or local)."""
        kap, _ = self.fluid.gw_kappa()
        return 2.0 * kap[:, None, None, None] * self.interface_e_minus_d()

    def interface_force(self, solid_id: int | None = None) -> np.ndarray:
        """Force of the fluid on the solid [N per unit depth], F = -int_Gamma t ds, with the
        weak traction the solid equation sees, t = n . (sigma_f(u_h, p) + 2 kappa (E - D))
        (eq. 4.43; n out of the fluid), E - D from the fluid velocity relative to the
        solid's interface velocity (collective).

        Args:
            solid_id: only the interface of this cilium (the ``solid_id`` of the boundary
                segments, one per cilium of the solid mesh); None: all of Gamma.

        ``self.fluid.interface_force()`` refuses (it does not see the solid's velocity).
        """
        import ufl
        from fsi_cutfem.forms.rheology import cauchy_stress
        fl = self.fluid
        ci = fl.ci
        uh, ph = ufl.split(fl.w)
        t = ufl.dot(cauchy_stress(self.model, uh, ph, fl.P), ci.n)
        w = self._coupling().gw._wi  # interface quadrature weights (cut cell, point)
        if solid_id is not None:
            solid_id = fl.check_solid_id(solid_id)
            t = fl._body_mask(solid_id) * t
            w = w * fl._body_point_mask(solid_id)
        F = np.array([ci.form(t[i] * ci.dGamma, follow=False).assemble_scalar()
                      for i in range(2)])
        S = self.interface_gw_stress()  # 2 kappa (E - D) at the interface points
        local = np.einsum("cq,cqi,cqij->j", w, ci.cut.interface.normal, S)
        return -(F + self.comm.allreduce(local, MPI.SUM))

    def forces(self) -> dict[int, np.ndarray]:
        """The force on every solid of the interface, ``{solid_id: F}`` (see
        :meth:`interface_force`; collective)."""
        b = self.fluid.ci.boundary
        ids = np.unique(b.solid_id[b.wet])
        return {int(i): self.interface_force(int(i)) for i in ids}

    def tip_displacement(self, X_tip) -> np.ndarray:
        """Solid displacement at the reference point X_tip (identical on every rank)."""
        return np.asarray(self.solid.evaluate_displacement(np.atleast_2d(X_tip)))[0]
