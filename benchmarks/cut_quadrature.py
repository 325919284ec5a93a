"""Cost and accuracy of cutting and runtime sub-triangle quadrature (issue: cut cells).

For background meshes of n x n squares (x2 triangles) on the unit box, cut by a cilium
(L = 0.5, T_c = 0.02, semicircular P2 tip, clamped to the floor at x = 0.5) and by a disk
(R = 0.25 at the centre), it times

* cutting (candidate pairs, clipping, chain closing, classification of all cells),
* rule construction (curved sub-triangle and interface rules, padding) plus the update of the
  compiled runtime form (re-tabulating its tables at the new points),
* assembly of a P2/P1 Stokes-type bilinear form over the cut cells with the runtime kernels,
* standard dolfinx assembly of the same form on the whole uncut mesh (the reference cost),

and computes the accuracy checks with the code the tests use (fsi_cutfem.cut.checks).

Usage:
    .venv/bin/python benchmarks/cut_quadrature.py [--quick] [--json PATH]

JSON keys:
    ``cases``: list of {``shape``, ``n``, ``cells``, ``cut_cells``, ``max_points``,
    ``t_setup_s`` (once per mesh), ``t_cut_s``, ``t_rules_s`` (rules + form update),
    ``t_assemble_runtime_s``, ``t_assemble_standard_s``, ``overhead`` (cut + rules + runtime
    assembly over standard assembly)};
    ``checks``: {``uncut_max_abs_diff``, ``polygon_area_rel_err`` (max relative error of the
    fluid moments x^a y^b, a+b <= 4, rotated square and L-shape), ``p2_area_rel_err`` (same for
    the P2 cilium), ``perimeter_rel_err``, ``divergence_theorem_err``,
    ``mpi2_vs_serial_diff``};
    ``growth_exponent``: fitted exponent of (cut + rules + runtime assembly) time vs n.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import basix
import basix.ufl
import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.fem.petsc
from fsi_cutfem.assembly.integration import CUT_ID, CutIntegration
from fsi_cutfem.cut import Cutter, SolidBoundary
from fsi_cutfem.cut.checks import (fluid_integral, fluid_moments, interface_integral,
                                   perimeter, solid_moments)
from fsi_cutfem.geometry import box_mesh, rounded_cilium
from fsi_cutfem.io import write_json
from fsi_cutfem.quadrature import CutForm, standard_rule

POWERS = [(a, b) for a in range(5) for b in range(5 - a)]
ROOT = Path(__file__).resolve().parents[1]


def stokes_form(W, measure):
    u, p = ufl.TrialFunctions(W)
    v, q = ufl.TestFunctions(W)
    D = lambda w: ufl.sym(ufl.grad(w))  # noqa: E731
    return (2.0 * ufl.inner(D(u), D(v)) - p * ufl.div(v) - q * ufl.div(u)) * measure


def taylor_hood(msh):
    el = basix.ufl.mixed_element([basix.ufl.element("Lagrange", "triangle", 2, shape=(2,)),
                                  basix.ufl.element("Lagrange", "triangle", 1)])
    return fem.functionspace(msh, el)


def cilium_boundary(comm=MPI.COMM_SELF):
    sm = rounded_cilium(0.5, 0.02, base=(0.5, 0.0), h=0.02 / 4, comm=comm)
    return SolidBoundary.from_solid_mesh(sm)


def best_of(fn, k=3):
    ts = []
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def run_case(shape, b, n, comm):
    msh, _ = box_mesh((0, 0), (1, 1), (n, n), comm=comm)
    t0 = time.perf_counter()
    ci = CutIntegration(msh, b, degree=4)
    t_setup = time.perf_counter() - t0 - ci.timings["cut"]
    W = taylor_hood(msh)
    a_cut = ci.form(stokes_form(W, ufl.Measure("dx", domain=msh, subdomain_id=CUT_ID)))
    # re-cut (same position, timing the hot path of a Newton iteration)
    t_recut = []
    for _ in range(3):
        ci.recut(b)
        t_recut.append(dict(ci.timings))
    best = min(t_recut, key=lambda d: d["cut"] + d["update_forms"])
    tc = best
    t_cut = tc["pairs"] + tc["clip"] + tc["close"] + tc["classify"]
    t_rules = tc["rules"] + tc["pad"] + tc["update_forms"]
    t_rt = best_of(lambda: a_cut.assemble_matrix().destroy())
    a_std = fem.form(stokes_form(W, ufl.dx(domain=msh, metadata={"quadrature_degree": 4})))
    t_std = best_of(lambda: dolfinx.fem.petsc.assemble_matrix(a_std).destroy())
    t_rt, t_std, t_cut, t_rules = (comm.allreduce(v, MPI.MAX) for v in (t_rt, t_std, t_cut, t_rules))
    ncut = comm.allreduce(ci.cut_cells.size, MPI.SUM)
    return dict(shape=shape, n=n, cells=msh.topology.index_map(2).size_global, cut_cells=ncut,
                max_points=int(ci.cut.volume.num_points), t_setup_s=t_setup, t_cut_s=t_cut,
                t_rules_s=t_rules, t_assemble_runtime_s=t_rt, t_assemble_standard_s=t_std,
                overhead=(t_cut + t_rules + t_rt) / t_std)


def accuracy_checks(comm, b_cil):
    out = {}
    # runtime == standard on uncut cells (max abs entry of the difference)
    msh, _ = box_mesh((0, 0), (1, 1), (8, 8), comm=comm)
    W = taylor_hood(msh)
    cells = np.arange(msh.topology.index_map(2).size_local, dtype=np.int32)
    dxr = ufl.Measure("dx", domain=msh, subdomain_id=7)
    cf = CutForm(stokes_form(W, dxr), {7: standard_rule(basix.CellType.triangle, cells, 4)})
    A = cf.assemble_matrix()
    B = dolfinx.fem.petsc.assemble_matrix(
        fem.form(stokes_form(W, ufl.dx(domain=msh, metadata={"quadrature_degree": 4}))))
    B.assemble()
    A.axpy(-1.0, B)
    out["uncut_max_abs_diff"] = comm.allreduce(_local_max_abs(A), MPI.MAX)
    # polygons
    msh, _ = box_mesh((0, 0), (1, 1), (64, 64), comm=comm)
    ct = Cutter(msh)
    errs = []
    for v in (np.array([[0.5, 0.2], [0.8, 0.5], [0.5, 0.8], [0.2, 0.5]]) + 0.0123,
              np.array([[0.2, 0.2], [0.7, 0.2], [0.7, 0.4], [0.4, 0.4], [0.4, 0.7],
                        [0.2, 0.7]]) + 1e-3):
        b = SolidBoundary.polygon(v)
        cm = ct.cut(b)
        ex = _box_moments() - solid_moments(b, POWERS)
        errs.append(np.max(np.abs(fluid_moments(msh, cm, POWERS) - ex) / np.abs(ex)))
    out["polygon_area_rel_err"] = float(max(errs))
    # P2 cilium, lifted off the floor and tilted so the whole closed curve is inside
    b = b_cil.transformed(17.0, (0.01, 0.053), about=(0.5, 0.0))
    cm = ct.cut(b)
    ex = _box_moments() - solid_moments(b, POWERS)
    out["p2_area_rel_err"] = float(np.max(np.abs(fluid_moments(msh, cm, POWERS) - ex) / np.abs(ex)))
    per = interface_integral(msh, cm, lambda x, n: np.ones(x.shape[:-1]))
    out["perimeter_rel_err"] = abs(per - perimeter(b)) / perimeter(b)
    # divergence theorem on the disk (F polynomial, degree 3)
    bd = SolidBoundary.circle((0.5, 0.5), 0.25)
    cm = ct.cut(bd)
    F = lambda x: np.stack([x[..., 0] ** 2 * x[..., 1] + x[..., 1] ** 3,  # noqa: E731
                            x[..., 0] * x[..., 1] ** 2 - x[..., 0] ** 3 * x[..., 1]], -1)
    divF = lambda x: 4 * x[..., 0] * x[..., 1] - x[..., 0] ** 3  # noqa: E731
    box_flux = (0.5 + 0.25) - 0.25 + (0.5 - 0.25)
    wet = interface_integral(msh, cm, lambda x, n: np.sum(F(x) * n, axis=-1))
    out["divergence_theorem_err"] = abs(fluid_integral(msh, cm, divF) - (box_flux + wet))
    return out


def _local_max_abs(A):
    r0, r1 = A.getOwnershipRange()
    m = 0.0
    for i in range(r0, r1):
        _, vals = A.getRow(i)
        if vals.size:
            m = max(m, float(np.abs(vals).max()))
    return m


def _box_moments():
    return np.array([1.0 / ((a + 1) * (b + 1)) for a, b in POWERS])


def mpi_values(comm, b_cil):
    """Numbers compared between 1 and 2 ranks: fluid moments and interface integrals."""
    msh, _ = box_mesh((0, 0), (1, 1), (48, 48), comm=comm)
    ct = Cutter(msh)
    vals = []
    for b in (b_cil, SolidBoundary.circle((0.5, 0.5), 0.25)):
        cm = ct.cut(b)
        vals += list(fluid_moments(msh, cm, POWERS))
        vals.append(interface_integral(msh, cm, lambda x, n: x[..., 0] * n[..., 1]))
    return vals


def main(argv=None):
    ap = argparse.ArgumentParser(description="cut-cell quadrature cost and accuracy")
    ap.add_argument("--quick", action="store_true", help="n = 64, 128 only")
    ap.add_argument("--json", default="results/cut_quadrature.json")
    ap.add_argument("--mpi-values", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    b_cil = cilium_boundary()
    if a.mpi_values:
        v = mpi_values(comm, b_cil)
        if comm.rank == 0:
            print(json.dumps(v))
        return
    ns = [64, 128] if a.quick else [64, 128, 256, 512]
    cases = []
    for n in ns:
        for shape, b in (("cilium", b_cil), ("disk", SolidBoundary.circle((0.5, 0.5), 0.25))):
            c = run_case(shape, b, n, comm)
            cases.append(c)
            if comm.rank == 0:
                print(f"{shape:7s} n={n:4d} cut cells {c['cut_cells']:5d} N={c['max_points']:3d} "
                      f"cut {c['t_cut_s']:.4f}s rules {c['t_rules_s']:.4f}s runtime asm "
                      f"{c['t_assemble_runtime_s']:.4f}s | standard asm "
                      f"{c['t_assemble_standard_s']:.4f}s -> overhead {100 * c['overhead']:.1f}%",
                      flush=True)
    checks = accuracy_checks(comm, b_cil)
    serial = mpi_values(MPI.COMM_SELF, b_cil)
    if comm.size == 1:
        # a fresh MPI job: drop this (singleton) process's MPI/PMI variables
        env = {k: v for k, v in os.environ.items()
               if not any(s in k.upper() for s in ("PMI", "MPI", "HYDRA"))}
        r = subprocess.run([str(ROOT / ".venv/bin/mpiexec"), "-n", "2", sys.executable,
                            __file__, "--mpi-values"], capture_output=True, text=True,
                           check=True, env=env, timeout=1200)
        par = json.loads(r.stdout.strip().splitlines()[-1])
    else:
        par = mpi_values(comm, b_cil)
    checks["mpi2_vs_serial_diff"] = float(np.max(np.abs(np.array(par) - np.array(serial))))
    growth = {}
    for shape in ("cilium", "disk"):
        cs = [c for c in cases if c["shape"] == shape]
        if len(cs) >= 2:
            t = [c["t_cut_s"] + c["t_rules_s"] + c["t_assemble_runtime_s"] for c in cs]
            growth[shape] = float(np.polyfit(np.log([c["n"] for c in cs]), np.log(t), 1)[0])
    data = dict(cases=cases, checks=checks, growth_exponent=growth)
    write_json(a.json, data, comm)
    if comm.rank == 0:
        print(json.dumps(checks, indent=1))
        print("growth exponents (time ~ n^e):", growth)
        print(f"wrote {a.json}")
    return data


if __name__ == "__main__":
    main()
