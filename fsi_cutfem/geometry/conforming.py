"""Body-fitted (conforming) meshes of a box with rigid obstacles and flexible solids.

These are the meshes of the moving-mesh ALE reference solver (:mod:`fsi_cutfem.solvers.mbfm`,
thesis section 4.3.1): one triangle mesh of the box whose cells are tagged fluid or solid(i)
and whose fluid and solid parts share the nodes of every fluid-solid interface Gamma_fs (the
mesh *conforms* to the solids). Rigid obstacles are holes: they have no cells, their boundary
is a wall of the fluid.

Two builders:

* :func:`conforming_mesh` -- the general one: a box ``[x0, x1] x [y0, y1]`` with any number of
  rigid obstacles (:class:`Circle`, :class:`Polygon`, :class:`ClosedCurve`: a closed spline
  through given points) and flexible solids (:class:`Cilium`: the straight cilium of
  :func:`fsi_cutfem.geometry.rounded_cilium`, any angle, rounded or flat tip), each clamped to
  a box side or to an obstacle. Built with gmsh's OpenCASCADE kernel: the box, the obstacles
  and the solids are *fragmented* (boolean union keeping every piece), the obstacle pieces
  removed; a cilium's straight sides start a root of one thickness behind its base point, so
  a base point on the floor or on an obstacle's boundary buries the root in the wall, and the
  clamp is exactly the part of the solid's boundary that touches the wall (for a cilium on a
  circle: an arc). Geometry order 2 by default (curved cells: gmsh puts the mid-side nodes on
  the exact curves, boundary length and area errors O(h^4)).
* :func:`channel_with_beam` -- the mesh of thesis figure 4.10 (one beam on the floor of a
  square channel, built with the built-in kernel, affine cells). It is kept as it is, not
  rebuilt through :func:`conforming_mesh`: the stored MBFM reference results and the XFEM
  comparison of ``demos/beam_pressure_drop.py`` are computed on exactly this triangulation
  (tip node, tip size fields), which the OpenCASCADE builder does not reproduce node for
  node. Its beam is the body ``"beam"`` of the same bookkeeping.

Tags (both builders). Cells: ``FLUID`` and ``SOLID_CELLS + i`` for solid i. Facets:
``LEFT``, ``RIGHT``, ``BOTTOM``, ``TOP`` (the fluid part of each box side; values of
:mod:`fsi_cutfem.geometry.background`), then one tag per body: an obstacle's boundary, a
solid's wet boundary (interior facets between fluid and solid cells) and its clamp (exterior
facets where it touches the wall). :attr:`ConformingMesh.tags` names them: ``"left"``,
``"right"``, ``"bottom"``, ``"top"``, ``"<name>"`` (obstacle boundary or solid wet boundary),
``"<name>:clamp"``; :attr:`ConformingMesh.bodies` holds each body's tags, tip and exact
measures.

Mesh size: ``h`` of each body on its boundary (a cilium also ``h_tip`` within one thickness of
its tip), growing linearly with the distance to the body, h + ``growth`` * distance, up to
``h_far`` (gmsh Distance + Threshold fields, the minimum over the bodies). The mesh is
generated on rank 0 and distributed by ``dolfinx.io.gmsh.model_to_mesh`` with shared-facet
ghosting (interface integrals). Bad input (an unknown shape, a body outside the box, bodies
that overlap or touch, a solid attached to nothing, a solid cut in pieces) raises
``ValueError`` on every rank, naming the body. Lengths in metres (any consistent unit works).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import ClassVar

import gmsh
import numpy as np
from mpi4py import MPI

import dolfinx.io.gmsh
import dolfinx.mesh
from fsi_cutfem.geometry.background import BOTTOM, LEFT, RIGHT, TOP
from fsi_cutfem.geometry.shapes import _add_cilium, _cilium_params, gmsh_session

__all__ = ["FLUID", "SOLID_CELLS", "LEFT", "RIGHT", "TOP", "BOTTOM", "CLAMP", "INTERFACE",
           "BOX_SIDES", "Body", "ConformingMesh", "Circle", "Polygon", "ClosedCurve", "Cilium",
           "conforming_mesh", "channel_with_beam"]

FLUID = 1  #: cell tag of fluid cells
SOLID_CELLS = 2  #: cell tag of the (first) solid; solid i of :func:`conforming_mesh`: + i
CLAMP = 5  #: facet tag of the clamped beam base of :func:`channel_with_beam`
INTERFACE = 6  #: facet tag of Gamma_fs of :func:`channel_with_beam`
BODY_TAG0 = 10  #: first facet tag of the bodies of :func:`conforming_mesh`
#: facet tags of the box sides by name
BOX_SIDES = {"left": LEFT, "right": RIGHT, "bottom": BOTTOM, "top": TOP}


def _check_positive(**kw) -> None:
    for k, v in kw.items():
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                       and v > 0):
            raise ValueError(f"{k} must be a finite positive number, got {v!r}")


def _point(p, what: str) -> tuple[float, float]:
    try:
        x, y = (float(c) for c in p)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a point (x, y), got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{what} must be finite, got {p!r}")
    return x, y


# ---------------------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class Circle:
    """A rigid circular obstacle (a hole in the mesh).

    Args:
        center: centre (x, y) (m).
        radius: radius (m, > 0).
        name: the body's name (tags, forces); default ``"obstacle<i>"``.
        h: mesh size on its boundary (m); default 2 pi radius / 24.
    """

    center: tuple[float, float]
    radius: float
    name: str | None = None
    h: float | None = None
    kind: ClassVar[str] = "circle"

    def _resolved(self, what: str) -> "Circle":
        c = _point(self.center, f"{what}: center")
        _check_positive(**{f"{what}: radius": self.radius})
        h = 2.0 * math.pi * self.radius / 24.0 if self.h is None else self.h
        _check_positive(**{f"{what}: h": h})
        return replace(self, center=c, radius=float(self.radius), h=float(h))

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center)
        return c - self.radius, c + self.radius

    def _add(self, occ) -> int:
        return occ.addDisk(self.center[0], self.center[1], 0.0, self.radius, self.radius)

    @property
    def size(self) -> float:
        """Diameter (m)."""
        return 2.0 * self.radius


def _segments_cross(p, q, r, s) -> bool:
    """Proper or touching intersection of the segments pq and rs (2D)."""
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2, d3, d4 = orient(r, s, p), orient(r, s, q), orient(p, q, r), orient(p, q, s)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0)


class _PointBody:
    """Bounding box and size of a body given by ``points`` (Polygon, ClosedCurve). A spline
    through the points may bulge beyond their hull; the OpenCASCADE check after the boolean
    operations catches what this box misses."""

    def bbox(self):
        P = np.asarray(self.points)
        return P.min(axis=0), P.max(axis=0)

    @property
    def size(self) -> float:
        """Smallest extent of the bounding box (m)."""
        lo, hi = self.bbox()
        return float(np.min(hi - lo))


@dataclass(frozen=True)
class Polygon(_PointBody):
    """A rigid polygonal obstacle (a hole in the mesh).

    Args:
        points: its corners (x, y) in order (m), at least 3, a simple (not self-intersecting)
            polygon; the last corner connects to the first.
        name: the body's name; default ``"obstacle<i>"``.
        h: mesh size on its boundary (m); default the shortest side / 4.
    """

    points: tuple
    name: str | None = None
    h: float | None = None
    kind: ClassVar[str] = "polygon"

    def _resolved(self, what: str) -> "Polygon":
        pts = tuple(_point(p, f"{what}: corner {k}") for k, p in enumerate(self.points))
        if len(pts) < 3:
            raise ValueError(f"{what}: a polygon needs at least 3 corners, got {len(pts)}")
        P = np.asarray(pts)
        sides = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
        if np.min(sides) <= 1e-12 * np.max(sides):
            raise ValueError(f"{what}: two consecutive corners coincide")
        n = len(pts)
        for a in range(n):
            for b in range(a + 2, n):
                if a == 0 and b == n - 1:
                    continue  # adjacent through the closing side
                if _segments_cross(P[a], P[(a + 1) % n], P[b], P[(b + 1) % n]):
                    raise ValueError(f"{what}: the polygon intersects itself (sides {a} and "
                                     f"{b})")
        area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
        if abs(area) <= 1e-12 * np.max(sides) ** 2:
            raise ValueError(f"{what}: the polygon has zero area")
        h = float(np.min(sides)) / 4.0 if self.h is None else self.h
        _check_positive(**{f"{what}: h": h})
        return replace(self, points=pts, h=float(h))

    def _add(self, occ) -> int:
        tags = [occ.addPoint(x, y, 0.0) for x, y in self.points]
        lines = [occ.addLine(tags[k], tags[(k + 1) % len(tags)]) for k in range(len(tags))]
        return occ.addPlaneSurface([occ.addCurveLoop(lines)])


@dataclass(frozen=True)
class ClosedCurve(_PointBody):
    """A rigid obstacle bounded by a smooth closed curve: the periodic spline through
    ``points`` (gmsh ``addSpline`` with the first point repeated at the end).

    Args:
        points: at least 3 points (x, y) on the curve, in order (m).
        name: the body's name; default ``"obstacle<i>"``.
        h: mesh size on its boundary (m); default the length of the polygon through the
            points / 32.
    """

    points: tuple
    name: str | None = None
    h: float | None = None
    kind: ClassVar[str] = "closed_curve"

    def _resolved(self, what: str) -> "ClosedCurve":
        pts = tuple(_point(p, f"{what}: point {k}") for k, p in enumerate(self.points))
        if len(pts) < 3:
            raise ValueError(f"{what}: a closed curve needs at least 3 points, got {len(pts)}")
        P = np.asarray(pts)
        sides = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
        if np.min(sides) <= 1e-12 * np.max(sides):
            raise ValueError(f"{what}: two consecutive points coincide")
        h = float(np.sum(sides)) / 32.0 if self.h is None else self.h
        _check_positive(**{f"{what}: h": h})
        return replace(self, points=pts, h=float(h))

    def _add(self, occ) -> int:
        tags = [occ.addPoint(x, y, 0.0) for x, y in self.points]
        curve = occ.addSpline(tags + [tags[0]])
        return occ.addPlaneSurface([occ.addCurveLoop([curve])])


@dataclass(frozen=True)
class Cilium:
    """A flexible straight cilium (beam) with a rounded or flat tip, clamped where its base
    meets a wall: a box side or a rigid obstacle (:func:`fsi_cutfem.geometry.rounded_cilium`'s
    shape; the straight sides continue one thickness behind ``base``, into the wall).

    Args:
        length: from the base point to the tip point along the axis (m, > 0).
        thickness: T_c (m, > 0).
        tip_radius: radius of the tip corners, 0 <= r <= T_c / 2 (default T_c / 2: a
            semicircular tip; 0: flat).
        base: the base point (x, y) on the wall (m): on a box side, or on (or inside) an
            obstacle's boundary.
        angle_deg: direction of the axis from the base (degrees from +x; 90 = up).
        name: the body's name; default ``"solid<i>"``.
        h: mesh size in and around the cilium (m); default T_c / 3.
        h_tip: mesh size within one thickness of the tip point (m); default min(h, r) for
            r > 0, else h.
    """

    length: float
    thickness: float
    tip_radius: float | None = None
    base: tuple[float, float] = (0.0, 0.0)
    angle_deg: float = 90.0
    name: str | None = None
    h: float | None = None
    h_tip: float | None = None
    kind: ClassVar[str] = "cilium"

    def _resolved(self, what: str) -> "Cilium":
        try:
            r, h = _cilium_params(self.length, self.thickness, self.tip_radius, self.h)
        except ValueError as e:
            raise ValueError(f"{what}: {e}") from None
        b = _point(self.base, f"{what}: base")
        ang = float(self.angle_deg)
        if not math.isfinite(ang):
            raise ValueError(f"{what}: angle_deg must be finite, got {self.angle_deg!r}")
        ht = (min(h, r) if r > 0 else h) if self.h_tip is None else self.h_tip
        _check_positive(**{f"{what}: h_tip": ht})
        return replace(self, length=float(self.length), thickness=float(self.thickness),
                       tip_radius=float(r), base=b, angle_deg=ang, h=float(h), h_tip=float(ht))

    @property
    def axis(self) -> np.ndarray:
        a = math.radians(self.angle_deg)
        return np.array([math.cos(a), math.sin(a)])

    @property
    def tip(self) -> np.ndarray:
        """Reference tip point base + length * axis (a mesh node)."""
        return np.asarray(self.base) + self.length * self.axis

    @property
    def size(self) -> float:
        return float(self.thickness)

    def _add(self, occ) -> int:
        _, _, surf = _add_cilium(self.length, self.thickness, self.tip_radius, self.base,
                                 self.angle_deg, self.h, kernel=occ, root=self.thickness,
                                 tip_vertex=True)
        return surf


# ------------------------------------------------------------------------------ the mesh
@dataclass
class Body:
    """One body of a :class:`ConformingMesh`.

    Attributes:
        name: its name (the key in :attr:`ConformingMesh.bodies` and in ``tags``).
        kind: ``"obstacle"`` (rigid, no cells) or ``"solid"`` (flexible, cells).
        shape: the shape it was built from (:class:`Circle`, ..., :class:`Cilium`) or None.
        facet_tag: the obstacle's boundary / the solid's wet boundary Gamma_fs.
        cell_tag: the solid's cells (solids only).
        clamp_tag: the solid's clamped facets (solids only).
        tip: the solid's reference tip point, a mesh node (m).
        thickness: the solid's thickness T_c (m).
        exact_area: area of the exact solid, or of the exact hole of an obstacle (m^2).
        exact_length: length of the exact boundary tagged ``facet_tag`` (m).
        arclength: the exact reference arc length of points on the boundary (m), if known
            (else the solver measures it along the mesh).
    """

    name: str
    kind: str
    shape: object = None
    facet_tag: int = -1
    cell_tag: int | None = None
    clamp_tag: int | None = None
    tip: np.ndarray | None = None
    thickness: float | None = None
    exact_area: float = math.nan
    exact_length: float = math.nan
    arclength: Callable | None = None

    @property
    def is_solid(self) -> bool:
        return self.kind == "solid"

    @property
    def size(self) -> float:
        """A length scale of the body (m): a solid's thickness, an obstacle's size."""
        if self.thickness is not None:
            return float(self.thickness)
        return float(getattr(self.shape, "size", math.sqrt(self.exact_area)))


@dataclass
class ConformingMesh:
    """A box mesh conforming to its bodies, with its tags and exact geometry.

    Attributes:
        mesh: dolfinx mesh (2D triangles, geometry order 1 or 2).
        cell_tags: ``FLUID`` / ``SOLID_CELLS + i`` on every cell.
        facet_tags: box sides, body boundaries, clamps (see the module docstring).
        params: construction parameters (sizes, and the beam's for :func:`channel_with_beam`).
        exact_solid_area: total area of the exact solids (m^2).
        exact_interface_length: total length of the exact wet solid boundaries (m).
        bodies: the bodies by name (obstacles first, in the order given).
        tags: facet tags by name: ``"left"``, ``"right"``, ``"bottom"``, ``"top"``, each body's
            name, ``"<solid>:clamp"``.
        box: ((x0, y0), (x1, y1)) (m).
        exact_fluid_area: area of the exact fluid region (m^2).
    """

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags
    params: dict = field(default_factory=dict)
    exact_solid_area: float = math.nan
    exact_interface_length: float = math.nan
    bodies: dict = field(default_factory=dict)
    tags: dict = field(default_factory=dict)
    box: tuple = ((0.0, 0.0), (1.0, 1.0))
    exact_fluid_area: float = math.nan

    @property
    def solids(self) -> list[Body]:
        """The flexible solids, in cell-tag order."""
        return [b for b in self.bodies.values() if b.is_solid]

    @property
    def obstacles(self) -> list[Body]:
        return [b for b in self.bodies.values() if not b.is_solid]

    def body(self, name: str | None = None, solid: bool = False) -> Body:
        """The body called ``name``; without a name the only solid (``solid=True``) or the
        only body. Raises ``ValueError`` naming the known bodies otherwise."""
        pool = self.solids if solid else list(self.bodies.values())
        if name is None:
            if len(pool) != 1:
                raise ValueError(f"the mesh has {len(pool)} {'solids' if solid else 'bodies'} "
                                 f"({[b.name for b in pool]}): name one")
            return pool[0]
        if name not in self.bodies or (solid and not self.bodies[name].is_solid):
            raise ValueError(f"unknown {'solid' if solid else 'body'} {name!r}; known: "
                             f"{[b.name for b in pool]}")
        return self.bodies[name]

    @property
    def tip(self) -> np.ndarray:
        """Reference tip point (m) of the only solid."""
        return np.asarray(self.body(solid=True).tip)

    @property
    def length_scale(self) -> float:
        """The smallest body size (m): solid thickness, else obstacle size, else the box's
        smaller side (scales of the solver's row scaling)."""
        sizes = [b.size for b in self.solids] or [b.size for b in self.obstacles]
        if sizes:
            return float(min(sizes))
        (x0, y0), (x1, y1) = self.box
        return float(min(x1 - x0, y1 - y0))

    def reference_arclength(self, X: np.ndarray) -> np.ndarray:
        """Arc length (m) along the exact reference Gamma_fs of the beam of
        :func:`channel_with_beam` of the points X (n, 2), measured from the left base corner
        (x_base - T/2, 0) up the left side, over the tip, down to the right base corner.
        Points off the curve are projected onto the nearest piece."""
        p = self.params
        if "tip_radius" not in p or "x_base" not in p:
            raise ValueError("reference_arclength is the beam's of channel_with_beam; use "
                             "Body.arclength or the solver's interface_fields")
        T2, L, r, xb = 0.5 * p["thickness"], p["length"], p["tip_radius"], p["x_base"]
        X = np.atleast_2d(np.asarray(X, dtype=float))[:, :2]
        x, y = X[:, 0] - xb, X[:, 1]
        side = L - r
        arc = 0.5 * math.pi * r
        flat = 2.0 * (T2 - r)
        s = np.empty(len(X))
        for i in range(len(X)):
            xi, yi = x[i], y[i]
            if yi <= side:
                s[i] = yi if xi < 0 else 2 * side + 2 * arc + flat - yi
                continue
            if xi < -T2 + r:  # left arc, centre (-T2 + r, side), from angle pi to pi/2
                th = math.atan2(yi - side, xi - (-T2 + r))
                s[i] = side + r * (math.pi - min(max(th, 0.5 * math.pi), math.pi))
            elif xi > T2 - r:  # right arc, centre (T2 - r, side), from angle pi/2 to 0
                th = math.atan2(yi - side, xi - (T2 - r))
                s[i] = side + arc + flat + r * (0.5 * math.pi - min(max(th, 0.0), 0.5 * math.pi))
            else:
                s[i] = side + arc + (xi + T2 - r)
        return s


# ------------------------------------------------------------------------ general builder
OBSTACLE_SHAPES = (Circle, Polygon, ClosedCurve)
SOLID_SHAPES = (Cilium,)


class _GeometryError(ValueError):
    """Bad geometry found while building the gmsh model (raised on every rank)."""


def _validate(box, obstacles, solids, h_far, growth, order):
    """Checks every rank can make before gmsh: returns the resolved shapes and names."""
    try:
        (x0, y0), (x1, y1) = box
        x0, y0, x1, y1 = (float(v) for v in (x0, y0, x1, y1))
    except (TypeError, ValueError):
        raise ValueError(f"box must be ((x0, y0), (x1, y1)), got {box!r}") from None
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or not (x1 > x0 and y1 > y0):
        raise ValueError(f"box must have x1 > x0 and y1 > y0 (finite), got {box!r}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2 (geometry order), got {order!r}")
    _check_positive(growth=growth)
    h_far = min(x1 - x0, y1 - y0) / 10.0 if h_far is None else h_far
    _check_positive(h_far=h_far)
    obstacles, solids = list(obstacles), list(solids)
    res_o, res_s, names = [], [], []
    for kind, items, allowed, out in (("obstacle", obstacles, OBSTACLE_SHAPES, res_o),
                                      ("solid", solids, SOLID_SHAPES, res_s)):
        for i, sh in enumerate(items):
            if not isinstance(sh, allowed):
                raise TypeError(f"{kind} {i} must be one of "
                                f"{[c.__name__ for c in allowed]}, got {type(sh).__name__}")
            name = f"{kind}{i}" if sh.name is None else sh.name
            if not (isinstance(name, str) and name and ":" not in name):
                raise ValueError(f"{kind} {i}: name must be a non-empty string without ':', "
                                 f"got {name!r}")
            if name in BOX_SIDES or name in names:
                raise ValueError(f"{kind} {i}: name {name!r} is already used (box sides "
                                 f"{list(BOX_SIDES)}, bodies {names})")
            names.append(name)
            r = replace(sh._resolved(f"{kind} {name!r}"), name=name)
            if sh.h is None:  # a default size never exceeds h_far
                r = replace(r, h=min(r.h, h_far))
            if isinstance(r, Cilium) and sh.h_tip is None:
                r = replace(r, h_tip=min(r.h_tip, r.h))
            hs = [r.h] + ([r.h_tip] if isinstance(r, Cilium) else [])
            if max(hs) > h_far:
                raise ValueError(f"{kind} {name!r}: mesh size {max(hs):g} exceeds h_far = "
                                 f"{h_far:g}")
            out.append(r)
    lo_box, hi_box = np.array([x0, y0]), np.array([x1, y1])
    for ob in res_o:
        lo, hi = ob.bbox()
        if not (np.all(lo > lo_box) and np.all(hi < hi_box)):
            raise ValueError(f"obstacle {ob.name!r} ({ob.kind}, bounding box "
                             f"{lo.tolist()}..{hi.tolist()}) is not inside the box "
                             f"{lo_box.tolist()}..{hi_box.tolist()}: move it or enlarge the box")
    for i, ob in enumerate(res_o):  # circles: the analytic overlap test (others: gmsh's)
        for ob2 in res_o[:i]:
            if isinstance(ob, Circle) and isinstance(ob2, Circle):
                dist = math.dist(ob.center, ob2.center)
                if dist <= ob.radius + ob2.radius:
                    raise ValueError(f"obstacles {ob2.name!r} and {ob.name!r} overlap or touch "
                                     f"(centre distance {dist:g} <= radius sum "
                                     f"{ob.radius + ob2.radius:g})")
    for so in res_s:
        tip = so.tip
        if not (np.all(tip > lo_box) and np.all(tip < hi_box)):
            raise ValueError(f"solid {so.name!r}: its tip {tip.tolist()} is outside the box "
                             f"{lo_box.tolist()}..{hi_box.tolist()}")
        base = np.asarray(so.base)
        if not (np.all(base >= lo_box) and np.all(base <= hi_box)):
            raise ValueError(f"solid {so.name!r}: its base {base.tolist()} is outside the box")
    return (x0, y0, x1, y1), float(h_far), float(growth), res_o, res_s


def _curve_midpoint(c: int) -> np.ndarray:
    lo, hi = gmsh.model.getParametrizationBounds(1, c)
    return np.asarray(gmsh.model.getValue(1, c, [0.5 * (lo[0] + hi[0])]))[:2]


def _build_model(box, h_far, growth, order, obstacles, solids) -> dict:
    """Rank 0: the gmsh model (OpenCASCADE, fragmented, obstacles removed), physical groups,
    size fields and mesh. Returns the bookkeeping broadcast to all ranks."""
    x0, y0, x1, y1 = box
    occ = gmsh.model.occ
    s_box = occ.addRectangle(x0, y0, 0.0, x1 - x0, y1 - y0)
    tools = [(2, ob._add(occ)) for ob in obstacles] + [(2, so._add(occ)) for so in solids]
    if tools:
        _, omap = occ.fragment([(2, s_box)], tools)
    else:
        omap = [[(2, s_box)]]
    occ.synchronize()
    no = len(obstacles)
    box_out = {t for _, t in omap[0]}
    obs_out = [{t for _, t in omap[1 + k]} for k in range(no)]
    sol_out = [{t for _, t in omap[1 + no + i]} for i in range(len(solids))]
    all_obs = set().union(*obs_out) if obs_out else set()
    for k in range(no):
        for l in range(k):
            if obs_out[k] & obs_out[l]:
                raise _GeometryError(f"obstacles {obstacles[l].name!r} and "
                                     f"{obstacles[k].name!r} overlap")
        if not obs_out[k] <= box_out:
            raise _GeometryError(f"obstacle {obstacles[k].name!r} reaches outside the box")
    for i, so in enumerate(solids):
        for j in range(i):
            if sol_out[i] & sol_out[j]:
                raise _GeometryError(f"solids {solids[j].name!r} and {so.name!r} overlap")
    pieces = []
    for i, so in enumerate(solids):
        p = (sol_out[i] & box_out) - all_obs
        if len(p) != 1:
            raise _GeometryError(
                f"solid {so.name!r} is {'entirely inside an obstacle' if not p else 'cut in '
                f'{len(p)} pieces by an obstacle or the box'}: check its base, angle and "
                f"length")
        pieces.append(p.pop())
    outside = set().union(*sol_out) - box_out if sol_out else set()
    fluid = box_out - all_obs - set(pieces)
    if len(fluid) != 1:
        raise _GeometryError(f"the bodies split the fluid into {len(fluid)} regions (it must be "
                             f"one connected region)")
    fluid = fluid.pop()

    # classify the curves by the surfaces on either side
    owner = {fluid: ("fluid", None)}
    for k, s in enumerate(obs_out):
        owner.update({t: ("obstacle", k) for t in s})
    owner.update({t: ("solid", i) for i, t in enumerate(pieces)})
    owner.update({t: ("outside", None) for t in outside})
    sides = {n: [] for n in BOX_SIDES}
    obs_curves = [[] for _ in obstacles]
    wet = [[] for _ in solids]
    clamp = [[] for _ in solids]
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    for _, c in gmsh.model.getEntities(1):
        up = [owner[int(s)] for s in gmsh.model.getAdjacencies(1, c)[0]]
        kinds = sorted(k for k, _ in up)
        sol = [i for k, i in up if k == "solid"]
        if len(sol) == 2:
            raise _GeometryError(f"solids {solids[sol[0]].name!r} and {solids[sol[1]].name!r} "
                                 f"touch")
        if kinds == ["fluid"]:
            m = _curve_midpoint(c)
            for n, ok in (("left", abs(m[0] - x0) < tol), ("right", abs(m[0] - x1) < tol),
                          ("bottom", abs(m[1] - y0) < tol), ("top", abs(m[1] - y1) < tol)):
                if ok:
                    sides[n].append(c)
                    break
            else:
                raise _GeometryError(f"a fluid boundary curve through {m.tolist()} lies on no "
                                     f"box side and no body")
        elif "fluid" in kinds and sol:
            wet[sol[0]].append(c)
        elif "fluid" in kinds and "obstacle" in kinds:
            obs_curves[next(i for k, i in up if k == "obstacle")].append(c)
        elif sol:  # a solid against an obstacle, outside the box, or on a box side
            clamp[sol[0]].append(c)
    for k, ob in enumerate(obstacles):
        if not obs_curves[k]:
            raise _GeometryError(f"obstacle {ob.name!r} touches no fluid (inside a solid?)")
    for i, so in enumerate(solids):
        if not clamp[i]:
            raise _GeometryError(f"solid {so.name!r} is attached to nothing: its base "
                                 f"{list(so.base)} must lie on a box side or on an obstacle's "
                                 f"boundary")
        if not wet[i]:
            raise _GeometryError(f"solid {so.name!r} touches no fluid")
        # the tip must be a vertex on the wet boundary
        t = so.tip
        e = 1e-9 * max(x1 - x0, y1 - y0)
        pts = gmsh.model.getEntitiesInBoundingBox(t[0] - e, t[1] - e, -e, t[0] + e, t[1] + e,
                                                  e, dim=0)
        on_wet = [p for _, p in pts
                  if set(gmsh.model.getAdjacencies(0, p)[0].tolist()) & set(wet[i])]
        if not on_wet:
            raise _GeometryError(f"solid {so.name!r}: its tip {t.tolist()} is not on its wet "
                                 f"boundary (inside an obstacle or another solid?)")
    # exact measures (OpenCASCADE masses of the exact CAD entities)
    mass = lambda d, ts: float(sum(occ.getMass(d, t) for t in ts))  # noqa: E731
    info = dict(fluid_area=mass(2, [fluid]),
                obstacle_area=[mass(2, s) for s in obs_out],
                obstacle_length=[mass(1, cs) for cs in obs_curves],
                solid_area=[mass(2, [p]) for p in pieces],
                wet_length=[mass(1, cs) for cs in wet],
                clamp_length=[mass(1, cs) for cs in clamp])
    removed = [(2, t) for t in sorted(all_obs | outside)]
    if removed:
        gmsh.model.removeEntities(removed, recursive=True)

    # physical groups
    gmsh.model.addPhysicalGroup(2, [fluid], FLUID, name="fluid")
    for i, (so, p) in enumerate(zip(solids, pieces)):
        gmsh.model.addPhysicalGroup(2, [p], SOLID_CELLS + i, name=so.name)
    tags = {}
    for n, cs in sides.items():
        if cs:
            gmsh.model.addPhysicalGroup(1, cs, BOX_SIDES[n], name=n)
        tags[n] = BOX_SIDES[n]
    t = BODY_TAG0
    for k, ob in enumerate(obstacles):
        gmsh.model.addPhysicalGroup(1, obs_curves[k], t, name=ob.name)
        tags[ob.name] = t
        t += 1
    for i, so in enumerate(solids):
        gmsh.model.addPhysicalGroup(1, wet[i], t, name=so.name)
        gmsh.model.addPhysicalGroup(1, clamp[i], t + 1, name=f"{so.name}:clamp")
        tags[so.name], tags[f"{so.name}:clamp"] = t, t + 1
        t += 2
    info["tags"] = tags

    # size fields: h on each body, h + growth * distance away from it, capped at h_far
    fd = gmsh.model.mesh.field
    fields = []

    def threshold(dist_field, h, d0):
        th = fd.add("Threshold")
        fd.setNumber(th, "InField", dist_field)
        fd.setNumber(th, "SizeMin", h)
        fd.setNumber(th, "SizeMax", h_far)
        fd.setNumber(th, "DistMin", d0)
        fd.setNumber(th, "DistMax", d0 + max(h_far - h, 0.0) / growth + 1e-12 * h_far)
        fields.append(th)

    body_curves = [(ob.h, obs_curves[k]) for k, ob in enumerate(obstacles)]
    body_curves += [(so.h, wet[i] + clamp[i]) for i, so in enumerate(solids)]
    for h, cs in body_curves:
        f = fd.add("Distance")
        fd.setNumbers(f, "CurvesList", cs)
        longest = max(occ.getMass(1, c) for c in cs)
        fd.setNumber(f, "Sampling", int(min(4000, max(20, math.ceil(2.0 * longest / h)))))
        threshold(f, h, 0.0)
    for so in solids:  # the tip: h_tip within one thickness of the tip point
        if so.h_tip < so.h:
            e = 1e-9 * max(x1 - x0, y1 - y0)
            tp = so.tip
            vs = gmsh.model.getEntitiesInBoundingBox(tp[0] - e, tp[1] - e, -e, tp[0] + e,
                                                    tp[1] + e, e, dim=0)
            f = fd.add("Distance")
            fd.setNumbers(f, "PointsList", [p for _, p in vs])
            threshold(f, so.h_tip, so.thickness)
    if fields:
        fmin = fd.add("Min")
        fd.setNumbers(fmin, "FieldsList", fields)
        fd.setAsBackgroundMesh(fmin)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h_far)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.model.mesh.generate(2)
    if order == 2:
        gmsh.model.mesh.setOrder(2)
    return info


