"""Solid (issue 5): incompressible hyperelastic cilium, P2/P1 total Lagrangian, plane strain."""

import math

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.mesh
from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry import SOLID, WET, cilia, rounded_cilium
from fsi_cutfem.solid import SolidNewtonError, SolidProblem, density_from_elasticity_number

L, T = 0.5, 0.02          # thesis section 5.1 cilium (H = 1): L = 0.5 H, T_c = 0.02 H
ASPECT = L / T            # 25, the minimum aspect ratio for the beam comparison
_MESHES = {}


def _cilium(h, tip_radius=0.0, comm=MPI.COMM_WORLD, **kw):
    """Cached cilium meshes. Sharp tips (tip_radius = 0) mesh in 0.02 s; rounded tips take
    3-25 s in gmsh (MeshSizeFromCurvature), so only one test uses a (partly) rounded tip."""
    key = (h, tip_radius, comm.size, tuple(sorted(kw.items())))
    if key not in _MESHES:
        _MESHES[key] = rounded_cilium(L, T, tip_radius=tip_radius, h=h, comm=comm, **kw)
    return _MESHES[key]


class _ConstantState:
    """Evaluate spatially constant UFL expressions of a constant 2x2 matrix F (compiled once)."""

    def __init__(self, build):
        self.mesh = dolfinx.mesh.create_unit_square(MPI.COMM_SELF, 1, 1)
        self.F = fem.Constant(self.mesh, np.eye(2))
        M = build(self.F)
        self.forms = [[fem.form(M[i, j] * ufl.dx(domain=self.mesh)) for j in range(2)]
                      for i in range(2)]

    def __call__(self, Fm):
        self.F.value[:] = Fm
        return np.array([[fem.assemble_scalar(f) for f in row] for row in self.forms])


# --------------------------------------------------------------------------------------------
# form level: the constitutive relation (eq. 2.10) and its strain energy

def test_stress_matches_eq_2_10_with_minus_sign():
    """sigma from UFL-differentiated W equals G_I (B - I) - G_II (B^-1 - I) - p I at J = 1."""
    GI, GII, p = 3.0, 1.25, 0.7
    a, b, c = 1.3, 0.4, -0.2
    Fm = np.array([[a, b], [c, (1 + b * c) / a]])          # det F = 1 exactly
    sig = _ConstantState(lambda F: sf.cauchy_stress(F, p, GI, GII))(Fm)
    B = Fm @ Fm.T
    ref = GI * (B - np.eye(2)) - GII * (np.linalg.inv(B) - np.eye(2)) - p * np.eye(2)
    # exact up to round-off of the UFL-generated kernel (entries O(10))
    assert np.allclose(sig, ref, rtol=0, atol=1e-12)
    # stress-free reference and W(I) = 0 (the ln J terms shift the multiplier only)
    P = _ConstantState(lambda F: sf.first_piola(F, 0.0, GI, GII))(np.eye(2))
    assert np.allclose(P, 0, atol=1e-14)
    W = _ConstantState(lambda F: sf.strain_energy(F, GI, GII) * ufl.Identity(2))(np.eye(2))
    assert np.allclose(W, 0, atol=1e-14)


def _uniaxial_curve(GI, GII, lams):
    """Plane-strain uniaxial Cauchy stress sigma_yy (Pa) at axial stretches (sigma_xx = 0)."""
    ev = _ConstantState(lambda F: sf.cauchy_stress(F, 0.0, GI, GII))
    out = []
    for lam in lams:
        s0 = ev(np.diag([1.0 / lam, lam]))
        out.append(s0[1, 1] - s0[0, 0])                      # p chosen so that sigma_xx = 0
    return np.array(out)


def test_mooney_rivlin_stiffer_in_compression():
    """Section 2.1.1: MR (G_II > 0) is stiffer than neo-Hookean in uniaxial compression."""
    GI, GII = 1.0, 0.5
    lams = np.linspace(0.5, 0.95, 10)
    nh = _uniaxial_curve(GI, 0.0, lams)
    mr = _uniaxial_curve(GI, GII, lams)
    assert np.all(nh < 0) and np.all(mr < nh)                # compressive, MR larger magnitude
    # analytic plane-strain curve: sigma = (G_I + G_II)(lam^2 - lam^-2); in plane strain
    # I1 = I2, so the MR/NH ratio is the constant (G_I + G_II)/G_I (see forms/solid.py)
    assert np.allclose(mr, (GI + GII) * (lams**2 - lams**-2), rtol=1e-12)
    assert np.allclose(mr / nh, (GI + GII) / GI, rtol=1e-12)
    # the tangent stiffness d sigma / d lam grows under compression for both models
    dmr = np.gradient(mr, lams)
    assert np.all(np.diff(dmr) < 0)


