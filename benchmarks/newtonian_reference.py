"""Reference states of two Newtonian FSI runs, for the "Newtonian results do not move" test.

Written on main before the fluid-model layer was merged (commit 6f8c70c: with the cut
and run-folder fixes of issue 25, without issue 19's fluid models) and stored in
``tests/data/newtonian_reference.npz``; ``tests/test_newtonian_reference.py`` recomputes both runs
with today's code and requires agreement to 1e-12 relative (the fluid quantities to their
round-off floor: see the test).

* ``default``: ``scenes/default.toml`` for its first 30 steps (serial): per step t, the tip
  position and the section fluxes Q_left/Q_right; the final solid state vector and the norms
  of the final fluid velocity and pressure arrays.
* ``beam``: the pressure-drop beam of ``demos/beam_pressure_drop.py`` at N = 51 (uniform
  mesh), its first 3 steps: the tip displacement, the Newton iterations and u_x, p, tau_xy at
  the interface points. (At N = 51, h = 1.0 T_c, coarser than the T_c / 1.5 the cilium scenes
  require: on the commit of the reference, both the uniform and the graded N = 51 runs stop
  at step 4 with 5-6 cells holding fluid on both sides of the beam.)

Usage:
    .venv/bin/python benchmarks/newtonian_reference.py [--out tests/data/newtonian_reference.npz]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def default_scene(steps: int = 30) -> dict:
    from _default_scene import default_scene_after
    sim, out, _ = default_scene_after(steps, MPI.COMM_SELF, "newtonian_ref_")
    from fsi_cutfem.io import read_timeseries
    ts = read_timeseries(out / "timeseries.csv")  # (skips the run-id line before the header)
    fsi = sim.fsi
    W = fsi.fluid.W
    u = fsi.fluid.w.sub(0).collapse().x.array
    p = fsi.fluid.w.sub(1).collapse().x.array
    return {"default_t": ts["t"],
            "default_tip": np.stack([ts["tip_x"], ts["tip_y"]], axis=1),
            "default_Q": np.stack([ts["Q_left"], ts["Q_right"]], axis=1),
            "default_newton": ts["newton"],
            "default_solid": fsi.solid.w.x.array.copy(),
            "default_u_norm": np.linalg.norm(u), "default_p_norm": np.linalg.norm(p),
            "default_fluid_dofs": W.dofmap.index_map.size_global}


def beam(N: int = 51) -> dict:
    spec = importlib.util.spec_from_file_location("bpd", ROOT / "demos" / "beam_pressure_drop.py")
    bpd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bpd)
    r = bpd.run_xfem(N, nsteps=3, graded=False)
    f = r["fields"]
    return {"beam_tip": np.array(r["tip"]), "beam_newton": np.array(r["iterations"]),
            **{f"beam_{k}": np.asarray(f[k]) for k in ("s", "ux", "p", "tau_xy")}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "tests" / "data" / "newtonian_reference.npz"))
    a = ap.parse_args(argv)
    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("run serially")
    data = {**default_scene(), **beam()}
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    np.savez_compressed(a.out, commit=np.array(commit), **data)
    print(f"wrote {a.out} (commit {commit})")


if __name__ == "__main__":
    main()
