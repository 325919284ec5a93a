"""gmsh solid builders and the background mesh: areas, boundary lengths, facet tags."""

import math

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.geometry import (BOTTOM, CLAMPED, LEFT, RIGHT, SOLID, TOP, WET, box_mesh, cilia,
                                 curled_cilium, disk, rounded_cilium)


def _integrals(sm):
    """(area, perimeter, clamped length) of a SolidMesh, summed over ranks."""
    m = sm.mesh
    ds = ufl.Measure("ds", domain=m, subdomain_data=sm.facet_tags)
    one = fem.Constant(m, 1.0)
    vals = [fem.assemble_scalar(fem.form(one * ufl.dx(domain=m))),
            fem.assemble_scalar(fem.form(one * ds)),
            fem.assemble_scalar(fem.form(one * ds(CLAMPED)))]
    return np.array([m.comm.allreduce(v, MPI.SUM) for v in vals])


def _check_tags_cover_boundary(sm):
    m = sm.mesh
    fdim = m.topology.dim - 1
    m.topology.create_connectivity(fdim, m.topology.dim)
    ext = np.sort(dolfinx.mesh.exterior_facet_indices(m.topology))
    ft = sm.facet_tags
    # exactly the exterior facets are tagged, each once, with CLAMPED or WET
    assert np.array_equal(np.sort(ft.indices), np.unique(ft.indices))
    assert np.array_equal(np.sort(ft.indices), ext)
    assert set(np.unique(ft.values)).issubset({CLAMPED, WET})


@pytest.mark.mpi
@pytest.mark.parametrize("order", [1, 2])
def test_rounded_cilium_area_perimeter(comm, order):
    L, T = 0.5, 0.02
    sm = rounded_cilium(L, T, base=(0.5, 0.0), order=order, comm=comm)
    area, perim, clamped = _integrals(sm)
    assert sm.exact_area == pytest.approx(L * T - 0.5 * (4 - math.pi) * (T / 2) ** 2, rel=1e-15)
    # issue 2: area to 1e-3 relative at default resolution (P1 misses the tip segments' area,
    # ~ (4-pi)/2 r^2 * (h/r)^2 / 12 at most; P2 is O(h^4))
    assert abs(area - sm.exact_area) / sm.exact_area < (1e-3 if order == 1 else 1e-6)
    assert abs(perim - sm.exact_perimeter) / sm.exact_perimeter < (1e-3 if order == 1 else 1e-6)
    assert clamped == pytest.approx(T, rel=1e-13)  # straight: exact
    _check_tags_cover_boundary(sm)
    if comm.size > 1:  # parallel equals serial
        ref = _integrals(rounded_cilium(L, T, base=(0.5, 0.0), order=order, comm=MPI.COMM_SELF))
        assert np.allclose([area, perim, clamped], ref, rtol=1e-12, atol=0)


def test_cilia_components_and_tags():
    """Two cilia in one mesh: each tagged part has its own exact area; one spec = rounded_cilium."""
    specs = [dict(length=0.5, thickness=0.04, base=(0.5, 0.0), tip_radius=0.0),
             dict(length=0.3, thickness=0.06, base=(1.0, 0.0), tip_radius=0.0, h=0.03)]
    sm = cilia(specs, comm=MPI.COMM_SELF)
    assert sm.kind == "cilia"
    m = sm.mesh
    dx = ufl.Measure("dx", domain=m, subdomain_data=sm.cell_tags)
    one = fem.Constant(m, 1.0)
    # sharp tips: straight P2 cells, so the areas are exact to round-off
    for i, sp in enumerate(specs):
        area = fem.assemble_scalar(fem.form(one * dx(SOLID + i)))
        assert area == pytest.approx(sp["length"] * sp["thickness"], rel=1e-12)
    area, perim, clamped = _integrals(sm)
    assert area == pytest.approx(sm.exact_area, rel=1e-12)
    assert perim == pytest.approx(sm.exact_perimeter, rel=1e-12)
    assert clamped == pytest.approx(0.04 + 0.06, rel=1e-12)  # both bases
    _check_tags_cover_boundary(sm)
    one_spec = cilia(specs[:1], comm=MPI.COMM_SELF)
    ref = rounded_cilium(0.5, 0.04, base=(0.5, 0.0), tip_radius=0.0, comm=MPI.COMM_SELF)
    assert np.array_equal(one_spec.mesh.geometry.x, ref.mesh.geometry.x)
    with pytest.raises(ValueError, match="overlap"):
        cilia([specs[0], dict(length=0.5, thickness=0.04, base=(0.52, 0.0))], comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="unknown keys"):
        cilia([dict(length=0.5, thickness=0.04, x=0.5)], comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="at least one"):
        cilia([], comm=MPI.COMM_SELF)