def conforming_mesh(
    box=((0.0, 0.0), (1.0, 1.0)),
    obstacles=(),
    solids=(),
    *,
    h_far: float | None = None,
    growth: float = 0.2,
    order: int = 2,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> ConformingMesh:
    """Body-fitted mesh of a box with rigid obstacles (holes) and flexible solids.

    Example (a cylinder in a channel with a flap clamped to the floor behind it)::

        geo = conforming_mesh(((0, 0), (4e-3, 1e-3)),
                              obstacles=[Circle((1e-3, 5e-4), 1.5e-4, name="cylinder")],
                              solids=[Cilium(4e-4, 4e-5, base=(2e-3, 0), name="flap")])
        geo.tags   # {'left': 1, 'right': 2, 'bottom': 3, 'top': 4, 'cylinder': 10,
                   #  'flap': 11, 'flap:clamp': 12}

    Args:
        box: ((x0, y0), (x1, y1)) (m).
        obstacles: rigid obstacles, :class:`Circle`, :class:`Polygon` or :class:`ClosedCurve`,
            strictly inside the box, not overlapping or touching each other.
        solids: flexible solids (:class:`Cilium`), each clamped to a box side or an
            obstacle, not overlapping or touching each other.
        h_far: the largest mesh size (m), away from the bodies; default the box's smaller
            side / 10. A body's default h is capped at it; a given h must not exceed it.
        growth: growth rate of the mesh size with the distance from a body (> 0).
        order: geometry order (2: curved cells on the exact curves; 1: affine).
        comm: communicator to distribute the mesh on.

    Returns:
        The :class:`ConformingMesh` (``bodies`` in the order obstacles, solids).

    Raises:
        ValueError: bad sizes, names, shapes, or a body outside the box, overlapping or
            touching bodies, a solid attached to nothing or cut in pieces (on every rank).
        TypeError: an obstacle or solid of an unknown type.
    """
    bx, h_far, growth, obstacles, solids = _validate(box, obstacles, solids, h_far, growth, order)
    with gmsh_session("fsi_cutfem_conforming"):
        info, err = None, None
        if comm.rank == 0:
            try:
                info = _build_model(bx, h_far, growth, order, obstacles, solids)
            except _GeometryError as e:
                err = str(e)
            except Exception as e:  # a gmsh failure: report it on every rank
                err = f"gmsh could not build the geometry: {type(e).__name__}: {e}"
        err = comm.bcast(err, root=0)
        if err is not None:
            raise ValueError(err)
        info = comm.bcast(info, root=0)
        part = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, 2)
        data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2, partitioner=part)
    tags = info["tags"]
    bodies = {}
    for k, ob in enumerate(obstacles):
        bodies[ob.name] = Body(ob.name, "obstacle", ob, facet_tag=tags[ob.name],
                               exact_area=info["obstacle_area"][k],
                               exact_length=info["obstacle_length"][k])
    for i, so in enumerate(solids):
        bodies[so.name] = Body(so.name, "solid", so, facet_tag=tags[so.name],
                               cell_tag=SOLID_CELLS + i, clamp_tag=tags[f"{so.name}:clamp"],
                               tip=so.tip, thickness=so.thickness,
                               exact_area=info["solid_area"][i],
                               exact_length=info["wet_length"][i])
    params = dict(box=((bx[0], bx[1]), (bx[2], bx[3])), h_far=h_far, growth=growth, order=order,
                  H=bx[3] - bx[1], W=bx[2] - bx[0])
    return ConformingMesh(data.mesh, data.cell_tags, data.facet_tags, params,
                          exact_solid_area=float(sum(info["solid_area"])),
                          exact_interface_length=float(sum(info["wet_length"])),
                          bodies=bodies, tags=tags, box=params["box"],
                          exact_fluid_area=info["fluid_area"])