# --------------------------------------------------------------------------------------------
# exactness: patch test, rigid rotation

def _patch(comm, model_GII=0.0):
    GI = 1e4
    sm = rounded_cilium(0.2, 0.1, tip_radius=0.0, h=0.05, comm=comm)  # affine (straight) cells
    a, b, c = 1.1, 0.2, -0.1
    F0 = np.array([[a, b], [c, (1 + b * c) / a]])
    p0 = 0.3 * GI
    P0 = sf.first_piola(fem.Constant(sm.mesh, F0), p0, GI, model_GII)
    N = ufl.FacetNormal(sm.mesh)

    def traction(sp):  # dead load P(F0, p0) N on the wet boundary
        return sf.reference_traction_residual(ufl.dot(P0, N), sp.w_test, sp.ds_wet)

    sp = SolidProblem(sm, GI, model_GII, extra_residual=traction)

    def exact(x):
        return np.vstack([(F0[0, 0] - 1) * x[0] + F0[0, 1] * x[1],
                          F0[1, 0] * x[0] + (F0[1, 1] - 1) * x[1]])

    sp.set_clamp_displacement(exact)
    # (1) the exact homogeneous state satisfies the discrete equations (consistency)
    sp.w.sub(0).interpolate(exact)
    sp.w.sub(1).interpolate(lambda x: np.full(x.shape[1], p0 / sp.G))
    sp.w.x.scatter_forward()
    r_exact = sp.assemble_residual().norm()
    # (2) Newton from a perturbed state (5 % of the displacement, 10 % in pressure) returns
    # to it: dead-load incompressible problems are not unique in general (Rivlin's cube), so a
    # nearby start is used instead of a load path from the reference state
    sp.w.sub(0).interpolate(lambda x: exact(x) * (1 + 0.05 * np.sin(9 * x[0] + 7 * x[1]) * x[1]))
    sp.w.sub(1).interpolate(lambda x: np.full(x.shape[1], 1.1 * p0 / sp.G))
    sp.w.x.scatter_forward()
    sp.solve()
    X = sp.V.tabulate_dof_coordinates()[:, :2]
    d = sp.displacement().x.array.reshape(-1, 2)
    err_d = np.abs(d - X @ (F0 - np.eye(2)).T).max()
    err_p = np.abs(sp.pressure().x.array - p0).max()
    return comm.allreduce(err_d, MPI.MAX), comm.allreduce(err_p, MPI.MAX), r_exact


@pytest.mark.mpi
@pytest.mark.parametrize("GII", [0.0, 0.4e4])
def test_patch_test_homogeneous_deformation_exact(comm, GII):
    err_d, err_p, r_exact = _patch(comm, GII)
    # the exact solution is in the P2/P1 space: residual and errors at round-off
    # (residual entries ~ G h = 500 Pa m; displacements O(0.02) m; pressure 3e3 Pa)
    assert r_exact < 1e-10 * 1e4
    assert err_d < 1e-12 and err_p < 1e-8 * 1e4
    if comm.size > 1:
        ref = _patch(MPI.COMM_SELF, GII)
        assert ref[0] < 1e-12 and ref[1] < 1e-4 and ref[2] < 1e-6


def _rigid(comm, theta=1.0):
    GI = 1e4
    sm = _cilium(T / 2, 0.005, comm)                         # curved P2 tip corners
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    sp = SolidProblem(sm, GI, G_II=0.5 * GI)
    sp.set_clamp_displacement(lambda x: np.vstack([(R[0, 0] - 1) * x[0] + R[0, 1] * x[1],
                                                   R[1, 0] * x[0] + (R[1, 1] - 1) * x[1]]))
    rep = sp.solve()
    sig = sp.stress().x.array
    X = sp.V.tabulate_dof_coordinates()[:, :2]
    d = sp.displacement().x.array.reshape(-1, 2)
    err_d = comm.allreduce(np.abs(d - X @ (R - np.eye(2)).T).max(initial=0), MPI.MAX)
    err_s = comm.allreduce(np.abs(sig).max(initial=0), MPI.MAX)
    return err_d, err_s, rep


