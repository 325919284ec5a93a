"""Flow metrics (thesis section 2.5): flow rate through vertical sections, point sampling.

All functions are collective over the mesh communicator and return the same value on every
rank. Point evaluation uses only owned cells, so each point is counted once.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.geometry as dg
import dolfinx.la as la

__all__ = ["sample_velocity", "flow_rate_vertical", "SectionFlux"]


def sample_velocity(u: fem.Function, pts: np.ndarray) -> np.ndarray:
    """u at points pts[m, 2] (NaN where no owned cell of any rank contains the point)."""
    msh = u.function_space.mesh
    nown = msh.topology.index_map(2).size_local
    tree = dg.bb_tree(msh, 2, entities=np.arange(nown, dtype=np.int32))
    x = np.zeros((pts.shape[0], 3))
    x[:, :2] = pts
    coll = dg.compute_colliding_cells(msh, dg.compute_collisions_points(tree, x), x)
    vals = np.zeros((pts.shape[0], 2))
    found = np.zeros(pts.shape[0])
    idx = [i for i in range(pts.shape[0]) if len(coll.links(i))]
    if idx:
        cells = np.array([coll.links(i)[0] for i in idx], np.int32)
        vals[idx] = u.eval(x[idx], cells)
        found[idx] = 1.0
    vals = msh.comm.allreduce(vals, MPI.SUM)
    found = msh.comm.allreduce(found, MPI.SUM)
    out = np.full_like(vals, np.nan)
    ok = found > 0
    out[ok] = vals[ok] / found[ok, None]
    return out


def flow_rate_vertical(u: fem.Function, x0: float) -> float:
    """Volume flux int u_x(x0, y) dy [m^2/s] through the whole vertical line x = x0.

    Each owned cell crossed by the line contributes the integral over its chord with a
    3-point Gauss rule, exact for the P2 velocity (quadratic along the chord); the sum over
    ranks is exact up to round-off. The line must not cross the solid and must not run
    along mesh edges.
    """
    msh = u.function_space.mesh
    nown = msh.topology.index_map(2).size_local
    X = msh.geometry.x[msh.geometry.dofmaps[0]][:nown, :, :2]
    h = float(np.min(np.ptp(X[:, :, 0], axis=1)[np.ptp(X[:, :, 0], axis=1) > 0])) \
        if nown else 1.0
    if np.any(np.abs(X[:, :, 0] - x0) < 1e-10 * h):
        raise ValueError(f"x0 = {x0} passes through mesh vertices; choose a generic abscissa")
    ys = []
    for e in range(3):
        p, q = X[:, e], X[:, (e + 1) % 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (x0 - p[:, 0]) / (q[:, 0] - p[:, 0])
        ok = (s >= 0) & (s <= 1)
        ys.append(np.where(ok, p[:, 1] + s * (q[:, 1] - p[:, 1]), np.nan))
    ys = np.stack(ys, 1)
    hit = np.sum(np.isfinite(ys), axis=1) >= 2
    cells = np.flatnonzero(hit).astype(np.int32)
    ya, yb = np.nanmin(ys[hit], axis=1), np.nanmax(ys[hit], axis=1)
    g, w = np.polynomial.legendre.leggauss(3)
    mid, half = 0.5 * (ya + yb), 0.5 * (yb - ya)
    yq = mid[:, None] + half[:, None] * g[None, :]
    pts = np.zeros((cells.size * 3, 3))
    pts[:, 0] = x0
    pts[:, 1] = yq.ravel()
    vals = u.eval(pts, np.repeat(cells, 3)) if cells.size else np.zeros((0, 2))
    flux = float(np.sum(vals[:, 0].reshape(-1, 3) * w[None, :] * half[:, None]))
    return msh.comm.allreduce(flux, MPI.SUM)


class SectionFlux:
    """Discretely conservative volume flux through vertical sections (consistent flux).

    The line integral of :func:`flow_rate_vertical` sees the pointwise divergence of the
    Taylor-Hood velocity, which is not zero (only its P1 moments are), so two sections with
    no solid between them differ by int div u_h ~ ``h^2 |u''|`` (measured 3e-5 of max ``|Q|``
    next to the curled cilium of the default scene). The flux through x = a is instead measured as

        Q(a) = int_{Omega} grad psi_a . u_h dx,

    psi_a the P1 nodal interpolant of the step H(x - a) (a ramp across the cells next to
    the line). For a uniform flow U through a channel of height H it gives U H. Between two
    sections, Q(a) - Q(b) = -int (psi_a - psi_b) div u_h + boundary terms, and psi_a -
    psi_b is a pressure test function of the continuity equation (q, div u)_{Omega_f} = 0
    (thesis eq. 4.19): so Q(a) = Q(b) to the solver tolerance whenever the region between
    the lines holds no solid, no pinned pressure dof and no strong velocity data other than
    no-slip walls. This is the Green's-identity flux functional of conservative flux
    recovery; it converges to the line flux at the rate of the velocity.

    Each section is one vector g_a over the mixed space (u, p), assembled once; a flux is
    one dot product. The ramp cells must lie in the fluid: :meth:`valid` reports whether a
    cell classification (0 = fluid) leaves them uncut.

    Args:
        W: mixed Taylor-Hood space (velocity = subspace 0).
        sections: abscissae a. ``"left"`` / ``"right"`` stand for the outer boundaries
            x_min / x_max (ramp in the first / last layer of cells).
        pinned_point: (x, y) of a pinned pressure vertex, or None. Its continuity equation
            is not imposed, so a region around it does not conserve the flux: the cells
            at that vertex count as non-fluid in :meth:`conserved`.
        stabilization: optional ``callable(psi) -> functional`` (e.g.
            :meth:`fsi_cutfem.fluid.CutStokes.stabilization_flux_form`): the stabilisation
            term of the continuity equation tested with the section weight psi_a, added to
            Q(a). The pressure ghost penalty sits in the continuity rows of cut cells; when
            a cut cell touches a section's ramp cells, its share is part of the discrete
            flux across the section (without it two sections differ by j_p(p_h, psi_a -
            psi_b), measured up to 6e-6 of the flow in the default scene). The
            functionals read the solution they were compiled with, so call the object with
            that same function.
    """

    def __init__(self, W: fem.FunctionSpace, sections, pinned_point=None, stabilization=None):
        import ufl

        msh = W.mesh
        self.comm = msh.comm
        V1 = fem.functionspace(msh, ("Lagrange", 1))
        xg = msh.geometry.x[:, 0]
        x_min = self.comm.allreduce(float(xg.min()) if xg.size else np.inf, MPI.MIN)
        x_max = self.comm.allreduce(float(xg.max()) if xg.size else -np.inf, MPI.MAX)
        tol = 1e-10 * max(x_max - x_min, 1e-300)
        v = ufl.split(ufl.TestFunction(W))[0]
        imap = W.dofmap.index_map
        self._nown = imap.size_local * W.dofmap.index_map_bs
        nown_c = msh.topology.index_map(2).size_local
        cdofs = V1.dofmap.list[:nown_c]
        self._g, self._ramp, self._psi, self._psi_fns = [], [], [], []
        self._regions = {}
        self._V1, self._cdofs = V1, cdofs
        self._pin_cells = np.zeros(0, np.int32)
        if pinned_point is not None:
            X = msh.geometry.x[msh.geometry.dofmaps[0][:nown_c], :2]
            d = np.linalg.norm(X - np.asarray(pinned_point, float)[None, None, :2], axis=2)
            self._pin_cells = np.flatnonzero(d.min(axis=1) < tol).astype(np.int32)
        for s in sections:
            psi = fem.Function(V1)
            if s == "left":
                step = lambda x: (x[0] > x_min + tol).astype(float)  # noqa: E731
            elif s == "right":
                step = lambda x: (x[0] >= x_max - tol).astype(float)  # noqa: E731
            else:
                try:
                    a = float(s)
                except (TypeError, ValueError):
                    raise ValueError(f"a section is 'left', 'right' or an abscissa, got {s!r}") \
                        from None
                if not (x_min < a <= x_max):
                    raise ValueError(f"section x = {a} is outside the mesh [{x_min}, {x_max}]")
                step = lambda x, a=a: (x[0] >= a - tol).astype(float)  # noqa: E731
            psi.interpolate(step)
            self._psi_fns.append(psi)
            b = fem.assemble_vector(fem.form(ufl.inner(ufl.grad(psi), v) * ufl.dx))
            b.scatter_reverse(la.InsertMode.add)
            self._g.append(b.array[: self._nown].copy())
            vals = psi.x.array[cdofs]
            self._psi.append(psi.x.array.copy())
            self._ramp.append(np.flatnonzero(np.ptp(vals, axis=1) > 0.5).astype(np.int32))
        self._stab = None
        if stabilization is not None:
            forms = [stabilization(p) for p in self._psi_fns]
            self._stab = None if any(f is None for f in forms) else forms

    def ramp_cells(self, i: int) -> np.ndarray:
        """Owned cells (local indices) on which section i's weight varies."""
        return self._ramp[i]

    def valid(self, cell_class: np.ndarray) -> list[bool]:
        """Per section: True when every ramp cell is a fluid cell (class 0); collective."""
        cc = np.asarray(cell_class)
        ok = np.array([np.all(cc[r] == 0) for r in self._ramp], dtype=np.int32)
        glob = np.empty_like(ok)
        self.comm.Allreduce(ok, glob, op=MPI.MIN)
        return [bool(v) for v in glob]

    def conserved(self, i: int, j: int, cell_class: np.ndarray) -> bool:
        """True when Q_i = Q_j holds discretely: every cell between sections i and j (the
        support of psi_i - psi_j, and one layer of cells around it) is a fluid cell: no
        solid and no pinned pressure vertex lies between them; collective."""
        key = (min(i, j), max(i, j))
        if key not in self._regions:
            self._regions[key] = self._region(np.abs(self._psi[i] - self._psi[j]) > 0.5)
        cc = np.array(cell_class[: self._cdofs.shape[0]], copy=True)
        cc[self._pin_cells] = 1
        ok = np.array([np.all(cc[self._regions[key]] == 0)], np.int32)
        glob = np.empty_like(ok)
        self.comm.Allreduce(ok, glob, op=MPI.MIN)
        return bool(glob[0])

    def _region(self, nodes: np.ndarray) -> np.ndarray:
        """Owned cells that can enter the continuity equations tested with a P1 weight
        nonzero at ``nodes`` (bool per local P1 dof): the cells of its support and their
        neighbours through a vertex, since the pressure ghost penalty couples a cut cell's
        facets to the pressure tests of the cells next to it."""
        support = np.any(nodes[self._cdofs], axis=1)
        mark = fem.Function(self._V1)
        mark.x.array[np.unique(self._cdofs[support])] = 1.0
        mark.x.scatter_reverse(la.InsertMode.add)  # a support cell on another rank
        mark.x.scatter_forward()
        return np.flatnonzero(np.any(mark.x.array[self._cdofs] > 0.5, axis=1)).astype(np.int32)

    def __call__(self, w: fem.Function) -> np.ndarray:
        """Fluxes [m^2/s] of the velocity in the mixed function ``w``, one per section."""
        x = w.x.array[: self._nown]
        loc = np.array([g @ x for g in self._g])
        out = self.comm.allreduce(loc, MPI.SUM)
        if self._stab is not None:  # functionals of the current state (summed over ranks)
            out = out + np.array([f.assemble_scalar() for f in self._stab])
        return out
