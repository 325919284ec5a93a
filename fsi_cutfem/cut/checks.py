"""Independent accuracy checks of cut rules (used by the tests and benchmarks/cut_quadrature.py).

* :func:`solid_moments` integrates x^a y^b over the region bounded by the solid curves with
  Green's theorem on the curves themselves (high-order Gauss on each segment) - it does not
  use the cutter.
* :func:`fluid_moments` integrates x^a y^b over the fluid domain from the cutter's output:
  a standard degree-10 triangle rule on FLUID cells plus the runtime rule on CUT cells.
* :func:`interface_integral` integrates a vector field F . n_f over Gamma_fs with the
  interface rule; with :func:`fluid_divergence` it checks the divergence theorem.
All sums are over owned cells and all-reduced over the mesh communicator.
"""

from __future__ import annotations

import basix
import numpy as np
from mpi4py import MPI

from fsi_cutfem.cut.boundary import SolidBoundary
from fsi_cutfem.cut.cutter import FLUID, CutMesh

__all__ = ["solid_moments", "fluid_moments", "interface_integral", "fluid_integral",
           "to_physical", "perimeter"]


def _gl(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1), 0.5 * w


def solid_moments(b: SolidBoundary, powers: list[tuple[int, int]], n: int = 40) -> np.ndarray:
    """Integral of x^a y^b over the solid region, by Green: oint x^(a+1) y^b / (a+1) dy."""
    t, w = _gl(n)
    seg = np.repeat(np.arange(b.num_segments)[:, None], n, axis=1)
    tt = np.broadcast_to(t, seg.shape)
    x = b.eval(seg, tt)
    dx = b.deriv(seg, tt)
    out = []
    for a, c in powers:
        f = x[..., 0] ** (a + 1) * x[..., 1] ** c / (a + 1) * dx[..., 1]
        out.append(np.sum(f * w))
    return np.array(out)


def perimeter(b: SolidBoundary, wet_only: bool = True, n: int = 40) -> float:
    """Length of the (wet) solid boundary by Gauss quadrature on the curves."""
    t, w = _gl(n)
    segs = np.flatnonzero(b.wet) if wet_only else np.arange(b.num_segments)
    seg = np.repeat(segs[:, None], n, axis=1)
    d = b.deriv(seg, np.broadcast_to(t, seg.shape))
    return float(np.sum(np.linalg.norm(d, axis=-1) * w))


def _cells_xyz(msh):
    return msh.geometry.x[msh.geometry.dofmaps[0]][:, :, :2]


def to_physical(msh, cells: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Map reference points ref[nc, N, 2] of cells to physical coordinates."""
    V = _cells_xyz(msh)[cells]
    return V[:, None, 0] + ref[..., 0:1] * (V[:, None, 1] - V[:, None, 0]) + \
        ref[..., 1:2] * (V[:, None, 2] - V[:, None, 0])


def fluid_integral(msh, cm: CutMesh, f, degree: int = 10) -> float:
    """Integral over the fluid domain of f(x[..., 2]) -> values (owned cells, all-reduced)."""
    nown = msh.topology.index_map(2).size_local
    V = _cells_xyz(msh)
    fl = np.flatnonzero(cm.cell_class[:nown] == FLUID)
    qp, qw = basix.make_quadrature(basix.CellType.triangle, degree)
    Vf = V[fl]
    x = Vf[:, None, 0] + qp[None, :, 0:1] * (Vf[:, None, 1] - Vf[:, None, 0]) + \
        qp[None, :, 1:2] * (Vf[:, None, 2] - Vf[:, None, 0])
    det = np.abs((Vf[:, 1, 0] - Vf[:, 0, 0]) * (Vf[:, 2, 1] - Vf[:, 0, 1])
                 - (Vf[:, 1, 1] - Vf[:, 0, 1]) * (Vf[:, 2, 0] - Vf[:, 0, 0]))
    total = np.sum(f(x) * qw[None, :] * det[:, None])
    r = cm.volume
    if r.cells.size:
        xc = to_physical(msh, r.cells, r.points)
        Vc = V[r.cells]
        detc = np.abs((Vc[:, 1, 0] - Vc[:, 0, 0]) * (Vc[:, 2, 1] - Vc[:, 0, 1])
                      - (Vc[:, 1, 1] - Vc[:, 0, 1]) * (Vc[:, 2, 0] - Vc[:, 0, 0]))
        total += np.sum(f(xc) * r.weights * detc[:, None])
    return msh.comm.allreduce(float(total), MPI.SUM)


def fluid_moments(msh, cm: CutMesh, powers: list[tuple[int, int]]) -> np.ndarray:
    """Integrals of x^a y^b over the fluid domain."""
    return np.array([fluid_integral(msh, cm, lambda x, a=a, c=c: x[..., 0] ** a * x[..., 1] ** c)
                     for a, c in powers])


def interface_integral(msh, cm: CutMesh, f) -> float:
    """Integral over Gamma_fs of f(x, n) (n out of the fluid) with the interface rule."""
    r = cm.interface
    if r.cells.size == 0:
        return msh.comm.allreduce(0.0, MPI.SUM)
    V = _cells_xyz(msh)[r.cells]
    det = np.abs((V[:, 1, 0] - V[:, 0, 0]) * (V[:, 2, 1] - V[:, 0, 1])
                 - (V[:, 1, 1] - V[:, 0, 1]) * (V[:, 2, 0] - V[:, 0, 0]))
    x = to_physical(msh, r.cells, r.points)
    val = np.sum(f(x, r.normal) * r.weights * det[:, None])
    return msh.comm.allreduce(float(val), MPI.SUM)
