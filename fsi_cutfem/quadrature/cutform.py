"""UFL forms with per-cell runtime quadrature, assembled by dolfinx (:class:`CutForm`).

Write the form once in UFL. Cell integrals whose subdomain id is a key of ``rules`` are
*runtime integrals*: they are evaluated on the rule's cells with the rule's points and weights.
All other integrals (cell integrals on tagged cells, exterior/interior facet integrals) are
ordinary dolfinx integrals. Everything is assembled as ONE dolfinx form (standard sparsity,
dofmaps, ghosting, bcs), so the usual dolfinx/PETSc workflow applies.

Example::

    dx = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags)
    n = point_data(mesh, (2,), "n")             # per-point interface normal
    a = inner(grad(u), grad(v)) * dx(UNCUT) + inner(grad(u), grad(v)) * dx(CUT) \
        + dot(grad(u), n) * v * dx(IFACE)
    cf = CutForm(a, rules={CUT: vol_rule, IFACE: iface_rule}, point_data={n: normals})
    A = cf.assemble_matrix(bcs=[bc])
    cf.update(rules={CUT: new_vol_rule, IFACE: new_iface_rule}, point_data={n: new_normals})
"""

from __future__ import annotations

import typing

import basix
import basix.ufl
import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from dolfinx import cpp as _cpp
from dolfinx.fem import IntegralType
from mpi4py import MPI
from petsc4py import PETSc

from fsi_cutfem.logging import get_logger
from fsi_cutfem.quadrature import ffcx_kernels as fk
from fsi_cutfem.quadrature.rule import RuleError, RuntimeRule, capacity_for

__all__ = ["CutForm", "PointData", "point_data"]

_log = get_logger(__name__)
_ITYPES = {0: IntegralType.cell, 1: IntegralType.exterior_facet, 2: IntegralType.interior_facet}


class PointData(ufl.Coefficient):
    """A per-quadrature-point value of a runtime integral (not a finite element function).

    Made by :func:`point_data`. Its values are supplied to :class:`CutForm` per runtime cell
    and point as ``float64[nc, N, *shape]`` (same ``nc``, ``N`` as the rule). It may appear
    only in runtime integrals, without derivatives.
    """

    def __init__(self, space, shape, name):
        super().__init__(space)
        self.value_shape = tuple(shape)
        self.name = name

    def __str__(self):
        return f"PointData({self.name})"


def point_data(mesh: dolfinx.mesh.Mesh, shape: tuple[int, ...] = (), name: str = "q") -> PointData:
    """Declare a per-point quantity for runtime integrals (normals, interface velocities...).

    Args:
        mesh: the mesh of the form.
        shape: value shape, ``()`` scalar, ``(gdim,)`` vector, ``(d, d)`` tensor.
        name: label used in error messages.
    """
    el = basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=tuple(shape), degree=1)
    return PointData(ufl.FunctionSpace(mesh.ufl_domain(), el), shape, name)


def _find_mesh(form: ufl.Form) -> dolfinx.mesh.Mesh:
    for a in form.arguments():
        return a.ufl_function_space().mesh
    for c in form.coefficients():
        if isinstance(c, dolfinx.fem.Function):
            return c.function_space.mesh
    raise ValueError("cannot find the dolfinx mesh of a form without arguments or Functions; "
                     "pass mesh=...")


def _as_array(x, dtype):
    return np.ascontiguousarray(np.asarray(x, dtype=dtype))