@pytest.mark.mpi
def test_rigid_rotation_zero_stress(comm):
    err_d, err_s, rep = _rigid(comm)
    # a 57 degree rotation of the base rotates the whole cilium rigidly: stress and
    # displacement errors at Newton's tolerance (rtol 1e-10; measured 1e-9 m = 2e-9 L)
    assert err_d < 1e-8 and err_s < 1e-6 * 1.5e4
    assert len(rep.increments) >= 1
    if comm.size > 1:
        ref = _rigid(MPI.COMM_SELF)
        assert ref[0] < 1e-8 and ref[1] < 1e-2


# --------------------------------------------------------------------------------------------
# incompressibility and the beam limit

def _bent_cilium(h, comm=MPI.COMM_WORLD, G=1e4, delta_over_L=0.3):
    f = delta_over_L * 8 * G * T**2 / (3 * L**3)            # EB deflection delta_over_L * L
    sp = SolidProblem(_cilium(h, 0.0, comm), G, force={"type": "constant", "f": [f, 0.0]})
    sp.solve()
    return sp


def _detF_away_from_base(sp):
    J = ufl.det(sf.deformation_gradient(sp.d))
    e = fem.assemble_scalar(fem.form(ufl.conditional(ufl.gt(sp.X[1], 0.05), (J - 1) ** 2, 0.0)
                                     * sp.dx))
    return math.sqrt(sp.comm.allreduce(e, MPI.SUM))


def test_detF_L2_to_discretisation_order():
    """Large bending (tip deflection 0.28 L): det F = 1 weakly (exactly against P1 tests) and
    ||det F - 1||_L2 -> 0 with h. Measured (h = T/2, T/4): 3.9e-4, 2.2e-4 over the whole
    solid (the clamped corners are singular and dominate), 2.1e-6, 5.2e-7 away from the base."""
    coarse, fine = _bent_cilium(T / 2), _bent_cilium(T / 4)
    e_c, e_f = coarse.detF_error()[1], fine.detF_error()[1]
    assert e_c < 1e-3 and e_f < 0.7 * e_c                    # measured ratio 0.55
    rate = math.log2(_detF_away_from_base(coarse) / _detF_away_from_base(fine))
    assert rate > 1.5                                        # O(h^2) expected, measured 2.0
    # the discrete constraint holds exactly: (q, det F - 1) = 0 for q = 1, X, Y
    J = ufl.det(sf.deformation_gradient(fine.d))
    for q in (1.0, fine.X[0], fine.X[1]):
        v = fine.comm.allreduce(fem.assemble_scalar(fem.form(q * (J - 1) * fine.dx)), MPI.SUM)
        assert abs(v) < 1e-13                                # Newton residual floor


def _cantilever(comm, h, formulation="mixed", degree=2, G=1e4):
    f = 1e-4 * G * T**2 / L**3                               # EB delta/L = 3.75e-5: linear
    sp = SolidProblem(_cilium(h, 0.0, comm), G, force={"type": "constant", "f": [f, 0.0]},
                      formulation=formulation, degree=degree)
    sp.solve()
    ux = sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0]
    return ux / sf.euler_bernoulli_tip_deflection(f, L, T, G)


@pytest.mark.mpi
def test_cantilever_euler_bernoulli(comm):
    """Tip deflection of the L/T = 25 cantilever vs EB with E' = 4 G (plane strain, nu = 1/2).

    Measured ratio: 0.9910 (h = T/2), 0.9923 (T/3), 0.9931 (T/4): mesh converged to 1e-3;
    the remaining -0.7 % is 2D elasticity vs beam theory (clamp and shear, O(T/L))."""
    assert ASPECT >= 25
    r = _cantilever(comm, T / 3)
    assert abs(r - 1) < 0.02
    if comm.size > 1:
        assert r == pytest.approx(_cantilever(MPI.COMM_SELF, T / 3), rel=1e-9)


def test_no_locking_p2p1_vs_locking_p1_penalty():
    """P2/P1 is locking free; P1 displacement-only with a penalty (kappa = 1e4 G) locks."""
    r_mixed = _cantilever(MPI.COMM_WORLD, T / 2)
    r_p1 = _cantilever(MPI.COMM_WORLD, T / 2, formulation="penalty", degree=1)
    assert abs(r_mixed - 1) < 0.02
    assert 1e-3 < r_p1 < 0.2   # measured 0.034: the locked beam is ~30x too stiff


