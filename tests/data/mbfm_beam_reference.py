"""Writes tests/data/mbfm_beam_reference.json: the thesis-4.5.2 beam case of the MBFM solver at
the test resolution, computed by the code *before* the general-geometry MBFM (branch
fluid-models, commit c605289), so tests/test_mbfm.py can check the generalised solver
reproduces it.

    PYTHONPATH=$PWD .venv/bin/python tests/data/mbfm_beam_reference.py
"""

import json
import subprocess
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np
from mpi4py import MPI

from fsi_cutfem.forms.rheology import Carreau
from fsi_cutfem.solvers import MBFMSolver, thesis_mesh

RES, STEPS = 0.35, 4


def case(geo, **kw):
    s = MBFMSolver(geo, **kw)
    tips, its = [], []
    for _ in range(STEPS):
        its.append(s.step().iterations)
        tips.append(s.tip_displacement().tolist())
    f = s.interface_fields()
    return dict(kwargs={k: str(v) for k, v in kw.items()}, tip=tips, iterations=its,
                fluxes=s.fluxes(), dofs=s.num_dofs,
                interface={k: np.asarray(f[k]).tolist() for k in ("s_ref", "ux", "p", "tau_xy")})


def main():
    geo = thesis_mesh(RES, comm=MPI.COMM_SELF)
    out = dict(resolution=RES, steps=STEPS,
               commit=subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True,
                                     text=True).stdout.strip(),
               default=case(geo),
               harmonic=case(geo, pressure_drop=2.0, mesh_stiffening=0.0),
               carreau=case(geo, fluid=Carreau(eta_0=1e-3, eta_inf=2e-4, lam=0.05, n=0.5)))
    Path(__file__).with_suffix(".json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
