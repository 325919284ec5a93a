"""Metrics of a cilium simulation.

* :mod:`fsi_cutfem.metrics.flow`: flow rate through vertical sections and point sampling of
  a dolfinx velocity (thesis section 2.5; collective over the mesh communicator).
* :mod:`fsi_cutfem.metrics.cycles`: pure-numpy post-processing of the recorded time series
  (flow per cycle, mean flow rate, efficiency, tip-path periodicity and swept area; thesis
  sections 2.5, 5.1.2 and 7.1).
"""

from fsi_cutfem.metrics.cycles import (
    cycle_boundaries,
    cycle_summary,
    displaced_flow_per_cycle,
    efficiency,
    enclosed_area,
    flow_per_cycle,
    integrate,
    mean_flow_rate,
    periodicity,
    resample_cycle,
    shoelace_area,
    swept_area,
)
from fsi_cutfem.metrics.flow import SectionFlux, flow_rate_vertical, sample_velocity

__all__ = [
    "sample_velocity",
    "flow_rate_vertical",
    "SectionFlux",
    "cycle_boundaries",
    "integrate",
    "flow_per_cycle",
    "mean_flow_rate",
    "displaced_flow_per_cycle",
    "efficiency",
    "resample_cycle",
    "periodicity",
    "shoelace_area",
    "enclosed_area",
    "swept_area",
    "cycle_summary",
]
