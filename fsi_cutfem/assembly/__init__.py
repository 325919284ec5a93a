"""Assembly helpers around the cut integration: inactive dofs, constraints, system blocks."""

from fsi_cutfem.assembly.inactive import active_cells, inactive_dofs

__all__ = ["active_cells", "inactive_dofs"]
