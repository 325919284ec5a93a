"""Shared by the benchmarks: the default cilium scene run for some steps in a temporary folder.

The benchmarks are run as scripts (``python benchmarks/NAME.py``), so this module is imported
from the script's own folder.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)

from fsi_cutfem.scenes import load_scene
from fsi_cutfem.scenes.runner import Simulation

ROOT = Path(__file__).resolve().parents[1]


def default_scene_after(steps: int, comm, prefix: str, configure=None):
    """Run ``scenes/default.toml`` (no plots) for ``steps`` steps on ``comm`` in a fresh
    temporary folder; ``configure(sim)`` may change the built simulation first.

    Returns ``(sim, out, summary)``: the simulation at the state after the last step, the
    run folder and the run's summary (status "interrupted": it stops with a checkpoint).
    """
    sc = load_scene(ROOT / "scenes" / "default.toml", ["output.plots=false"])
    tmp = tempfile.mkdtemp(prefix=prefix) if comm.rank == 0 else None
    out = Path(comm.bcast(tmp, root=0)) / "run"
    sim = Simulation(sc, out=out, comm=comm, stop_after=steps, progress=False)
    if configure is not None:
        configure(sim)
    return sim, out, sim.run()
