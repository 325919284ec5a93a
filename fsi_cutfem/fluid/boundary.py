"""Outer boundary conditions of the fluid, by name (what a user writes for their own problem).

The outer boundary of the background mesh is split into tagged facets (``box_mesh`` returns
the tags ``LEFT``, ``RIGHT``, ``BOTTOM``, ``TOP`` of :mod:`fsi_cutfem.geometry`). Each tag gets
one condition:

* :meth:`FluidBoundaryConditions.velocity`: u = g strongly (a profile: inflow, a moving wall);
* :meth:`FluidBoundaryConditions.no_slip`: u = 0 strongly (a wall);
* :meth:`FluidBoundaryConditions.pressure`: the traction t = sigma n = -p n (a pressure inlet
  or outlet; a pressure drop p1 - p2 between two of them drives a channel flow);
* a tag without a condition is **stress-free**, t = sigma n = 0 (the natural condition of the
  weak form: an open outflow);
* :meth:`FluidBoundaryConditions.periodic_x`: the fluid is periodic between the ``LEFT`` and
  ``RIGHT`` sides (a channel that repeats; the whole-problem FSI solver
  :class:`~fsi_cutfem.solvers.monolithic.MonolithicFSI` applies it).

The interface with a solid (cut by the mesh) is not an outer boundary: its no-slip condition
is the interface method's (modified Gerstenberger-Wall by default).

Example::

    msh, ft = box_mesh((0, 0), (2, 1), (64, 32))
    bcs = (FluidBoundaryConditions(ft)
           .velocity(LEFT, lambda x: np.stack([4 * x[1] * (1 - x[1]), 0 * x[0]]))
           .no_slip(TOP, BOTTOM))                 # RIGHT: stress-free outflow
    stokes = CutStokes(msh, SolidBoundary.circle((0.6, 0.5), 0.1), 1e-3, bcs=bcs)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["FluidBoundaryConditions"]


def _zero(x):
    return np.zeros((2, x.shape[1]))


class FluidBoundaryConditions:
    """Conditions on the tagged outer facets of the fluid mesh (see the module doc).

    Args:
        facet_tags: the boundary facet tags (a dolfinx ``MeshTags``).
    """

    def __init__(self, facet_tags):
        self.facet_tags = facet_tags
        self._velocity: dict[int, Callable] = {}
        self._pressure: dict[int, float] = {}
        self.periodic = False

    def _claim(self, tag: int):
        tag = int(tag)
        if tag in self._velocity or tag in self._pressure:
            raise ValueError(f"boundary tag {tag} already has a condition")
        # collective: a tag may be absent from one rank's facets; only a tag that occurs on
        # no rank is an error
        from mpi4py import MPI
        comm = self.facet_tags.topology.comm
        if not comm.allreduce(bool(np.any(self.facet_tags.values == tag)), MPI.LOR):
            raise ValueError(f"boundary tag {tag} does not occur in the facet tags")
        return tag

    def velocity(self, tag: int, g: Callable) -> "FluidBoundaryConditions":
        """u = g on ``tag`` (strongly); g maps points x[2, n] to values [2, n] [m/s]."""
        self._velocity[self._claim(tag)] = g
        return self

    def no_slip(self, *tags: int) -> "FluidBoundaryConditions":
        """u = 0 on each of ``tags`` (walls)."""
        for t in tags:
            self._velocity[self._claim(t)] = _zero
        return self

    def pressure(self, tag: int, p: float) -> "FluidBoundaryConditions":
        """The traction t = -p n on ``tag`` [Pa] (n the outward normal)."""
        if not np.isfinite(p):
            raise ValueError(f"pressure on boundary tag {tag} must be finite, got {p}")
        self._pressure[self._claim(tag)] = float(p)
        return self

    def periodic_x(self) -> "FluidBoundaryConditions":
        """Periodic in x between the LEFT and RIGHT sides (whole-problem FSI solver)."""
        from fsi_cutfem.geometry import LEFT, RIGHT
        for t in (LEFT, RIGHT):
            if t in self._velocity or t in self._pressure:
                raise ValueError("a periodic side cannot also carry a velocity or pressure")
        self.periodic = True
        return self

    # --------------------------------------------------------------- the solvers' forms
    @property
    def dirichlet(self):
        """``(facet_tags, {tag: g})`` of the velocity conditions, or None."""
        return (self.facet_tags, dict(self._velocity)) if self._velocity else None

    @property
    def pressure_bcs(self):
        """``(facet_tags, {tag: p})`` of the traction conditions, or None."""
        return (self.facet_tags, dict(self._pressure)) if self._pressure else None

    def describe(self) -> str:
        parts = [f"tag {t}: velocity" for t in self._velocity]
        parts += [f"tag {t}: pressure {p:g} Pa" for t, p in self._pressure.items()]
        parts.append("other tags: stress-free" + (", periodic in x" if self.periodic else ""))
        return "; ".join(parts)
