"""Solvers that drive whole FSI problems (currently the MBFM ALE reference solver)."""

from fsi_cutfem.solvers.mbfm import (MBFMNewtonError, MBFMSolver, MBFMStepReport,
                                     MeshInversionError, thesis_mesh)

__all__ = ["MBFMSolver", "MBFMStepReport", "MBFMNewtonError", "MeshInversionError",
           "thesis_mesh"]
