"""Integration over the cut fluid domain and the interface: measures, rules, compiled forms.

:class:`CutIntegration` ties a :class:`~fsi_cutfem.cut.Cutter` (geometry) to
:class:`~fsi_cutfem.quadrature.CutForm` (runtime kernels). A form is written once in UFL
with the measures

* ``ci.dx``: the fluid domain Omega_f (standard kernels on uncut fluid cells, subdomain id
  ``FLUID_ID``; runtime volume rules on cut cells, id ``CUT_ID``; nothing on solid cells),
* ``ci.dGamma``: the interface Gamma_fs (runtime interface rules on cut cells, id ``IFACE_ID``),
* ``ci.dS_gp``: interior facets with a cut neighbour and fluid on both sides (ghost penalty,
  id ``GP_ID``),
* ``ci.dS_active``: every interior facet with fluid on both sides (the convection
  stabilisation of :mod:`fsi_cutfem.forms.inertia`, id ``ACTIVE_FACETS_ID``),

and with ``ci.n`` (unit normal out of the fluid, per interface point) and further per-point
data declared by :meth:`CutIntegration.point_data`. :meth:`CutIntegration.form` compiles a
UFL form; :meth:`CutIntegration.recut` moves the solid and updates every compiled form
without recompiling while the rules fit the compiled capacity.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import ufl
from ufl.measure import MeasureSum

import dolfinx.mesh
from fsi_cutfem.cut import CUT, FLUID, Cutter, CutMesh, SolidBoundary
from fsi_cutfem.quadrature import CutForm, RuntimeRule, point_data

__all__ = ["FLUID_ID", "CUT_ID", "IFACE_ID", "GP_ID", "ACTIVE_FACETS_ID", "CutIntegration",
           "FluidMeasure"]

FLUID_ID, CUT_ID, IFACE_ID, GP_ID, ACTIVE_FACETS_ID = 0, 1, 2, 3, 4


class FluidMeasure(MeasureSum):
    """The measure of the fluid domain Omega_f: ``expr * ci.dx`` integrates over the uncut
    fluid cells (standard kernels, subdomain id ``FLUID_ID``) and the fluid parts of the cut
    cells (runtime rules, id ``CUT_ID``), nothing over the solid.

    It composes with UFL as ``ufl.dx`` does: ``expr * ci.dx`` (and, for convenience,
    ``ci.dx * expr``), sums with other measures (``expr * (ci.dx + ci.dGamma)``), and
    ``ci.dx(degree=q)`` or ``ci.dx(metadata={...})`` sets the quadrature degree of the uncut
    cells (the cut cells use the runtime rules of ``CutIntegration(degree=...)``).
    """

    def __init__(self, mesh, degree=None, metadata=None):
        md = dict(metadata or {})
        if degree is not None:
            md["quadrature_degree"] = int(degree)
        self._mesh = mesh
        self._std = ufl.Measure("dx", domain=mesh, subdomain_id=FLUID_ID, metadata=md)
        self._cut = ufl.Measure("dx", domain=mesh, subdomain_id=CUT_ID)
        super().__init__(self._std, self._cut)

    def __call__(self, degree=None, metadata=None) -> "FluidMeasure":
        md = {**self._std.metadata(), **(metadata or {})}
        return FluidMeasure(self._mesh, degree, md)

    def __mul__(self, other):
        if isinstance(other, (ufl.core.expr.Expr, int, float)):
            return other * self
        return NotImplemented

    def __repr__(self) -> str:
        return f"FluidMeasure({self._std!r} + {self._cut!r})"


class CutIntegration:
    """Measures and runtime rules for a fixed background mesh cut by a moving solid.

    Args:
        msh: background fluid mesh (affine triangles).
        boundary: initial solid boundary.
        degree: polynomial degree integrated exactly on cut sub-triangles (and the quadrature
            degree of the standard kernels on uncut cells, unless ``std_degree`` is given).
        std_degree: quadrature degree on uncut fluid cells and ghost-penalty facets (default:
            UFL's estimate). Nonlinear integrands need a fixed degree, so that a residual and
            its Jacobian (whose estimated degrees differ) use one rule.
        interface_degree: degree along interface pieces (default 2 * degree + 2).
        extension_layers: solid cells within this many facet layers of a cut cell form the
            *extension band* (:attr:`extension_cells`): the ghost penalty acts on their facets
            too and their dofs stay active, so the discrete solution is extended into the
            solid by the penalty alone (no volume integral there). A moving interface needs
            it: the previous state must be defined where the fluid will be after the step
            (the ghost-penalty extension of Burman, Frei & Massing 2022). Default 0.
    """

    def __init__(self, msh: dolfinx.mesh.Mesh, boundary: SolidBoundary, degree: int = 4,
                 std_degree: int | None = None, interface_degree: int | None = None,
                 extension_layers: int = 0):
        if isinstance(extension_layers, bool) or not (isinstance(extension_layers, int)
                                                      and extension_layers >= 0):
            raise ValueError(f"extension_layers must be an integer >= 0, got "
                             f"{extension_layers!r}")
        self.extension_layers = int(extension_layers)
        self.mesh = msh
        self.cutter = Cutter(msh)
        self.degree = degree
        self.interface_degree = interface_degree
        self.dx = FluidMeasure(msh, std_degree)
        self.dGamma = ufl.Measure("dx", domain=msh, subdomain_id=IFACE_ID)
        self.dS_gp = ufl.Measure("dS", domain=msh, subdomain_id=GP_ID, metadata=(
            {"quadrature_degree": std_degree} if std_degree is not None else {}))
        self.dS_active = ufl.Measure("dS", domain=msh, subdomain_id=ACTIVE_FACETS_ID,
                                     metadata=({"quadrature_degree": std_degree}
                                               if std_degree is not None else {}))
        msh.topology.create_connectivity(1, 2)
        f2c = msh.topology.connectivity(1, 2)
        nf_own = msh.topology.index_map(1).size_local
        off = f2c.offsets[: nf_own + 1]
        interior = np.flatnonzero(np.diff(off) == 2).astype(np.int32)
        self._int_facets = interior
        self._int_cells = np.stack([f2c.array[off[interior]], f2c.array[off[interior] + 1]], 1)
        # every local facet between two local cells (the extension band's growth)
        offa = f2c.offsets
        two = np.flatnonzero(np.diff(offa) == 2)
        self._adjacent = np.stack([f2c.array[offa[two]], f2c.array[offa[two] + 1]], 1)
        self.extension_cells = np.zeros(0, bool)
        self.n = point_data(msh, (2,), "n_fs")
        self._pd_fns: dict = {}  # PointData -> callable(x, n, seg, t) -> values
        self._forms: list[CutForm] = []
        self.timings: dict[str, float] = {}
        self.cut: CutMesh | None = None
        self.recut(boundary)

    # ------------------------------------------------------------------------------------
    def point_data(self, shape: tuple[int, ...], name: str,
                   values: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]):
        """Declare per-interface-point data: ``values(x, n, segment, t) -> array[..., *shape]``.

        The callable receives arrays of shape (nc, N, 2), (nc, N, 2), (nc, N), (nc, N) (padding
        points have segment -1) and is evaluated again after each :meth:`recut`.
        """
        pd = point_data(self.mesh, shape, name)
        self._pd_fns[pd] = (shape, values)
        return pd

    def _point_values(self, forms_pd):
        r = self.cut.interface
        out = {}
        for pd in forms_pd:
            if pd is self.n:
                out[pd] = r.normal
            else:
                shape, fn = self._pd_fns[pd]
                v = np.asarray(fn(r.x, r.normal, r.segment, r.t), dtype=np.float64)
                v = np.broadcast_to(v, r.weights.shape + tuple(shape)).copy()
                v[r.weights == 0] = 0.0
                if not np.all(np.isfinite(v)):
                    raise FloatingPointError(f"point data {name_of(pd)} has non-finite values")
                out[pd] = v
        return out

    def _rules(self):
        c = self.cut
        return {CUT_ID: RuntimeRule(c.volume.cells, c.volume.points, c.volume.weights),
                IFACE_ID: RuntimeRule(c.interface.cells, c.interface.points,
                                      c.interface.weights)}

    def _used_pd(self, form: ufl.Form):
        return [c for c in ufl.algorithms.extract_coefficients(form)
                if c is self.n or c in self._pd_fns]

    def form(self, form: ufl.Form, follow: bool = True) -> CutForm:
        """Compile a UFL form written with ``dx``/``dGamma``.

        Args:
            form: the UFL form.
            follow: update it on every later :meth:`recut` (the system forms). Use False for
                one-off functionals (errors, forces), which would otherwise be re-tabulated
                at every re-cut for the rest of the run.
        """
        # derivatives first (a Jacobian from ufl.derivative): terms that do not depend on
        # the state drop out, with the point data only they used
        form = ufl.algorithms.expand_derivatives(form)
        ids = {i.subdomain_id() for i in form.integrals_by_type("cell")}
        rules = {k: v for k, v in self._rules().items() if k in ids}
        pds = self._used_pd(form)
        cf = CutForm(form, rules, point_data=self._point_values(pds),
                     standard_cells={FLUID_ID: self.fluid_cells}, mesh=self.mesh,
                     standard_facets=self._standard_facets())
        cf._fsi_pd = pds
        if follow:
            self._forms.append(cf)
        return cf

    @property
    def fluid_cells(self) -> np.ndarray:
        """Owned uncut fluid cells."""
        nown = self.mesh.topology.index_map(2).size_local
        return np.flatnonzero(self.cut.cell_class[:nown] == FLUID).astype(np.int32)

    @property
    def ghost_penalty_facets(self) -> np.ndarray:
        """Owned interior facets with a cut neighbour and fluid in both neighbours; with an
        extension band, also those with a band cell and both neighbours fluid, cut or band."""
        cc = self.cut.cell_class[self._int_cells]
        ext = self.extension_cells[self._int_cells]
        active = (cc == FLUID) | (cc == CUT) | ext
        sel = active.all(axis=1) & ((cc == CUT) | ext).any(axis=1)
        return self._int_facets[sel]

    def _extension_band(self) -> np.ndarray:
        """Mask of the local cells of the extension band: SOLID cells within
        ``extension_layers`` facet layers of a CUT cell (owners decide, ghosts are told)."""
        cc = self.cut.cell_class
        band = np.zeros(cc.size, bool)
        if self.extension_layers == 0:
            return band
        import dolfinx.la
        imap = self.mesh.topology.index_map(self.mesh.topology.dim)
        nown = imap.size_local
        marked = dolfinx.la.vector(imap, 1, dtype=np.float64)
        marked.array[:] = (cc == CUT).astype(float)
        a, b = self._adjacent[:, 0], self._adjacent[:, 1]
        for _ in range(self.extension_layers):
            m = marked.array > 0.5
            grow = m.copy()
            grow[b[m[a]]] = True
            grow[a[m[b]]] = True
            marked.array[:nown] = grow[:nown].astype(float)
            marked.scatter_forward()
        return (marked.array > 0.5) & (cc != FLUID) & (cc != CUT)

    @property
    def active_interior_facets(self) -> np.ndarray:
        """Owned interior facets with fluid in both neighbours (uncut or cut)."""
        cc = self.cut.cell_class[self._int_cells]
        active = (cc == FLUID) | (cc == CUT)
        return self._int_facets[active.all(axis=1)]

    def _standard_facets(self) -> dict[int, np.ndarray]:
        return {GP_ID: self.ghost_penalty_facets, ACTIVE_FACETS_ID: self.active_interior_facets}

    @property
    def cut_cells(self) -> np.ndarray:
        """Owned cut cells (those with runtime rules)."""
        return self.cut.volume.cells

    def recut(self, boundary: SolidBoundary) -> CutMesh:
        """Cut by a new solid boundary; update all compiled forms (collective)."""
        t0 = time.perf_counter()
        self.cut = self.cutter.cut(boundary, self.degree, self.interface_degree)
        self.boundary = boundary
        self.extension_cells = self._extension_band()
        t1 = time.perf_counter()
        rules = self._rules()
        for cf in self._forms:
            cf.update(rules={k: rules[k] for k in cf.rules},
                      point_data=self._point_values(cf._fsi_pd),
                      standard_cells={FLUID_ID: self.fluid_cells},
                      standard_facets=self._standard_facets())
        t2 = time.perf_counter()
        self.timings = {"cut": t1 - t0, "update_forms": t2 - t1, **self.cut.timings}
        return self.cut

    @property
    def cell_class(self) -> np.ndarray:
        return self.cut.cell_class

    def active_cell_mask(self) -> np.ndarray:
        cc = self.cut.cell_class
        return (cc == FLUID) | (cc == CUT)

    def dof_cell_class(self) -> np.ndarray:
        """The cell classes that decide which dofs are active: the cut's, with the extension
        band's cells counted as fluid-carrying (their dofs are extended by the penalty)."""
        cc = self.cut.cell_class.copy()
        cc[self.extension_cells] = CUT
        return cc


def name_of(pd) -> str:
    return str(pd)