# --------------------------------------------------------------------------------------------
# Newton

def _orders(res, floor):
    """Observed convergence orders log(e_{k+1}/e_k) / log(e_k/e_{k-1}) of values above floor."""
    r = [x for x in res if x > floor]
    return [math.log(r[k + 1] / r[k]) / math.log(r[k] / r[k - 1]) for k in range(1, len(r) - 1)
            if r[k] != r[k - 1]]


def _terminal_iterations(rep):
    """Iterations of the final load increment from the first residual below 1e-3 of the
    increment's largest residual to convergence. Quadratic convergence (digits doubling)
    needs <= 3 to reach 1e-10 relative from there; linear convergence at rate 0.1 needs 7."""
    r = np.asarray(rep.residuals[-1])
    kmax = int(np.argmax(r))
    k0 = kmax + int(np.argmax(r[kmax:] <= 1e-3 * r.max()))
    return len(r) - 1 - k0


@pytest.mark.parametrize("G", [1e3, 1e4, 1e5, 1e6, 1e7, 1e8])
def test_newton_quadratic_over_moduli(G):
    """Step force f0 = 4e3 (thesis 5.1, eq. 5.1) on the L = 0.5, T = 0.02 cilium, G_s = 1e3..1e8.

    The EB load parameter 3 f L^3 / (8 G T^2) ranges from 940 (G = 1e3: the cilium is pulled
    flat and stretched by ~45 %) to 1e-5; load increments are chosen adaptively."""
    sp = SolidProblem(_cilium(T / 2, 0.0, MPI.COMM_SELF), G, force={"type": "step", "f0": 4e3})
    rep = sp.solve(1.0)
    last = rep.residuals[-1]
    print(f"G={G:.0e}: {rep.iterations} its, {len(rep.increments)} increments, last history",
          ["%.2e" % r for r in last], "corrections", ["%.2e" % r for r in rep.corrections[-1]])
    assert last[-1] <= max(1e-10 * last[0], 1e-13 * G)
    # quadratic terminal convergence: measured 1-3 terminal iterations (G = 1e3..1e8)
    assert _terminal_iterations(rep) <= 3
    tip = sp.evaluate_displacement(np.array([[0.0, L]]))[0]
    assert tip[0] > 0 and math.isfinite(tip[1])


def test_newton_large_bending_rotating_force():
    """Thesis 5.2 cilium in vacuum (G = 1e4, f0 = 8e3, omega = 1): quasi-static following of
    the rotating force to t = 1/8; tip rotation > 90 degrees (measured 135)."""
    sp = SolidProblem(_cilium(T / 2, 0.0, MPI.COMM_SELF), 1e4,
                      force={"type": "rotating", "f0": 8e3, "omega": 1.0})
    P = np.array([[0.0, L - T], [0.0, L - T - 0.02]])
    for t in np.linspace(0.0, 0.125, 4):
        rep = sp.solve(t)
        print(f"t={t:.4f}: its={rep.iterations} history", ["%.2e" % r for r in rep.residuals[-1]],
              "corrections", ["%.2e" % r for r in rep.corrections[-1]])
        assert _terminal_iterations(rep) <= 3
    x = P + sp.evaluate_displacement(P)
    rot = math.degrees(math.atan2(x[0, 1] - x[1, 1], x[0, 0] - x[1, 0])) - 90.0
    assert rot < -90.0 and rot == pytest.approx(-135.0, abs=3.0)   # cilium follows the force


def test_newton_failure_is_loud():
    sp = SolidProblem(_cilium(T, 0.0, MPI.COMM_SELF), 1e3, force={"type": "step", "f0": 4e3},
                      max_iterations=2,
                      min_increment=0.25)
    with pytest.raises(SolidNewtonError, match="max_iterations"):
        sp.solve(1.0)
    assert np.all(sp.w.x.array == 0)                         # state restored


@pytest.mark.parametrize("kw,key", [({"G_I": -1.0}, "G_I"), ({"G_I": 1.0, "G_II": -1.0}, "G_II"),
                                    ({"G_I": 1.0, "density": -1.0}, "density"),
                                    ({"G_I": 1.0, "newmark": (0.1, 0.5)}, "newmark"),
                                    ({"G_I": 1.0, "formulation": "foo"}, "formulation")])