def test_p2_exact_where_straight():
    """Sharp rectangle (tip_radius = 0) and partly rounded tips: straight parts exact for P2."""
    sm = rounded_cilium(0.3, 0.05, tip_radius=0.0, angle_deg=30.0, base=(0.2, 0.1), order=2)
    area, perim, clamped = _integrals(sm)
    assert area == pytest.approx(0.3 * 0.05, rel=1e-12)
    assert perim == pytest.approx(2 * (0.3 + 0.05), rel=1e-12)
    assert clamped == pytest.approx(0.05, rel=1e-12)
    # rounded corners smaller than T/2 (the thesis' 0.0099 H tip with T_c = 0.02 H)
    sm = rounded_cilium(0.5, 0.02, tip_radius=0.0099, order=2)
    area, perim, _ = _integrals(sm)
    assert abs(area - sm.exact_area) / sm.exact_area < 1e-6
    assert abs(perim - sm.exact_perimeter) / sm.exact_perimeter < 1e-6
    _check_tags_cover_boundary(sm)


@pytest.mark.parametrize("order", [1, 2])
def test_curled_cilium(order):
    L, T, R = 100.0, 2.0, 32.0  # thesis chapter 3 (micrometres)
    sm = curled_cilium(L, T, R, base=(10.0, 0.0), h=1.0, order=order)
    area, perim, clamped = _integrals(sm)
    # P1 chords lose area ~ L*T*(h/R)^2/12 relative 1e-4; P2 arcs are O((h/R)^4)
    assert abs(area - L * T) / (L * T) < (1e-3 if order == 1 else 1e-7)
    assert abs(perim - (2 * L + 2 * T)) / (2 * L + 2 * T) < (1e-3 if order == 1 else 1e-7)
    assert clamped == pytest.approx(T, rel=1e-13)
    _check_tags_cover_boundary(sm)
    # the lower surface leaves the base tangent to the floor: no node below it
    assert sm.mesh.geometry.x[:, 1].min() > -1e-12


def test_disk():
    sm = disk(0.2, center=(0.1, -0.3))
    area, perim, clamped = _integrals(sm)
    # P2 arcs: relative error O((h/R)^4) with h = R/8 gives ~2e-4 as a bound; 4e-7 observed
    assert abs(area - math.pi * 0.04) / (math.pi * 0.04) < 1e-5
    assert abs(perim - 0.4 * math.pi) / (0.4 * math.pi) < 1e-5
    sm1 = disk(0.2, order=1)
    a1 = _integrals(sm1)[0]
    assert abs(a1 - math.pi * 0.04) > 100 * abs(area - math.pi * 0.04)  # P2 really curved
    assert clamped == 0.0
    _check_tags_cover_boundary(sm)


@pytest.mark.parametrize("kw, match", [
    (dict(length=-1.0, thickness=0.02), "length"),
    (dict(length=0.5, thickness=0.02, tip_radius=0.02), "tip_radius"),
    (dict(length=0.5, thickness=0.02, order=3), "order"),
    (dict(length=0.5, thickness=float("nan")), "thickness"),
])
def test_bad_input_rounded(kw, match):
    with pytest.raises(ValueError, match=match):
        rounded_cilium(**kw)


def test_bad_input_curled():
    with pytest.raises(ValueError, match="close on itself"):
        curled_cilium(7.0, 0.1, 1.0)
    with pytest.raises(ValueError, match="2\\*radius"):
        curled_cilium(1.0, 3.0, 1.0)


