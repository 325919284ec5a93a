"""Fluid solvers on the cut background mesh, and the fluid model on the dolfinx side."""

from fsi_cutfem.fluid.boundary import FluidBoundaryConditions
from fsi_cutfem.fluid.models import as_model, model_constants
from fsi_cutfem.fluid.stokes import (METHODS, CutStokes, FluidNewtonError, StokesResult,
                                     solve_direct, taylor_hood_space)

__all__ = ["METHODS", "CutStokes", "FluidNewtonError", "StokesResult", "solve_direct",
           "taylor_hood_space", "as_model", "model_constants", "FluidBoundaryConditions"]
