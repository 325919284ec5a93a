"""gmsh builders for the solid meshes: straight cilium with rounded tip (one, or several in one
mesh), curled cilium, disk.

Every builder meshes on rank 0 with gmsh's built-in kernel, distributes the mesh with
``dolfinx.io.gmsh.model_to_mesh`` and returns a :class:`SolidMesh` with facet tags
``CLAMPED`` (facets attached to the wall) and ``WET`` (facets in contact with fluid). The
geometry order (1 or 2) is selectable; with ``order=2`` gmsh places the mid-side nodes on the
exact curves, so straight parts are exact and arcs are approximated to O(h^4) in area.

Lengths are in the caller's units (the thesis uses either SI or units of the channel height H).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import gmsh
import numpy as np
from mpi4py import MPI

import dolfinx.io.gmsh
import dolfinx.mesh

__all__ = ["CLAMPED", "WET", "SOLID", "SolidMesh", "rounded_cilium", "cilia", "curled_cilium",
           "disk"]

SOLID = 1  #: cell tag of the solid
CLAMPED = 1  #: facet tag of clamped (wall-attached) facets
WET = 2  #: facet tag of facets wetted by the fluid


@dataclass
class SolidMesh:
    """A solid's mesh with its tags and the exact geometry it discretises.

    Attributes:
        mesh: the dolfinx mesh (2D, triangles, geometry order 1 or 2).
        cell_tags: cell tags (all cells ``SOLID``; cilium i of :func:`cilia` has ``SOLID + i``).
        facet_tags: facet tags, ``CLAMPED`` or ``WET`` on every exterior facet.
        kind: ``"rounded_cilium"``, ``"cilia"``, ``"curled_cilium"`` or ``"disk"``.
        params: the construction parameters (lengths, centre, ...).
        exact_area: area of the exact (curved) geometry.
        exact_perimeter: length of the exact boundary.
    """

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags
    kind: str
    params: dict = field(default_factory=dict)
    exact_area: float = math.nan
    exact_perimeter: float = math.nan


@contextlib.contextmanager
def gmsh_session(name: str = "fsi_cutfem_solid"):
    """Initialise gmsh for one model and finalise it afterwards (unless already initialised)."""
    owns = not gmsh.isInitialized()
    if owns:
        gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(name)
    try:
        yield
    finally:
        gmsh.model.remove()
        if owns:
            gmsh.finalize()


def _check_positive(**kw: float) -> None:
    for k, v in kw.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{k} must be a finite positive number, got {v!r}")


def _check_order(order: int) -> None:
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2 (geometry order of the solid mesh), got {order!r}")


def _mesh_and_distribute(comm: MPI.Comm, h: float, order: int, curve_loop_builder) -> tuple:
    """Build the model on rank 0.

    ``curve_loop_builder`` returns (clamped, wet) curve ids, or (clamped, wet, groups) with
    ``groups`` = {cell tag: surface ids} (default: every surface tagged ``SOLID``).
    """
    with gmsh_session():
        if comm.rank == 0:
            clamped, wet, *groups = curve_loop_builder()
            gmsh.model.geo.synchronize()
            if groups:
                for tag, surfs in groups[0].items():
                    gmsh.model.addPhysicalGroup(2, surfs, tag, name=f"solid_{tag}")
            else:
                surfaces = [s for _, s in gmsh.model.getEntities(2)]
                gmsh.model.addPhysicalGroup(2, surfaces, SOLID, name="solid")
            if clamped:
                gmsh.model.addPhysicalGroup(1, clamped, CLAMPED, name="clamped")
            gmsh.model.addPhysicalGroup(1, wet, WET, name="wet")
            gmsh.option.setNumber("Mesh.MeshSizeMax", h)
            gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
            gmsh.option.setNumber("Mesh.Algorithm", 6)
            gmsh.model.mesh.generate(2)
            if order == 2:
                gmsh.model.mesh.setOrder(2)
        data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    return data.mesh, data.cell_tags, data.facet_tags


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _cilium_params(length: float, thickness: float, tip_radius: float | None,
                   h: float | None) -> tuple[float, float]:
    """Validated (tip radius, mesh size) of a rounded cilium."""
    _check_positive(length=length, thickness=thickness)
    r = 0.5 * thickness if tip_radius is None else float(tip_radius)
    if not (0.0 <= r <= 0.5 * thickness * (1 + 1e-12)):
        raise ValueError(f"tip_radius must be in [0, thickness/2] = [0, {0.5 * thickness}], got {r}")
    r = min(r, 0.5 * thickness)
    if r >= length:
        raise ValueError(f"tip_radius ({r}) must be smaller than length ({length})")
    h = thickness / 3 if h is None else h
    _check_positive(h=h)
    return r, h


def _add_cilium(length: float, thickness: float, r: float, base, angle_deg: float,
                h: float, kernel=None, root: float = 0.0,
                tip_vertex: bool = False) -> tuple[int, list[int], int]:
    """Add one rounded cilium to a gmsh CAD kernel: (base curve, wet curves, surface).

    Args:
        kernel: ``gmsh.model.geo`` (default) or ``gmsh.model.occ`` (same calls).
        root: the straight sides start ``root`` behind the base point (along -axis); the
            body-fitted channel builder (:mod:`fsi_cutfem.geometry.conforming`) buries this
            root in the wall or obstacle it clamps the cilium to. 0: the base facet passes
            through ``base``.
        tip_vertex: put a vertex at the tip point (0, length) of the axis (splits the top line
            of a flat or rounded-corner tip; the semicircular tip has one anyway).
    """
    t2 = 0.5 * thickness
    Q = _rot(math.radians(angle_deg - 90.0))
    b = np.asarray(base, dtype=float)
    # the tip arcs get a finer size so P2 arcs stay accurate (the rest of the mesh uses h)
    h_tip = min(h, 0.5 * r) if r > 0 else h
    geo = gmsh.model.geo if kernel is None else kernel

    def P(x, y, lc=h):  # local (x across, y along the axis) -> gmsh point
        gx, gy = b + Q @ np.array([x, y])
        return geo.addPoint(gx, gy, 0.0, lc)

    def top_line(a, c):  # the flat top, split at the tip point when asked
        if not tip_vertex:
            return [geo.addLine(a, c)]
        m = P(0.0, length, h_tip)
        return [geo.addLine(a, m), geo.addLine(m, c)]

    p0, p1 = P(-t2, -root), P(t2, -root)
    base_l = geo.addLine(p0, p1)
    if r > 0:
        p2 = P(t2, length - r, h_tip)
        c_r = P(t2 - r, length - r, h_tip)
        c_l = P(-t2 + r, length - r, h_tip)
        p5 = P(-t2, length - r, h_tip)
        right = geo.addLine(p1, p2)
        if r < t2:
            p3, p4 = P(t2 - r, length, h_tip), P(-t2 + r, length, h_tip)
            arc_r = geo.addCircleArc(p2, c_r, p3)
            top = top_line(p3, p4)
            arc_l = geo.addCircleArc(p4, c_l, p5)
            tip = [arc_r, *top, arc_l]
        else:  # semicircle: split in two arcs (gmsh arcs must be < pi)
            p3 = P(0.0, length, h_tip)
            tip = [geo.addCircleArc(p2, c_r, p3), geo.addCircleArc(p3, c_l, p5)]
        left = geo.addLine(p5, p0)
    else:
        p2, p3 = P(t2, length), P(-t2, length)
        right = geo.addLine(p1, p2)
        tip = top_line(p2, p3)
        left = geo.addLine(p3, p0)
    wet = [right, *tip, left]
    loop = geo.addCurveLoop([base_l, *wet])
    surf = geo.addPlaneSurface([loop])
    return base_l, wet, surf


def _cilium_area_perimeter(length: float, thickness: float, r: float) -> tuple[float, float]:
    return (thickness * length - 0.5 * (4.0 - math.pi) * r * r,
            2 * thickness + 2 * length - 4 * r + math.pi * r)


def rounded_cilium(
    length: float,
    thickness: float,
    tip_radius: float | None = None,
    base: tuple[float, float] = (0.0, 0.0),
    angle_deg: float = 90.0,
    h: float | None = None,
    order: int = 2,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> SolidMesh:
    """Straight cilium of ``length`` x ``thickness`` whose tip corners are rounded.

    The base (a straight facet of width ``thickness``, tagged ``CLAMPED``) is centred at
    ``base`` and the cilium points in direction ``angle_deg`` (90 = vertical, standing on a
    horizontal floor). The tip corners are quarter circles of radius ``tip_radius``
    (0 < r <= thickness/2; r = thickness/2 gives a semicircular tip, r = 0 a sharp rectangle).

    Args:
        length: distance from base to tip along the axis.
        thickness: width T_c.
        tip_radius: corner radius at the tip; default thickness/2.
        base: centre of the clamped base facet.
        angle_deg: direction of the axis from the base, degrees from the x-axis.
        h: target mesh size; default thickness/3.
        order: geometry order (1 or 2).
        comm: communicator to distribute the mesh on.
    """
    r, h = _cilium_params(length, thickness, tip_radius, h)
    _check_order(order)
    b = tuple(map(float, base))

    def build():
        base_l, wet, _ = _add_cilium(length, thickness, r, b, angle_deg, h)
        return [base_l], wet

    mesh, ct, ft = _mesh_and_distribute(comm, h, order, build)
    area, perim = _cilium_area_perimeter(length, thickness, r)
    params = dict(length=length, thickness=thickness, tip_radius=r, base=b,
                  angle_deg=angle_deg, h=h, order=order)
    return SolidMesh(mesh, ct, ft, "rounded_cilium", params, area, perim)


def cilia(specs: list[dict], order: int = 2, comm: MPI.Comm = MPI.COMM_WORLD) -> SolidMesh:
    """Several straight rounded cilia in one solid mesh (e.g. the two cilia of a mixing box).

    The cilia are the connected components of one mesh, so one solid problem, one boundary
    and one monolithic system hold them all. Cilium i gets the cell tag ``SOLID + i``
    (material parameters per cilium are set per tag, see
    :class:`fsi_cutfem.solid.SolidProblem`); the facet tags are ``CLAMPED`` and ``WET`` as
    for :func:`rounded_cilium`, and a single spec gives the same mesh as that function.

    Args:
        specs: one dict per cilium with the keys ``length``, ``thickness`` and optionally
            ``tip_radius``, ``base`` (default (0, 0)), ``angle_deg`` (default 90) and ``h``
            (default thickness/3), as in :func:`rounded_cilium`.
        order: geometry order (1 or 2).
        comm: communicator to distribute the mesh on.

    Raises:
        ValueError: for an empty list, unknown keys, bad values, or two cilia whose bounding
            boxes (straight configuration) overlap.
    """
    if not specs:
        raise ValueError("cilia() needs at least one cilium spec")
    _check_order(order)
    allowed = {"length", "thickness", "tip_radius", "base", "angle_deg", "h"}
    full, boxes = [], []
    for i, sp in enumerate(specs):
        bad = set(sp) - allowed
        if bad:
            raise ValueError(f"cilium spec {i}: unknown keys {sorted(bad)} (allowed "
                             f"{sorted(allowed)})")
        L, T = sp.get("length"), sp.get("thickness")
        r, h = _cilium_params(L, T, sp.get("tip_radius"), sp.get("h"))
        b = tuple(map(float, sp.get("base", (0.0, 0.0))))
        ang = float(sp.get("angle_deg", 90.0))
        full.append(dict(length=L, thickness=T, tip_radius=r, base=b, angle_deg=ang, h=h))
        Q = _rot(math.radians(ang - 90.0))
        corners = np.array(b) + np.array([[-T / 2, 0], [T / 2, 0], [T / 2, L], [-T / 2, L]]) @ Q.T
        boxes.append((corners.min(0), corners.max(0)))
    for i in range(len(boxes)):
        for j in range(i):
            (lo_i, hi_i), (lo_j, hi_j) = boxes[i], boxes[j]
            if np.all(lo_i < hi_j) and np.all(lo_j < hi_i):
                raise ValueError(f"cilia {j} and {i} overlap (bounding boxes {boxes[j]} and "
                                 f"{boxes[i]}): move their bases apart")

    def build():
        clamped, wet, groups = [], [], {}
        for i, sp in enumerate(full):
            base_l, w, surf = _add_cilium(sp["length"], sp["thickness"], sp["tip_radius"],
                                          sp["base"], sp["angle_deg"], sp["h"])
            clamped.append(base_l)
            wet += w
            groups[SOLID + i] = [surf]
        return clamped, wet, groups

    mesh, ct, ft = _mesh_and_distribute(comm, max(sp["h"] for sp in full), order, build)
    ap = [_cilium_area_perimeter(sp["length"], sp["thickness"], sp["tip_radius"]) for sp in full]
    return SolidMesh(mesh, ct, ft, "cilia", dict(cilia=full, order=order),
                     sum(a for a, _ in ap), sum(p for _, p in ap))


def curled_cilium(
    length: float,
    thickness: float,
    radius: float,
    base: tuple[float, float] = (0.0, 0.0),
    h: float | None = None,
    order: int = 2,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> SolidMesh:
    """Curled cilium (thesis chapter 3, figure 3.3): an annular sector of centre-line radius R.

    The clamped end is the straight facet x = base_x, 0 <= y - base_y <= thickness, so the
    cilium's lower surface starts tangent to the floor y = base_y. The centre line leaves the
    base in the +x direction and curls counter-clockwise (up and back) through the angle
    length/radius; the free end is a straight facet.

    Args:
        length: centre-line length L.
        thickness: T_c (< 2 R).
        radius: centre-line radius R of the curl; length/radius must be below 1.9 pi so the
            curl does not close on itself.
        base: lower corner of the clamped facet (on the floor).
        h: target mesh size; default thickness/3.
        order: geometry order (1 or 2).
        comm: communicator.
    """
    _check_positive(length=length, thickness=thickness, radius=radius)
    if thickness >= 2 * radius:
        raise ValueError(f"thickness ({thickness}) must be smaller than 2*radius ({2 * radius})")
    sweep = length / radius
    if sweep >= 1.9 * math.pi:
        raise ValueError(f"length/radius = {sweep:.3f} rad: the curl would close on itself; "
                         f"need length < 1.9*pi*radius = {1.9 * math.pi * radius}")
    h = thickness / 3 if h is None else h
    _check_positive(h=h)
    _check_order(order)
    bx, by = map(float, base)
    cx, cy = bx, by + 0.5 * thickness + radius
    r_out, r_in = radius + 0.5 * thickness, radius - 0.5 * thickness
    # angle measured from the centre; the base is straight below it (-pi/2)
    nseg = max(2, math.ceil(sweep / (0.45 * math.pi)))  # gmsh arcs must span < pi
    angles = -0.5 * math.pi + np.linspace(0.0, sweep, nseg + 1)

    def build():
        geo = gmsh.model.geo
        c = geo.addPoint(cx, cy, 0.0)
        po = [geo.addPoint(cx + r_out * math.cos(a), cy + r_out * math.sin(a), 0.0) for a in angles]
        pi_ = [geo.addPoint(cx + r_in * math.cos(a), cy + r_in * math.sin(a), 0.0) for a in angles]
        outer = [geo.addCircleArc(po[i], c, po[i + 1]) for i in range(nseg)]
        end = geo.addLine(po[-1], pi_[-1])
        inner = [geo.addCircleArc(pi_[i + 1], c, pi_[i]) for i in reversed(range(nseg))]
        clamp = geo.addLine(pi_[0], po[0])
        wet = [*outer, end, *inner]
        loop = geo.addCurveLoop([clamp, *wet])
        geo.addPlaneSurface([loop])
        return [clamp], wet

    mesh, ct, ft = _mesh_and_distribute(comm, h, order, build)
    params = dict(length=length, thickness=thickness, radius=radius, base=(bx, by), h=h,
                  order=order)
    return SolidMesh(mesh, ct, ft, "curled_cilium", params, length * thickness,
                     2 * length + 2 * thickness)


def disk(
    radius: float,
    center: tuple[float, float] = (0.0, 0.0),
    h: float | None = None,
    order: int = 2,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> SolidMesh:
    """Disk of ``radius`` centred at ``center``; its whole boundary is ``WET``.

    Args:
        radius: disk radius.
        center: centre.
        h: target mesh size; default radius/8.
        order: geometry order (1 or 2).
        comm: communicator.
    """
    _check_positive(radius=radius)
    h = radius / 8 if h is None else h
    _check_positive(h=h)
    _check_order(order)
    cx, cy = map(float, center)

    def build():
        geo = gmsh.model.geo
        c = geo.addPoint(cx, cy, 0.0)
        pts = [geo.addPoint(cx + radius * math.cos(a), cy + radius * math.sin(a), 0.0)
               for a in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)]
        arcs = [geo.addCircleArc(pts[i], c, pts[(i + 1) % 4]) for i in range(4)]
        geo.addPlaneSurface([geo.addCurveLoop(arcs)])
        return [], arcs

    mesh, ct, ft = _mesh_and_distribute(comm, h, order, build)
    params = dict(radius=radius, center=(cx, cy), h=h, order=order)
    return SolidMesh(mesh, ct, ft, "disk", params, math.pi * radius**2, 2 * math.pi * radius)
