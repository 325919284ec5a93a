"""Solvers that drive whole FSI problems (currently the MBFM body-fitted ALE reference solver)."""

from fsi_cutfem.solvers.mbfm import (Free, MBFMNewtonError, MBFMSolver, MBFMStepReport,
                                     MeshInversionError, NoSlip, Pressure, Traction, Velocity,
                                     parabolic_inflow, thesis_mesh)

__all__ = ["MBFMSolver", "MBFMStepReport", "MBFMNewtonError", "MeshInversionError",
           "thesis_mesh", "NoSlip", "Velocity", "Traction", "Pressure", "Free",
           "parabolic_inflow"]