@pytest.mark.mpi
def test_box_mesh_tags_and_grading(comm):
    msh, ft = box_mesh((0, 0), (2.0, 1.0), (16, 8), comm=comm, grading={"x": (1.0, 4.0)})
    ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
    one = fem.Constant(msh, 1.0)
    L = [comm.allreduce(fem.assemble_scalar(fem.form(one * ds(t))), MPI.SUM)
         for t in (LEFT, RIGHT, BOTTOM, TOP)]
    assert np.allclose(L, [1.0, 1.0, 2.0, 2.0], rtol=1e-13)
    area = comm.allreduce(fem.assemble_scalar(fem.form(one * ufl.dx(domain=msh))), MPI.SUM)
    assert area == pytest.approx(2.0, rel=1e-13)
    # graded: cells near x = 1 are about 4x smaller than those at the ends
    x = msh.geometry.x
    xs = np.unique(np.round(x[:, 0], 12))
    xs = np.array(sorted(set(comm.allreduce(list(xs), MPI.SUM))))
    dx = np.diff(xs)
    assert dx.max() / dx.min() > 3.0
    with pytest.raises(ValueError, match="ratio"):
        box_mesh((0, 0), (1, 1), (4, 4), grading={"x": (0.5, 0.5)})


def test_band_map_hits_band_edges_exactly():
    """Issue 25: grid vertices that fall on a band edge lie exactly on it (main: 1.9e-14 off).

    [-1, 1] with the band [-0.2, 0.2] (ratio 3, ramps 0.2) holds 10 + 12 + 10 cells of 32.
    """
    from fsi_cutfem.geometry.background import band_map

    x = band_map(-1.0, 1.0, -0.2, 0.2, 3.0)(np.linspace(-1.0, 1.0, 33))
    assert x[10] == -0.2 and x[22] == 0.2 and x[0] == -1.0 and x[-1] == 1.0
    assert np.all(np.diff(x) > 0)
    # band cells 0.4 / 12 (the density is constant there: exact up to round-off)
    assert np.allclose(np.diff(x[10:23]), 0.4 / 12, rtol=1e-12)
    # an edge inside a cell stays inside it: the default scene's y axis (45.39 band cells)
    y = band_map(0.0, 1.0, 0.0, 0.6, 3.0)(np.linspace(0.0, 1.0, 59))
    assert np.min(np.abs(y - 0.6)) > 0.3 * np.diff(y).min()


def test_sized_box_mesh_meets_the_target_sizes():
    """sized_box_mesh: the fewest squares whose side is at most h outside the bands and at
    most h_band inside them (sizes that do not divide the box, so the counts are rounded
    up); bad input is refused with its argument named."""
    from fsi_cutfem.geometry import sized_box_mesh
    h, hx, hy = 0.13, 0.031, 0.017
    msh, ft = sized_box_mesh((0.0, 0.0), (2.0, 1.0), h, band_x=(0.7, 1.3, hx),
                             band_y=(0.0, 0.35, hy), comm=MPI.COMM_SELF)
    x = msh.geometry.x
    for ax, (lo, hi, hb) in ((0, (0.7, 1.3, hx)), (1, (0.0, 0.35, hy))):
        v = np.unique(np.round(x[:, ax], 12))
        d, c = np.diff(v), 0.5 * (v[1:] + v[:-1])
        band = (c > lo) & (c < hi)
        # upper bounds up to the band map's 1e-9 snapping; the rounding up of the count
        # makes cells at most one cell's worth smaller (>= 0.8 h_band for >= 5 cells)
        assert d[band].max() <= hb * (1 + 1e-8) and d[band].min() >= 0.8 * hb
        assert d.max() <= h * (1 + 1e-8)
    # uniform: ceil(2 / 0.13) = 16, ceil(1 / 0.13) = 8 squares
    m2, _ = sized_box_mesh((0.0, 0.0), (2.0, 1.0), h, comm=MPI.COMM_SELF)
    assert m2.topology.index_map(2).size_global == 2 * 16 * 8
    with pytest.raises(ValueError, match="band_y"):
        sized_box_mesh((0.0, 0.0), (2.0, 1.0), h, band_y=(0.0, 0.35, 0.2), comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="band_x"):
        sized_box_mesh((0.0, 0.0), (2.0, 1.0), h, band_x=(1.5, 2.5, 0.05), comm=MPI.COMM_SELF)
