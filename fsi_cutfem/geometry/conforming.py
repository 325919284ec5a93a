"""gmsh builder of a body-fitted channel mesh with a clamped, tip-rounded beam (thesis fig. 4.10).

One triangle mesh of the whole channel ``[0, W] x [0, H]`` whose cells are tagged ``FLUID`` or
``SOLID`` and whose fluid and solid parts share the nodes of the interface Gamma_fs (the mesh
*conforms* to the solid). It is the mesh of the moving-mesh ALE reference solver
(:mod:`fsi_cutfem.solvers.mbfm`, thesis section 4.3.1). The beam of length ``length`` and
thickness ``thickness`` stands on the floor y = 0 centred at x = ``x_base`` (default W/2); its
two tip corners are quarter circles of radius ``tip_radius`` (thesis: 0.0099 H with a thickness
of 0.02 H, which leaves a straight top of 0.0002 H; a node sits at its centre, the *tip point*
(x_base, length) whose displacement the solver reports).

Facet tags (exterior facets plus the interior interface):
``LEFT``, ``RIGHT``, ``TOP`` (channel walls, x = 0, x = W, y = H), ``BOTTOM`` (the fluid part
of the floor), ``CLAMP`` (the beam's base, also on y = 0), ``INTERFACE`` (Gamma_fs: the wetted
beam boundary, interior facets between a fluid and a solid cell).
The values of LEFT/RIGHT/BOTTOM/TOP are those of :mod:`fsi_cutfem.geometry.background`.

Mesh size: ``h_beam`` on the beam sides, ``h_tip`` within a few tip radii of the tip, growing
linearly with the distance from the beam to ``h_far`` (gmsh Distance + Threshold fields). The
mesh is generated on rank 0 with gmsh's built-in kernel (Frontal-Delaunay) and distributed by
``dolfinx.io.gmsh.model_to_mesh`` with shared-facet ghosting (interface integrals). Geometry order 1 (affine cells): the arcs are approximated by
chords of length <= h_tip (area error <= r h_tip^2 / 6 per arc). Lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gmsh
import numpy as np
from mpi4py import MPI

import dolfinx.io.gmsh
import dolfinx.mesh
from fsi_cutfem.geometry.background import BOTTOM, LEFT, RIGHT, TOP
from fsi_cutfem.geometry.shapes import gmsh_session

__all__ = ["FLUID", "SOLID_CELLS", "LEFT", "RIGHT", "TOP", "BOTTOM", "CLAMP", "INTERFACE",
           "ConformingMesh", "channel_with_beam"]

FLUID = 1  #: cell tag of fluid cells
SOLID_CELLS = 2  #: cell tag of solid (beam) cells
CLAMP = 5  #: facet tag of the clamped beam base (y = 0, |x - x_base| <= thickness / 2)
INTERFACE = 6  #: facet tag of Gamma_fs (interior facets between fluid and solid cells)


@dataclass
class ConformingMesh:
    """A channel mesh conforming to a beam, with its tags and exact geometry.

    Attributes:
        mesh: dolfinx mesh (2D, affine triangles).
        cell_tags: ``FLUID`` / ``SOLID_CELLS`` on every cell.
        facet_tags: ``LEFT``, ``RIGHT``, ``TOP``, ``BOTTOM``, ``CLAMP``, ``INTERFACE``.
        params: construction parameters (H, W, length, thickness, tip_radius, x_base, sizes).
        exact_solid_area: area of the exact rounded beam (m^2).
        exact_interface_length: length of the exact Gamma_fs (m).
    """

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags
    params: dict = field(default_factory=dict)
    exact_solid_area: float = math.nan
    exact_interface_length: float = math.nan

    @property
    def tip(self) -> np.ndarray:
        """Reference tip point (x_base, length) (m)."""
        return np.array([self.params["x_base"], self.params["length"]])

    def reference_arclength(self, X: np.ndarray) -> np.ndarray:
        """Arc length (m) along the exact reference Gamma_fs of the points X (n, 2), measured from
        the left base corner (x_base - T/2, 0) up the left side, over the tip, down to the right
        base corner. Points off the curve are projected onto the nearest piece."""
        p = self.params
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


def _check_positive(**kw) -> None:
    for k, v in kw.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{k} must be a finite positive number, got {v!r}")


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
        The :class:`ConformingMesh`.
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
    return ConformingMesh(data.mesh, data.cell_tags, data.facet_tags, params, area, perim)
