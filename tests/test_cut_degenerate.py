"""Cut classification near tangency: exact fluid areas, consistency checks, band-graded meshes.

Issue 25: a circle touching mesh lines within ~1e-12 h made whole fluid cells solid, silently
(4 cells at delta = 1e-13 on h = 0.05), and the drag on a cylinder on a band-graded mesh whose
band edges are the circle's tangent lines moved by 1.4 %. The study behind the random test is
benchmarks/cut_degenerate.py (1e5 placements: ``--n 100000``; results/cut_degenerate.json).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

import fsi_cutfem.cut.cutter as cutter_mod
from fsi_cutfem.cut import (FLUID, SOLID, CutConsistencyError, Cutter, DegenerateCutError,
                            SolidBoundary, cut_mesh)
from fsi_cutfem.cut.checks import fluid_integral, solid_in_box
from fsi_cutfem.geometry import box_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import cut_degenerate  # noqa: E402

DELTAS = [0.0, 1e-14, 1e-13, 2.5e-13, 5e-13, 7.5e-13, 1e-12, 1e-11, 1e-9]


def _area(msh, cm):
    return fluid_integral(msh, cm, lambda x: np.ones(x.shape[:-1]), degree=1)


@pytest.fixture(scope="module")
def mesh80():
    # h = 0.05: the unit circle centred near the origin is tangent to the mesh lines x = +-1,
    # y = +-1 and passes through the vertices (+-0.6, +-0.8), (+-0.8, +-0.6)
    return box_mesh((-2, -2), (2, 2), (80, 80), comm=MPI.COMM_SELF)[0]


@pytest.mark.parametrize("delta", DELTAS)
def test_circle_near_tangent_uniform(mesh80, delta):
    """Issue 25's case: circle R = 1 at (delta, 0); main made 4 fluid cells solid at 1e-13."""
    msh = mesh80
    c = np.array([delta, 0.0])
    cm = cut_mesh(msh, SolidBoundary.circle(c, 1.0))
    exact = 16.0 - math.pi
    # the cut is exact up to round-off of ~1e4 cell sums; one lost cell is 1.25e-3 = 1e-4 rel.
    assert abs(_area(msh, cm) - exact) / exact < 1e-13
    # no cell outside the circle (centroid outside, vertices at most touching) is solid, no
    # cell inside is fluid; (the old defect: cells touching at (0, -1) became solid)
    V = msh.geometry.x[msh.geometry.dofmaps[0]][:, :, :2]
    r = np.linalg.norm(V - c, axis=2)
    rc = np.linalg.norm(V.mean(axis=1) - c, axis=1)
    outside = (r.min(axis=1) >= 1.0 - 1e-9) & (rc > 1.0)
    inside = (r.max(axis=1) <= 1.0 + 1e-9) & (rc < 1.0)
    assert not np.any(cm.cell_class[outside] == SOLID)
    assert not np.any(cm.cell_class[inside] == FLUID)
    # the built-in checks ran and saw the same (area to 1e-9 |Omega| or they would raise)
    assert abs(cm.checks["area_error"]) < 1e-12 and abs(cm.checks["length_error"]) < 1e-9


@pytest.fixture(scope="module")
def cylinder_mesh():
    # box [-1, 1]^2, bands [-0.2, 0.2] in x and y (ratio 3): 10 + 12 + 10 cells per axis, so
    # the band edges are the mesh lines x, y = +-0.2, where the cylinder R = 0.2 touches them
    return box_mesh((-1, -1), (1, 1), (32, 32), comm=MPI.COMM_SELF,
                    grading={"x": ("band", -0.2, 0.2, 3.0), "y": ("band", -0.2, 0.2, 3.0)})


def test_band_edges_are_mesh_lines(cylinder_mesh):
    """band_map puts the vertices on the band edges exactly (main: 1.9e-14 off)."""
    msh, _ = cylinder_mesh
    for ax in range(2):
        v = np.unique(msh.geometry.x[:, ax])
        assert -0.2 in v and 0.2 in v
        assert v[0] == -1.0 and v[-1] == 1.0
        # 12 equal cells of 0.4 / 12 in the band (the density is constant there)
        d = np.diff(v)
        band = (v[:-1] >= -0.2) & (v[1:] <= 0.2)
        assert band.sum() == 12 and np.allclose(d[band], 0.4 / 12, rtol=1e-3)


@pytest.mark.parametrize("c", [(1e-13, 0.0), (0.0, 1e-13), (1e-13, 1e-13), (2e-13, -3e-13)])
def test_cylinder_touching_band_edges_area(cylinder_mesh, c):
    """Circles touching the band edges within 1e-12: main lost 1-2 cells (1.2e-3 in area)."""
    msh, _ = cylinder_mesh
    cm = cut_mesh(msh, SolidBoundary.circle(c, 0.2))
    exact = 4.0 - math.pi * 0.04
    assert abs(_area(msh, cm) - exact) / exact < 1e-13


