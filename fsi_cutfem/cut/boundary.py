"""Solid boundary curves: closed chains of P2 segments or exact circular arcs.

A :class:`SolidBoundary` is the union of closed, positively oriented curves (the solid on the
left of the direction of travel). Each segment is either

* ``P2``: the quadratic Lagrange curve through (start, mid, end) at t = 0, 1/2, 1, i.e. a
  P2 boundary facet of a solid mesh in its current configuration x = X + d, or
* ``ARC``: an exact circular arc c + R (cos theta, sin theta), theta = th0 + t (th1 - th0).

Every segment carries ``wet`` (False for clamped facets: they bound the solid region but carry
no fluid-structure interface integral) and, for P2 segments, the solid facet it came from so
interface points can be traced back to the solid mesh (``solid_cell``, ``local_facet``,
``flip``: whether t runs opposite to the facet's reference parameter).

The whole boundary is replicated on every rank (it is small: one row per boundary facet).
Segments are stored in a rank-independent order (sorted by global facet index), so cutting
gives identical rules on any number of ranks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["P2", "ARC", "SolidBoundary"]

P2, ARC = 0, 1


@dataclass
class SolidBoundary:
    """Closed oriented boundary curves of the solid region (see module docstring).

    Attributes:
        kind: int8[ns], ``P2`` or ``ARC``.
        nodes: float[ns, 3, 2], P2 nodes (start, mid, end); for arcs the points at t = 0, 1/2, 1.
        arc: float[ns, 5], (cx, cy, R, th0, th1) for arcs (NaN for P2 segments).
        prev: int32[ns], the segment whose end is this segment's start.
        wet: bool[ns].
        solid_id: int32[ns], which solid the segment belongs to.
        facet: int64[ns], global facet index in its solid mesh (-1 for analytic curves).
        solid_cell: int64[ns], original (input) global cell index on the solid mesh (-1 if none).
        local_facet: int8[ns], local facet index of that facet in the solid cell.
        flip: bool[ns], True when t runs from the facet's reference vertex 1 to vertex 0.
    """

    kind: np.ndarray
    nodes: np.ndarray
    arc: np.ndarray
    prev: np.ndarray
    wet: np.ndarray
    solid_id: np.ndarray
    facet: np.ndarray
    solid_cell: np.ndarray
    local_facet: np.ndarray
    flip: np.ndarray

    @property
    def num_segments(self) -> int:
        return int(self.kind.size)

    def curve_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(loop id, position along its closed loop) of every segment, from ``prev``.

        Depends only on the topology (``prev``), so it is cached on the object and shared by
        rigidly moved copies.
        """
        cached = getattr(self, "_curve_pos", None)
        if cached is not None:
            return cached
        ns = self.num_segments
        nxt = np.empty(ns, np.int64)
        nxt[self.prev] = np.arange(ns)
        loop = np.full(ns, -1, np.int64)
        pos = np.zeros(ns, np.int64)
        lid = 0
        for s0 in range(ns):  # O(ns) walk, ns = number of boundary facets
            if loop[s0] >= 0:
                continue
            s, k = s0, 0
            while loop[s] < 0:
                loop[s], pos[s] = lid, k
                s, k = nxt[s], k + 1
            lid += 1
        self._curve_pos = (loop, pos)
        return loop, pos

    # ---- evaluation (vectorised over arrays of segment ids and parameters) ----------------
    def eval(self, seg: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Points gamma_seg(t); ``seg`` and ``t`` broadcast; returns (..., 2)."""
        return self._evaluate(seg, t, derivative=False)

    def deriv(self, seg: np.ndarray, t: np.ndarray) -> np.ndarray:
        """d gamma / dt; returns (..., 2)."""
        return self._evaluate(seg, t, derivative=True)

    def _evaluate(self, seg, t, derivative: bool) -> np.ndarray:
        seg, t = np.broadcast_arrays(np.asarray(seg), np.asarray(t, dtype=float))
        shape = seg.shape + (2,)
        seg, t = seg.reshape(-1), t.reshape(-1)
        if seg.size == 0:
            return np.empty(shape)
        p2 = self.kind[seg] == P2
        n_p2 = int(np.count_nonzero(p2))
        out = None if n_p2 in (0, seg.size) else np.empty((seg.size, 2))
        if n_p2:
            tt = (t if out is None else t[p2])[:, None]
            n = self.nodes[seg if out is None else seg[p2]]
            if derivative:  # Lagrange P2 shape functions at t = 0, 1/2, 1 and their slopes
                w = (4 * tt - 3, 4 - 8 * tt, 4 * tt - 1)
            else:
                w = ((1 - tt) * (1 - 2 * tt), 4 * tt * (1 - tt), tt * (2 * tt - 1))
            val = n[:, 0] * w[0] + n[:, 1] * w[1] + n[:, 2] * w[2]
            if out is None:
                return val.reshape(shape)
            out[p2] = val
        if n_p2 < seg.size:
            arc = ~p2
            a = self.arc[seg if out is None else seg[arc]]
            dth = a[:, 4] - a[:, 3]
            th = a[:, 3] + (t if out is None else t[arc]) * dth
            if derivative:
                val = (a[:, 2] * dth)[:, None] * np.stack([-np.sin(th), np.cos(th)], -1)
            else:
                val = a[:, :2] + a[:, 2:3] * np.stack([np.cos(th), np.sin(th)], -1)
            if out is None:
                return val.reshape(shape)
            out[arc] = val
        return out.reshape(shape)

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Conservative bounding boxes (lo, hi) of each segment, float[ns, 2] each."""
        n = self.nodes
        ctrl = 2.0 * n[:, 1] - 0.5 * (n[:, 0] + n[:, 2])  # Bezier control point of the P2 curve
        pts = np.stack([n[:, 0], n[:, 2], ctrl], axis=1)
        lo, hi = pts.min(axis=1), pts.max(axis=1)
        arc = self.kind == ARC
        if arc.any():  # arcs (< pi): the chord-midpoint-tangent triangle contains the arc
            a = self.arc[arc]
            half = 0.5 * (a[:, 4] - a[:, 3])
            mid = 0.5 * (a[:, 3] + a[:, 4])
            rr = a[:, 2] / np.cos(half)
            apex = a[:, :2] + rr[:, None] * np.stack([np.cos(mid), np.sin(mid)], -1)
            pts = np.stack([n[arc, 0], n[arc, 2], apex], axis=1)
            lo[arc], hi[arc] = pts.min(axis=1), pts.max(axis=1)
        return lo, hi

    def line_roots(self, seg: np.ndarray, a: np.ndarray, nrm: np.ndarray) -> np.ndarray:
        """Parameters t in [0, 1] where segment ``seg`` meets the line nrm.(x - a) = 0.

        Args:
            seg: int[m] segment ids; a: float[m, 2] a point on each line; nrm: float[m, 2]
            line normals (any length).

        Returns:
            float[m, 2] roots (NaN where none); a segment lying on the line returns NaN here
            (callers detect that case through :meth:`eval`).
        """
        m = seg.size
        out = np.full((m, 2), np.nan)
        p2 = self.kind[seg] == P2
        if p2.any():
            n = self.nodes[seg[p2]]
            v = nrm[p2]
            f0 = np.einsum("ij,ij->i", n[:, 0] - a[p2], v)
            fm = np.einsum("ij,ij->i", n[:, 1] - a[p2], v)
            f1 = np.einsum("ij,ij->i", n[:, 2] - a[p2], v)
            # f(t) = A t^2 + B t + C through f(0) = f0, f(1/2) = fm, f(1) = f1
            A = 2 * f0 - 4 * fm + 2 * f1
            B = -3 * f0 + 4 * fm - f1
            C = f0
            out[p2] = _quadratic_roots(A, B, C)
        if (~p2).any():
            ar = self.arc[seg[~p2]]
            v = nrm[~p2]
            vn = np.linalg.norm(v, axis=1)
            rhs = -np.einsum("ij,ij->i", ar[:, :2] - a[~p2], v) / (ar[:, 2] * vn)
            phi = np.arctan2(v[:, 1], v[:, 0])
            ok = np.abs(rhs) <= 1.0
            acs = np.arccos(np.clip(rhs, -1, 1))
            th0, th1 = ar[:, 3], ar[:, 4]
            r = np.full((ar.shape[0], 2), np.nan)
            for k, sgn in enumerate((1.0, -1.0)):
                th = phi + sgn * acs
                # bring into [th0, th0 + 2 pi) and convert to t
                t = np.mod(th - th0, 2 * np.pi) / (th1 - th0)
                t = np.where(np.mod(th - th0, 2 * np.pi) > 2 * np.pi - 1e-14, 0.0, t)
                r[:, k] = np.where(ok, t, np.nan)
            out[~p2] = r
        out[(out < -1e-13) | (out > 1 + 1e-13)] = np.nan
        return np.clip(out, 0.0, 1.0)

    # ---- constructors --------------------------------------------------------------------
    @classmethod
    def circle(cls, center: tuple[float, float], radius: float, nseg: int = 8,
               wet: bool = True, solid_id: int = 0) -> SolidBoundary:
        """Exact circle (counter-clockwise: solid inside) split into ``nseg`` arcs (>= 3)."""
        if not (radius > 0 and math.isfinite(radius)):
            raise ValueError(f"circle radius must be positive and finite, got {radius}")
        if nseg < 3:
            raise ValueError(f"nseg must be >= 3 (each arc spans less than pi), got {nseg}")
        th = np.linspace(0.0, 2 * np.pi, nseg + 1)
        c = np.asarray(center, float)
        arc = np.column_stack([np.full(nseg, c[0]), np.full(nseg, c[1]), np.full(nseg, radius),
                               th[:-1], th[1:]])
        tm = np.stack([th[:-1], 0.5 * (th[:-1] + th[1:]), th[1:]], axis=1)
        nodes = c + radius * np.stack([np.cos(tm), np.sin(tm)], axis=-1)
        ns = nseg
        return cls(kind=np.full(ns, ARC, np.int8), nodes=nodes, arc=arc,
                   prev=np.roll(np.arange(ns, dtype=np.int32), 1), wet=np.full(ns, wet),
                   solid_id=np.full(ns, solid_id, np.int32), facet=np.full(ns, -1, np.int64),
                   solid_cell=np.full(ns, -1, np.int64), local_facet=np.full(ns, -1, np.int8),
                   flip=np.zeros(ns, bool))

    @classmethod
    def polygon(cls, vertices: np.ndarray, wet: bool | np.ndarray = True,
                solid_id: int = 0) -> SolidBoundary:
        """Closed polygon (vertices counter-clockwise) as straight P2 segments."""
        v = np.asarray(vertices, float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ValueError("polygon vertices must be an array of shape (n >= 3, 2)")
        area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if area <= 0:
            raise ValueError("polygon vertices must be counter-clockwise (solid on the left)")
        w = np.roll(v, -1, axis=0)
        return cls.from_p2_nodes(np.stack([v, 0.5 * (v + w), w], axis=1), wet=wet,
                                 solid_id=solid_id)

    @classmethod
    def from_p2_nodes(cls, nodes: np.ndarray, wet: bool | np.ndarray = True,
                      solid_id: int = 0) -> SolidBoundary:
        """One closed curve from consecutive P2 segments (nodes[i, 2] == nodes[i+1, 0])."""
        nodes = np.asarray(nodes, float)
        ns = nodes.shape[0]
        gap = np.abs(nodes[:, 0] - np.roll(nodes[:, 2], 1, axis=0)).max()
        scale = np.abs(nodes).max() + 1.0
        if gap > 1e-12 * scale:
            raise ValueError(f"P2 segments do not form a closed chain (gap {gap:.3e})")
        return cls(kind=np.full(ns, P2, np.int8), nodes=nodes, arc=np.full((ns, 5), np.nan),
                   prev=np.roll(np.arange(ns, dtype=np.int32), 1),
                   wet=np.broadcast_to(np.asarray(wet, bool), (ns,)).copy(),
                   solid_id=np.full(ns, solid_id, np.int32), facet=np.full(ns, -1, np.int64),
                   solid_cell=np.full(ns, -1, np.int64), local_facet=np.full(ns, -1, np.int8),
                   flip=np.zeros(ns, bool))

    @classmethod
    def from_solid_mesh(cls, solid, displacement=None, solid_id: int = 0,
                        wet_tag: int | None = None) -> SolidBoundary:
        """Boundary of a P2 (or P1) solid mesh in its current configuration X + d.

        Args:
            solid: a :class:`fsi_cutfem.geometry.SolidMesh`.
            displacement: optional dolfinx Function (vector Lagrange of the mesh's geometry
                degree) giving d at the geometry nodes.
            solid_id: id stored on every segment.
            wet_tag: facet tag marking wet facets (default ``fsi_cutfem.geometry.WET``).
        """
        from fsi_cutfem.geometry import WET  # local import: geometry imports gmsh

        wet_tag = WET if wet_tag is None else wet_tag
        msh = solid.mesh
        comm = msh.comm
        tdim = msh.topology.dim
        msh.topology.create_connectivity(tdim - 1, tdim)
        msh.topology.create_connectivity(tdim, tdim - 1)
        f2c = msh.topology.connectivity(tdim - 1, tdim)
        c2f = msh.topology.connectivity(tdim, tdim - 1)
        ft = solid.facet_tags
        fmap = msh.topology.index_map(tdim - 1)
        nf_owned = fmap.size_local
        facets = ft.indices[ft.indices < nf_owned]
        tags = ft.values[ft.indices < nf_owned]
        cells = np.array([f2c.links(f)[0] for f in facets], dtype=np.int32)
        loc = np.array([np.flatnonzero(c2f.links(c) == f)[0] for c, f in zip(cells, facets)],
                       dtype=np.int8)
        gdm = msh.geometry.dofmaps[0]
        deg = msh.geometry.cmaps[0].degree
        x = msh.geometry.x[:, :2].copy()
        if displacement is not None:
            V = displacement.function_space
            if V.element.basix_element.degree != deg:
                raise ValueError("displacement must use the solid mesh's geometry degree")
            dofs = V.dofmap.list
            bs = V.dofmap.index_map_bs
            d = displacement.x.array.reshape(-1, bs)[:, :2]
            # geometry node k of a cell and dof k of a same-degree Lagrange space coincide
            x[gdm.ravel()] = msh.geometry.x[gdm.ravel(), :2] + d[dofs.ravel()]
        # local facet i of a triangle is opposite vertex i: vertices (i+1)%3, (i+2)%3,
        # mid-side node 3 + i (P2)
        va = gdm[cells, (loc + 1) % 3]
        vb = gdm[cells, (loc + 2) % 3]
        vo = gdm[cells, loc]
        pa, pb, po = x[va], x[vb], x[vo]
        pm = x[gdm[cells, 3 + loc]] if deg == 2 else 0.5 * (pa + pb)
        # solid on the left: the opposite vertex must be left of a -> b
        cross = (pb[:, 0] - pa[:, 0]) * (po[:, 1] - pa[:, 1]) - \
            (pb[:, 1] - pa[:, 1]) * (po[:, 0] - pa[:, 0])
        flip = cross < 0
        start = np.where(flip[:, None], pb, pa)
        end = np.where(flip[:, None], pa, pb)
        nodes = np.stack([start, pm, end], axis=1)
        gin = msh.geometry.input_global_indices
        ga, gb = np.asarray(gin)[va], np.asarray(gin)[vb]
        gstart, gend = np.where(flip, gb, ga), np.where(flip, ga, gb)
        gfacet = fmap.local_to_global(facets.astype(np.int32))
        cmap = msh.topology.original_cell_index
        gcell = np.asarray(cmap)[cells]
        rows = dict(nodes=nodes.reshape(-1, 6), wet=(tags == wet_tag), gstart=gstart, gend=gend,
                    gfacet=gfacet, gcell=gcell, loc=loc, flip=flip)
        allrows = comm.allgather(rows)
        cat = {k: np.concatenate([r[k] for r in allrows]) for k in rows}
        order = np.argsort(cat["gfacet"], kind="stable")
        cat = {k: v[order] for k, v in cat.items()}
        ns = order.size
        # link: prev[i] is the segment whose end vertex is i's start vertex
        by_end = {int(g): i for i, g in enumerate(cat["gend"])}
        try:
            prev = np.array([by_end[int(g)] for g in cat["gstart"]], dtype=np.int32)
        except KeyError as e:
            raise ValueError("solid boundary is not closed (a boundary vertex has no "
                             "predecessor facet)") from e
        if np.unique(prev).size != ns:
            raise ValueError("solid boundary is not a set of simple closed curves "
                             "(a vertex is shared by more than two boundary facets)")
        return cls(kind=np.full(ns, P2, np.int8), nodes=cat["nodes"].reshape(ns, 3, 2),
                   arc=np.full((ns, 5), np.nan), prev=prev, wet=cat["wet"].astype(bool),
                   solid_id=np.full(ns, solid_id, np.int32), facet=cat["gfacet"].astype(np.int64),
                   solid_cell=cat["gcell"].astype(np.int64),
                   local_facet=cat["loc"].astype(np.int8), flip=cat["flip"].astype(bool))

    def transformed(self, angle_deg: float = 0.0, shift: tuple[float, float] = (0.0, 0.0),
                    about: tuple[float, float] = (0.0, 0.0)) -> SolidBoundary:
        """A rigidly moved copy: rotation by ``angle_deg`` about ``about``, then ``shift``."""
        th = np.radians(angle_deg)
        Q = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        c = np.asarray(about, float)
        sh = np.asarray(shift, float)
        nodes = (self.nodes - c) @ Q.T + c + sh
        arc = self.arc.copy()
        isarc = self.kind == ARC
        arc[isarc, :2] = (arc[isarc, :2] - c) @ Q.T + c + sh
        arc[isarc, 3:5] += th
        out = SolidBoundary(self.kind.copy(), nodes, arc, self.prev.copy(), self.wet.copy(),
                            self.solid_id.copy(), self.facet.copy(), self.solid_cell.copy(),
                            self.local_facet.copy(), self.flip.copy())
        if getattr(self, "_curve_pos", None) is not None:
            out._curve_pos = self._curve_pos
        return out

    @staticmethod
    def merge(parts: list[SolidBoundary]) -> SolidBoundary:
        """Union of several boundaries (e.g. two cilia); segment ids are renumbered."""
        off = np.cumsum([0] + [p.num_segments for p in parts])
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        prev = np.concatenate([p.prev + o for p, o in zip(parts, off)]).astype(np.int32)
        return SolidBoundary(kind=cat("kind"), nodes=cat("nodes"), arc=cat("arc"), prev=prev,
                             wet=cat("wet"), solid_id=cat("solid_id"), facet=cat("facet"),
                             solid_cell=cat("solid_cell"), local_facet=cat("local_facet"),
                             flip=cat("flip"))

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """Point-in-solid by ray casting (parity) along a fixed oblique direction.

        Intended for points not on the boundary (cell centroids); vectorised over
        points x segments in chunks. Points outside the bounding box of all segments are
        outside without a test (tracers far from the solid cost nothing).
        """
        allpts = np.atleast_2d(np.asarray(pts, float))
        result = np.zeros(allpts.shape[0], bool)
        if self.num_segments == 0 or allpts.shape[0] == 0:
            return result
        lo, hi = self.bbox()
        lo, hi = lo.min(axis=0), hi.max(axis=0)
        cand = np.flatnonzero(np.all((allpts >= lo) & (allpts <= hi), axis=1))
        if cand.size == 0:
            return result
        pts = allpts[cand]
        d = np.array([math.cos(0.3141), math.sin(0.3141)])  # oblique: avoids mesh-aligned hits
        nrm = np.array([-d[1], d[0]])
        ns = self.num_segments
        inside = np.zeros(pts.shape[0], bool)
        chunk = max(1, 2_000_000 // max(ns, 1))
        seg_all = np.arange(ns)
        for i0 in range(0, pts.shape[0], chunk):
            p = pts[i0:i0 + chunk]
            m = p.shape[0]
            seg = np.tile(seg_all, m)
            a = np.repeat(p, ns, axis=0)
            roots = self.line_roots(seg, a, np.broadcast_to(nrm, a.shape))
            cnt = np.zeros(m * ns, int)
            for k in range(2):
                t = roots[:, k]
                ok = np.isfinite(t) & (t < 1.0)  # half-open: shared endpoints counted once
                if ok.any():
                    x = self.eval(seg[ok], t[ok])
                    ahead = np.einsum("ij,j->i", x - a[ok], d) > 0
                    cnt[np.flatnonzero(ok)[ahead]] += 1
            inside[i0:i0 + m] = (cnt.reshape(m, ns).sum(axis=1) % 2) == 1
        result[cand] = inside
        return result


def _quadratic_roots(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Real roots of A t^2 + B t + C (numerically stable form); NaN where absent.

    Degenerate (linear) equations give one root; an identically zero equation gives none.
    """
    scale = np.maximum(np.maximum(np.abs(A), np.abs(B)), np.abs(C))
    scale = np.where(scale > 0, scale, 1.0)
    A, B, C = A / scale, B / scale, C / scale
    out = np.full(A.shape + (2,), np.nan)
    lin = np.abs(A) < 1e-13
    with np.errstate(divide="ignore", invalid="ignore"):
        # linear
        bl = lin & (np.abs(B) > 1e-14)
        out[bl, 0] = -C[bl] / B[bl]
        q = ~lin
        disc = B * B - 4 * A * C
        # a tangent touch (disc slightly negative from round-off) gives the double root
        disc = np.where(q & (disc < 0) & (disc > -1e-13), 0.0, disc)
        ok = q & (disc >= 0)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        qq = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1 = np.where(np.abs(qq) > 0, qq / A, -B / (2 * A))
        r2 = np.where(np.abs(qq) > 0, C / qq, -B / (2 * A))
        out[ok, 0] = r1[ok]
        out[ok, 1] = r2[ok]
    return out
