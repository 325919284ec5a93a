"""Solid: incompressible hyperelastic cilium on its own gmsh mesh (dolfinx side)."""

from fsi_cutfem.solid.problem import (NewtonReport, SolidNewtonError, SolidProblem,
                                      density_from_elasticity_number)

__all__ = ["NewtonReport", "SolidNewtonError", "SolidProblem", "density_from_elasticity_number"]
