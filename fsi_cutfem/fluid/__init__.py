"""Fluid solvers on the cut background mesh."""

from fsi_cutfem.fluid.stokes import METHODS, CutStokes, StokesResult, solve_direct, taylor_hood_space

__all__ = ["METHODS", "CutStokes", "StokesResult", "solve_direct", "taylor_hood_space"]
