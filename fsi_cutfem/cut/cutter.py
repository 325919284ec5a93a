"""Cut a fixed triangular fluid mesh by a solid boundary; build runtime quadrature rules.

Thesis section 4.1.1 (figure 4.3) splits each cut fluid element by a Delaunay triangulation of
its nodes and the intersection points and then curves the sub-triangles along the P2 solid
boundary. We build equivalent curved sub-triangles differently, without a triangulation:

1. *Clip.* Every solid boundary segment is split at its crossings with the three edges of each
   nearby cell; the sub-intervals inside the cell are the cell's *curve pieces* (exact: they are
   pieces of the P2 curve, or of the exact circle).
2. *Close.* The pieces form chains that enter and leave the cell through its boundary. Walking
   the cell boundary counter-clockwise from each chain entry to the next exit gives the fluid
   parts of the cell edges (*edge pieces*); the reversed curve pieces plus the edge pieces are
   the positively oriented boundary of the fluid part K_f.
3. *Cone.* With a point O in the cell, K_f is the signed sum of the "curved sub-triangles"
   (O, piece): for a curve piece gamma(t) the map x(s, t) = O + s (gamma(t) - O) has Jacobian
   s det(gamma - O, gamma'); for a straight piece it is an ordinary triangle. A tensor
   Gauss rule (Gauss-Legendre in t, in s with the weight s) integrates polynomials of degree p
   on a P2 piece exactly with (p + 2) x ceil((p + 2) / 2) points; straight pieces use basix's
   degree-p triangle rule. Signed weights make the sum exact for any polynomial integrand
   even when K_f is not star-shaped from O (O is the mean of the piece end points).

Interface rules are Gauss-Legendre rules on the wet curve pieces with ds weights and unit
normals pointing out of the fluid (into the solid). A piece lying on a cell edge (a solid
facet aligned with the mesh) belongs to the cell on its fluid side only.

Near-degenerate placements (the boundary tangent to a mesh line, through or near a vertex,
along an edge, 1e-16 ... 1e-11 h off any of these) are decided by one predicate,
:func:`_assign_pieces`: geometry within TOL_ON (relative to the edge length) of an edge counts
as lying on it, both cells sharing the edge see bitwise opposite distances, and chains
shorter than TOL_TINY h only touch a cell. So every part of the curve belongs to exactly one
cell, a cell's class never contradicts its pieces, and cells the curve only touches take their
class from their neighbours. Every cut is then checked against the curves
(:func:`fsi_cutfem.cut.checks.verify_cut`: fluid area, interface length and normals).

All work is vectorised over (cell, segment) pairs; the only Python loops run over a fixed
handful of edges/roots. Each rank cuts its own local cells (owned and ghost); rules are
returned for owned cut cells. The boundary is replicated and the arithmetic per cell is the
same on every rank, so the rules do not depend on the partition.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import basix
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

import dolfinx.mesh
from fsi_cutfem.cut.boundary import P2, SolidBoundary

__all__ = ["FLUID", "CUT", "SOLID", "CellRule", "InterfaceRule", "CutMesh", "DegenerateCutError",
           "CutConsistencyError", "Cutter", "cut_mesh"]

FLUID, CUT, SOLID = 0, 1, 2

#: band of the cell boundary: a point whose distance from edge k's line is at most TOL_ON
#: times the edge's length lies on edge k; geometry inside the band is treated as lying on
#: the edge (see _assign_pieces). Also the tolerance of crossings at edge ends (barycentric).
TOL_ON = 1e-11
#: a curve piece or chain shorter than TOL_TINY h inside the band only touches the cell
TOL_TINY = 10 * TOL_ON
#: a cell whose fluid part is below this fraction of |K| is solid (slivers of 1e-12 stay cut)
TOL_EMPTY = 1e-14
#: fluid fractions outside [-TOL_FRAC, 1 + TOL_FRAC] contradict the cut pieces (an error)
TOL_FRAC = 1e-9


class DegenerateCutError(RuntimeError):
    """The solid boundary meets a cell in a configuration the cutter cannot resolve."""


class CutConsistencyError(DegenerateCutError):
    """A cut failed its consistency checks (fluid area, interface length or closure).

    Raised collectively by :meth:`Cutter.cut`; the message names the mismatch, its tolerance
    and the likely cause (see :func:`fsi_cutfem.cut.checks.verify_cut`).
    """


@dataclass
class CellRule:
    """Runtime quadrature rule on a set of cells, padded to N points per cell.

    Attributes:
        cells: int32[nc] local cell indices (owned cells).
        points: float[nc, N, 2] reference coordinates in the parent cell.
        weights: float[nc, N] reference-measure weights (physical weight / ``|det J|``); zero
            for padding points.
    """

    cells: np.ndarray
    points: np.ndarray
    weights: np.ndarray

    @property
    def num_points(self) -> int:
        return int(self.points.shape[1])


@dataclass
class InterfaceRule(CellRule):
    """Interface rule: a :class:`CellRule` whose weights integrate over Gamma_fs ∩ K (ds).

    Extra per-point data (padding points have zero weight and zero data):
        x: float[nc, N, 2] physical coordinates.
        normal: float[nc, N, 2] unit normal pointing out of the fluid (into the solid).
        segment: int32[nc, N] boundary segment of each point (-1 for padding).
        t: float[nc, N] segment parameter of each point.
    """

    x: np.ndarray = None
    normal: np.ndarray = None
    segment: np.ndarray = None
    t: np.ndarray = None


@dataclass
class CutMesh:
    """Result of cutting: cell classes and rules.

    Attributes:
        cell_class: int8[num local cells incl. ghosts], FLUID / CUT / SOLID.
        volume: rule for the fluid part of owned cut cells.
        interface: rule on the wet interface pieces of owned cut cells.
        fluid_fraction: float[nc] ``|K_f| / |K|`` for the cells of ``volume``.
        chains: int[nc] number of separate pieces of solid boundary crossing each cell of
            ``volume``; two or more mean fluid on several sides of the solid inside one
            cell (e.g. a cilium thinner than the cell), which one set of dofs per node
            cannot represent.
        components: int[nc] number of connected fluid parts in each cell of ``volume``
            (boundary loops of K_f: arcs of the cell boundary joined by the chains).
        timings: seconds spent in the phases (``pairs``, ``clip``, ``close``, ``rules``,
            ``classify``, ``pad``, ``checks``).
        checks: the consistency checks of the cut (global fluid area, interface length and
            normal integral, their expected values, errors and tolerances; see
            :func:`fsi_cutfem.cut.checks.verify_cut`); empty when checks are off.
    """

    cell_class: np.ndarray
    volume: CellRule
    interface: InterfaceRule
    fluid_fraction: np.ndarray
    chains: np.ndarray = None
    components: np.ndarray = None
    timings: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)

    def cells_of(self, cls: int, owned_only: bool = True, num_owned: int | None = None):
        """Local indices of cells of class ``cls`` (FLUID, CUT or SOLID)."""
        idx = np.flatnonzero(self.cell_class == cls).astype(np.int32)
        if owned_only and num_owned is not None:
            idx = idx[idx < num_owned]
        return idx


# --------------------------------------------------------------------------------------------
def _cell_vertices(msh: dolfinx.mesh.Mesh) -> np.ndarray:
    if msh.topology.cell_type != dolfinx.mesh.CellType.triangle:
        raise NotImplementedError("cutting is implemented for triangle meshes")
    if msh.geometry.cmaps[0].degree != 1:
        raise ValueError("the background fluid mesh must have affine (P1) geometry")
    return msh.geometry.x[msh.geometry.dofmaps[0]][:, :, :2]


class _CellBins:
    """Static bin structure of the background cells (computed once per mesh)."""

    def __init__(self, V: np.ndarray, margin: np.ndarray):
        lo_c = np.minimum(np.minimum(V[:, 0], V[:, 1]), V[:, 2]) - margin[:, None]
        hi_c = np.maximum(np.maximum(V[:, 0], V[:, 1]), V[:, 2]) + margin[:, None]
        sample = slice(None, None, max(1, V.shape[0] // 4096))
        self.size = float(np.median(hi_c[sample] - lo_c[sample], axis=0).max())
        self.origin = lo_c.min(axis=0)
        self.lo_c, self.hi_c = lo_c, hi_c
        ci0, ci1 = self.ranges(lo_c, hi_c)
        self.gmin, self.gmax = ci0.min(axis=0), ci1.max(axis=0)
        self.a0, self.a1 = ci0 - self.gmin, ci1 - self.gmin + 1

    def ranges(self, lo, hi):
        i0 = np.floor((lo - self.origin) / self.size).astype(np.int64)
        i1 = np.floor((hi - self.origin) / self.size).astype(np.int64)
        return i0, i1

    @staticmethod
    def expand(i0, i1):
        nx = i1[:, 0] - i0[:, 0] + 1
        ny = i1[:, 1] - i0[:, 1] + 1
        cnt = nx * ny
        owner = np.repeat(np.arange(i0.shape[0]), cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        bx = i0[owner, 0] + k % nx[owner]
        by = i0[owner, 1] + k // nx[owner]
        return owner, bx * 1_000_003 + by

    def pairs(self, lo_s: np.ndarray, hi_s: np.ndarray):
        """(cell, segment) pairs whose bounding boxes overlap (sorted by cell * ns + seg)."""
        si0, si1 = self.ranges(lo_s, hi_s)
        gmin, gmax = self.gmin, self.gmax
        keep = np.all(si1 >= gmin, axis=1) & np.all(si0 <= gmax, axis=1)
        si0 = np.maximum(si0, gmin) - gmin
        si1 = np.minimum(si1, gmax) - gmin
        segs = np.flatnonzero(keep)
        # occupancy grid of the bins touched by segments, with a summed-area table, so only
        # the cells whose bin range meets an occupied bin enter the sort-based join
        shape = tuple(gmax - gmin + 1)
        occ = np.zeros((shape[0] + 1, shape[1] + 1), np.int64)
        s_owner, s_bin = self.expand(si0[segs], si1[segs])
        occ[s_bin // 1_000_003 + 1, s_bin % 1_000_003 + 1] = 1
        sat = occ.cumsum(0).cumsum(1)
        a0, a1 = self.a0, self.a1
        hits = sat[a1[:, 0], a1[:, 1]] - sat[a0[:, 0], a1[:, 1]] - sat[a1[:, 0], a0[:, 1]] + \
            sat[a0[:, 0], a0[:, 1]]
        cand = np.flatnonzero(hits > 0)
        s_owner = segs[s_owner]
        c_owner, c_bin = self.expand(a0[cand], a1[cand] - 1)
        c_owner = cand[c_owner]
        order = np.argsort(c_bin, kind="stable")
        c_bin, c_owner = c_bin[order], c_owner[order]
        left = np.searchsorted(c_bin, s_bin, "left")
        right = np.searchsorted(c_bin, s_bin, "right")
        cnt = right - left
        seg_rep = np.repeat(s_owner, cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        cell_rep = c_owner[np.repeat(left, cnt) + k]
        ns = lo_s.shape[0]
        key = np.unique(cell_rep.astype(np.int64) * ns + seg_rep)
        cells, segs = key // ns, key % ns
        ok = np.all(hi_s[segs] >= self.lo_c[cells], axis=1) & \
            np.all(lo_s[segs] <= self.hi_c[cells], axis=1)
        return cells[ok].astype(np.int64), segs[ok].astype(np.int64)


def _barycentric(W: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points x[m, 2] in ccw triangles W[m, 3, 2]."""
    a, b, c = W[:, 0], W[:, 1], W[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    l1 = ((x[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (x[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (x[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (x[:, 0] - a[:, 0])) / det
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def _edge_frames(W: np.ndarray):
    """Canonical frames of the cell edges, identical in the two cells sharing an edge.

    Edge e of the ccw cell W runs W[e] -> W[e+1]. With p the lexicographically smaller end and
    d = q - p, the signed distance of x from the edge's line, in units of the edge length and
    positive inside the cell, is scale * cross(d, x - p), scale = +-1 / |d|^2. The neighbour
    across the edge evaluates the same p, d and |d|^2 with the opposite sign, so both cells
    take bitwise opposite values for the same point.

    Returns:
        (p, d, scale): float[nc, 3, 2], float[nc, 3, 2], float[nc, 3].
    """
    a, b = W, np.roll(W, -1, axis=1)
    swap = (a[..., 0] > b[..., 0]) | ((a[..., 0] == b[..., 0]) & (a[..., 1] > b[..., 1]))
    p = np.where(swap[..., None], b, a)
    d = np.where(swap[..., None], a, b) - p
    return p, d, np.where(swap, -1.0, 1.0) / np.einsum("cei,cei->ce", d, d)


def _edge_distance(p: np.ndarray, d: np.ndarray, scale: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Signed distances (edge-length units, positive inside) of x[n, ..., 2] from the 3 edges."""
    x = x[..., None, :]  # (n, ..., 1, 2) against edges (n, 1.., 3, 2)
    ex = (slice(None),) + (None,) * (x.ndim - 3)
    return scale[ex] * (d[ex][..., 0] * (x[..., 1] - p[ex][..., 1])
                        - d[ex][..., 1] * (x[..., 0] - p[ex][..., 0]))


def _segment_distance_range(boundary: SolidBoundary, p: np.ndarray, d: np.ndarray,
                            scale: np.ndarray, segp: np.ndarray):
    """Bounds of the edge distances s_k (see :func:`_edge_frames`) over whole segments.

    P2 segments: the extreme Bezier control values (s is affine, so s o gamma is a quadratic
    with these control values). Arcs c + R u(theta): s(theta) = s(c) + R scale |d| sin(theta -
    phi_d), exact: its values at the ends and, where theta - phi_d = +-pi/2 lies on the arc,
    s(c) +- R scale |d|. Both cells sharing an edge get bitwise opposite bounds.

    Returns:
        (lo, hi): float[np, 3] each.
    """
    sn = _edge_distance(p, d, scale, boundary.nodes[segp])  # (np, 3 nodes, 3 edges)
    ctrl = np.stack([sn[:, 0], 2.0 * sn[:, 1] - 0.5 * (sn[:, 0] + sn[:, 2]), sn[:, 2]], axis=1)
    lo, hi = ctrl.min(axis=1), ctrl.max(axis=1)
    arc = np.flatnonzero(boundary.kind[segp] != P2)
    if arc.size:
        a = boundary.arc[segp[arc]]
        pa, da, sca = p[arc], d[arc], scale[arc]
        ends = sn[arc][:, [0, 2]]
        lo_a, hi_a = ends.min(axis=1), ends.max(axis=1)
        s_c = _edge_distance(pa, da, sca, a[:, None, :2])[:, 0]
        amp = sca * a[:, 2:3] * np.linalg.norm(da, axis=-1)
        phi = np.arctan2(da[..., 1], da[..., 0])
        th0, span = np.minimum(a[:, 3:4], a[:, 4:5]), np.abs(a[:, 4:5] - a[:, 3:4])
        for sgn in (1.0, -1.0):  # theta - phi = sgn pi/2: s = s_c + sgn amp
            on_arc = np.mod(phi + sgn * 0.5 * np.pi - th0, 2 * np.pi) <= span
            v = s_c + sgn * amp
            lo_a = np.where(on_arc, np.minimum(lo_a, v), lo_a)
            hi_a = np.where(on_arc, np.maximum(hi_a, v), hi_a)
        lo[arc], hi[arc] = lo_a, hi_a
    return lo, hi


def _assign_pieces(boundary: SolidBoundary, frames, segp: np.ndarray, t0: np.ndarray,
                   t1: np.ndarray, hp: np.ndarray):
    """Which curve pieces belong to their cell: one predicate, consistent between neighbours.

    A piece is a parameter interval [t0, t1] of segment ``segp`` between consecutive crossings
    of the cell's edges, so inside the cell it stays in the closed triangle. With s_k the
    signed distance from edge k's line in units of the edge's length (:func:`_edge_frames`:
    the cell across the edge computes exactly -s_k) at t = 1/4, 1/2, 3/4 of the interval:

    * where the whole segment lies beyond the band on one side of edge k's line, or inside
      the band (a straight facet along a mesh line), s_k is decided for all its points from
      exact bounds over the segment (:func:`_segment_distance_range`): both cells get them
      alike, where the rounding of points evaluated on the curve could put a point at
      +TOL_ON in one cell and at -TOL_ON in the other;
    * the piece is *out* when some s_k < -TOL_ON (for some sample and edge);
    * otherwise it is *in* with respect to edge k when some s_k > TOL_ON (the neighbour across
      k then sees that point out), and *on* edge k when all s_k <= TOL_ON: geometry inside
      this band counts as lying on the edge. Longer than TOL_TINY h (a solid facet along a
      mesh edge, a tangency shallower than the band) the piece goes with the cell into which
      its fluid side, the right of the curve, points: an interface on an edge belongs to the
      fluid next to it, and exactly one of the two cells takes it. Shorter (a touch at a
      vertex or a tangency point, whose crossings round to one place) it goes with both, so
      the chains passing there stay connected; a chain made of nothing else is dropped by
      the caller (the curve only touches that cell).

    The piece belongs to the cell when it is not out and it is in, or goes with the cell,
    for all three edges. As the two cells sharing an edge classify the same points with
    opposite signs, every part of the curve longer than TOL_TINY h belongs to exactly one
    cell, and the perimeter positions of the two ends of a chain are never closer than its
    length.

    Args:
        boundary: the solid boundary.
        frames: (p, d, scale) of :func:`_edge_frames` per piece.
        segp: int[np] segment per piece.
        t0, t1: float[np] parameter interval per piece.
        hp: float[np] cell size per piece (longest edge).

    Returns:
        (inside, tiny, chord): bool[np], bool[np] (inside pieces shorter than TOL_TINY h lying
        on an edge; they carry no interface integral) and float[np], the distance between
        the piece's end points.
    """
    p, d, scale = frames
    f = np.array([0.25, 0.5, 0.75])
    x = boundary.eval(np.repeat(segp[:, None], 3, axis=1), t0[:, None] + f * (t1 - t0)[:, None])
    sd = _edge_distance(p, d, scale, x)  # (np, 3 samples, 3 edges)
    # where the whole segment lies on one side of an edge's line, or in its band, decide from
    # exact bounds of s_k over the segment: both cells compute them alike from the segment's
    # data, while the rounding of points evaluated on the curve differs between them
    lo_s, hi_s = _segment_distance_range(boundary, p, d, scale, segp)
    sd = np.where((lo_s > TOL_ON)[:, None, :], 1.0, sd)
    sd = np.where((hi_s < -TOL_ON)[:, None, :], -1.0, sd)
    sd = np.where(((lo_s >= -TOL_ON) & (hi_s <= TOL_ON))[:, None, :], 0.0, sd)
    out = (sd < -TOL_ON).any(axis=(1, 2))
    is_in = sd.max(axis=1) > TOL_ON
    on = ~is_in
    chord = np.linalg.norm(boundary.eval(segp, t1) - boundary.eval(segp, t0), axis=1)
    tiny = on.any(axis=1) & (chord <= TOL_TINY * hp)
    fluid_in = np.zeros_like(on)
    j = np.flatnonzero(on.any(axis=1) & ~tiny)
    if j.size:
        tan = boundary.deriv(segp[j], 0.5 * (t0[j] + t1[j]))
        nf = np.stack([tan[:, 1], -tan[:, 0]], axis=1)  # right of the curve: the fluid side
        # d s_k / d nf = scale_k cross(d_k, nf), with the same sign rule as s_k
        fluid_in[j] = scale[j] * (d[j][..., 0] * nf[:, None, 1] - d[j][..., 1] * nf[:, None, 0]) > 0
    ok = is_in | tiny[:, None] | fluid_in
    return ~out & ok.all(axis=1), tiny & ~out, chord


def _chain_ids(cell: np.ndarray, seg: np.ndarray, k: np.ndarray, entry: np.ndarray,
               loop_id: np.ndarray, loop_pos: np.ndarray) -> np.ndarray:
    """Chain index of each inside piece (a chain: consecutive pieces of one curve in one cell).

    Args:
        cell, seg, k: int[n] cell, segment and interval index of each inside piece.
        entry: bool[n], the piece starts a chain (its predecessor along the curve is not in
            the cell).
        loop_id, loop_pos: per segment, from :meth:`SolidBoundary.curve_positions`.

    Returns:
        int[n] chain ids 0 ... nchains - 1; a chain passing the start of its closed curve
        gets one id, and so does a closed curve lying inside one cell.
    """
    n = cell.size
    order = np.lexsort((k, loop_pos[seg], loop_id[seg], cell))
    c, lp, en = cell[order], loop_id[seg][order], entry[order]
    start = np.ones(n, bool)
    start[1:] = (c[1:] != c[:-1]) | (lp[1:] != lp[:-1])
    cid = np.cumsum(start | en) - 1
    gs = np.flatnonzero(start)
    ge = np.append(gs[1:], n) - 1
    has_entry = np.add.reduceat(en.astype(np.int64), gs) > 0
    wrap = has_entry & ~en[gs]  # the group's first pieces continue its last chain
    remap = np.arange(cid[-1] + 1)
    remap[cid[gs[wrap]]] = cid[ge[wrap]]
    out = np.empty(n, np.int64)
    out[order] = remap[cid]
    return out


def _perimeter_coord(lam: np.ndarray) -> np.ndarray:
    """Position s in [0, 3) along the ccw boundary (edge e: vertex e -> e+1) from barycentrics."""
    e = np.argmin(np.stack([lam[:, 2], lam[:, 0], lam[:, 1]], axis=1), axis=1)  # edge e: lam_{e+2}=0
    idx = np.arange(lam.shape[0])
    la, lb = lam[idx, e], lam[idx, (e + 1) % 3]
    s = e + np.clip(lb / np.maximum(la + lb, 1e-300), 0.0, 1.0)
    return np.mod(s, 3.0)


def _point_at(W: np.ndarray, s: np.ndarray) -> np.ndarray:
    e = np.floor(s).astype(np.int64) % 3
    lam = s - np.floor(s)
    idx = np.arange(s.size)
    return W[idx, e] + lam[:, None] * (W[idx, (e + 1) % 3] - W[idx, e])


@functools.lru_cache(maxsize=64)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre rule with n points on [0, 1] (cached, read-only arrays)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def _group_pad(cell_of_pt: np.ndarray, arrays: list[np.ndarray], cells_all: np.ndarray,
               npad: int | None):
    """Group per-point arrays by cell (cells_all order) and zero-pad to N points per cell."""
    pos = np.searchsorted(cells_all, cell_of_pt)
    order = np.argsort(pos, kind="stable")
    pos = pos[order]
    cnt = np.bincount(pos, minlength=cells_all.size)
    N = int(cnt.max()) if cnt.size else 0
    N = max(N, npad or 0)
    slot = np.arange(pos.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    out = []
    for a in arrays:
        a = a[order]
        buf = np.zeros((cells_all.size, N) + a.shape[1:], dtype=a.dtype)
        buf[pos, slot] = a
        out.append(buf)
    return out, N


class Cutter:
    """Cuts one fixed background mesh by moving solid boundaries.

    The mesh-dependent data (cell vertices, sizes, bins, facet adjacency) are computed once;
    :meth:`cut` is called for every new solid position (each Newton iteration).

    Every cut is checked (collectively, at a cost of a few per cent of the cut:
    ``benchmarks/cut_degenerate.py`` measures it): the fluid area summed over the ranks must
    equal ``|Omega|`` minus the exact area of the solid inside the box, and the interface rules
    must integrate the length and the normal of the wet boundary inside the box; otherwise
    :class:`CutConsistencyError` is raised. The area and interface checks need a rectangular
    fluid domain (a :func:`~fsi_cutfem.geometry.box_mesh`); on other meshes only the per-cell
    checks run.

    Args:
        msh: background fluid mesh (affine triangles).
        check: run the consistency checks on every cut (default True).
    """

    def __init__(self, msh: dolfinx.mesh.Mesh, check: bool = True):
        self.msh = msh
        V = _cell_vertices(msh)
        self.V = V
        self.ncell = V.shape[0]
        self.nowned = msh.topology.index_map(2).size_local
        det0 = ((V[:, 1, 0] - V[:, 0, 0]) * (V[:, 2, 1] - V[:, 0, 1])
                - (V[:, 1, 1] - V[:, 0, 1]) * (V[:, 2, 0] - V[:, 0, 0]))
        self.W = np.where((det0 < 0)[:, None, None], V[:, [0, 2, 1]], V)  # ccw copy
        self.area = 0.5 * np.abs(det0)
        # inverse Jacobians of the reference maps (reference coordinates of rule points)
        self.Jinv = np.linalg.inv(np.stack([V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]], axis=-1))
        e = self.W - np.roll(self.W, 1, axis=1)
        self.hK = np.sqrt((e * e).sum(axis=2).max(axis=1))
        self.edge_p, self.edge_d, self.edge_scale = _edge_frames(self.W)
        self.bins = _CellBins(V, 1e-9 * self.hK)
        msh.topology.create_connectivity(1, 2)
        f2c = msh.topology.connectivity(1, 2)
        off = f2c.offsets
        interior = np.flatnonzero(np.diff(off) == 2)
        self.adj = (f2c.array[off[interior]], f2c.array[off[interior] + 1])
        self.comm = msh.comm
        self.check = bool(check)
        # the domain, for the checks: its area and, if it is a rectangle, the box
        from mpi4py import MPI

        comm, own = self.comm, slice(0, self.nowned)
        self.domain_area = comm.allreduce(float(self.area[own].sum()), op=MPI.SUM)
        Vo = V[own].reshape(-1, 2)
        lo = [comm.allreduce(float(Vo[:, k].min()) if Vo.size else np.inf, op=MPI.MIN)
              for k in range(2)]
        hi = [comm.allreduce(float(Vo[:, k].max()) if Vo.size else -np.inf, op=MPI.MAX)
              for k in range(2)]
        self.h_min = comm.allreduce(float(self.hK[own].min()) if self.nowned else np.inf,
                                    op=MPI.MIN)
        box_area = (hi[0] - lo[0]) * (hi[1] - lo[1])
        self.box = (lo[0], lo[1], hi[0], hi[1]) \
            if abs(box_area - self.domain_area) <= 1e-12 * self.domain_area else None

    def cut(self, boundary: SolidBoundary, degree: int = 4, interface_degree: int | None = None,
            comm_max_points: bool = True) -> CutMesh:
        """Classify the cells and build volume and interface rules on the cut cells.

        Collective: an error on any rank is raised on every rank (no rank is left waiting).

        Args:
            boundary: the solid boundary curves (solid on their left).
            degree: polynomial degree (in x) integrated exactly on each curved sub-triangle.
            interface_degree: degree integrated exactly along a P2 interface piece in its
                parameter (default ``2 * degree + 2``, which covers the P2 curve's metric).
            comm_max_points: pad rules to the maximum point count over all ranks (needed for
                assembly with one compiled kernel).

        Raises:
            DegenerateCutError: when chains of curve pieces cannot be closed in a cell, or
                a cell's pieces bound no region (the message names the cell and its
                coordinates).
            CutConsistencyError: when the cut fails the checks (see the class docstring).
        """
        err = None
        try:
            cm = self._cut_local(boundary, degree, interface_degree)
        except Exception as e:  # noqa: BLE001 - re-raised below on every rank
            err = e
        failed = self.comm.allreduce(err is not None, op=_lor())
        if err is not None:
            raise err
        if failed:
            raise DegenerateCutError("cutting failed on another rank (see its message)")
        if self.check:
            from fsi_cutfem.cut.checks import verify_cut  # checks imports this module

            t0 = time.perf_counter()
            cm.checks = verify_cut(self, boundary, cm)
            cm.timings["checks"] += time.perf_counter() - t0
        else:
            cm.checks = {}
        if comm_max_points:
            nv = self.comm.allreduce(cm.volume.num_points, op=_max())
            ni = self.comm.allreduce(cm.interface.num_points, op=_max())
            cm.volume = _pad_rule(cm.volume, nv)
            cm.interface = _pad_rule(cm.interface, ni)
        return cm

    def _cut_local(self, boundary: SolidBoundary, degree: int = 4,
                   interface_degree: int | None = None) -> CutMesh:
        """This rank's cut (rules padded to the local maximum point count); see :meth:`cut`."""
        if degree < 0 or int(degree) != degree:
            raise ValueError(f"degree must be a non-negative integer, got {degree}")
        qdeg = 2 * degree + 2 if interface_degree is None else int(interface_degree)
        timings = {}
        t0 = time.perf_counter()
        V, W, area, hK = self.V, self.W, self.area, self.hK
        ncell, nowned = self.ncell, self.nowned
        lo_s, hi_s = boundary.bbox()
        cells, segs = self.bins.pairs(lo_s, hi_s)
        ns = boundary.num_segments
        m = cells.size
        timings["pairs"] = time.perf_counter() - t0

        # ---- 1. clip every candidate segment to its cell ----------------------------------------
        t0 = time.perf_counter()
        Wc = W[cells]
        h = hK[cells]
        roots = [np.zeros((m, 1)), np.ones((m, 1))]
        for e in range(3):
            a, b = Wc[:, e], Wc[:, (e + 1) % 3]
            ev = b - a
            nrm = np.stack([-ev[:, 1], ev[:, 0]], axis=1)
            r = boundary.line_roots(segs, a, nrm)
            # a segment lying on the edge's line: split it where the edge ends instead
            fvals = np.stack([np.einsum("ij,ij->i", boundary.nodes[segs, k] - a, nrm) for k in range(3)], 1)
            on_line = np.all(np.abs(fvals) <= TOL_ON * h[:, None] * np.linalg.norm(nrm, axis=1)[:, None], 1)
            if on_line.any():
                r2 = np.concatenate([boundary.line_roots(segs, a, ev), boundary.line_roots(segs, b, ev)], 1)
                r = np.where(on_line[:, None], np.nan, r)
                roots.append(np.where(on_line[:, None], r2, np.nan))
            # keep roots whose point lies on the edge segment
            for k in range(r.shape[1]):
                ok = np.isfinite(r[:, k])
                if ok.any():
                    x = boundary.eval(segs[ok], r[ok, k])
                    lam = np.einsum("ij,ij->i", x - a[ok], ev[ok]) / np.einsum("ij,ij->i", ev[ok], ev[ok])
                    bad = (lam < -TOL_ON) | (lam > 1 + TOL_ON)
                    rk = r[:, k]
                    rk[np.flatnonzero(ok)[bad]] = np.nan
            roots.append(r)
        ts = np.sort(np.concatenate(roots, axis=1), axis=1)  # NaN last
        # de-duplicate (a crossing at a cell vertex is found on two edges)
        d = np.diff(ts, axis=1)
        dup = np.concatenate([np.zeros((m, 1), bool), ~(d > 1e-13)], axis=1) & np.isfinite(ts)
        dup[:, 0] = False
        ts[dup] = np.nan
        ts = np.sort(ts, axis=1)
        ta, tb = ts[:, :-1], ts[:, 1:]
        valid = np.isfinite(ta) & np.isfinite(tb)
        # which pieces belong to the cell: one predicate for all near-degenerate placements
        pi, pk = np.nonzero(valid)
        inside = np.zeros_like(valid)
        tiny = np.zeros_like(valid)
        chord = np.zeros(ta.shape)
        cp = cells[pi]
        inside[pi, pk], tiny[pi, pk], chord[pi, pk] = _assign_pieces(
            boundary, (self.edge_p[cp], self.edge_d[cp], self.edge_scale[cp]), segs[pi],
            ta[pi, pk], tb[pi, pk], h[pi])
        # intervals are contiguous and cover [0, 1]: index of the last valid one per pair
        nvalid = valid.sum(axis=1)
        last = nvalid - 1
        ar = np.arange(m)
        first_in = inside[:, 0]
        last_in = inside[ar, last]
        timings["clip"] = time.perf_counter() - t0

        # ---- 2. chain entries / exits -----------------------------------------------------------
        t0 = time.perf_counter()
        key = cells * ns + segs  # sorted (np.unique in _candidate_pairs)
        nxt = np.empty(ns, np.int64)
        nxt[boundary.prev] = np.arange(ns)

        def lookup(c, s):
            k = c * ns + s
            pos = np.clip(np.searchsorted(key, k), 0, m - 1)
            return np.where(key[pos] == k, pos, -1)

        pp = lookup(cells, boundary.prev[segs].astype(np.int64))
        pn = lookup(cells, nxt[segs])
        pred_last_in = np.where(pp >= 0, last_in[np.maximum(pp, 0)], False)
        succ_first_in = np.where(pn >= 0, first_in[np.maximum(pn, 0)], False)
        prev_in = np.concatenate([pred_last_in[:, None], inside[:, :-1]], axis=1)
        next_in = np.concatenate([inside[:, 1:], np.zeros((m, 1), bool)], axis=1)
        next_in[ar, last] = succ_first_in
        entry = inside & ~prev_in
        exit_ = inside & ~next_in
        # chains shorter than TOL_TINY h only touch the cell (at a vertex or a tangency point):
        # the cell is not cut there, and its class comes from its neighbours (step 4)
        loop_id, loop_pos = boundary.curve_positions()
        ci, ck = np.nonzero(inside)
        if ci.size:
            cid = _chain_ids(cells[ci], segs[ci], ck, entry[ci, ck], loop_id, loop_pos)
            chain_len = np.bincount(cid, chord[ci, ck])
            chain_h = np.zeros(chain_len.size)
            chain_h[cid] = h[ci]
            drop = (chain_len <= TOL_TINY * chain_h)[cid]
            for flags in (inside, entry, exit_):
                flags[ci[drop], ck[drop]] = False
        ei, ek = np.nonzero(entry)
        xi, xk = np.nonzero(exit_)
        pe = boundary.eval(segs[ei], ta[ei, ek])
        px = boundary.eval(segs[xi], tb[xi, xk])
        lam_e = _barycentric(Wc[ei], pe)
        lam_x = _barycentric(Wc[xi], px)
        for lam_, idx in ((lam_e, ei), (lam_x, xi)):
            if lam_.size and (lam_.min(axis=1) > 1e-8).any():
                j = idx[np.argmax(lam_.min(axis=1) > 1e-8)]
                raise DegenerateCutError(
                    f"a boundary chain ends inside fluid cell {cells[j]} (vertices {W[cells[j]].tolist()}); "
                    "the solid boundary is not closed there")
        end_cell = np.concatenate([cells[ei], cells[xi]])
        end_s = np.concatenate([_perimeter_coord(lam_e), _perimeter_coord(lam_x)])
        end_type = np.concatenate([np.ones(ei.size, np.int8), np.zeros(xi.size, np.int8)])  # 1 entry
        end_seg = np.concatenate([segs[ei], segs[xi]])
        end_curve = np.concatenate([loop_pos[segs[ei]] + ta[ei, ek], loop_pos[segs[xi]] + tb[xi, xk]])
        end_loop = loop_id[end_seg]
        order = np.lexsort((end_s, end_cell))
        end_cell, end_s, end_type = end_cell[order], end_s[order], end_type[order]
        end_curve, end_loop = end_curve[order], end_loop[order]
        npts = end_cell.size
        if npts:
            start_of = np.searchsorted(end_cell, end_cell, "left")
            stop_of = np.searchsorted(end_cell, end_cell, "right")
            nxt_i = np.where(np.arange(npts) + 1 < stop_of, np.arange(npts) + 1, start_of)
            bad = (end_type == 1) & (end_type[nxt_i] != 0) | (end_type == 0) & (end_type[nxt_i] != 1)
            if bad.any():
                c = end_cell[np.argmax(bad)]
                raise DegenerateCutError(
                    f"chain entries and exits do not alternate along the boundary of cell {c} "
                    f"(vertices {W[c].tolist()}): the solid boundary touches the cell in a way the "
                    "cutter cannot resolve (self-intersecting or overlapping solids?)")
            ent = np.flatnonzero(end_type == 1)
            sa = end_s[ent]
            sb = end_s[nxt_i[ent]]
            sb = np.where(sb < sa, sb + 3.0, sb)
            arc_cell = end_cell[ent]
        else:
            sa = sb = np.zeros(0)
            arc_cell = np.zeros(0, np.int64)
        # cells with curve pieces but no chain ends: closed loops inside the cell
        piece_cells = np.unique(cells[np.any(inside, axis=1)])
        loop_cells = np.setdiff1d(piece_cells, end_cell)
        sa = np.concatenate([sa, np.zeros(loop_cells.size)])
        sb = np.concatenate([sb, np.full(loop_cells.size, 3.0)])
        arc_cell = np.concatenate([arc_cell, loop_cells])
        # straight edge pieces: split arcs at the cell's vertices
        P_list, Q_list, C_list = [], [], []
        base = np.floor(sa)
        for j in range(4):
            lo = np.maximum(sa, base + j)
            hi = np.minimum(sb, base + j + 1)
            ok = hi > lo
            if ok.any():
                Wj = W[arc_cell[ok]]
                P_list.append(_point_at(Wj, lo[ok]))
                # the end of a piece ending at a vertex is that vertex (s = k exactly)
                Q_list.append(_point_at(Wj, np.where(hi[ok] == base[ok] + j + 1,
                                                     np.mod(hi[ok], 3.0), hi[ok])))
                C_list.append(arc_cell[ok])
        Ps = np.concatenate(P_list) if P_list else np.zeros((0, 2))
        Qs = np.concatenate(Q_list) if Q_list else np.zeros((0, 2))
        Cs = np.concatenate(C_list) if C_list else np.zeros(0, np.int64)
        # curve pieces (fluid orientation is the reverse of the stored one)
        ci, ck = np.nonzero(inside)
        cp_cell, cp_seg, cp_t0, cp_t1 = cells[ci], segs[ci], ta[ci, ck], tb[ci, ck]
        cp_tiny = tiny[ci, ck]
        timings["close"] = time.perf_counter() - t0

        # ---- 3. cone point O per cell and quadrature ---------------------------------------------
        t0 = time.perf_counter()
        cut_cells = np.unique(np.concatenate([Cs, cp_cell]))
        pos_c = lambda c: np.searchsorted(cut_cells, c)  # noqa: E731
        g0 = boundary.eval(cp_seg, cp_t0)
        g1 = boundary.eval(cp_seg, cp_t1)
        allc = np.concatenate([Cs, Cs, cp_cell, cp_cell])
        allp = np.concatenate([Ps, Qs, g0, g1])
        cnt = np.bincount(pos_c(allc), minlength=cut_cells.size)
        O = np.stack([np.bincount(pos_c(allc), allp[:, k], cut_cells.size) for k in range(2)],
                     1).astype(np.float64)
        O /= np.maximum(cnt, 1)[:, None]
        # straight pieces: basix triangle rule of the degree
        qp, qw = basix.make_quadrature(basix.CellType.triangle, max(degree, 1))
        Oi = O[pos_c(Cs)]
        e1, e2 = Ps - Oi, Qs - Oi
        dets = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        xs = Oi[:, None] + qp[None, :, 0:1] * e1[:, None] + qp[None, :, 1:2] * e2[:, None]
        ws = qw[None, :] * dets[:, None]
        # curve pieces: tensor rule, Gauss-Legendre in t and in s with weight s
        nt = degree + 2
        nsq = (degree + 3) // 2
        gt, gwt = _gauss_legendre(nt)
        gs, gws = _gauss_legendre(nsq)
        Oc = O[pos_c(cp_cell)]
        dt = (cp_t1 - cp_t0)
        tau = cp_t0[:, None] + dt[:, None] * gt[None, :]  # (np, nt)
        segrep = np.repeat(cp_seg[:, None], nt, axis=1)
        gam = boundary.eval(segrep, tau)  # (np, nt, 2)
        dgam = boundary.deriv(segrep, tau)
        rel = gam - Oc[:, None]
        jac = rel[..., 0] * dgam[..., 1] - rel[..., 1] * dgam[..., 0]  # det(gamma - O, gamma')
        # fluid orientation reverses the curve: weight sign -1
        xc = Oc[:, None, None] + gs[None, None, :, None] * rel[:, :, None, :]  # (np, nt, nsq, 2)
        wc = -(gwt[None, :, None] * dt[:, None, None] * jac[:, :, None]) * (gws * gs)[None, None, :]
        vol_x = np.concatenate([xs.reshape(-1, 2), xc.reshape(-1, 2)])
        vol_w = np.concatenate([ws.ravel(), wc.ravel()])
        vol_c = np.concatenate([np.repeat(Cs, qw.size), np.repeat(cp_cell, nt * nsq)])
        fluid_area = np.bincount(pos_c(vol_c), vol_w, cut_cells.size).astype(np.float64)
        frac = fluid_area / area[cut_cells]

        # interface pieces: the wet ones; a piece shorter than TOL_TINY h lying in the band of
        # the cell boundary may be held by several cells (it only links their chains) and
        # carries no interface integral
        iface = boundary.wet[cp_seg] & ~cp_tiny
        gq, gwq = _gauss_legendre(max(1, (qdeg + 2) // 2))
        ip = np.flatnonzero(iface)
        tau_i = cp_t0[ip, None] + (cp_t1 - cp_t0)[ip, None] * gq[None, :]
        seg_i = np.repeat(cp_seg[ip, None], gq.size, axis=1)
        xi_ = boundary.eval(seg_i, tau_i)
        dgi = boundary.deriv(seg_i, tau_i)
        speed = np.linalg.norm(dgi, axis=-1)
        wi = gwq[None, :] * (cp_t1 - cp_t0)[ip, None] * speed
        ni = np.stack([-dgi[..., 1], dgi[..., 0]], axis=-1) / np.maximum(speed, 1e-300)[..., None]
        ic = np.repeat(cp_cell[ip], gq.size)
        timings["rules"] = time.perf_counter() - t0

        # ---- 4. classification ------------------------------------------------------------------
        t0 = time.perf_counter()
        cell_class = np.full(ncell, -1, np.int8)
        bad = (frac < -TOL_FRAC) | (frac > 1 + TOL_FRAC)
        if bad.any():
            c = cut_cells[np.argmax(bad)]
            raise DegenerateCutError(
                f"cell {c} (vertices {W[c].tolist()}) gets a fluid fraction "
                f"{frac[np.argmax(bad)]:.6g} outside [0, 1]: its boundary pieces do not bound a "
                "region, i.e. the solid boundary crosses itself or another solid there")
        has_iface = np.zeros(cut_cells.size, bool)
        has_iface[pos_c(ic)] = True
        cls_cut = np.where(frac <= TOL_EMPTY, SOLID,
                           np.where((frac >= 1 - TOL_EMPTY) & ~has_iface, FLUID, CUT))
        cell_class[cut_cells] = cls_cut
        # remaining cells: connected components of the non-cut cells share one status
        rest = cell_class < 0
        rest[cut_cells] = False
        c0, c1 = self.adj
        keep = rest[c0] & rest[c1]
        g = scipy.sparse.csr_matrix((np.ones(keep.sum()), (c0[keep], c1[keep])), shape=(ncell, ncell))
        ncomp, label = scipy.sparse.csgraph.connected_components(g, directed=False)
        rest_idx = np.flatnonzero(rest)
        if rest_idx.size:
            labs, first = np.unique(label[rest_idx], return_index=True)
            rep = rest_idx[first]
            inside_rep = boundary.contains(W[rep].mean(axis=1))
            status = np.full(ncomp, FLUID, np.int8)
            status[labs] = np.where(inside_rep, SOLID, FLUID)
            cell_class[rest_idx] = status[label[rest_idx]]
        timings["classify"] = time.perf_counter() - t0

        # ---- 5. rules on owned cut cells -----------------------------------------------------------
        t0 = time.perf_counter()
        rc = cut_cells[(cls_cut == CUT) & (cut_cells < nowned)]
        frac_rc = frac[np.searchsorted(cut_cells, rc)]
        nchain = np.zeros(rc.size, np.int64)
        if arc_cell.size:
            ent_cells = arc_cell[np.isin(arc_cell, rc)]
            np.add.at(nchain, np.searchsorted(rc, ent_cells), 1)
        ncomp = np.minimum(nchain, 1)
        for i in np.flatnonzero(nchain >= 2):  # rare: count the fluid parts of the cell
            ncomp[i] = _fluid_components(rc[i], end_cell, end_type, end_curve, end_loop)

        def to_ref(c, x):
            return np.einsum("nij,nj->ni", self.Jinv[c], x - V[c, 0])

        sel = np.isin(vol_c, rc)
        vc, vx, vw = vol_c[sel], vol_x[sel], vol_w[sel]
        vref = to_ref(vc, vx)
        vw_ref = vw / (2.0 * area[vc])  # |det J| = 2 |K|
        sel_i = np.isin(ic, rc)
        icc = ic[sel_i]
        xi_f, ni_f, wi_f = xi_.reshape(-1, 2)[sel_i], ni.reshape(-1, 2)[sel_i], wi.ravel()[sel_i]
        seg_f, tau_f = seg_i.ravel()[sel_i], tau_i.ravel()[sel_i]
        iref = to_ref(icc, xi_f)
        iw_ref = wi_f / (2.0 * area[icc])
        Nv = Ni = None
        (pv, wv), _ = _group_pad(vc, [vref, vw_ref], rc, Nv)
        (pi_, wi_, xg, ng, sg, tg), _ = _group_pad(
            icc, [iref, iw_ref, xi_f, ni_f, seg_f.astype(np.int32), tau_f], rc, Ni)
        sg[wi_ == 0] = -1
        volume = CellRule(rc.astype(np.int32), pv, wv)
        interface = InterfaceRule(rc.astype(np.int32), pi_, wi_, x=xg, normal=ng, segment=sg, t=tg)
        timings["pad"] = time.perf_counter() - t0

        # ---- 6. this rank's sums for the consistency checks (verify_cut) -------------------------
        t0 = time.perf_counter()
        checks = {}
        if self.check:
            fl = np.flatnonzero(cell_class[:nowned] == FLUID)
            # interface pieces of owned cells taken as solid (fluid part <= TOL_EMPTY |K|)
            gone = np.isin(ic, cut_cells[(cls_cut == SOLID) & (cut_cells < nowned)])
            wg, ng_ = wi.ravel()[gone], ni.reshape(-1, 2)[gone]
            checks["local"] = np.array([
                float(area[fl].sum() + np.sum(frac_rc * area[rc])), float(wi_f.sum()),
                float(wi_f @ ni_f[:, 0]), float(wi_f @ ni_f[:, 1]), float(wg.sum()),
                float(wg @ ng_[:, 0]), float(wg @ ng_[:, 1])])
        timings["checks"] = time.perf_counter() - t0
        return CutMesh(cell_class, volume, interface, frac_rc, nchain, ncomp, timings, checks)


def cut_mesh(msh: dolfinx.mesh.Mesh, boundary: SolidBoundary, degree: int = 4,
             interface_degree: int | None = None, comm_max_points: bool = True) -> CutMesh:
    """One-off cut (builds a :class:`Cutter`; reuse a Cutter when the solid moves)."""
    return Cutter(msh).cut(boundary, degree, interface_degree, comm_max_points)


def _fluid_components(cell, end_cell, end_type, end_curve, end_loop) -> int:
    """Number of boundary loops of K_f in one cell (= connected fluid parts).

    The fluid boundary alternates between cell-boundary arcs (entry -> next exit, ccw) and
    reversed chains (that exit -> its chain's entry); each cycle of the map
    entry -> entry of the chain whose exit ends the arc is one loop.
    """
    sel = np.flatnonzero(end_cell == cell)  # sorted by perimeter position
    if sel.size == 0:
        return 0
    typ, cur, lp = end_type[sel], end_curve[sel], end_loop[sel]
    n = sel.size
    ent = np.flatnonzero(typ == 1)
    # the exit matching an entry: next exit along the same closed curve (cyclic)
    entry_of_exit = {}
    for x in np.flatnonzero(typ == 0):
        cand = [e for e in ent if lp[e] == lp[x]]
        before = [e for e in cand if cur[e] <= cur[x]]
        entry_of_exit[x] = max(before, key=lambda e: cur[e]) if before else \
            max(cand, key=lambda e: cur[e])
    sigma = {e: entry_of_exit[(e + 1) % n] for e in ent}
    seen, loops = set(), 0
    for e in ent:
        if e in seen:
            continue
        loops += 1
        while e not in seen:
            seen.add(e)
            e = sigma[e]
    return loops


def _max():
    from mpi4py import MPI

    return MPI.MAX


def _lor():
    from mpi4py import MPI

    return MPI.LOR


def _pad_rule(rule: CellRule, N: int) -> CellRule:
    """Zero-pad every per-point array of a rule to N points (segment ids with -1)."""
    n0 = rule.num_points
    if N == n0:
        return rule
    kw = {}
    for name, val in vars(rule).items():
        if name == "cells" or val is None:
            kw[name] = val
            continue
        pad = [(0, 0), (0, N - n0)] + [(0, 0)] * (val.ndim - 2)
        kw[name] = np.pad(val, pad, constant_values=-1 if name == "segment" else 0)
    return type(rule)(**kw)
