"""Shared fixtures.

Tests marked ``mpi`` are run twice by ``scripts/test.sh``: serially and under
``mpiexec -n 2``. They take the ``comm`` fixture (COMM_WORLD) and compare against a
computation on ``MPI.COMM_SELF`` (the serial reference), so the 2-rank run checks
parallel == serial inside one test.
"""

import fsi_cutfem  # noqa: F401  (orders MPI before dolfinx)
import pytest
from mpi4py import MPI


@pytest.fixture
def comm() -> MPI.Comm:
    return MPI.COMM_WORLD


@pytest.fixture
def tmp_path_shared(tmp_path_factory):
    """A temporary folder with the same path on every rank (rank 0 creates it)."""
    c = MPI.COMM_WORLD
    path = tmp_path_factory.mktemp("shared") if c.rank == 0 else None
    return c.bcast(path, root=0)
