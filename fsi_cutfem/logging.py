"""Rank-aware logging: only rank 0 logs at INFO unless FSI_CUTFEM_DEBUG is set."""

from __future__ import annotations

import logging
import os

from mpi4py import MPI

__all__ = ["get_logger"]


def get_logger(name: str) -> logging.Logger:
    """Return a logger that is silent on ranks > 0 (unless ``FSI_CUTFEM_DEBUG=1``).

    Records go to one console handler on ``sys.stderr`` (the ``fsi_cutfem`` logger's); while a
    run's progress bar is drawn, :class:`fsi_cutfem.io.progress.RunProgress` routes that
    handler through ``tqdm.write`` so that a record never lands on the bar's line.

    Args:
        name: logger name, usually ``__name__``.
    """
    log = logging.getLogger(name)
    root = logging.getLogger("fsi_cutfem")
    if not root.handlers:
        h = logging.StreamHandler()
        rank = MPI.COMM_WORLD.rank
        h.setFormatter(logging.Formatter(f"[%(levelname)s r{rank}] %(name)s: %(message)s"))
        root.addHandler(h)
        debug = os.environ.get("FSI_CUTFEM_DEBUG", "") not in ("", "0")
        root.setLevel(logging.DEBUG if debug else (logging.INFO if rank == 0 else logging.WARNING))
    return log
