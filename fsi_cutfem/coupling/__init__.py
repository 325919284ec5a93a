"""Whole-problem coupling of the cut fluid with the Lagrangian solid (monolithic FSI)."""
