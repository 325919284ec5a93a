"""Runtime-quadrature assembly: UFL forms with per-cell quadrature rules, assembled by dolfinx.

Public interface:

- :class:`RuntimeRule` -- per-cell points (reference coordinates) and reference-measure weights.
- :func:`point_data` -- declare a per-point quantity (normal, interface velocity) in UFL.
- :class:`CutForm` -- compile a UFL form whose cell integrals with ids in ``rules`` use the
  rules; assemble matrices, vectors and scalars with dolfinx/PETSc; :meth:`CutForm.update`
  re-cuts without recompiling while the point count fits the compiled capacity.
- :func:`standard_rule` -- the basix rule on given cells (reference/testing).

The FFCx-output rewriting lives only in :mod:`fsi_cutfem.quadrature.ffcx_kernels`.
"""

from fsi_cutfem.quadrature.cutform import CutForm, PointData, point_data
from fsi_cutfem.quadrature.ffcx_kernels import KernelShapeError
from fsi_cutfem.quadrature.rule import RuleError, RuntimeRule, capacity_for, standard_rule

__all__ = ["CutForm", "PointData", "point_data", "RuntimeRule", "RuleError", "KernelShapeError",
           "capacity_for", "standard_rule"]
