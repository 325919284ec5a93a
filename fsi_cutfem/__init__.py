"""fsi-cutfem: fluid-structure interaction of artificial cilia on fixed cut-cell meshes.

The fluid lives on a fixed Eulerian dolfinx mesh whose cells cut by the solid are integrated
over their fluid part only (XFEM, runtime sub-triangle quadrature); each solid lives on its
own Lagrangian gmsh mesh. See ``README.md`` and ``DESIGN.md`` (shared) for the architecture.

Importing this package imports ``dolfinx_solver`` first, which orders ``mpi4py.MPI`` ahead
of the compiled dolfinx/petsc4py bindings; user code never has to.
"""

import dolfinx_solver as _dolfinx_solver  # noqa: F401  (must precede dolfinx/petsc4py)

__version__ = "0.1.0"
__all__ = ["__version__"]
