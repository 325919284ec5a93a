"""Independent checks of cut rules: on every cut (verify_cut), in the tests and the benchmarks.

* :func:`solid_moments` integrates x^a y^b over the region bounded by the solid curves with
  Green's theorem on the curves themselves (high-order Gauss on each segment) - it does not
  use the cutter.
* :func:`fluid_moments` integrates x^a y^b over the fluid domain from the cutter's output:
  a standard degree-10 triangle rule on FLUID cells plus the runtime rule on CUT cells.
* :func:`interface_integral` integrates a vector field F . n_f over Gamma_fs with the
  interface rule; with :func:`fluid_divergence` it checks the divergence theorem.
* :func:`solid_in_box` gives the exact area of the solid inside a rectangular fluid box and
  the length and normal integral of the wet boundary there, from the curves alone; the
  :class:`~fsi_cutfem.cut.Cutter` compares every cut with it (:func:`verify_cut`).
All sums are over owned cells and all-reduced over the mesh communicator.
"""

from __future__ import annotations

import basix
import numpy as np
from mpi4py import MPI

from fsi_cutfem.cut.boundary import SolidBoundary
from fsi_cutfem.cut.cutter import FLUID, CutConsistencyError, CutMesh
from fsi_cutfem.cut.cutter import _gauss_legendre as _gl

__all__ = ["solid_moments", "fluid_moments", "interface_integral", "fluid_integral",
           "to_physical", "perimeter", "solid_in_box", "verify_cut", "AREA_TOL", "LENGTH_TOL"]

#: fluid area: |A_f - (|Omega| - |S n Omega|)| <= AREA_TOL |Omega| (the cut is exact to
#: round-off, ~1e-14; one cell taken for solid or fluid by mistake changes A_f by |K|)
AREA_TOL = 1e-9
#: wet length and normal integral: mismatch <= LENGTH_TOL * (length + 1e4 h_min). The
#: interface rule integrates |gamma'| with Gauss-Legendre on each piece (~1e-10 relative for
#: P2 pieces); pieces within 1e-11 edge lengths of a box wall count as lying on it in the
#: cut and within 1e-12 box sizes here, which can differ by sqrt(8 R 1e-11 h) at a tangency.
LENGTH_TOL = 1e-7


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