def test_invalid_parameters(kw, key):
    sm = _cilium(T, 0.0, MPI.COMM_SELF)
    with pytest.raises(ValueError, match=key):
        SolidProblem(sm, **kw)


# --------------------------------------------------------------------------------------------
# inertia

def _frequency_ratio(comm, steps_per_period=40):
    G, El = 1e4, 1.0
    # El = rho L^2 / (G t2^2) = 1 with t2 = 0.1 s (table 2.1)
    rho = density_from_elasticity_number(El, G, L, 0.1)
    f_eb = sf.euler_bernoulli_first_frequency(L, T, G, rho)
    dt = 1.0 / f_eb / steps_per_period
    sp = SolidProblem(_cilium(T / 2, 0.0, comm), G, density=rho, dt=dt)
    b = 1.8751040687119611
    s_ = (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))

    def v0(x):       # EB first mode, v = (phi(Y), 0): div v = det grad v = 0 so a0 = 0
        s = b * x[1] / L
        return np.vstack([1e-4 * (np.cosh(s) - np.cos(s) - s_ * (np.sinh(s) - np.sin(s))),
                          0 * s])

    sp.set_initial_velocity(v0)
    ts, us = [0.0], [0.0]
    for k in range(1, int(1.2 * steps_per_period) + 1):
        sp.step(k * dt)
        ts.append(sp.t)
        us.append(sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0])
    ts, us = np.array(ts), np.array(us)
    cross = [ts[i] - us[i] * (ts[i + 1] - ts[i]) / (us[i + 1] - us[i])
             for i in range(1, len(us) - 1) if us[i] * us[i + 1] <= 0 and us[i] != 0]
    return (1.0 / (2.0 * (cross[1] - cross[0]))) / f_eb


@pytest.mark.mpi
def test_first_bending_frequency(comm):
    """Free vibration (Newmark trapezoidal, 40 steps/period) vs the EB first frequency;
    measured ratio 1.0022 (the scheme's period error is (omega dt)^2/12 = 0.2 %)."""
    r = _frequency_ratio(comm)
    assert abs(r - 1) < 0.03
    if comm.size > 1:
        assert r == pytest.approx(_frequency_ratio(MPI.COMM_SELF), rel=1e-8)


# --------------------------------------------------------------------------------------------
# actuation in the solid, interface data

def test_electrostatic_body_force_total():
    """Eq. 3.6 on a horizontal plate at height y0: total force = -k L (1/(y0-T/2) - 1/(y0+T/2))."""
    y0, k = 0.05, 2.0
    sm = rounded_cilium(L, T, tip_radius=0.0, base=(0.0, y0), angle_deg=0.0, h=T / 2)
    spec = {"type": "electrostatic", "epsilon": 1.0, "voltage": 2.0, "thickness": 1.0}
    sp = SolidProblem(sm, 1e4, force=spec)
    sp.set_time(0.1)
    assert float(sp.k_es.value) == pytest.approx(k)
    fy = sp.comm.allreduce(fem.assemble_scalar(fem.form(sp.body_force[1] * sp.dx)), MPI.SUM)
    exact = -k * L * (1 / (y0 - T / 2) - 1 / (y0 + T / 2))
    assert fy == pytest.approx(exact, rel=1e-6)             # 1/y^2 on P2 quadrature, 5 digits