def test_cylinder_drag_band_graded(cylinder_mesh):
    """Drag of the Stokes cylinder (demos/cylinder.py's exact solution) does not jump at 1e-13.

    Main: F_x = 12.5672 (exact 4 pi = 12.5664) for the centred cylinder and 12.3933 (-1.4 %)
    when it moves by 1e-13. Now 12.56719, 12.56720 and, moved by 1e-9, 12.56722: cells with
    vanishing cut parts come and go with the position, which moves the drag by ~2e-6
    relative (3 % of its discretisation error, 7e-5); 1e-5 is 1400x below the defect.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos"))
    import cylinder as cy
    from fsi_cutfem.fluid import CutStokes
    from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP

    msh, ft = cylinder_mesh
    F = []
    for c in [(0.0, 0.0), (1e-13, 0.0)]:
        g = lambda x, c=c: cy.exact_np(x, c)[0]  # noqa: E731
        p0 = float(cy.exact_np(np.array([[-1.0], [-1.0]]), c)[1][0])
        st = CutStokes(msh, SolidBoundary.circle(c, cy.R), cy.ETA,
                       dirichlet=(ft, {t: g for t in (LEFT, RIGHT, BOTTOM, TOP)}),
                       pressure_point=((-1.0, -1.0), p0))
        st.solve()
        F.append(st.interface_force())
    # discretisation error of the drag here: 7e-5 relative to 4 pi
    assert abs(F[0][0] / (4 * math.pi) - 1) < 2e-4
    assert abs(F[1][0] - F[0][0]) / abs(F[0][0]) < 1e-5
    assert abs(F[1][1] - F[0][1]) < 1e-5 * abs(F[0][0])


@pytest.fixture(scope="module")
def shapes():
    return cut_degenerate.shapes()


def test_random_near_degenerate_placements(shapes):
    """1000 placements of circles and cilia against mesh lines and vertices, offsets 10^-k h.

    Every family on both meshes; fluid area exact to 1e-10 relative (the cut is exact up to
    round-off; a misclassified cell costs >= 1.4e-4 of the area here) and no cut refused or
    failing its consistency checks. Study: ``benchmarks/cut_degenerate.py --n 100000``.
    """
    res = cut_degenerate.run(1000, seed=20250, shp=shapes)
    assert res["placements"] >= 1000
    for m in res["families"].values():
        for fam, st in m.items():
            assert st["count"] >= 60, fam
    assert res["failures"] == 0, res["failure_messages"]
    assert res["worst_rel_area_error"] < 1e-10
    # every offset exponent k = 0 ... 16 and the exact placements were drawn
    assert min(res["offsets"].values()) > 20


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)
def test_random_near_degenerate_placements_1e5(shapes):
    """The study's 1e5 placements (1-3 hours on this machine, depending on its load; the same
    as ``benchmarks/cut_degenerate.py --n 100000``, which also writes the statistics)."""
    res = cut_degenerate.run(100_000, seed=0, shp=shapes)
    assert res["placements"] >= 100_000
    assert res["failures"] == 0, res["failure_messages"]
    assert res["worst_rel_area_error"] < 1e-10


def _old_assign(boundary, frames, segp, t0, t1, hp):
    """The predicate of main: a piece is in the cell when its midpoint is within 1e-11 of it."""
    p, d, scale = frames
    x = boundary.eval(segp, 0.5 * (t0 + t1))
    sd = cutter_mod._edge_distance(p, d, scale, x[:, None])[:, 0]
    n = segp.size
    return (sd >= -cutter_mod.TOL_ON).all(axis=1), np.zeros(n, bool), np.zeros(n)


def test_checks_catch_the_old_defect(mesh80, monkeypatch):
    """With main's midpoint predicate the consistency check raises instead of a wrong area."""
    monkeypatch.setattr(cutter_mod, "_assign_pieces", _old_assign)
    with pytest.raises(CutConsistencyError, match="fluid area") as e:
        cut_mesh(mesh80, SolidBoundary.circle((1e-13, 0.0), 1.0))
    assert "tolerance 1e-09 |Omega|" in str(e.value)
    # without the checks the cut goes through, silently short of whole cells (main's output)
    cm = Cutter(mesh80, check=False).cut(SolidBoundary.circle((1e-13, 0.0), 1.0))
    assert abs(_area(mesh80, cm) - (16 - math.pi)) > 1e-3


def test_checks_catch_nested_and_overlapping_solids():
    """Overlapping solids double-count the overlap in |S|: the cut refuses them loudly."""
    msh, _ = box_mesh((0, 0), (1, 1), (24, 24), comm=MPI.COMM_SELF)
    nested = SolidBoundary.merge([SolidBoundary.circle((0.5, 0.5), 0.3),
                                  SolidBoundary.circle((0.5, 0.5), 0.1)])
    with pytest.raises(CutConsistencyError, match="overlap"):
        cut_mesh(msh, nested)
    crossing = SolidBoundary.merge([SolidBoundary.circle((0.4, 0.5), 0.2),
                                    SolidBoundary.circle((0.6, 0.5), 0.2)])
    with pytest.raises(DegenerateCutError):
        cut_mesh(msh, crossing)