def solid_in_box(b: SolidBoundary, box: tuple[float, float, float, float],
                 tol: float = 1e-12, n: int = 10) -> dict:
    """Exact area of the solid inside a rectangle and the wet boundary inside it.

    Green's theorem on the boundary of S n Omega, Omega = [x0, x1] x [y0, y1], with the form
    x dy: the solid curves are split at the four box lines; pieces inside the box count, and
    pieces lying on a wall (within ``tol`` times the box size) count when the solid is on the
    box side; horizontal walls add nothing (dy = 0), and the parts of the vertical walls
    inside the solid add x_wall times their signed length. Gauss-Legendre with ``n`` points
    per piece is exact for P2 pieces (x dy is cubic in t) and converges exponentially on arcs.

    The wet boundary inside the box is what the interface rules of a cut must integrate: wet
    pieces inside, plus wet pieces on a wall with the fluid on the box side.

    Args:
        b: the solid boundary.
        box: (x0, y0, x1, y1).
        tol: wall band, relative to the box size.
        n: Gauss points per piece.

    Returns:
        dict with ``area`` (|S n Omega|), ``wet_length`` and ``wet_normal`` (float[2],
        integral of the unit normal pointing into the solid over the wet boundary inside the
        box: exactly the rotated chord of each piece).
    """
    x0, y0, x1, y1 = map(float, box)
    size = max(x1 - x0, y1 - y0)
    ns = b.num_segments
    seg = np.arange(ns)
    out = dict(area=0.0, wet_length=0.0, wet_normal=np.zeros(2))
    if ns == 0:
        return out
    # only segments reaching the box boundary are split at its lines
    eps = tol * size
    lo, hi = b.bbox()
    within = (lo[:, 0] > x0 + eps) & (hi[:, 0] < x1 - eps) & (lo[:, 1] > y0 + eps) & \
        (hi[:, 1] < y1 - eps)
    away = (hi[:, 0] < x0 - eps) | (lo[:, 0] > x1 + eps) | (hi[:, 1] < y0 - eps) | \
        (lo[:, 1] > y1 + eps)
    near = np.flatnonzero(~within & ~away)
    s, t0, t1 = seg[within], np.zeros(int(within.sum())), np.ones(int(within.sum()))
    inside = np.ones(s.size, bool)
    on_wall = np.zeros(s.size, bool)
    wall = np.zeros(s.size, np.int64)
    solid_in = np.zeros(s.size, bool)

    def wall_dist(p):  # signed distance to the four walls / size, (..., 4)
        return np.stack([p[..., 0] - x0, x1 - p[..., 0], p[..., 1] - y0, y1 - p[..., 1]],
                        -1) / size

    if near.size:
        m = near.size
        lines = (((x0, y0), (1.0, 0.0)), ((x1, y0), (1.0, 0.0)), ((x0, y0), (0.0, 1.0)),
                 ((x0, y1), (0.0, 1.0)))
        cols = [np.zeros((m, 1)), np.ones((m, 1))]
        for a, nrm in lines:
            cols.append(b.line_roots(near, np.broadcast_to(a, (m, 2)),
                                     np.broadcast_to(nrm, (m, 2))))
        ts = np.sort(np.concatenate(cols, axis=1), axis=1)
        ta, tb = ts[:, :-1], ts[:, 1:]
        ok = np.isfinite(ta) & np.isfinite(tb) & (tb - ta > 1e-14)
        r, k = np.nonzero(ok)
        sn, ta, tb = near[r], ta[r, k], tb[r, k]
        f = np.array([0.25, 0.5, 0.75])
        pts = b.eval(np.repeat(sn[:, None], 3, axis=1), ta[:, None] + f * (tb - ta)[:, None])
        dist = wall_dist(pts)  # (np, 3, 4)
        depth = dist.min(axis=2).max(axis=1)
        wl = np.argmin(dist[:, 1], axis=1)
        inward = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])[wl]
        tan = b.deriv(sn, 0.5 * (ta + tb))
        s, t0, t1 = np.concatenate([s, sn]), np.concatenate([t0, ta]), np.concatenate([t1, tb])
        ins_n = depth > tol
        inside = np.concatenate([inside, ins_n])
        on_wall = np.concatenate([on_wall, ~ins_n & (depth >= -tol)])
        wall = np.concatenate([wall, wl])
        # the solid (left of the curve) on the box side of the wall
        solid_in = np.concatenate([solid_in, (-tan[:, 1] * inward[:, 0]
                                              + tan[:, 0] * inward[:, 1]) > 0])
    # Gauss points on every piece in the box or on a wall
    keep = np.flatnonzero(inside | on_wall)
    s, t0, t1, inside = s[keep], t0[keep], t1[keep], inside[keep]
    on_wall, wall, solid_in = on_wall[keep], wall[keep], solid_in[keep]
    gt, gw = _gl(n)
    tt = t0[:, None] + (t1 - t0)[:, None] * gt[None, :]
    sr = np.repeat(s[:, None], n, axis=1)
    x, dx = b.eval(sr, tt), b.deriv(sr, tt)
    wq = gw[None, :] * (t1 - t0)[:, None]
    # area: Green with x dy on the solid's boundary pieces in the box ...
    a_sel = inside | (on_wall & solid_in)
    out["area"] = float(np.sum((x[..., 0] * dx[..., 1] * wq)[a_sel]))
    # ... and on the parts of the vertical walls inside the solid
    for c, sign, w_id in ((x0, -1.0, 0), (x1, 1.0, 1)):
        if lo[:, 0].min() > c + eps or hi[:, 0].max() < c - eps:
            continue
        rt = b.line_roots(seg, np.broadcast_to((c, y0), (ns, 2)),
                          np.broadcast_to((1.0, 0.0), (ns, 2)))
        f = np.isfinite(rt)
        ys = b.eval(np.broadcast_to(seg[:, None], rt.shape)[f], rt[f])[:, 1]
        ys = np.unique(np.clip(np.concatenate([ys, [y0, y1]]), y0, y1))
        ya, yb = ys[:-1], ys[1:]
        ym = 0.5 * (ya + yb)
        covered = np.zeros(ym.size, bool)
        for j in np.flatnonzero(on_wall & (wall == w_id)):  # (eps: joints of such pieces)
            yy = b.eval(np.array([s[j], s[j]]), np.array([t0[j], t1[j]]))[:, 1]
            covered |= (ym >= yy.min() - eps) & (ym <= yy.max() + eps)
        cand = ~covered & (yb - ya > 0)
        if cand.any():
            inn = b.contains(np.stack([np.full(int(cand.sum()), c), ym[cand]], 1))
            out["area"] += sign * c * float(np.sum((yb - ya)[cand][inn]))
    # wet boundary the fluid in the box touches
    w_sel = np.flatnonzero(b.wet[s] & (inside | (on_wall & ~solid_in)))
    if w_sel.size:
        speed = np.linalg.norm(dx[w_sel], axis=-1)
        out["wet_length"] = float(np.sum(speed * wq[w_sel]))
        ends = b.eval(np.stack([s[w_sel], s[w_sel]], 1), np.stack([t0[w_sel], t1[w_sel]], 1))
        chord = ends[:, 1] - ends[:, 0]
        out["wet_normal"] = np.array([-chord[:, 1].sum(), chord[:, 0].sum()])
    return out