class CutForm:
    """A UFL form some of whose cell integrals use per-cell runtime quadrature rules.

    Args:
        form: UFL form (rank 0, 1 or 2) on a single mesh; arguments on one function space
            each (mixed elements allowed); Functions and Constants anywhere; :func:`point_data`
            coefficients only in runtime integrals.
        rules: ``{subdomain_id: RuntimeRule}``; each id must be the id of a cell integral
            (``dx(id)``) of ``form``. The rule gives that integral's cells (owned only) and
            points/reference-measure weights. A rank without such cells passes an empty rule
            (``RuntimeRule.empty(tdim)``).
        point_data: ``{PointData: array}`` (the coefficient appears in one runtime id) or
            ``{(subdomain_id, PointData): array}``; array ``float64[nc, N, *shape]`` for that
            id's rule (padded points are ignored).
        standard_cells: cells of standard cell integrals: ``{subdomain_id: int32 owned cells}``
            (overrides the measure's ``subdomain_data``) or a cell MeshTags; ids not given use
            the measure's ``subdomain_data``; an unnumbered ``dx`` is all owned cells.
        capacity: minimum compiled points per runtime cell (default: from the rules, rounded up
            by :func:`~fsi_cutfem.quadrature.rule.capacity_for`).
        cache_dir: compiled-kernel cache (default ``~/.cache/fsi_cutfem/quadrature``).
        mesh: the dolfinx mesh; needed only for a functional without Functions/arguments.
        standard_facets: ``{subdomain_id: local facet indices}`` for interior-facet integrals
            ``dS(id)`` whose facet set changes with the cut (e.g. ghost-penalty facets);
            overrides the measure's ``subdomain_data``. Give each interior facet on one rank
            only (owned facets).

    Runtime kernels are compiled for ``capacity >= N`` points, with ``N`` the maximum point
    count over all cells and ranks; :meth:`update` recompiles only when ``N`` outgrows it.
    """

    def __init__(self, form: ufl.Form, rules: dict[int, RuntimeRule],
                 point_data: dict | None = None, standard_cells=None,
                 capacity: int | dict[int, int] | None = None, cache_dir=None,
                 mesh: dolfinx.mesh.Mesh | None = None, standard_facets: dict | None = None):
        if not isinstance(form, ufl.Form):
            raise TypeError(f"form must be a ufl.Form, got {type(form).__name__}")
        domains = ufl.domain.extract_domains(form)
        if len(domains) != 1:
            raise ValueError(f"CutForm needs a form on exactly one mesh, got {len(domains)}")
        self._ufl = form
        self.mesh: dolfinx.mesh.Mesh = mesh if mesh is not None else _find_mesh(form)
        if self.mesh.ufl_domain() != domains[0]:
            raise ValueError("mesh is not the integration domain of the form")
        self.comm = self.mesh.comm
        self._cache_dir = cache_dir
        self._cell_type = self.mesh.basix_cell()
        tdim = self.mesh.topology.dim
        self._tdim = tdim
        self._num_owned = self.mesh.topology.index_map(tdim).size_local
        self._min_cap = capacity if isinstance(capacity, dict) else (
            {} if capacity is None else {k: int(capacity) for k in rules})

        cell_ids = {i.subdomain_id() for i in form.integrals_by_type("cell")}
        self._runtime_ids = sorted(int(k) for k in rules)
        for k in self._runtime_ids:
            if k not in cell_ids:
                raise RuleError(f"rule id {k} is not the subdomain id of any cell integral of "
                                f"the form (cell ids: {sorted(map(str, cell_ids))})")
        self._pd_ids: dict[PointData, set[int]] = {}
        for integ in form.integrals():
            pds = [c for c in ufl.algorithms.extract_coefficients(integ.integrand())
                   if isinstance(c, PointData)]
            runtime = integ.integral_type() == "cell" and integ.subdomain_id() in rules
            if pds and not runtime:
                raise RuleError(f"point data {[str(p) for p in pds]} used in a "
                                f"{integ.integral_type()} integral with id {integ.subdomain_id()} "
                                "that has no runtime rule")
            for p in pds:
                self._pd_ids.setdefault(p, set()).add(int(integ.subdomain_id()))

        self._rules: dict[int, RuntimeRule] = {}
        self._pd: dict[tuple[int, PointData], np.ndarray] = {}
        self._standard_cells: dict[int, np.ndarray] = {}
        self._standard_facets: dict[int, np.ndarray] = {}
        self._standard_tags = None
        self._capacity: dict[int, int] = {}
        self._compiled: fk.CompiledForm | None = None
        self.update(rules=rules, point_data=point_data or {}, standard_cells=standard_cells,
                    standard_facets=standard_facets)

    # ------------------------------------------------------------------ configuration
    @property
    def capacity(self) -> dict[int, int]:
        """Compiled point capacity of each runtime id."""
        return dict(self._capacity)

    @property
    def rules(self) -> dict[int, RuntimeRule]:
        return dict(self._rules)

    @property
    def form(self) -> dolfinx.fem.Form:
        """The dolfinx form (pass :meth:`pack_coefficients` as ``coeffs`` when assembling)."""
        return self._form

    def update(self, rules: dict[int, RuntimeRule] | None = None, point_data: dict | None = None,
               standard_cells=None, standard_facets: dict | None = None) -> None:
        """Replace rules, point data and/or standard cells (e.g. after re-cutting).

        Recompiles only if a rule's point count (max over ranks) exceeds the compiled capacity.
        Point data of a runtime id whose rule changed must be supplied again unless its shape
        still matches. Collective.
        """
        rules = rules or {}
        for k, r in rules.items():
            if int(k) not in self._runtime_ids:
                raise RuleError(f"update: rule id {k} is not a runtime id {self._runtime_ids}")
            if not isinstance(r, RuntimeRule):
                raise TypeError(f"rule {k} must be a RuntimeRule, got {type(r).__name__}")
            r.validate(self._cell_type, self._tdim, self._num_owned)
        self._rules.update({int(k): r for k, r in rules.items()})
        if standard_cells is not None:
            self._set_standard_cells(standard_cells)
        if standard_facets is not None:
            self._standard_facets.update({int(k): np.ascontiguousarray(v, dtype=np.int32)
                                          for k, v in standard_facets.items()})
        for key, arr in (point_data or {}).items():
            if isinstance(key, tuple):
                sid, pd = key
                sids = [int(sid)]
            else:
                pd = key
                sids = sorted(self._pd_ids.get(pd, ()))
                if len(sids) > 1:
                    raise RuleError(f"point data {pd} is used in runtime ids {sids}; key it as "
                                    "(id, coefficient)")
            if not isinstance(pd, PointData) or pd not in self._pd_ids:
                raise RuleError(f"point_data key {key!r} is not a PointData of this form")
            for sid in sids:
                self._pd[(sid, pd)] = _as_array(arr, np.float64)

        # Capacities (collective)
        nloc = np.array([self._rules[k].num_points for k in self._runtime_ids], dtype=np.int64)
        nglob = np.zeros_like(nloc)
        self.comm.Allreduce(nloc, nglob, op=MPI.MAX)
        recompile = self._compiled is None
        for k, n in zip(self._runtime_ids, nglob):
            need = max(capacity_for(int(n)), self._min_cap.get(k, 0))
            if need > self._capacity.get(k, 0) or self._compiled is None:
                if k in self._capacity and need > self._capacity[k]:
                    _log.info("runtime id %d: %d points exceed capacity %d; recompiling", k,
                              int(n), self._capacity[k])
                self._capacity[k] = need if k not in self._capacity else max(
                    need, self._capacity[k])
                recompile = True
        if recompile:
            self._compile()
        self._check_point_data()
        self._build_form()
        self._fill_rows()

    def _set_standard_cells(self, standard_cells):
        if isinstance(standard_cells, dict):
            out = {}
            for k, c in standard_cells.items():
                c = np.asarray(c)
                if c.ndim != 1 or (c.size and (c.min() < 0 or c.max() >= self._num_owned)):
                    raise RuleError(f"standard_cells[{k}] must be owned local cells in "
                                    f"[0, {self._num_owned})")
                out[int(k)] = np.ascontiguousarray(np.unique(c).astype(np.int32))
            self._standard_cells.update(out)
        elif hasattr(standard_cells, "find") and hasattr(standard_cells, "dim"):
            if standard_cells.dim != self._tdim:
                raise RuleError("standard_cells MeshTags must be cell tags")
            self._standard_tags = standard_cells
        else:
            raise TypeError("standard_cells must be a dict {id: cells} or a cell MeshTags")

    # ------------------------------------------------------------------ compile
    def _compile(self):
        replaced: dict[int, dict] = {}
        self._pd_coef: dict[tuple[int, PointData], ufl.Coefficient] = {}
        new_integrals = []
        rts = {}
        for k in self._runtime_ids:
            pts, wts = fk.placeholder_rule(self._cell_type, k, self._capacity[k])
            rts[k] = (pts, self._capacity[k])
            replaced[k] = {"md": {"quadrature_rule": "custom", "quadrature_points": pts,
                                  "quadrature_weights": wts}}
        # New point-data coefficients are created now, after every user coefficient, so they
        # have the highest counts and come last in FFCx's coefficient order.
        for pd, sids in sorted(self._pd_ids.items(), key=lambda kv: kv[0].count()):
            for sid in sorted(sids):
                pts, _ = rts[sid]
                el = basix.ufl.quadrature_element(
                    self.mesh.basix_cell(), value_shape=pd.value_shape, scheme="custom",
                    points=pts, weights=replaced[sid]["md"]["quadrature_weights"])
                self._pd_coef[(sid, pd)] = ufl.Coefficient(
                    ufl.FunctionSpace(self.mesh.ufl_domain(), el))
        for integ in self._ufl.integrals():
            sid = integ.subdomain_id()
            if integ.integral_type() == "cell" and sid in replaced:
                mapping = {pd: c for (s, pd), c in self._pd_coef.items() if s == sid}
                f = ufl.replace(integ.integrand(), mapping) if mapping else integ.integrand()
                new_integrals.append(integ.reconstruct(integrand=f, metadata=replaced[sid]["md"]))
            else:
                new_integrals.append(integ)
        form = ufl.Form(new_integrals)
        self._compiled_ufl = form
        self._compiled = fk.compile_form(form, rts, self.comm, self._cache_dir)
        coeffs = form.coefficients()
        self._num_real = sum(1 for c in coeffs if isinstance(c, dolfinx.fem.Function))
        if any(not isinstance(c, dolfinx.fem.Function) for c in coeffs[:self._num_real]) or any(
                isinstance(c, dolfinx.fem.Function) for c in coeffs[self._num_real:]):
            raise RuntimeError("point-data coefficients are not last in FFCx order")
        for c in coeffs[self._num_real:]:
            if c not in self._pd_coef.values():
                raise TypeError(f"coefficient {c} is neither a dolfinx Function nor point data")
        for c in coeffs[:self._num_real]:
            el = c.function_space.element
            if el.needs_dof_transformations:
                raise NotImplementedError("coefficients needing dof transformations")
        self._coeffs = coeffs
        self._pd_offset = {key: self._compiled.coefficient_offsets[coeffs.index(c)]
                           for key, c in self._pd_coef.items()}

    def _check_point_data(self):
        for (sid, pd) in self._pd_coef:
            if (sid, pd) not in self._pd:
                raise RuleError(f"no values supplied for point data {pd} in runtime id {sid}")
            arr = self._pd[(sid, pd)]
            r = self._rules[sid]
            want = (r.num_cells, r.num_points, *pd.value_shape)
            if arr.shape != want and not (r.num_cells == 0 and arr.size == 0):
                raise RuleError(f"point data {pd} for id {sid} has shape {arr.shape}, expected "
                                f"(nc, N, *shape) = {want}")
            if not np.all(np.isfinite(arr)):
                raise RuleError(f"point data {pd} for id {sid} has NaN/inf values")

    # ------------------------------------------------------------------ dolfinx form
    def _entities(self, itype: int, sid: int):
        topo = self.mesh.topology
        tdim = self._tdim
        t = _ITYPES[itype]
        if itype == 0:
            if sid in self._standard_cells:
                return self._standard_cells[sid]
            if sid == -1:
                return np.arange(self._num_owned, dtype=np.int32)
            tags = self._standard_tags
            if tags is None:
                tags = self._subdomain_data("cell")
            if tags is None:
                raise RuleError(f"cell integral dx({sid}) has no rule, no standard_cells entry "
                                "and no subdomain_data")
            return np.ascontiguousarray(tags.find(sid)[tags.find(sid) < self._num_owned]
                                        .astype(np.int32))
        topo.create_connectivity(tdim - 1, tdim)
        topo.create_connectivity(tdim, tdim - 1)
        key = "exterior_facet" if itype == 1 else "interior_facet"
        if itype == 2 and sid in self._standard_facets:
            return np.asarray(_cpp.fem.compute_integration_domains(
                t, topo._cpp_object, self._standard_facets[sid]), dtype=np.int32)
        if sid == -1:
            if itype == 1:
                facets = _cpp.mesh.exterior_facet_indices(topo._cpp_object)
            else:
                facets = np.arange(topo.index_map(tdim - 1).size_local, dtype=np.int32)
            return np.asarray(_cpp.fem.compute_integration_domains(t, topo._cpp_object, facets),
                              dtype=np.int32)
        tags = self._subdomain_data(key)
        if tags is None:
            raise RuleError(f"{key} integral with id {sid} has no subdomain_data")
        return np.asarray(dolfinx.fem.forms.get_integration_domains(t, tags, [sid])[0][1],
                          dtype=np.int32)

    def _subdomain_data(self, key):
        sd = self._ufl.subdomain_data()
        data = [d for d in sd.get(self._ufl.ufl_domain(), {}).get(key, []) if d is not None]
        return data[0] if data else None

    def _build_form(self):
        c = self._compiled
        integrals: dict = {}
        perm = False
        # dolfinx (0.11) packs kernel-built forms by integral position: ids must be 0..n-1 per
        # integral type, so subdomain ids are renumbered (self._cpp_id maps them)
        self._cpp_id: dict[tuple[int, int], int] = {}
        for (itype, sid), (ptr, mask, p) in sorted(c.integrals.items()):
            if itype not in _ITYPES:
                raise NotImplementedError(f"integral type {itype} not supported by CutForm")
            perm |= p
            if itype == 0 and sid in self._rules:
                ents = self._rules[sid].cells
            else:
                ents = self._entities(itype, sid)
            # dolfinx takes the *indices* of the active coefficients (point data excluded: it
            # is not a dolfinx coefficient and is filled into the rows by this class)
            active = np.flatnonzero(mask[:self._num_real]).astype(np.int8)
            lst = integrals.setdefault(_ITYPES[itype], [])
            self._cpp_id[(itype, sid)] = len(lst)
            lst.append(
                (len(lst), ptr, np.ascontiguousarray(ents, dtype=np.int32), active))
        ftype = dolfinx.fem.form_cpp_class(np.float64)
        spaces = [a.ufl_function_space()._cpp_object for a in self._ufl.arguments()]
        coeffs = [f._cpp_object for f in self._coeffs[:self._num_real]]
        consts = [k._cpp_object for k in self._compiled_ufl.constants()]
        cpp = ftype(spaces, integrals, coeffs, consts, perm, [], self.mesh._cpp_object)
        self._form = dolfinx.fem.Form(cpp, ufcx_form=c.ufcx_form, code=c.source,
                                      module=c.module)

    def _fill_rows(self):
        """Per-cell rows of the runtime integrals: point data and runtime tables."""
        self._rows: dict[int, np.ndarray] = {}
        mid = basix.geometry(self._cell_type).mean(axis=0)
        for sid in self._runtime_ids:
            k = self._compiled.runtime[sid]
            r = self._rules[sid]
            nc, n, cap = r.num_cells, r.num_points, k.capacity
            row = np.zeros((nc, k.row_width))
            pts = np.empty((nc, cap, self._tdim))
            pts[:] = mid
            wts = np.zeros((nc, cap))
            if nc:
                pts[:, :n] = r.points
                wts[:, :n] = r.weights
            fk.tabulate_extra(k, pts, wts, row)
            for (s, pd), off in self._pd_offset.items():
                if s != sid or nc == 0:
                    continue
                vs = int(np.prod(pd.value_shape, dtype=int))
                block = row[:, off:off + cap * vs].reshape(nc, cap, vs)
                block[:, :n] = self._pd[(sid, pd)].reshape(nc, n, vs)
            self._rows[sid] = row

    # ------------------------------------------------------------------ assembly
    def pack_coefficients(self) -> dict:
        """Packed coefficients for every integral (runtime rows refreshed from the Functions)."""
        packed = dolfinx.fem.pack_coefficients(self._form)
        wf = self._compiled.coefficient_offsets[self._num_real]
        for sid in self._runtime_ids:
            key = (IntegralType.cell, self._cpp_id[(0, sid)])
            row = self._rows[sid]
            if wf:
                std = packed[key]
                if std.shape != (row.shape[0], wf):
                    raise RuntimeError(f"dolfinx packed {std.shape} for id {sid}, expected "
                                       f"{(row.shape[0], wf)}")
                row[:, :wf] = std
            packed[key] = row
        return packed

    def create_matrix(self) -> PETSc.Mat:
        """A PETSc matrix with this form's sparsity (changes when the rules' cells change).

        For a square form (same test and trial space) the full diagonal is in the pattern, so
        constrained dofs outside every integrated cell (e.g. dofs inside the solid) still get
        their unit diagonal from the bcs.
        """
        V0, V1 = self._form.function_spaces
        if V0 is not V1 and V0 != V1:
            return dolfinx.fem.petsc.create_matrix(self._form)
        sp = dolfinx.fem.create_sparsity_pattern(self._form)
        imap = V0.dofmap.index_map
        sp.insert_diagonal(np.arange(imap.size_local, dtype=np.int32))  # block rows
        sp.finalize()
        return dolfinx.cpp.la.petsc.create_matrix(self.comm, sp)

    def assemble_matrix(self, bcs: typing.Sequence = (), diag: float = 1.0,
                        A: PETSc.Mat | None = None) -> PETSc.Mat:
        """Assemble the bilinear form; rows/columns of ``bcs`` dofs zeroed, ``diag`` on the
        diagonal (as :func:`dolfinx.fem.petsc.assemble_matrix`). ``A`` (optional) must have a
        compatible sparsity; it is zeroed first."""
        if self._form.rank != 2:
            raise ValueError(f"assemble_matrix needs a bilinear form, rank {self._form.rank}")
        coeffs = self.pack_coefficients()
        if A is None:
            A = self.create_matrix()
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, self._form, bcs=list(bcs), diag=diag,
                                          coeffs=coeffs)
        A.assemble()
        return A

    def assemble_vector(self, bcs: typing.Sequence = (), a: "CutForm | None" = None,
                        x0: PETSc.Vec | None = None, alpha: float = 1.0) -> PETSc.Vec:
        """Assemble the linear form, ghost-accumulated.

        With ``bcs`` and the bilinear ``a`` (a :class:`CutForm` or dolfinx Form), applies
        lifting ``b -= alpha * A (g - x0)`` and sets ``b[bc] = alpha * (g - x0)`` — the dolfinx
        convention (``x0`` and ``alpha=-1`` for Newton residuals). Without ``a``, only sets the
        bc values.
        """
        if self._form.rank != 1:
            raise ValueError(f"assemble_vector needs a linear form, rank {self._form.rank}")
        b = dolfinx.fem.petsc.assemble_vector(self._form, coeffs=self.pack_coefficients())
        bcs = list(bcs)
        if a is not None and bcs:
            af, ac = (a.form, a.pack_coefficients()) if isinstance(a, CutForm) else (a, None)
            dolfinx.fem.petsc.apply_lifting(b, [af], bcs=[bcs], x0=None if x0 is None else [x0],
                                            alpha=alpha, coeffs=None if ac is None else [ac])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if bcs:
            dolfinx.fem.petsc.set_bc(b, bcs, x0, alpha)
        return b

    def assemble_scalar(self) -> float:
        """Assemble the functional and sum over ranks (collective)."""
        if self._form.rank != 0:
            raise ValueError(f"assemble_scalar needs a functional, rank {self._form.rank}")
        local = dolfinx.fem.assemble_scalar(self._form, coeffs=self.pack_coefficients())
        return self.comm.allreduce(local, op=MPI.SUM)
