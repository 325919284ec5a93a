"""Cutting and runtime rules: exact polygon/P2 moments, interface rules, degenerate cuts, MPI."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.cut import CUT, FLUID, SOLID, SolidBoundary, cut_mesh
from fsi_cutfem.cut.checks import (fluid_integral, fluid_moments, interface_integral,
                                   perimeter, solid_moments)
from fsi_cutfem.geometry import box_mesh, disk, rounded_cilium

POWERS = [(a, b) for a in range(5) for b in range(5 - a)]  # a + b <= 4


def box_moments(powers, x1=1.0, y1=1.0):
    return np.array([x1 ** (a + 1) / (a + 1) * y1 ** (b + 1) / (b + 1) for a, b in powers])


def rel_moment_error(msh, cm, b):
    exact = box_moments(POWERS) - solid_moments(b, POWERS)
    got = fluid_moments(msh, cm, POWERS)
    return np.max(np.abs(got - exact) / np.abs(exact))


ROT_SQUARE = np.array([[0.5, 0.2], [0.8, 0.5], [0.5, 0.8], [0.2, 0.5]]) + 0.0123
L_SHAPE = np.array([[0.2, 0.2], [0.7, 0.2], [0.7, 0.4], [0.4, 0.4], [0.4, 0.7], [0.2, 0.7]]) + 1e-3


@pytest.fixture(scope="module")
def cilium_boundary():
    # P2 gmsh mesh of the cilium (L = 0.5, T_c = 0.02), serial
    sm = rounded_cilium(0.5, 0.02, base=(0.5, 0.0), comm=MPI.COMM_SELF)
    return SolidBoundary.from_solid_mesh(sm), sm


@pytest.mark.mpi
@pytest.mark.parametrize("verts", [ROT_SQUARE, L_SHAPE], ids=["rotated_square", "L_shape"])
def test_polygon_moments_exact(comm, verts):
    msh, _ = box_mesh((0, 0), (1, 1), (24, 24), comm=comm)
    b = SolidBoundary.polygon(verts)
    cm = cut_mesh(msh, b)
    # moments up to degree 4 with a degree-4 rule: exact up to round-off (sums of ~1e3 terms)
    assert rel_moment_error(msh, cm, b) < 1e-12
    if comm.size > 1:
        ms, _ = box_mesh((0, 0), (1, 1), (24, 24), comm=MPI.COMM_SELF)
        cs = cut_mesh(ms, b)
        assert np.allclose(fluid_moments(msh, cm, POWERS), fluid_moments(ms, cs, POWERS),
                           rtol=1e-12, atol=0)


@pytest.mark.mpi
def test_p2_curved_moments_perimeter_divergence(comm, cilium_boundary):
    b0, sm = cilium_boundary
    # tilt the cilium so its P2 tip and sides cut cells at generic angles
    b = b0.transformed(17.0, (0.01, 0.003), about=(0.5, 0.0))
    # the clamped base must stay inside the box for the closed-curve check: lift it
    b = b.transformed(0.0, (0.0, 0.05))
    msh, _ = box_mesh((0, 0), (1, 1), (40, 40), comm=comm)
    cm = cut_mesh(msh, b)
    # exact integrals over the region bounded by the P2 curve (Green on the curve): 1e-11
    assert rel_moment_error(msh, cm, b) < 1e-11
    # interface rule: perimeter of the wet P2 curve (here every facet but the base)
    per = interface_integral(msh, cm, lambda x, n: np.ones(x.shape[:-1]))
    assert abs(per - perimeter(b)) / perimeter(b) < 1e-9
    # divergence theorem with F = (x^2 y + y^3, x y^2 - x^3 y) on the fluid domain, box
    # boundary outward normal and n_f on the interface: wet + clamped base both bound the
    # fluid here, so include the base through a full-boundary rule check below
    F = lambda x: np.stack([x[..., 0] ** 2 * x[..., 1] + x[..., 1] ** 3,  # noqa: E731
                            x[..., 0] * x[..., 1] ** 2 - x[..., 0] ** 3 * x[..., 1]], -1)
    divF = lambda x: 2 * x[..., 0] * x[..., 1] + 2 * x[..., 0] * x[..., 1] - x[..., 0] ** 3  # noqa: E731
    lhs = fluid_integral(msh, cm, divF)
    # box boundary flux of F (exact): right x=1: int_0^1 (y + y^3) dy; left x=0: -int y^3;
    # top y=1: int (x - x^3) dx; bottom y=0: -0
    box_flux = (0.5 + 0.25) - 0.25 + (0.5 - 0.25)
    wet = interface_integral(msh, cm, lambda x, n: np.sum(F(x) * n, axis=-1))
    # the (dry) base facet: straight, outward normal of the fluid is +e_y rotated with the
    # cilium; integrate it directly on the curve
    t, w = np.polynomial.legendre.leggauss(12)
    t, w = 0.5 * (t + 1), 0.5 * w
    base = np.flatnonzero(~b.wet)
    xb = b.eval(np.repeat(base[:, None], t.size, 1), np.broadcast_to(t, (base.size, t.size)))
    db = b.deriv(np.repeat(base[:, None], t.size, 1), np.broadcast_to(t, (base.size, t.size)))
    nb = np.stack([-db[..., 1], db[..., 0]], -1)  # out of fluid, times |gamma'|
    dry = np.sum(np.sum(F(xb) * nb, -1) * w)
    assert abs(lhs - (box_flux + wet + dry)) < 1e-11
    if comm.size > 1:
        ms, _ = box_mesh((0, 0), (1, 1), (40, 40), comm=MPI.COMM_SELF)
        cs = cut_mesh(ms, b)
        assert abs(fluid_integral(ms, cs, divF) - lhs) < 1e-12
        assert abs(interface_integral(ms, cs, lambda x, n: np.ones(x.shape[:-1])) - per) < 1e-12


def test_exact_circle_and_p2_disk():
    msh, _ = box_mesh((0, 0), (1, 1), (32, 32), comm=MPI.COMM_SELF)
    b = SolidBoundary.circle((0.51, 0.47), 0.2)
    cm = cut_mesh(msh, b, degree=6)
    area = fluid_integral(msh, cm, lambda x: np.ones(x.shape[:-1]))
    # exact circle: the arc pieces are not polynomial; degree-6 tensor rules on pieces of
    # angle ~ h/R = 0.16 rad converge far below 1e-12
    assert abs(area - (1 - math.pi * 0.04)) < 1e-12
    per = interface_integral(msh, cm, lambda x, n: np.ones(x.shape[:-1]))
    assert abs(per - 0.4 * math.pi) < 1e-12
    # normals are radial, pointing into the disk (out of the fluid)
    r = cm.interface
    x = (r.normal * r.weights[..., None] != 0)
    from fsi_cutfem.cut.checks import to_physical
    xp = to_physical(msh, r.cells, r.points)
    radial = (np.array([0.51, 0.47]) - xp) / 0.2
    assert np.allclose(r.normal[x[..., 0]], radial[x[..., 0]], atol=1e-12)
    # a P2 gmsh disk
    sm = disk(0.2, center=(0.5, 0.5), comm=MPI.COMM_SELF)
    b2 = SolidBoundary.from_solid_mesh(sm)
    cm2 = cut_mesh(msh, b2)
    assert rel_moment_error(msh, cm2, b2) < 1e-11


def _areas(msh, cm):
    V = msh.geometry.x[msh.geometry.dofmaps[0]][:, :, :2]
    a = 0.5 * np.abs((V[:, 1, 0] - V[:, 0, 0]) * (V[:, 2, 1] - V[:, 0, 1])
                     - (V[:, 1, 1] - V[:, 0, 1]) * (V[:, 2, 0] - V[:, 0, 0]))
    frac = cm.fluid_fraction
    return a, frac


def test_random_placements(cilium_boundary):
    """1000 random placements of a cilium and a disk; every cut is valid and areas add up."""
    b0, _ = cilium_boundary
    msh, _ = box_mesh((0, 0), (1, 1), (16, 16), comm=MPI.COMM_SELF)
    rng = np.random.default_rng(1)
    A_cil = solid_moments(b0, [(0, 0)])[0]
    worst = 0.0
    for i in range(1000):
        if i % 2 == 0:
            ang = rng.uniform(0, 360)
            # centre of the cilium stays >= 0.27 from the box sides (its half length is 0.25)
            c = rng.uniform(0.27, 0.73, 2)
            b = b0.transformed(ang, c - np.array([0.5, 0.25]), about=(0.5, 0.25))
            A = A_cil
        else:
            R = rng.uniform(0.01, 0.3)
            c = rng.uniform(R + 1e-3, 1 - R - 1e-3, 2)
            b = SolidBoundary.circle(c, R)
            A = math.pi * R * R
        cm = cut_mesh(msh, b)
        frac = cm.fluid_fraction
        assert np.all(frac >= -1e-14) and np.all(frac <= 1 + 1e-14)  # fluid part in [0, |K|]
        area = fluid_integral(msh, cm, lambda x: np.ones(x.shape[:-1]), degree=1)
        worst = max(worst, abs(area + A - 1.0))
    assert worst < 1e-12, worst


@pytest.mark.parametrize("case", ["vertex", "edge", "tangent", "sliver", "twice", "outside"])
def test_degenerate_cuts(case):
    n = 8
    msh, _ = box_mesh((0, 0), (1, 1), (n, n), comm=MPI.COMM_SELF)
    h = 1.0 / n
    if case == "vertex":  # polygon vertices exactly on mesh vertices, edges through vertices
        v = np.array([[2, 2], [6, 3], [5, 6], [2, 5]], float) * h
        b = SolidBoundary.polygon(v)
    elif case == "edge":  # boundary along mesh edges (and along a cell diagonal)
        v = np.array([[2, 2], [6, 2], [6, 6]], float) * h
        b = SolidBoundary.polygon(v)
    elif case == "tangent":  # circle tangent to the mesh lines y = 2h and x = 6h
        b = SolidBoundary.circle((4 * h, 4 * h), 2 * h)
    elif case == "sliver":  # an L whose notch leaves fluid of relative area 1e-12 in a cell
        e = math.sqrt(0.5e-12) * h
        v = np.array([[h, h], [4 * h, h], [4 * h, 2 * h - e], [2 * h - e, 2 * h - e],
                      [2 * h - e, 4 * h], [h, 4 * h]])
        b = SolidBoundary.polygon(v)
    elif case == "twice":  # a strip thinner than a cell: cells cut twice
        v = np.array([[0.1, 0.41], [0.9, 0.41], [0.9, 0.43], [0.1, 0.43]])
        b = SolidBoundary.polygon(v)
    else:  # solid crossing the domain boundary
        b = SolidBoundary.circle((1.0, 0.5), 0.25)
    cm = cut_mesh(msh, b)
    frac = cm.fluid_fraction
    assert np.all(frac >= -1e-14) and np.all(frac <= 1 + 1e-14)
    area = fluid_integral(msh, cm, lambda x: np.ones(x.shape[:-1]), degree=1)
    A = solid_moments(b, [(0, 0)])[0] if case != "outside" else 0.5 * math.pi * 0.25 ** 2
    assert abs(area + A - 1.0) < 1e-13
    assert cm.components.max() <= (2 if case == "twice" else 1)
    if case == "sliver":
        # the sliver cell is kept as cut, with its tiny fluid area right to 1e-3 relative
        # (the area is 1e-12 |K|; round-off in the cone sums is ~1e-16 |K|)
        assert frac.min() == pytest.approx(1e-12, rel=1e-3)
    if case == "twice":
        # some cells have fluid on both sides of the strip: two interface pieces
        r = cm.interface
        nrm = r.normal[..., 1][r.weights > 0]
        assert (nrm > 0.99).any() and (nrm < -0.99).any()
        # and they are detected: two crossings, two separate fluid parts
        assert cm.chains.max() == 2 and cm.components.max() == 2
    if case == "edge":
        # the interface along mesh edges is counted once: its length is the perimeter
        per = interface_integral(msh, cm, lambda x, n: np.ones(x.shape[:-1]))
        assert abs(per - perimeter(b)) < 1e-13


def test_classification_and_bad_input():
    msh, _ = box_mesh((0, 0), (1, 1), (10, 10), comm=MPI.COMM_SELF)
    cm = cut_mesh(msh, SolidBoundary.circle((0.5, 0.5), 0.3))
    V = msh.geometry.x[msh.geometry.dofmaps[0]][:, :, :2]
    r = np.linalg.norm(V - 0.5, axis=2)
    assert np.all(cm.cell_class[np.all(r < 0.29, axis=1)] == SOLID)
    assert np.all(cm.cell_class[np.all(r > 0.31, axis=1)] == FLUID)
    # (vertices at exactly r = 0.3, e.g. (0.2, 0.5), touch the circle: margin 1e-9)
    assert np.all(cm.cell_class[(r.min(1) < 0.3 - 1e-9) & (r.max(1) > 0.3 + 1e-9)] == CUT)
    with pytest.raises(ValueError, match="counter-clockwise"):
        SolidBoundary.polygon(np.array([[0, 0], [0, 1], [1, 0]], float))
    with pytest.raises(ValueError, match="degree"):
        cut_mesh(msh, SolidBoundary.circle((0.5, 0.5), 0.3), degree=-1)


@pytest.mark.mpi
def test_rank_without_cut_cells(comm, cilium_boundary):
    """A solid in one corner: some ranks have no cut cell; results still equal serial."""
    b0, _ = cilium_boundary
    b = b0.transformed(0.0, (-0.45, 0.0))  # cilium at x = 0.05
    msh, _ = box_mesh((0, 0), (1, 1), (32, 32), comm=comm)
    cm = cut_mesh(msh, b)
    got = fluid_moments(msh, cm, POWERS[:6])
    ms, _ = box_mesh((0, 0), (1, 1), (32, 32), comm=MPI.COMM_SELF)
    ref = fluid_moments(ms, cut_mesh(ms, b), POWERS[:6])
    assert np.allclose(got, ref, rtol=1e-12, atol=0)
    # rules are padded to one point count on all ranks
    assert comm.allgather(cm.volume.num_points) == [cm.volume.num_points] * comm.size
