"""The body-fitted (MBFM) solver on general geometries (issue 25): the conforming-mesh builder,
boundary conditions, forces, and the validation cases.

* geometry: tags, exact areas and lengths (P2 curved cells), bad input;
* Stokes past a cylinder with the exact solution of thesis eq. 4.57 (box [-1, 1]^2, R = 0.2,
  Dirichlet data from the exact field, eta = 1; the exact force is (4 pi eta, 0)): velocity,
  pressure and drag converge at the P2/P1 rates, the reaction force faster than the boundary
  integral of sigma n;
* a flexible flap clamped to a cylinder in a channel with a parabolic inflow bends downstream;
* a Carreau fluid past the cylinder: Newton converges, drag below the zero-shear Newtonian one;
* body forces, traction/pressure conditions, time-dependent data.

Every mesh is small (<= 4k cells); the file takes ~1 minute serial.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.forms.rheology import Carreau
from fsi_cutfem.geometry.conforming import (BOX_SIDES, FLUID, Cilium, Circle, ClosedCurve,
                                            Polygon, conforming_mesh)
from fsi_cutfem.solvers import (Free, MBFMSolver, NoSlip, Pressure, Traction, Velocity,
                                parabolic_inflow)

def _integral(m, form) -> float:
    return m.comm.allreduce(fem.assemble_scalar(fem.form(form)), MPI.SUM)


#: no-slip floor and ceiling (an unlisted box side is stress-free)
WALLS = {"bottom": NoSlip(), "top": NoSlip()}


# ------------------------------------------------------------------------------- geometry
def _many_bodies(comm):
    return conforming_mesh(
        ((0.0, 0.0), (2.2, 0.41)),
        obstacles=[Circle((0.2, 0.2), 0.05, name="cylinder", h=0.01),
                   Polygon([(1.0, 0.1), (1.2, 0.1), (1.1, 0.25)], name="tri"),
                   ClosedCurve([(1.6 + 0.08 * math.cos(a), 0.2 + 0.05 * math.sin(a))
                                for a in np.linspace(0, 2 * np.pi, 8)[:-1]], name="egg")],
        solids=[Cilium(0.35, 0.02, tip_radius=0.0, base=(0.25, 0.2), angle_deg=0.0,
                       name="flap", h=0.005),
                Cilium(0.1, 0.01, base=(0.7, 0.0), name="cil")],
        h_far=0.04, comm=comm)


def _measures(geo) -> np.ndarray:
    m = geo.mesh
    dx = ufl.Measure("dx", m, subdomain_data=geo.cell_tags)
    ds = ufl.Measure("ds", m, subdomain_data=geo.facet_tags)
    dS = ufl.Measure("dS", m, subdomain_data=geo.facet_tags)
    one = fem.Constant(m, 1.0)
    vals = [_integral(m, one * dx(FLUID))]
    for b in geo.bodies.values():
        if b.is_solid:
            vals += [_integral(m, one * dx(b.cell_tag)), _integral(m, one("+") * dS(b.facet_tag)),
                     _integral(m, one * ds(b.clamp_tag))]
        else:
            vals.append(_integral(m, one * ds(b.facet_tag)))
    return np.array(vals)


@pytest.mark.mpi
def test_conforming_mesh_tags_and_exact_measures(comm):
    geo = _many_bodies(comm)
    assert geo.tags == {"left": 1, "right": 2, "bottom": 3, "top": 4, "cylinder": 10, "tri": 11,
                        "egg": 12, "flap": 13, "flap:clamp": 14, "cil": 15, "cil:clamp": 16}
    assert [b.name for b in geo.solids] == ["flap", "cil"]
    assert geo.bodies["cil"].cell_tag == 3 and np.allclose(geo.bodies["cil"].tip, [0.7, 0.1])
    meas = _measures(geo)
    exact = [geo.exact_fluid_area]
    for b in geo.bodies.values():
        exact += ([b.exact_area, b.exact_length, math.nan] if b.is_solid else [b.exact_length])
    exact = np.array(exact)
    ok = np.isfinite(exact)
    # P2 geometry: mid-side nodes on the exact curves, boundary/area errors O(h^4): measured
    # <= 7e-6 relative at these sizes (affine cells would give ~1e-3 on the circle)
    assert np.all(np.abs(meas[ok] - exact[ok]) <= 2e-5 * np.abs(exact[ok]))
    # the cilium on the floor is clamped along its base (the root below the floor is cut off),
    # the flap on the cylinder along an arc of the circle: the cylinder's wet boundary is the
    # rest of the circle
    clamp_cil, clamp_flap = meas[-1], meas[-4]
    assert clamp_cil == pytest.approx(0.01, rel=1e-10)
    arc = 2 * math.asin(0.01 / 0.05) * 0.05  # the flap (T = 0.02) meets it over +-asin(T/2R)
    assert clamp_flap == pytest.approx(arc, rel=1e-5)
    cyl = geo.bodies["cylinder"]
    assert cyl.exact_length == pytest.approx(2 * math.pi * 0.05 - arc, rel=1e-12)
    assert cyl.exact_area == pytest.approx(math.pi * 0.05**2, rel=1e-12)  # the hole
    assert geo.bodies["tri"].exact_length == pytest.approx(0.2 + 2 * math.hypot(0.1, 0.15))
    # every exterior facet carries exactly one tag: a box side, an obstacle, a clamp
    m = geo.mesh
    m.topology.create_connectivity(1, 2)
    nown = m.topology.index_map(1).size_local
    ext = dolfinx.mesh.exterior_facet_indices(m.topology)
    ft = geo.facet_tags
    ext_tags = set(BOX_SIDES.values()) | {10, 11, 12, 14, 16}
    tagged_ext = ft.indices[np.isin(ft.values, list(ext_tags))]
    assert np.array_equal(np.unique(ft.indices), np.sort(ft.indices))  # one tag per facet
    assert np.array_equal(np.sort(tagged_ext[tagged_ext < nown]), np.sort(ext[ext < nown]))
    # wet facets are interior facets between a fluid and a solid cell
    f2c = m.topology.connectivity(1, 2)
    ct = np.zeros(m.topology.index_map(2).size_local + m.topology.index_map(2).num_ghosts, int)
    ct[geo.cell_tags.indices] = geo.cell_tags.values
    for tag, cell_tag in ((13, 2), (15, 3)):
        for f in ft.find(tag):
            cs = f2c.links(f)
            if len(cs) == 2:  # (a ghost facet may see one of its cells only)
                assert sorted(ct[cs]) == [FLUID, cell_tag]
    if comm.size > 1:  # the same mesh on 2 ranks as serially
        ref = _measures(_many_bodies(MPI.COMM_SELF))
        assert np.allclose(meas, ref, rtol=1e-12, atol=0)


def test_bad_geometry_is_reported():
    box = ((0.0, 0.0), (1.0, 0.5))
    c = Circle((0.3, 0.25), 0.1, name="c")
    cases = [
        (dict(obstacles=[Circle((0.95, 0.25), 0.1)]), "not inside the box"),
        (dict(obstacles=[c, Circle((0.45, 0.25), 0.1, name="d")]), "overlap"),
        (dict(obstacles=[c, Polygon([(0.35, 0.2), (0.6, 0.2), (0.6, 0.3)], name="p")]),
         "overlap"),
        (dict(solids=[Cilium(0.2, 0.02, base=(0.5, 0.0)), Cilium(0.2, 0.02, base=(0.51, 0.0))]),
         "overlap"),
        (dict(solids=[Cilium(0.2, 0.02, base=(0.5, 0.1))]), "attached to nothing"),
        (dict(solids=[Cilium(0.6, 0.02, base=(0.5, 0.0))]), "outside the box"),
        (dict(obstacles=[c], solids=[Cilium(0.1, 0.02, base=(0.3, 0.0), name="c")]),
         "already used"),
        (dict(obstacles=[Circle((0.3, 0.25), 0.1, name="left")]), "already used"),
        (dict(obstacles=[c], solids=[Cilium(0.45, 0.02, base=(0.3, 0.0))]), "cut in 2 pieces"),
        (dict(obstacles=[c], solids=[Cilium(0.25, 0.02, base=(0.3, 0.0))]),
         "tip .* is not on its wet boundary"),
        (dict(obstacles=[Polygon([(0.2, 0.1), (0.4, 0.3), (0.4, 0.1), (0.2, 0.3)])]),
         "intersects itself"),
        (dict(obstacles=[Circle((0.3, 0.25), 0.1, h=0.02)], h_far=0.01), "exceeds h_far"),
    ]
    for kw, msg in cases:
        with pytest.raises(ValueError, match=msg):
            conforming_mesh(box, comm=MPI.COMM_SELF, **kw)
    with pytest.raises(TypeError, match="obstacle 0 must be one of"):
        conforming_mesh(box, obstacles=[Cilium(0.1, 0.01)], comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="box must have"):
        conforming_mesh(((0, 0), (0, 1)), comm=MPI.COMM_SELF)


# ---------------------------------------------------------- Stokes past a cylinder, exact
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from mbfm_validation import exact_cylinder  # noqa: E402  (eq. 4.57 of demos/cylinder.py)


def test_stokes_cylinder_exact_solution_converges():
    """(Issue 25 b) rigid cylinder, no solid dofs, exact Dirichlet data: measured
    eu = 5.8e-4, 8.4e-5, 1.1e-5 (rates 2.8, 3.0), ep = 3.3e-3, 9.3e-4, 2.4e-4 (1.8, 2.0),
    reaction drag error 1.4e-3, 1.2e-4, 8.3e-6 (3.5, 3.9), boundary-integral drag error
    1.6e-3, 5.9e-4, 1.6e-4 (1.4, 1.9) at k = 1, 2, 4."""
    F_exact = 4.0 * math.pi  # the force on the cylinder of eq. 4.57 with eta = 1
    rows = []
    for k in (1, 2, 4):
        s, rep, eu, ep = exact_cylinder(k)  # (k: mesh sizes divided by k)
        Fr, Ft = s.forces()["cylinder"], s.forces("traction")["cylinder"]
        rows.append((eu, ep, abs(Fr[0] - F_exact) / F_exact, abs(Ft[0] - F_exact) / F_exact,
                     abs(Fr[1]) / F_exact))
        # solid-free: only (u, p) are built and the linear problem takes one Newton step
        assert s._fields == ("u", "p_f") and not s.has_solids
        nu = s.V.dofmap.index_map.size_global * 2
        assert s.num_dofs == nu + s.Q.dofmap.index_map.size_global
        assert rep.iterations == 1 and rep.residuals[-1] < 1e-12 * rep.residuals[0]
    e = np.array(rows)
    rate = np.log(e[:-1] / e[1:]) / math.log(2.0)
    # P2/P1: velocity O(h^3), pressure O(h^2); bounds ~10% under the measured finest rates
    assert np.all(rate[:, 0] > 2.6) and np.all(rate[:, 1] > 1.6)
    # drag: the reaction converges like the energy error squared (h^4), the pointwise
    # traction like the stress (h^2); the reaction is the more accurate on every mesh, by
    # 20x on the finest
    assert rate[-1, 2] > 3.4 and rate[-1, 3] > 1.5
    assert np.all(e[:, 2] < 0.9 * e[:, 3]) and e[-1, 2] < 0.1 * e[-1, 3]
    assert e[-1, 2] < 2e-5
    assert np.all(e[:, 4] < 1e-4)  # symmetric: no lift (measured <= 2.1e-5 relative)


@pytest.mark.mpi
def test_stokes_cylinder_parallel_equals_serial(comm):
    s, _, eu, ep = exact_cylinder(1, comm=comm)
    F = s.forces()["cylinder"]
    if comm.size > 1:
        s1, _, eu1, ep1 = exact_cylinder(1, comm=MPI.COMM_SELF)
        F1 = s1.forces()["cylinder"]
        # a linear solve: round-off of the partitioned sums only
        assert np.allclose(F, F1, rtol=1e-10, atol=1e-12 * abs(F1[0]))
        assert abs(eu - eu1) <= 1e-8 * eu1 and abs(ep - ep1) <= 1e-8 * ep1
    assert abs(F[0] - 4 * math.pi) < 2e-3 * 4 * math.pi


def test_curved_cells_beat_affine_on_the_cylinder():
    """The same mesh with affine cells (order=1): the chords of the circle cost accuracy;
    measured drag error 3.9e-3 (affine) vs 1.2e-4 (P2) at k = 2."""
    s1 = exact_cylinder(2, order=1)[0]
    s2 = exact_cylinder(2, order=2)[0]
    e1, e2 = (abs(s.forces()["cylinder"][0] - 4 * math.pi) for s in (s1, s2))
    assert e2 < 0.1 * e1


# -------------------------------------------------------------- FSI: flap on a cylinder
H_CH, L_CH = 1e-2, 3e-2


@pytest.fixture(scope="module")
def flap_on_cylinder():
    """A channel H = 1 cm, L = 3 cm; a cylinder (R = 0.1 H) at (0.3 L, 0.4 H) carries a flap
    (length 0.25 H, thickness 0.02 H, G_s = 1e5 Pa) on its top; parabolic inflow
    u_max = 0.2 m/s, stress-free outflow, water; 3 steps of 1 ms."""
    R, T = 0.1 * H_CH, 0.02 * H_CH
    geo = conforming_mesh(((0.0, 0.0), (L_CH, H_CH)),
                          obstacles=[Circle((0.3 * L_CH, 0.4 * H_CH), R, name="cylinder",
                                            h=R / 3)],
                          solids=[Cilium(0.25 * H_CH, T, base=(0.3 * L_CH, 0.4 * H_CH + R),
                                         angle_deg=90.0, name="flap", h=T / 2)],
                          h_far=H_CH / 6, growth=0.3)
    s = MBFMSolver(geo, fluid=1e-3, G_s=1e5, dt=1e-3,
                   bcs={"left": Velocity(parabolic_inflow(0.2, 0.0, H_CH)), "right": Free(),
                         "bottom": NoSlip(), "top": NoSlip()})
    reps = s.run(3)
    return s, reps


def test_flap_on_cylinder_bends_downstream(flap_on_cylinder):
    """(Issue 25 c) runs, bends downstream, conserves volume, the two force methods agree."""
    s, reps = flap_on_cylinder
    assert all(r.iterations <= 5 for r in reps)
    assert all(r.min_J_fluid > 0.9 and r.min_J_solid > 0.99 for r in reps)
    dx, dy = s.tip_displacement("flap")
    T = s.geometry.bodies["flap"].thickness
    # pushed downstream by a fraction of its thickness (measured 0.23 T), shortening
    # geometrically (dy ~ -dx^2 / L_f: measured -1.2e-3 T)
    assert 0.1 * T < dx < 0.5 * T and dy < 0 and abs(dy) < 0.01 * T
    f = s.fluxes()
    assert abs(sum(f.values())) <= 1e-10 * abs(f["left"])  # incompressible: exact balance
    assert f["left"] < 0 < f["right"]
    Fr, Ft = s.forces(), s.forces("traction")
    for name in ("cylinder", "flap"):
        assert Fr[name][0] > 0  # drag downstream
        # measured 0.2% (cylinder) and 0.4% (flap) apart; the corners between the flap and
        # the cylinder (re-entrant, singular stress) make the per-body split mesh dependent
        assert abs(Fr[name][0] - Ft[name][0]) < 0.02 * Fr[name][0]
    # the interface fields along the flap: traction integrated with the sample weights is the
    # boundary-integral force; the arc length spans the wet boundary
    fl = s.interface_fields("flap")
    Fq = np.array([np.sum(fl["tx"] * fl["weights"]), np.sum(fl["ty"] * fl["weights"])])
    # (3 Gauss points per facet against the form's quadrature: measured 1e-6 relative)
    assert np.allclose(Fq, Ft["flap"], rtol=1e-5, atol=1e-5 * abs(Ft["flap"][0]))
    L_wet = s.geometry.bodies["flap"].exact_length
    assert np.all(np.diff(fl["s"]) > 0) and abs(fl["s"][-1] - L_wet) < 0.02 * L_wet
    # the flap's left (upstream) side sees a higher pressure than its right side
    n = len(fl["p"])
    assert np.mean(fl["p"][: n // 3]) > np.mean(fl["p"][-n // 3:])
    cy = s.interface_fields("cylinder")
    assert np.all(np.diff(cy["s_ref"]) >= 0) and cy["s_ref"][-1] < 2 * math.pi * 0.1 * H_CH


# ------------------------------------------------------------------- Carreau past a cylinder
@pytest.fixture(scope="module")
def channel_cylinder():
    return conforming_mesh(((0.0, 0.0), (4.0, 1.0)),
                           obstacles=[Circle((1.0, 0.5), 0.15, name="cyl", h=0.03)],
                           h_far=0.15, growth=0.3)


def test_carreau_past_cylinder(channel_cylinder):
    """(Issue 25 d) shear thinning lowers the drag: Carreau (eta_0 = 1, eta_inf = 0.01,
    lambda = 1, n = 0.5) at u_max = 1 (wall shear ~ 7 / s): Newton converges quadratically;
    measured drag 10.12 vs 27.91 for the Newtonian eta_0 = 1 fluid (and 0.28 for eta_inf)."""
    bcs = {"left": Velocity(parabolic_inflow(1.0, 0.0, 1.0)), "right": "free", **WALLS}
    drag = {}
    for key, fl in (("eta_0", 1.0), ("eta_inf", 0.01),
                    ("carreau", Carreau(eta_0=1.0, eta_inf=0.01, lam=1.0, n=0.5))):
        s = MBFMSolver(channel_cylinder, fluid=fl, bcs=bcs)
        rep = s.solve()
        drag[key] = s.forces()["cyl"][0]
        if key == "carreau":
            assert s.line_search and rep.iterations <= 8  # measured 6
            r = np.asarray(rep.residuals)
            assert r[-1] < 1e-10 * r[0]
            assert r[-1] / r[-2] < 1e-3 and r[-2] / r[-3] < 1e-2  # quadratic tail
    assert drag["eta_inf"] < drag["carreau"] < 0.6 * drag["eta_0"]
    # Newtonian drag is linear in the viscosity (same velocity data): a check of the path
    assert drag["eta_inf"] == pytest.approx(0.01 * drag["eta_0"], rel=1e-10)


# ---------------------------------------------------- boundary conditions and body forces
@pytest.fixture(scope="module")
def empty_channel():
    return conforming_mesh(((0.0, 0.0), (2.0, 1.0)), h_far=0.25, comm=MPI.COMM_SELF)


def test_body_force_poiseuille_is_exact(empty_channel):
    """A body force f_x between no-slip walls, the Poiseuille profile u = f y (H - y) / (2 eta)
    given at both ends: P2/P1 holds the exact solution (to round-off), with no pressure
    gradient (a wrongly signed or missing force would need p = -+ f x to balance it)."""
    f, eta = 3.0, 0.5
    prof = lambda x: np.vstack([f * x[1] * (1.0 - x[1]) / (2 * eta), 0.0 * x[1]])  # noqa: E731
    s = MBFMSolver(empty_channel, fluid=eta, fluid_force=lambda t: (f, 0.0),
                   bcs={"left": Velocity(prof), "right": Velocity(prof), **WALLS})
    s.solve()
    X = s.V.tabulate_dof_coordinates()
    u = s.w.x.array[s._map["u"]].reshape(-1, 2)
    exact = prof(X.T)[0]
    assert np.max(np.abs(u[:, 0] - exact)) < 1e-11 * np.max(exact)
    assert np.max(np.abs(u[:, 1])) < 1e-11 * np.max(exact)
    p = s.w.x.array[s._map["p_f"]]  # pinned to 0 at the lower-left corner (no natural side)
    assert np.allclose(s.pressure_pin[0], [0.0, 0.0])
    assert np.max(np.abs(p)) < 1e-10 * f


def test_traction_pressure_and_timed_data(empty_channel):
    """Pressure(p) equals Traction(-p n) (n = -e_x on the left), and a callable of (x, t)
    equals the constant at that time; the exact Poiseuille traction (callable of x, with its
    shear part) gives the exact flux; a ramped inflow carries the ramped flux."""
    p0, eta, L, H = 2.0, 1e-3, 2.0, 1.0
    a = MBFMSolver(empty_channel, bcs={"left": Pressure(p0), **WALLS})  # right: stress-free
    b = MBFMSolver(empty_channel, bcs={"left": Traction((p0, 0.0)), "right": Free(), **WALLS})
    c = MBFMSolver(empty_channel, bcs={"left": Pressure(lambda x, t: p0 * t), **WALLS}, dt=1.0)
    for s in (a, b):
        s.solve()
    c.step()  # t = 1: p = p0
    scale = np.max(np.abs(a.w.x.array))
    assert np.allclose(a.w.x.array, b.w.x.array, rtol=0, atol=1e-12 * scale)
    assert np.allclose(a.w.x.array, c.w.x.array, rtol=0, atol=1e-12 * scale)
    # the shear-free ends (sigma n = -p n: the thesis' condition) are not the Poiseuille
    # traction, whose shear part eta u'(y) they miss: the flux is measured 4.6% above
    # p0 H^3 / (12 eta L). The exact traction of u = G y (H - y) / (2 eta), p = p0 (1 - x/L):
    G = p0 / L
    du = lambda y: G * (H - 2 * y) / (2 * eta)  # noqa: E731
    q_exact = p0 * H**3 / (12 * eta * L)
    assert 1.0 < -a.fluxes()["left"] / q_exact < 1.1
    e = MBFMSolver(empty_channel, bcs={
        "left": Traction(lambda x: np.vstack([p0 + 0.0 * x[1], -eta * du(x[1])])),
        "right": Traction(lambda x: np.vstack([0.0 * x[1], eta * du(x[1])])), **WALLS})
    e.solve()
    fe = e.fluxes()
    assert -fe["left"] == pytest.approx(q_exact, rel=1e-10)
    assert fe["right"] == pytest.approx(q_exact, rel=1e-10)
    # a ramped parabolic inflow: half the flux at half the ramp time
    U, ramp = 0.3, 2.0
    s = MBFMSolver(empty_channel, bcs={"left": Velocity(parabolic_inflow(U, 0.0, 1.0, ramp)),
                                       "right": "free", **WALLS}, dt=1.0)
    s.step()
    assert -s.fluxes()["left"] == pytest.approx(0.5 * 2.0 / 3.0 * U, rel=1e-12)
    s.step()
    assert -s.fluxes()["left"] == pytest.approx(2.0 / 3.0 * U, rel=1e-12)


def test_solid_force_program_and_callable_agree():
    """A cilium in a closed box pushed by a solid body force: a ForceProgram dict, a
    callable of t and a constant give the same state; it bends along the force."""
    geo = conforming_mesh(((0.0, 0.0), (1.0, 1.0)),
                          solids=[Cilium(0.4, 0.04, base=(0.5, 0.0), name="c", h=0.02)],
                          h_far=0.2, comm=MPI.COMM_SELF)
    kw = dict(fluid=1.0, G_s=1e3, dt=0.05, bcs={n: "noslip" for n in BOX_SIDES})
    f0 = 2.0  # Euler-Bernoulli static tip deflection f0 T L^4 / (8 4 G I) = 0.3 T
    runs = [MBFMSolver(geo, solid_force={"type": "constant", "f": [f0, 0.0]}, **kw),
            MBFMSolver(geo, solid_force=lambda t: (f0, 0.0), **kw),
            MBFMSolver(geo, solid_force={"c": (f0, 0.0)}, **kw)]
    for s in runs:
        s.run(2)
    tips = [s.tip_displacement("c") for s in runs]
    assert np.allclose(tips[0], tips[1], rtol=1e-12) and np.allclose(tips[0], tips[2], rtol=1e-12)
    assert tips[0][0] > 0 and abs(tips[0][1]) < 0.1 * tips[0][0]
    # closed box (no natural boundary): the pressure is pinned at the lower-left corner
    assert np.allclose(runs[0].pressure_pin[0], [0.0, 0.0])
    f = runs[0].fluxes()
    assert all(f[n] == 0.0 for n in ("left", "right", "bottom", "top"))  # no-slip walls
    # the solid's area is conserved exactly (q_s = 1 tests det F - 1), so the flux through
    # Gamma_fs is the backward-Euler defect O(|d - d_n|^2 / dt): measured 2e-5 of the flow the
    # tip's motion displaces (tip speed x length)
    speed = np.linalg.norm(tips[0]) / (2 * kw["dt"])
    assert abs(f["c"]) < 1e-3 * speed * 0.4
    # the fluid resists the motion (quasi-static: it carries most of the applied force
    # f0 x area = 0.032 N/m; measured 0.026 after 2 steps)
    F = runs[0].forces()["c"]
    assert -f0 * 0.016 < F[0] < -0.5 * f0 * 0.016


def test_cut_solver_boundary_conditions_accepted(channel_cylinder):
    """The cut solvers' FluidBoundaryConditions (by integer tag, unlisted sides stress-free)
    give the same solve as the named conditions; integer tags work in the dict too."""
    from fsi_cutfem.fluid.boundary import FluidBoundaryConditions
    from fsi_cutfem.geometry import BOTTOM, LEFT, TOP
    g = parabolic_inflow(1.0, 0.0, 1.0)
    geo = channel_cylinder
    runs = [MBFMSolver(geo, bcs=FluidBoundaryConditions(geo.facet_tags).velocity(LEFT, g)
                       .no_slip(BOTTOM, TOP)),
            MBFMSolver(geo, bcs={"left": Velocity(g), "bottom": NoSlip(), "top": NoSlip()}),
            MBFMSolver(geo, bcs={LEFT: Velocity(g), BOTTOM: "noslip", TOP: "noslip",
                                 "right": Free(), geo.tags["cyl"]: NoSlip()})]
    for s in runs:
        s.solve()
    ref = runs[1].w.x.array
    for s in (runs[0], runs[2]):
        assert np.allclose(s.w.x.array, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    assert runs[1].bc_specs["right"] == Free()  # the default of a box side
    with pytest.raises(ValueError, match="periodic"):
        MBFMSolver(geo, bcs=FluidBoundaryConditions(geo.facet_tags).periodic_x())
    with pytest.raises(ValueError, match="two conditions"):
        MBFMSolver(geo, bcs={"left": Free(), LEFT: NoSlip()})


def test_bad_solver_input_is_reported(channel_cylinder, empty_channel):
    g = channel_cylinder
    with pytest.raises(ValueError, match="unknown boundary 'inlet'"):
        MBFMSolver(g, bcs={"inlet": Velocity((1.0, 0.0))})
    with pytest.raises(ValueError, match="unknown condition"):
        MBFMSolver(g, bcs={"left": "slip"})
    with pytest.raises(TypeError, match="must be NoSlip"):
        MBFMSolver(g, bcs={"left": 3.0})
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        MBFMSolver(g, bcs={"left": Velocity((1.0, 0.0, 0.0))})
    with pytest.raises(ValueError, match="not finite"):
        MBFMSolver(g, bcs={"left": Velocity(lambda x: np.vstack([np.nan * x[0], x[1]]))})
    with pytest.raises(ValueError, match="no solids"):
        MBFMSolver(g, solid_force=(1.0, 0.0))
    with pytest.raises(ValueError, match="pressure_drop"):
        MBFMSolver(g, bcs={"left": "free"}, pressure_drop=1.0)
    with pytest.raises(ValueError, match="body force"):
        MBFMSolver(g, fluid_force=(1.0, 2.0, 3.0))
    s = MBFMSolver(g, bcs={"left": NoSlip(), "right": Free()})
    with pytest.raises(ValueError, match="no solids"):
        s.tip_displacement()
    with pytest.raises(ValueError, match="unknown body"):
        s.interface_fields("flap")
    geo = conforming_mesh(((0.0, 0.0), (1.0, 1.0)),
                          solids=[Cilium(0.3, 0.05, base=(0.5, 0.0), name="c")], h_far=0.25,
                          comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="FSI interface"):
        MBFMSolver(geo, bcs={"c": NoSlip()})
    with pytest.raises(ValueError, match="unknown solids"):
        MBFMSolver(geo, G_s={"d": 1e3})


def test_demo_mbfm_obstacles_quick_runs(tmp_path_shared):
    """demos/mbfm_obstacles.py executes with --quick (it asserts its own results: drags
    downstream, the flap bent downstream, the two force methods within 3%, volume conserved,
    the cylinder's drag within 1% of the cylinder alone) and writes its JSON."""
    import importlib.util
    import json
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "demos" / "mbfm_obstacles.py"
    spec = importlib.util.spec_from_file_location("mbfm_obstacles_demo", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    js = pathlib.Path(tmp_path_shared) / "mbfm_obstacles.json"
    mod.main(["--quick", "--json", str(js), "--out", str(pathlib.Path(tmp_path_shared) / "o")])
    data = json.loads(js.read_text())
    assert data["quick"] is True and len(data["runs"]) == 1
    r = data["runs"][0]
    assert r["steps"] == 3 and r["tip"][0] > 0
    assert set(r["forces"]) == {"cylinder", "flap"}
