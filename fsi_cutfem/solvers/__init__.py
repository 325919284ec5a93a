"""Whole-problem solvers, side by side: the cut-cell FSI and the body-fitted reference.

* :class:`MonolithicFSI` (:mod:`fsi_cutfem.solvers.monolithic`): the method of this package,
  the fluid on a fixed background mesh cut by the solid (XFEM, modified Gerstenberger-Wall
  no-slip), the solid on its own Lagrangian mesh, one Newton system (thesis 4.2.4);
* :class:`MBFMSolver` (:mod:`fsi_cutfem.solvers.mbfm`): the moving body-fitted (ALE) mesh
  reference the cut-cell method is validated against (thesis 4.3.1), on any conforming
  geometry (:func:`fsi_cutfem.geometry.conforming_mesh`), with its boundary conditions
  (:class:`NoSlip`, :class:`Velocity`, :class:`Traction`, :class:`Pressure`, :class:`Free`).

The fluid alone on a cut mesh (rigid bodies, given interface velocities) is
:class:`fsi_cutfem.fluid.CutStokes`.
"""

from fsi_cutfem.solvers.mbfm import (Free, MBFMNewtonError, MBFMSolver, MBFMStepReport,
                                     MeshInversionError, NoSlip, Pressure, Traction, Velocity,
                                     parabolic_inflow, thesis_mesh)
from fsi_cutfem.solvers.monolithic import (FSINewtonError, MonolithicFSI, StepReport,
                                           ThinSolidError)

__all__ = ["MonolithicFSI", "FSINewtonError", "ThinSolidError", "StepReport", "MBFMSolver",
           "MBFMStepReport", "MBFMNewtonError", "MeshInversionError", "thesis_mesh", "NoSlip",
           "Velocity", "Traction", "Pressure", "Free", "parabolic_inflow"]
