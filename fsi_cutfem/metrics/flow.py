"""Flow metrics (thesis section 2.5): flow rate through vertical sections, point sampling.

All functions are collective over the mesh communicator and return the same value on every
rank. Point evaluation uses only owned cells, so each point is counted once.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.geometry as dg

__all__ = ["sample_velocity", "flow_rate_vertical"]


def sample_velocity(u: fem.Function, pts: np.ndarray) -> np.ndarray:
    """u at points pts[m, 2] (NaN where no owned cell of any rank contains the point)."""
    msh = u.function_space.mesh
    nown = msh.topology.index_map(2).size_local
    tree = dg.bb_tree(msh, 2, entities=np.arange(nown, dtype=np.int32))
    x = np.zeros((pts.shape[0], 3))
    x[:, :2] = pts
    coll = dg.compute_colliding_cells(msh, dg.compute_collisions_points(tree, x), x)
    vals = np.zeros((pts.shape[0], 2))
    found = np.zeros(pts.shape[0])
    idx = [i for i in range(pts.shape[0]) if len(coll.links(i))]
    if idx:
        cells = np.array([coll.links(i)[0] for i in idx], np.int32)
        vals[idx] = u.eval(x[idx], cells)
        found[idx] = 1.0
    vals = msh.comm.allreduce(vals, MPI.SUM)
    found = msh.comm.allreduce(found, MPI.SUM)
    out = np.full_like(vals, np.nan)
    ok = found > 0
    out[ok] = vals[ok] / found[ok, None]
    return out


def flow_rate_vertical(u: fem.Function, x0: float) -> float:
    """Volume flux int u_x(x0, y) dy [m^2/s] through the whole vertical line x = x0.

    Each owned cell crossed by the line contributes the integral over its chord with a
    3-point Gauss rule, exact for the P2 velocity (quadratic along the chord); the sum over
    ranks is exact up to round-off. The line must not cross the solid and must not run
    along mesh edges.
    """
    msh = u.function_space.mesh
    nown = msh.topology.index_map(2).size_local
    X = msh.geometry.x[msh.geometry.dofmaps[0]][:nown, :, :2]
    h = float(np.min(np.ptp(X[:, :, 0], axis=1)[np.ptp(X[:, :, 0], axis=1) > 0])) \
        if nown else 1.0
    if np.any(np.abs(X[:, :, 0] - x0) < 1e-10 * h):
        raise ValueError(f"x0 = {x0} passes through mesh vertices; choose a generic abscissa")
    ys = []
    for e in range(3):
        p, q = X[:, e], X[:, (e + 1) % 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (x0 - p[:, 0]) / (q[:, 0] - p[:, 0])
        ok = (s >= 0) & (s <= 1)
        ys.append(np.where(ok, p[:, 1] + s * (q[:, 1] - p[:, 1]), np.nan))
    ys = np.stack(ys, 1)
    hit = np.sum(np.isfinite(ys), axis=1) >= 2
    cells = np.flatnonzero(hit).astype(np.int32)
    ya, yb = np.nanmin(ys[hit], axis=1), np.nanmax(ys[hit], axis=1)
    g, w = np.polynomial.legendre.leggauss(3)
    mid, half = 0.5 * (ya + yb), 0.5 * (yb - ya)
    yq = mid[:, None] + half[:, None] * g[None, :]
    pts = np.zeros((cells.size * 3, 3))
    pts[:, 0] = x0
    pts[:, 1] = yq.ravel()
    vals = u.eval(pts, np.repeat(cells, 3)) if cells.size else np.zeros((0, 2))
    flux = float(np.sum(vals[:, 0].reshape(-1, 3) * w[None, :] * half[:, None]))
    return msh.comm.allreduce(flux, MPI.SUM)
