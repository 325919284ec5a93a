"""Output for ParaView: time series of dolfinx Functions, plus a JSON run index."""

from fsi_cutfem.io.fields import FieldWriter, write_json

__all__ = ["FieldWriter", "write_json"]