@pytest.mark.mpi
def test_interface_data_and_wet_traction(comm):
    sm = _cilium(T / 2, 0.0, comm)
    f = 0.05 * 8 * 1e4 * T**2 / (3 * L**3)
    sp = SolidProblem(sm, 1e4, force={"type": "constant", "f": [f, 0.0]})
    sp.solve()
    X = sp.wet_reference_coordinates()
    x = sp.wet_current_coordinates()
    assert X.shape == x.shape and len(sp.wet_dofs) == X.shape[0]
    d = sp.displacement().x.array.reshape(-1, 2)[sp.wet_dofs]
    assert np.allclose(x - X, d, atol=0)
    # wet facets carry WET and none touches the clamp (y = 0) except at its two end vertices
    assert np.all(sm.facet_tags.values[np.isin(sm.facet_tags.indices, sp.wet_facets)] == WET)
    # (w, t)_Gamma_wet with t = e_x, w = e_x integrates the wet length: perimeter - T
    form = fem.form(sp.wet_traction_form(ufl.as_vector((1.0, 0.0))))
    b = fem.assemble_vector(form)
    b.scatter_reverse(dolfinx.la.InsertMode.add)
    nloc = sp.W.dofmap.index_map.size_local * sp.W.dofmap.index_map_bs
    ux_dofs = sp.W.sub(0).sub(0).collapse()[1]
    owned = np.asarray(ux_dofs)[np.asarray(ux_dofs) < nloc]
    total = comm.allreduce(b.array[owned].sum(), MPI.SUM)
    assert total == pytest.approx(2 * L + T, rel=1e-12)      # straight boundary: exact
    # blocks for the coupling: Jacobian square, residual at the solution ~ 0
    A = sp.assemble_jacobian()
    r = sp.assemble_residual()
    assert A.getSize()[0] == A.getSize()[1] == r.getSize()
    assert r.norm() < 1e-9


def test_quasi_static_step_velocity_and_cut_boundary():
    """step() keeps d_n and the backward-Euler velocity; the displacement Function feeds the
    cut module's boundary builder (current boundary curve X + d for the coupling)."""
    sm = _cilium(T / 2, 0.0, MPI.COMM_SELF)
    f = 0.05 * 8 * 1e4 * T**2 / (3 * L**3)
    sp = SolidProblem(sm, 1e4, force={"type": "rotating", "f0": f, "omega": 1.0})
    sp.step(0.1)
    d1 = sp.displacement().x.array.copy()
    sp.step(0.2)
    d2 = sp.displacement().x.array
    assert np.allclose(sp.velocity().x.array, (d2 - d1) / 0.1, rtol=1e-12, atol=0)
    assert np.array_equal(sp.d_n.x.array, d2)
    with pytest.raises(ValueError, match="dt"):
        sp.step(0.2)                                         # time must advance
    from fsi_cutfem.cut.boundary import SolidBoundary
    sb = SolidBoundary.from_solid_mesh(sm, displacement=sp.displacement())
    ends = sb.nodes[sb.wet][:, [0, 2]].reshape(-1, 2)
    cur = sp.wet_current_coordinates()
    # every wet segment end point is a current wet dof position X + d (to round-off)
    dist = np.min(np.linalg.norm(ends[:, None, :] - cur[None, :, :], axis=2), axis=1)
    assert dist.max() < 1e-13


def test_jacobian_matches_finite_differences():
    """The UFL Jacobian is the exact derivative of the residual with every term switched on
    (Mooney-Rivlin, Newmark inertia, displacement-dependent electrostatic force of eq. 3.6):
    the Taylor remainder ||R(w + e v) - R(w) - e J v|| drops as e^2."""
    y0 = 0.05
    sm = rounded_cilium(L, T, tip_radius=0.0, base=(0.0, y0), angle_deg=0.0, h=T,
                        comm=MPI.COMM_SELF)
    spec = {"type": "sum", "terms": [
        {"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": T},
        {"type": "constant", "f": [10.0, -20.0]}]}
    sp = SolidProblem(sm, 1e4, 3e3, force=spec, density=10.0, dt=1e-2)
    sp.set_time(0.0)
    rng = np.random.default_rng(1)
    n = sp.w.x.array.size
    sp.w.x.array[:] = 1e-4 * rng.standard_normal(n)          # a generic (rough) state
    sp.v_n.x.array[:] = 1e-2 * rng.standard_normal(sp.v_n.x.array.size)
    # second order: halving e divides the remainder by 4 (measured 4.0007; a wrong or missing
    # Jacobian term gives 2; 3.8-4.2 allows for the O(e^3) term and round-off)
    assert 3.8 < taylor_remainder_ratio(sp, rng) < 4.2


def taylor_remainder_ratio(sp, rng) -> float:
    """||R(w + e v) - R(w) - e J v|| at e = 1e-6 over that at e / 2, for a random direction v
    that keeps the clamp (4 if the Jacobian is exact); the state is restored."""
    n = sp.w.x.array.size
    v = rng.standard_normal(n)
    bc = sp.bcs[0].dof_indices()[0]
    v[bc] = 0.0                                              # directions that keep the BCs
    sp.w.x.array[bc] = 0.0

    def R():
        return fem.assemble_vector(sp.residual).array.copy()

    J = fem.assemble_matrix(sp.jacobian).to_scipy()
    w0, r0 = sp.w.x.array.copy(), R()
    Jv = J @ v
    rem = []
    for e in (1e-6, 5e-7):
        sp.w.x.array[:] = w0 + e * v
        rem.append(np.linalg.norm(R() - r0 - e * Jv))
    sp.w.x.array[:] = w0
    return rem[0] / rem[1]