def verify_cut(cutter, boundary: SolidBoundary, cm: CutMesh) -> dict:
    """Collective consistency checks of one cut against the solid curves (see :class:`Cutter`).

    Compares, summed over the ranks' owned cells: the fluid area with |Omega| - |S n Omega|,
    the length of the interface rules with the wet boundary length inside the box, and the
    integral of their normals with the exact one (zero for a closed wet curve: the interface
    closes). Interface pieces of cells taken as solid because their fluid part is below
    TOL_EMPTY |K| are counted with the rules (their loss is a deliberate, tiny one).

    Args:
        cutter: the :class:`~fsi_cutfem.cut.Cutter` (its domain data).
        boundary: the boundary that was cut.
        cm: the cut, with ``cm.checks["local"]`` from the cutter.

    Returns:
        dict with the measured and expected values, errors and tolerances (also stored as
        ``cm.checks``).

    Raises:
        CutConsistencyError: on every rank when a check fails on the global sums.
    """
    comm = cutter.comm
    loc = cm.checks.pop("local")
    tot = comm.allreduce(loc, op=MPI.SUM)
    res = dict(fluid_area=float(tot[0]), interface_length=float(tot[1] + tot[4]),
               interface_normal=[float(tot[2] + tot[5]), float(tot[3] + tot[6])],
               dropped_interface_length=float(tot[4]), domain_area=cutter.domain_area,
               box=cutter.box)
    problems = []
    if cutter.box is not None:
        ex = solid_in_box(boundary, cutter.box)
        exp_area = cutter.domain_area - ex["area"]
        tol_a = AREA_TOL * cutter.domain_area
        tol_l = LENGTH_TOL * (ex["wet_length"] + 1e4 * cutter.h_min)
        err_a = res["fluid_area"] - exp_area
        err_l = res["interface_length"] - ex["wet_length"]
        err_n = float(np.max(np.abs(np.array(res["interface_normal"]) - ex["wet_normal"])))
        res.update(expected_fluid_area=exp_area, area_error=err_a, area_tol=tol_a,
                   expected_interface_length=ex["wet_length"], length_error=err_l,
                   expected_interface_normal=ex["wet_normal"].tolist(), normal_error=err_n,
                   length_tol=tol_l)
        if not abs(err_a) <= tol_a:
            problems.append(
                f"fluid area {res['fluid_area']:.15g} but |Omega| - |solid in Omega| = "
                f"{exp_area:.15g} (difference {err_a:.3e}, {err_a / cutter.domain_area:.3e} "
                f"of |Omega|, tolerance {AREA_TOL:g} |Omega|)")
        if not abs(err_l) <= tol_l:
            problems.append(
                f"interface length {res['interface_length']:.12g} but the wet boundary inside "
                f"the box is {ex['wet_length']:.12g} long (difference {err_l:.3e}, tolerance "
                f"{tol_l:.3e})")
        if not err_n <= tol_l:
            problems.append(
                f"the interface normals integrate to {np.round(res['interface_normal'], 12)} "
                f"instead of {np.round(ex['wet_normal'], 12)} (0 for a closed wet curve; "
                f"difference {err_n:.3e}, tolerance {tol_l:.3e}): the interface does not close")
    if not np.isfinite(tot).all():
        problems.append("non-finite fluid area or interface weights")
    failed = comm.allreduce(bool(problems), op=MPI.LOR)
    if failed:
        if not problems:
            problems = ["the check failed on another rank"]
        raise CutConsistencyError(
            "the cut is inconsistent with the solid boundary: " + "; ".join(problems) +
            ". Likely causes: solids that overlap or a boundary that crosses itself (two cilia "
            "in contact, a folded cilium, an overshooting Newton iterate: a smaller time step "
            "helps). Otherwise this is a cutter defect for "
            "this placement (moving the solid by 1e-9 of a cell may avoid it): please report "
            "the boundary (SolidBoundary.nodes/arc) and the mesh.")
    return res