def test_interface_checks(monkeypatch):
    """A wrong interface (length or normals) is reported with its tolerance."""
    msh, _ = box_mesh((0, 0), (1, 1), (16, 16), comm=MPI.COMM_SELF)
    b = SolidBoundary.circle((0.5, 0.5), 0.2)
    cm = cut_mesh(msh, b)
    assert abs(cm.checks["length_error"]) < 1e-12 and cm.checks["normal_error"] < 1e-12
    import fsi_cutfem.cut.checks as checks

    real = checks.solid_in_box

    def off(b, box):  # as if a piece of length 1e-3 went missing from the interface rules
        r = real(b, box)
        r["wet_length"] += 1e-3
        r["wet_normal"] = r["wet_normal"] + np.array([1e-3, 0.0])
        return r

    monkeypatch.setattr(checks, "solid_in_box", off)
    with pytest.raises(CutConsistencyError, match="interface length .* tolerance") as e:
        cut_mesh(msh, b)
    assert "does not close" in str(e.value)


def test_solid_in_box_exact():
    """The expected areas: circles across walls and corners, the cilium standing on the floor."""
    for c, R, exact in [((1.0, 0.5), 0.25, 0.5 * math.pi * 0.0625),  # half disk
                        ((0.0, 0.0), 0.25, 0.25 * math.pi * 0.0625),  # quarter disk
                        ((0.5, 0.5), 0.2, math.pi * 0.04),  # inside
                        ((0.5, 1.25), 0.25, 0.0),  # outside, touching the top wall
                        ((0.5, -0.2), 0.3, 0.09 * math.acos(2 / 3) - 0.2 * math.sqrt(0.05))]:
        r = solid_in_box(SolidBoundary.circle(c, R), (0.0, 0.0, 1.0, 1.0))
        assert abs(r["area"] - exact) < 1e-14
    # tangent to the right wall from inside where two arcs join (the study's one false alarm:
    # the tangency's crossings, 1e-8 apart, left a wall interval between the two arcs' pieces)
    R = 0.17889215699863817
    r = solid_in_box(SolidBoundary.circle((1.0 - R, 0.2), R), (0.0, 0.0, 1.0, 1.0))
    assert abs(r["area"] - math.pi * R * R) < 1e-15
    # circle crossing the right wall: wet length of the arc inside, normals sum to its chord
    r = solid_in_box(SolidBoundary.circle((1.0, 0.5), 0.25), (0.0, 0.0, 1.0, 1.0))
    assert abs(r["wet_length"] - math.pi * 0.25) < 1e-14
    assert np.allclose(r["wet_normal"], [0.5, 0.0], atol=1e-15)


@pytest.mark.mpi
def test_degenerate_cuts_parallel(comm, mesh80, shapes):
    """2 ranks: near-degenerate cuts and their checks equal serial; errors on every rank."""
    msh, _ = box_mesh((-2, -2), (2, 2), (80, 80), comm=comm)
    ct, cs = Cutter(msh), Cutter(mesh80)
    for d in (1e-13, 7.5e-13):
        b = SolidBoundary.circle((d, 0.0), 1.0)
        cm, ref = ct.cut(b), cs.cut(b)
        for key in ("fluid_area", "interface_length"):
            assert abs(cm.checks[key] - ref.checks[key]) < 1e-13 * abs(ref.checks[key])
        assert abs(_area(msh, cm) - _area(mesh80, ref)) < 1e-12
        assert comm.allreduce(cm.volume.cells.size, MPI.SUM) == ref.volume.cells.size
    # a consistency failure is raised on every rank (collective)
    nested = SolidBoundary.merge([SolidBoundary.circle((0.0, 0.0), 1.0),
                                  SolidBoundary.circle((0.0, 0.0), 0.5)])
    with pytest.raises(CutConsistencyError):
        ct.cut(nested)
    # a few random placements of the study on both rank counts
    msh2, _ = box_mesh((0, 0), (1, 1), (20, 20), comm=comm)
    xs, ys = cut_degenerate.mesh_lines(msh2)
    c2 = Cutter(msh2)
    ms, _ = box_mesh((0, 0), (1, 1), (20, 20), comm=MPI.COMM_SELF)
    c1 = Cutter(ms)
    rng = np.random.default_rng(7)
    for fam in cut_degenerate.FAMILIES:
        p = None
        while p is None:
            p = cut_degenerate.placement(rng, fam, xs, ys, shapes)
        a2, a1 = _area(msh2, c2.cut(p.boundary)), _area(ms, c1.cut(p.boundary))
        assert abs(a2 - a1) < 1e-13 and abs(a1 - (1 - p.solid_area)) < 1e-10
