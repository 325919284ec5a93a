"""Assembly around the cut integration: measures, inactive dofs, periodic constraints."""

from fsi_cutfem.assembly.inactive import active_cells, inactive_dofs
from fsi_cutfem.assembly.integration import (CUT_ID, FLUID_ID, GP_ID, IFACE_ID,
                                             CutIntegration)
from fsi_cutfem.assembly.periodic import PeriodicConstraint, PeriodicMismatchError

__all__ = ["active_cells", "inactive_dofs", "CutIntegration", "FLUID_ID", "CUT_ID", "IFACE_ID",
           "GP_ID", "PeriodicConstraint", "PeriodicMismatchError"]
