"""Kinematics of mixing: tracer particles, material lines and mixing measures.

Pure numpy on a velocity given as a callable ``velocity(x (N, 2), t) -> (N, 2)`` (e.g. the
FSI solver's time-interpolated field), so everything is testable without a solver.

* :mod:`fsi_cutfem.tracking.particles`: :func:`advect` (RK4 / adaptive Dormand-Prince 5(4),
  vectorised over all points) and :class:`ParticleSet` (box and solid violation checks with
  remedies, replicated on all MPI ranks); thesis sections 2.5 and 3.4.
* :mod:`fsi_cutfem.tracking.lines`: :class:`MaterialLine` with adaptive point insertion, the
  length stretch lambda = l / l_0 and its exponential growth rate; thesis sections 2.5, 5.2.
* :mod:`fsi_cutfem.tracking.mixing`: intensity of segregation (eq. 2.37), Shannon mixing
  entropy (eq. 2.38) and its normalised increase kappa_S (eq. 2.39).
"""

from fsi_cutfem.tracking.lines import (ExponentialFit, MaterialLine, catmull_rom_midpoints, circle,
                                       fit_exponential_rate, thesis_blob)
from fsi_cutfem.tracking.mixing import (bin_counts, entropy_rate, intensity_of_segregation,
                                        max_mixing_entropy, mixing_entropy,
                                        random_mixing_statistics)
from fsi_cutfem.tracking.particles import ParticleSet, advect

__all__ = [
    "advect",
    "ParticleSet",
    "MaterialLine",
    "circle",
    "thesis_blob",
    "catmull_rom_midpoints",
    "fit_exponential_rate",
    "ExponentialFit",
    "bin_counts",
    "intensity_of_segregation",
    "mixing_entropy",
    "max_mixing_entropy",
    "entropy_rate",
    "random_mixing_statistics",
]
