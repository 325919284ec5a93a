"""Interface coupling: weak Dirichlet conditions on cut interfaces, fluid-solid transfer."""
