"""Geometry cutting: solid boundary curves, cell classification, runtime quadrature rules."""

from fsi_cutfem.cut.boundary import ARC, P2, SolidBoundary
from fsi_cutfem.cut.cutter import (CUT, FLUID, SOLID, CellRule, CutConsistencyError, Cutter,
                                   CutMesh, DegenerateCutError, InterfaceRule, cut_mesh)

__all__ = ["ARC", "P2", "SolidBoundary", "CUT", "FLUID", "SOLID", "CellRule", "Cutter", "CutMesh",
           "CutConsistencyError", "DegenerateCutError", "InterfaceRule", "cut_mesh"]