# --------------------------------------------------------------------- thesis beam builder
def channel_with_beam(
    H: float = 0.01,
    W: float | None = None,
    length: float | None = None,
    thickness: float | None = None,
    tip_radius: float | None = None,
    x_base: float | None = None,
    h_beam: float | None = None,
    h_tip: float | None = None,
    h_far: float | None = None,
    growth: float = 0.15,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> ConformingMesh:
    """Channel [0, W] x [0, H] with a beam clamped at the floor, meshed conformingly (fig. 4.10).

    Defaults are the thesis case of section 4.5.2: W = H, length = 0.5 H, thickness = 0.02 H,
    tip_radius = 0.0099 H, x_base = W / 2, h_beam = thickness / 4, h_tip = tip_radius / 6,
    h_far = H / 20.

    The beam stands on the floor y = 0 centred at x = ``x_base``; its two tip corners are
    quarter circles of radius ``tip_radius`` (thesis: 0.0099 H with a thickness of 0.02 H,
    which leaves a straight top of 0.0002 H; a node sits at its centre, the *tip point*
    (x_base, length)). Facet tags: ``LEFT``, ``RIGHT``, ``TOP``, ``BOTTOM`` (the fluid part of
    the floor), ``CLAMP`` (the beam's base), ``INTERFACE`` (the wet beam boundary). Mesh size
    ``h_beam`` on the beam sides, ``h_tip`` within 3 tip radii of the tip corners, growing
    linearly with the distance from the beam to ``h_far``. Built-in kernel (Frontal-Delaunay),
    geometry order 1 (affine cells): the arcs are approximated by chords of length <= h_tip
    (area error <= r h_tip^2 / 6 per arc).

    Args:
        H: channel height (m, > 0).
        W: channel length (m).
        length: beam length L (< H).
        thickness: beam thickness T_c.
        tip_radius: tip corner radius r, 0 < r < thickness / 2 (a straight top must remain:
            the tip node sits on it).
        x_base: x of the beam axis (T_c / 2 < x_base < W - T_c / 2).
        h_beam: mesh size on the beam sides (m).
        h_tip: mesh size near the tip (m), within 3 r of the tip corners.
        h_far: largest mesh size (m), away from the beam.
        growth: mesh-size growth rate with the distance d from the beam, h = h_beam + growth d
            (capped at h_far).
        comm: communicator to distribute the mesh on.

    Returns:
        The :class:`ConformingMesh`, whose one body is the solid ``"beam"`` (tags
        ``"beam"`` = ``INTERFACE``, ``"beam:clamp"`` = ``CLAMP``).
    """
    W = H if W is None else W
    length = 0.5 * H if length is None else length
    thickness = 0.02 * H if thickness is None else thickness
    r = 0.0099 * H if tip_radius is None else tip_radius
    x_base = 0.5 * W if x_base is None else x_base
    h_beam = thickness / 4 if h_beam is None else h_beam
    h_tip = r / 6 if h_tip is None else h_tip
    h_far = H / 20 if h_far is None else h_far
    _check_positive(H=H, W=W, length=length, thickness=thickness, tip_radius=r, h_beam=h_beam,
                    h_tip=h_tip, h_far=h_far, growth=growth)
    T2 = 0.5 * thickness
    if not r < T2:
        raise ValueError(f"tip_radius must be < thickness/2 = {T2} (a straight top carries the "
                         f"tip node), got {r}")
    if not length < H:
        raise ValueError(f"length must be < H = {H}, got {length}")
    if not (T2 < x_base < W - T2):
        raise ValueError(f"x_base must be in ({T2}, {W - T2}), got {x_base}")
    if h_tip > h_beam or h_beam > h_far:
        raise ValueError(f"need h_tip <= h_beam <= h_far, got {h_tip}, {h_beam}, {h_far}")

    with gmsh_session("fsi_cutfem_conforming"):
        if comm.rank == 0:
            geo = gmsh.model.geo
            xl, xr, side = x_base - T2, x_base + T2, length - r
            P = lambda x, y: geo.addPoint(x, y, 0.0)  # noqa: E731  (sizes come from fields)
            c0, c1, c2, c3 = P(0, 0), P(W, 0), P(W, H), P(0, H)
            b0, b1 = P(xl, 0), P(xr, 0)
            sl, sr = P(xl, side), P(xr, side)
            cl, cr = P(xl + r, side), P(xr - r, side)
            tl, tr, tc = P(xl + r, length), P(xr - r, length), P(x_base, length)
            # beam boundary, oriented from the left base corner over the tip to the right one
            left = geo.addLine(b0, sl)
            arc_l = geo.addCircleArc(sl, cl, tl)
            top_l = geo.addLine(tl, tc)
            top_r = geo.addLine(tc, tr)
            arc_r = geo.addCircleArc(tr, cr, sr)
            right = geo.addLine(sr, b1)
            wet = [left, arc_l, top_l, top_r, arc_r, right]
            clamp = geo.addLine(b1, b0)
            floor_l, floor_r = geo.addLine(c0, b0), geo.addLine(b1, c1)
            wall_r, wall_t, wall_l = geo.addLine(c1, c2), geo.addLine(c2, c3), geo.addLine(c3, c0)
            solid_loop = geo.addCurveLoop([clamp, *wet])
            fluid_loop = geo.addCurveLoop([floor_l, *wet, floor_r, wall_r, wall_t, wall_l])
            s_solid = geo.addPlaneSurface([solid_loop])
            s_fluid = geo.addPlaneSurface([fluid_loop])
            geo.synchronize()
            gmsh.model.addPhysicalGroup(2, [s_fluid], FLUID, name="fluid")
            gmsh.model.addPhysicalGroup(2, [s_solid], SOLID_CELLS, name="solid")
            gmsh.model.addPhysicalGroup(1, [wall_l], LEFT, name="left")
            gmsh.model.addPhysicalGroup(1, [wall_r], RIGHT, name="right")
            gmsh.model.addPhysicalGroup(1, [wall_t], TOP, name="top")
            gmsh.model.addPhysicalGroup(1, [floor_l, floor_r], BOTTOM, name="bottom")
            gmsh.model.addPhysicalGroup(1, [clamp], CLAMP, name="clamp")
            gmsh.model.addPhysicalGroup(1, wet, INTERFACE, name="interface")
            # size fields: distance to the beam sides and to the tip
            fd = gmsh.model.mesh.field
            f_beam = fd.add("Distance")
            fd.setNumbers(f_beam, "CurvesList", [left, right, clamp])
            fd.setNumber(f_beam, "Sampling", 400)
            f_tipd = fd.add("Distance")
            fd.setNumbers(f_tipd, "CurvesList", [arc_l, top_l, top_r, arc_r])
            fd.setNumber(f_tipd, "Sampling", 100)
            th_b = fd.add("Threshold")
            fd.setNumber(th_b, "InField", f_beam)
            fd.setNumber(th_b, "SizeMin", h_beam)
            fd.setNumber(th_b, "SizeMax", h_far)
            fd.setNumber(th_b, "DistMin", 0.0)
            fd.setNumber(th_b, "DistMax", (h_far - h_beam) / growth)
            th_t = fd.add("Threshold")
            fd.setNumber(th_t, "InField", f_tipd)
            fd.setNumber(th_t, "SizeMin", h_tip)
            fd.setNumber(th_t, "SizeMax", h_far)
            fd.setNumber(th_t, "DistMin", 3.0 * r)
            fd.setNumber(th_t, "DistMax", 3.0 * r + (h_far - h_tip) / growth)
            fmin = fd.add("Min")
            fd.setNumbers(fmin, "FieldsList", [th_b, th_t])
            fd.setAsBackgroundMesh(fmin)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
            gmsh.option.setNumber("Mesh.Algorithm", 6)
            gmsh.model.mesh.generate(2)
        # shared-facet ghosting: Gamma_fs is an interior-facet (dS) integral for the solver
        part = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, 2)
        data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2, partitioner=part)
    area = thickness * length - (4.0 - math.pi) * r * r / 2.0
    perim = 2 * length + thickness - 4 * r + math.pi * r
    params = dict(H=H, W=W, length=length, thickness=thickness, tip_radius=r, x_base=x_base,
                  h_beam=h_beam, h_tip=h_tip, h_far=h_far, growth=growth)
    beam = Body("beam", "solid", None, facet_tag=INTERFACE, cell_tag=SOLID_CELLS,
                clamp_tag=CLAMP, tip=np.array([x_base, length]), thickness=thickness,
                exact_area=area, exact_length=perim)
    cm = ConformingMesh(data.mesh, data.cell_tags, data.facet_tags, params, area, perim,
                        bodies={"beam": beam},
                        tags={**BOX_SIDES, "beam": INTERFACE, "beam:clamp": CLAMP},
                        box=((0.0, 0.0), (W, H)), exact_fluid_area=W * H - area)
    beam.arclength = cm.reference_arclength
    return cm
