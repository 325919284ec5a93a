"""Output: ParaView time series, JSON, CSV time series (crash-safe), PNG plots."""

from fsi_cutfem.io.fields import FieldWriter, write_json, write_polyline_vtp, write_pvd
from fsi_cutfem.io.plots import (plot_field, plot_flow_rate, plot_stretch, plot_sweep, plot_tip_path,
                                 plot_tip_paths)
from fsi_cutfem.io.timeseries import TimeSeriesWriter, read_timeseries

__all__ = ["FieldWriter", "write_json", "write_polyline_vtp", "write_pvd", "TimeSeriesWriter", "read_timeseries",
           "plot_tip_path", "plot_tip_paths", "plot_flow_rate", "plot_field", "plot_sweep", "plot_stretch"]
