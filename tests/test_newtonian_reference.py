"""Newtonian results do not move (issue 19): the fluid-model layer reproduces the stored states
of the commit before it, tests/data/newtonian_reference.npz (written by
benchmarks/newtonian_reference.py, which names the runs and the commit).

Tolerance 1e-12 relative: the Newtonian path assembles the same forms and cell matrices as
before, but some products are now formed in a different order (the GW viscosity inside the
cell sums, the model's stress expression), which changes round-off (~1e-16 per operation);
the Newton iterations are the same, so the solid states and the beam's fields agree to
~1e-13. The default scene's fluid velocity, pressure and section fluxes are compared at
their round-off floor instead (see the test: 1e-12 is below it for Q).
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.io import read_timeseries

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "tests" / "data" / "newtonian_reference.npz"


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def ref():
    return np.load(REF)


def test_default_scene_first_30_steps(ref):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from _default_scene import default_scene_after
    sim, out, _ = default_scene_after(30, MPI.COMM_SELF, "newtonian_test_")
    ts = read_timeseries(out / "timeseries.csv")  # (skips the run-id line before the header)
    assert list(ts["newton"]) == list(ref["default_newton"])
    assert _rel(ts["t"], ref["default_t"]) < 1e-12
    assert _rel(np.stack([ts["tip_x"], ts["tip_y"]], axis=1), ref["default_tip"]) < 1e-12
    assert _rel(sim.fsi.solid.w.x.array, ref["default_solid"]) < 1e-12
    # The fluid quantities sit at the round-off floor of the same code, not at 1e-12: the
    # spread of the default scene between 1 and 2 ranks (a pure round-off perturbation) is
    # 3.7e-11 on Q_right and 3.6e-13 on the tip (results/default_scene_serial_vs_2rank.json).
    # Measured against the reference: Q 1.7e-11 (step 17), u 1.0e-12, p 5.5e-12, tip 3.3e-13,
    # solid 8.8e-13. A change of the discretisation moves them by orders of magnitude more.
    assert _rel(np.stack([ts["Q_left"], ts["Q_right"]], axis=1), ref["default_Q"]) < 5e-11
    u = np.linalg.norm(sim.fsi.fluid.w.sub(0).collapse().x.array)
    assert _rel(u, ref["default_u_norm"]) < 1e-11
    p = np.linalg.norm(sim.fsi.fluid.w.sub(1).collapse().x.array)
    assert _rel(p, ref["default_p_norm"]) < 1e-11


def test_beam_n51(ref):
    spec = importlib.util.spec_from_file_location("bpd", ROOT / "demos" / "beam_pressure_drop.py")
    bpd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bpd)
    r = bpd.run_xfem(51, nsteps=3, graded=False)
    assert list(r["iterations"]) == list(ref["beam_newton"])
    assert _rel(r["tip"], ref["beam_tip"]) < 1e-12
    for k in ("s", "ux", "p", "tau_xy"):
        assert _rel(r["fields"][k], ref[f"beam_{k}"]) < 1e-12, k
