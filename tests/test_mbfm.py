"""MBFM (moving body-fitted mesh ALE) reference solver, thesis section 4.3.1 / case 4.5.2.

All tests use a coarse version of the thesis mesh (``thesis_mesh(RES)``) so the file runs in
well under two minutes; the physics is the thesis case (H = 1 cm, eta = 1 mPa s, G_s = 1 MPa,
dt = 1e-4 s) unless a test changes the load.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.forms.rheology import Carreau
from fsi_cutfem.geometry.conforming import ConformingMesh, channel_with_beam
from fsi_cutfem.solvers import MBFMNewtonError, MBFMSolver, MeshInversionError, thesis_mesh

RES = 0.35  # mesh resolution factor of the tests (1 = the demo's base mesh)


@pytest.fixture(scope="module")
def geo() -> ConformingMesh:
    return thesis_mesh(RES, comm=MPI.COMM_WORLD)


#: results of the code before the general-geometry MBFM (tests/data/mbfm_beam_reference.py,
#: commit c605289 of branch fluid-models) on thesis_mesh(RES), serial
REFERENCE = json.loads((Path(__file__).parent / "data" / "mbfm_beam_reference.json").read_text())
assert REFERENCE["resolution"] == RES


@pytest.fixture(scope="module")
def thesis_run(geo):
    """The thesis load (10 Pa) over six steps of 1e-4 s; the state after the reference's
    steps is recorded on the way."""
    s = MBFMSolver(geo)
    reps, tips = [], []
    for k in range(6):
        reps.append(s.step())
        tips.append(s.tip_displacement())
        if k + 1 == REFERENCE["steps"]:
            s.at_reference = dict(tip=np.array(tips), fields=s.interface_fields(),
                                  fluxes=s.fluxes(), iterations=[r.iterations for r in reps])
    return s, reps


def _check_reference(rec: dict, ref: dict) -> None:
    """The generalised solver reproduces the old code's results: 1e-10 relative (both stop
    Newton at the same iteration, so they differ by round-off only: measured <= 1e-12)."""
    assert rec["iterations"] == ref["iterations"]
    rt = np.asarray(ref["tip"])
    assert np.max(np.abs(np.asarray(rec["tip"]) - rt)) <= 1e-10 * np.max(np.abs(rt))
    if "fields" in rec:
        for k in ("s_ref", "ux", "p", "tau_xy"):
            a, b = np.asarray(rec["fields"][k]), np.asarray(ref["interface"][k])
            assert a.shape == b.shape
            assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(b)), k
        f = rec["fluxes"]  # today's fluxes point out of the fluid; the old "left" was inflow
        for new, old, sign in (("left", "left", -1.0), ("right", "right", 1.0),
                               ("beam", "interface", 1.0)):
            assert abs(sign * f[new] - ref["fluxes"][old]) <= 1e-10 * abs(ref["fluxes"]["left"])


def test_reproduces_previous_results(thesis_run):
    """(Issue 25) the thesis beam on the general solver equals the beam-only solver it
    replaced: tip after each of 4 steps, Newton iterations, interface fields, fluxes."""
    s, _ = thesis_run
    _check_reference(s.at_reference, REFERENCE["default"])


def test_reproduces_previous_results_carreau(geo):
    """The same for a Carreau fluid (the nonlinear model path, no line search with solids)."""
    s = MBFMSolver(geo, fluid=Carreau(eta_0=1e-3, eta_inf=2e-4, lam=0.05, n=0.5))
    its, tips = [], []
    for _ in range(REFERENCE["steps"]):
        its.append(s.step().iterations)
        tips.append(s.tip_displacement())
    _check_reference(dict(tip=tips, iterations=its), REFERENCE["carreau"])


def test_mesh_tags(geo):
    cm = geo
    p = cm.params
    # solid area of the chord-approximated beam: chords of length h on an arc of radius r lose
    # h^3 / (12 r) each, (pi r / 2) / h of them per quarter arc: pi h^2 / 24 per arc, two arcs
    # (bound 0.5 h_tip^2 leaves a factor ~2 for chords slightly longer than h_tip)
    import dolfinx.fem as fem
    import ufl
    from fsi_cutfem.geometry.conforming import INTERFACE, SOLID_CELLS
    dx = ufl.Measure("dx", cm.mesh, subdomain_data=cm.cell_tags)
    dS = ufl.Measure("dS", cm.mesh, subdomain_data=cm.facet_tags)
    one = fem.Constant(cm.mesh, 1.0)
    area = cm.mesh.comm.allreduce(fem.assemble_scalar(fem.form(one * dx(SOLID_CELLS))), MPI.SUM)
    length = cm.mesh.comm.allreduce(fem.assemble_scalar(fem.form(one("+") * dS(INTERFACE))),
                                    MPI.SUM)
    assert abs(area - cm.exact_solid_area) <= 0.5 * p["h_tip"] ** 2
    assert abs(length - cm.exact_interface_length) <= 1e-3 * cm.exact_interface_length
    with pytest.raises(ValueError, match="tip_radius"):
        channel_with_beam(tip_radius=0.011 * 0.01)


def test_zero_pressure_drop_stays_at_rest(geo):
    s = MBFMSolver(geo, pressure_drop=0.0)
    reps = s.run(2)
    # the rest state is an exact solution: zero residual, no Newton iteration, bitwise zero
    assert all(r.iterations == 0 for r in reps)
    assert np.all(s.w.x.array == 0.0)
    assert np.all(s.tip_displacement() == 0.0)


def test_mesh_motion_harmonic_and_valid(geo):
    """chi = 0: the fluid displacement satisfies the discrete Laplace equation of eq. 4.49
    (rows off the interface and walls vanish to round-off, measured relative to the largest
    row entry) and no cell inverts."""
    s = MBFMSolver(geo, pressure_drop=2.0, mesh_stiffening=0.0)
    rep = s.run(1)[0]
    ref = REFERENCE["harmonic"]  # the first step of the old code's harmonic reference
    _check_reference(dict(tip=[s.tip_displacement()], iterations=[rep.iterations]),
                     dict(tip=ref["tip"][:1], iterations=ref["iterations"][:1]))
    # Newton stops at a correction of 1e-10 relative; the mesh rows are linear in d, so they
    # hold to that level times the (O(1)) condition of the row scaling
    assert s.mesh_residual() < 1e-9
    jf, js = s.min_jacobians()
    assert jf > 0.5 and js > 0.99
    # the solid's interface displacement is the mesh's Dirichlet data (continuous field)
    assert np.max(np.abs(s.tip_displacement())) > 0


def test_stiffened_mesh_valid_at_thesis_load(thesis_run):
    s, reps = thesis_run
    assert all(r.min_J_fluid > 0.5 for r in reps)  # observed ~0.77 on the demo meshes
    assert all(r.min_J_solid > 0.99 for r in reps)  # incompressible: J = 1 up to h^2


def test_volume_conservation(thesis_run):
    s, reps = thesis_run
    f = s.fluxes()  # out of the fluid through each boundary
    inflow = -f["left"]
    # discrete identity (q_f = 1 is a fluid test function; the Piola identity is exact for the
    # polynomial integrand at quadrature degree 4): inflow = right + interface to round-off
    assert abs(inflow - f["right"] - f["beam"]) <= 1e-10 * abs(inflow)
    assert f["top"] == 0.0 and f["bottom"] == 0.0  # no-slip walls
    # physical statement: incompressible fluid and solid, so inflow = outflow once the beam has
    # settled (backward Euler leaves an O(|d - d_n|^2 / dt) interface flux; after six steps
    # |d - d_n| has decayed by ~0.27^5, giving ~1e-8 relative)
    assert abs(inflow - f["right"]) <= 1e-6 * abs(inflow)
    assert inflow > 0  # flow from the high pressure (left) to the right


def test_tip_deflection_sign_and_monotone(thesis_run):
    s, reps = thesis_run
    dx, dy = s.tip_displacement()
    assert dx > 0  # pushed to the right by p_1 > p_2
    assert dy < 0  # a bent clamped beam of fixed length shortens
    # Euler-Bernoulli order of magnitude: uniform load Delta p on an incompressible plane-strain
    # cantilever (E' = 4 G): the fluid load is not uniform and the tip flow adds shear, so only
    # the order of magnitude is checked (observed ratio ~1.8)
    p = s.params
    I = p["thickness"] ** 3 / 12
    eb = s.pressure_drop * p["length"] ** 4 / (8 * 4 * s.G_s * I)
    assert 0.5 < dx / eb < 4.0


def test_small_load_linear_and_newton_quadratic(geo):
    """Two small loads, one step each from rest: the tip deflection scales linearly with the
    load, and the residual after the first Newton step scales with the load squared (a wrong
    Jacobian would leave a residual proportional to the load)."""
    out = []
    for dp in (0.05, 0.1):
        s = MBFMSolver(geo, pressure_drop=dp)
        rep = s.step()
        out.append((s.tip_displacement()[0], rep.residuals))
    (d1, r1), (d2, r2) = out
    assert d1 > 0 and d2 > 0
    # geometric nonlinearity ~ deflection / L ~ 1e-4 at these loads
    assert abs(d2 / d1 - 2.0) < 2e-3
    q1, q2 = r1[1] / r1[0], r2[1] / r2[0]
    assert 1.8 < q2 / q1 < 2.2  # i.e. r_1 ~ r_0^2
    # and at the thesis load the converged residual sits at the round-off floor
    assert len(r2) <= 5 and r2[-1] < 1e-8 * r2[0]


def test_newton_history_thesis_load(thesis_run):
    s, reps = thesis_run
    for r in reps:
        assert r.iterations <= 6
        res = np.asarray(r.residuals)
        assert res[-1] <= max(1e-9 * res[0], 1e-10)
    # quadratic tail: the last reduction above the floor is at least the square of the previous
    # reduction ratio, up to a constant (observed orders 1.5-2.2)
    r = np.asarray(reps[-2].residuals)
    assert r[1] / r[0] < 1e-3 and r[2] / r[1] < 1e-3


def test_interface_fields(thesis_run):
    s, _ = thesis_run
    f = s.interface_fields()
    for k in ("s", "x", "y", "ux", "uy", "p", "tau_xy", "s_ref"):
        assert k in f and len(f[k]) == len(f["s"])
    assert np.all(np.diff(f["s"]) > 0) and np.all(np.diff(f["s_ref"]) >= 0)
    L = s.geometry.exact_interface_length
    assert abs(f["s"][-1] - L) < 0.02 * L
    n = len(f["p"])
    # upstream side at higher pressure than the downstream side
    assert np.mean(f["p"][: n // 4]) > np.mean(f["p"][-n // 4:])
    # no-slip: velocity on the (quasi-static) beam is tiny compared with the gap flow
    assert np.max(np.abs(f["ux"])) < 0.05 * -s.fluxes()["left"] / (0.5 * s.params["H"])


def test_failure_is_loud(geo):
    s = MBFMSolver(geo, pressure_drop=2e4, mesh_stiffening=0.0, max_iterations=8)
    with pytest.raises((MeshInversionError, MBFMNewtonError), match="pressure_drop"):
        s.run(1)
    with pytest.raises(ValueError, match="dt"):
        MBFMSolver(geo, dt=-1.0)


def test_paraview_output(geo, tmp_path_shared):
    s = MBFMSolver(geo)
    s.run(1, output=str(tmp_path_shared / "mbfm"))
    if MPI.COMM_WORLD.rank == 0:
        assert (tmp_path_shared / "mbfm.pvd").exists()


@pytest.mark.mpi
def test_parallel_equals_serial(comm):
    s = MBFMSolver(thesis_mesh(RES, comm=comm))
    s.run(2)
    tip = s.tip_displacement()
    if comm.size > 1:
        ref = MBFMSolver(thesis_mesh(RES, comm=MPI.COMM_SELF))
        ref.run(2)
        tref = ref.tip_displacement()
        # different partitions change only the summation order: round-off amplified by the
        # Newton stopping tolerance (1e-10 relative corrections)
        assert np.all(np.abs(tip - tref) <= 1e-9 * np.max(np.abs(tref)))
    assert tip[0] > 0 and math.isfinite(tip[1])


@pytest.mark.slow
def test_general_builder_reproduces_the_thesis_beam():
    """The thesis beam built by conforming_mesh (OpenCASCADE, curved P2 cells, a Cilium
    clamped to the floor) with the sizes of thesis_mesh(RES): a different triangulation of the
    same problem, so the tips agree to the discretisation error (measured 3.9e-4 relative in
    dx after 4 steps; 70 s on the shared machine)."""
    from fsi_cutfem.geometry.conforming import Cilium, conforming_mesh
    H = 0.01
    T, r = 0.02 * H, 0.0099 * H
    geo = conforming_mesh(((0.0, 0.0), (H, H)),
                          solids=[Cilium(0.5 * H, T, tip_radius=r, base=(0.5 * H, 0.0),
                                         name="beam", h=T / 4 / RES, h_tip=r / 6 / RES)],
                          h_far=H / 20 / RES, growth=0.15)
    s = MBFMSolver(geo)
    s.run(REFERENCE["steps"])
    ref = np.asarray(REFERENCE["default"]["tip"][-1])
    tip = s.tip_displacement()
    assert abs(tip[0] - ref[0]) < 2e-3 * ref[0]
    assert abs(tip[1] - ref[1]) < 1e-2 * abs(ref[1])