def test_demo_beam_quick_runs(tmp_path_shared, comm):
    """demos/beam.py executes (rotating + mooney studies, --quick) and writes its outputs."""
    import importlib.util
    import json
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "demos" / "beam.py"
    spec = importlib.util.spec_from_file_location("beam_demo", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = pathlib.Path(tmp_path_shared)
    for study in ("mooney", "rotating"):
        js = out / f"{study}.json"
        mod.main([study, "--quick", "--out", str(out), "--json", str(js)])
        data = json.loads(js.read_text())
        assert data["quick"] is True and study in data
    rot = data["rotating"]
    assert rot["max_tip_rotation_deg"] > 90.0                 # measured 277 before the limit point
    assert all((out / pathlib.Path(f).name).exists() for f in rot["files"])


def test_per_cilium_moduli_equal_separate_problems():
    """Two cilia in one mesh with their own moduli (DG0 per cell tag) deform exactly as each
    cilium alone with its modulus: the components share no dofs, so the joint Newton solve
    must reproduce the separate ones to the Newton tolerance."""
    specs = [dict(length=0.2, thickness=0.04, base=(0.0, 0.0), tip_radius=0.0, h=0.02),
             dict(length=0.2, thickness=0.04, base=(0.3, 0.0), tip_radius=0.0, h=0.02)]
    force = {"type": "constant", "f": [2e3, 0.0]}
    G = [1e4, 4e4]
    both = SolidProblem(cilia(specs, comm=MPI.COMM_SELF), G_I={SOLID: G[0], SOLID + 1: G[1]},
                        force=force)
    assert both.moduli_by_tag == {SOLID: (G[0], 0.0), SOLID + 1: (G[1], 0.0)}
    both.solve(1.0)
    tips = np.array([[0.0, 0.19], [0.3, 0.19]])
    d_both = both.evaluate_displacement(tips)
    for i in range(2):
        alone = SolidProblem(cilia(specs[i:i + 1], comm=MPI.COMM_SELF), G_I=G[i], force=force)
        alone.solve(1.0)
        d = alone.evaluate_displacement(tips[i:i + 1])[0]
        assert np.linalg.norm(d) > 1e-3  # a real (nonlinear) deflection
        # Newton stops at rtol 1e-10 of the residual: displacements agree to ~1e-10
        assert np.allclose(d_both[i], d, rtol=0, atol=1e-9 * np.linalg.norm(d))
    # the stiffer cilium deflects less (same load, 4x the modulus)
    assert np.linalg.norm(d_both[1]) < 0.5 * np.linalg.norm(d_both[0])
    with pytest.raises(ValueError, match="no modulus for the cell tags"):
        SolidProblem(cilia(specs, comm=MPI.COMM_SELF), G_I={SOLID: 1e4})
    with pytest.raises(ValueError, match="G_I\\[2\\]"):
        SolidProblem(cilia(specs, comm=MPI.COMM_SELF), G_I={SOLID: 1e4, SOLID + 1: -1.0})


def test_element_quality_finds_the_collapsing_point():
    """element_quality: det F = 1 undeformed; for d = (0, -c Y^2 / 2) (exact in P2),
    det F = 1 - c Y, smallest at the tip Y = L, which moves to L - c L^2 / 2."""
    sp = SolidProblem(_cilium(T / 2, 0.0, MPI.COMM_SELF), 1e4)
    q, _ = sp.element_quality()
    assert abs(q - 1.0) < 1e-12
    c = 0.9 / L
    X = sp.V.tabulate_dof_coordinates()[:, :2]
    d = np.zeros_like(X)
    d[:, 1] = -0.5 * c * X[:, 1] ** 2
    sp.w.x.array[sp._V_to_W] = d.ravel()
    q, where = sp.element_quality()
    assert abs(q - 0.1) < 1e-9  # lattice includes the vertices: the exact minimum
    assert abs(where[1] - (L - 0.5 * c * L * L)) < 1e-9
