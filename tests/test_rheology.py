"""Fluid models (issue 19): form-level checks of the Carreau law and its tangent, the
consistent Newton linearisation in cut cells and interface terms (finite differences), the
kappa term's consistency, the scene keys, and the semi-analytic channel reference.

The Carreau parameters of the solver tests (eta_0 = 1, eta_inf = 0.01, lambda = 1, n = 0.5)
put the flows of these small cases in the shear-thinning range (lambda gamma_dot ~ 1 ... 20),
so every derivative term is exercised.
"""

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.fluid import CutStokes
from fsi_cutfem.fluid.analytic import channel_profile, shear_rate_at_stress
from fsi_cutfem.fluid.models import interface_kappa, stress_and_tangent, viscosity_and_slope
from fsi_cutfem.forms.rheology import (PRESETS, Carreau, Newtonian, make_model,
                                       rate_of_deformation, shear_rate_squared)
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh

CARREAU = Carreau(eta_0=1.0, eta_inf=0.01, lam=1.0, n=0.5)
SAMPLES = [np.array([[0.3, 1.2], [-0.4, 0.1]]), np.array([[0.0, 25.0], [0.0, 0.0]]),
           np.array([[1e-3, 0.0], [0.0, -1e-3]]), np.array([[-7.0, 3.0], [2.5, 7.0]])]


def _ufl_stress_tangent(model, G):
    L = ufl.variable(ufl.as_matrix(G.tolist()))
    tau = model.viscous_stress(L, model.parameters)
    dtau = ufl.algorithms.expand_derivatives(ufl.diff(tau, L))
    t = np.array([[tau[i, j](()) for j in range(2)] for i in range(2)])
    d = np.array([[[[dtau[i, j, k, l](()) for l in range(2)] for k in range(2)]
                   for j in range(2)] for i in range(2)])
    return t, d


@pytest.mark.parametrize("model", [CARREAU, make_model("carreau", preset="saliva"),
                                   Newtonian(0.7)])
@pytest.mark.parametrize("G", SAMPLES)
def test_tangent_equals_ufl_derivative(model, G):
    """The numpy stress and tangent used at the interface points (complex-step slope of the
    same law) equal UFL's stress and its symbolic derivative d tau / d grad u."""
    t_np, d_np, _ = stress_and_tangent(model, G[None])
    t_u, d_u = _ufl_stress_tangent(model, G)
    scale = np.abs(d_u).max()
    # both evaluate the same formulas in double precision: agreement to round-off
    assert np.allclose(t_np[0], t_u, rtol=1e-12, atol=1e-14 * np.abs(t_u).max())
    assert np.abs(d_np[0] - d_u).max() <= 1e-11 * scale


def test_carreau_tangent_analytic():
    """In simple shear, d tau_xy / d gamma_dot = eta + gamma_dot eta'(gamma_dot), the slope of
    the flow curve (positive for n > 0), from the closed-form derivative of the law."""
    m = CARREAU
    for g in (0.0, 0.3, 1.0, 17.0):
        G = np.array([[0.0, g], [0.0, 0.0]])
        _, d, _ = stress_and_tangent(m, G[None])
        e0, einf, lam, n = m.eta_0, m.eta_inf, m.lam, m.n
        eta = einf + (e0 - einf) * (1 + (lam * g) ** 2) ** ((n - 1) / 2)
        deta = (e0 - einf) * (n - 1) * lam ** 2 * g * (1 + (lam * g) ** 2) ** ((n - 3) / 2)
        assert d[0, 0, 1, 0, 1] == pytest.approx(eta + g * deta, rel=1e-13)
        assert d[0, 0, 1, 0, 1] > 0


def test_viscosity_law_and_presets():
    m = make_model("carreau", preset="saliva")
    assert (m.eta_0, m.eta_inf, m.lam, m.n) == (70.0, 1e-3, 100.0, 0.2)
    assert make_model("carreau", preset="saliva", eta_0=50.0).eta_0 == 50.0  # key by key
    eta, slope = viscosity_and_slope(m, np.array([0.0, 1e-8, 1.0, 1e12]))
    assert eta[0] == 70.0 and eta[-1] == pytest.approx(1e-3, rel=0.2)
    # power-law range: eta ~ gamma_dot^(n - 1) = gamma_dot^-0.8 (thesis 6.4), slope of
    # log eta against log gamma_dot between 1 and 100 s^-1 within 1 % of -0.8
    g = np.array([1.0, 100.0])
    e, _ = viscosity_and_slope(m, g * g)
    assert np.log(e[1] / e[0]) / np.log(100.0) == pytest.approx(-0.8, rel=0.01)
    assert np.all(slope[:3] < 0)
    with pytest.raises(ValueError, match="eta_inf"):
        Carreau(eta_0=1.0, eta_inf=2.0, lam=1.0, n=0.5)
    with pytest.raises(ValueError, match="n must"):
        Carreau(eta_0=1.0, eta_inf=0.1, lam=1.0, n=1.5)
    with pytest.raises(ValueError, match="kappa"):
        Carreau(eta_0=1.0, eta_inf=0.1, lam=1.0, n=0.5, kappa="median")
    with pytest.raises(ValueError, match="preset"):
        make_model("carreau", preset="honey")
    assert set(PRESETS) == {"saliva"}


def test_shear_rate_squared_of_simple_shear():
    G = ufl.as_matrix([[0.0, 3.0], [0.0, 0.0]])
    assert float(shear_rate_squared(rate_of_deformation(G))(())) == pytest.approx(9.0)


def test_channel_reference_limits():
    """The semi-analytic channel profile equals the Newtonian parabola, and its wall shear
    rate inverts the Carreau flow curve at the wall stress G H / 2."""
    G, H = 3.0, 2.0
    u = channel_profile(Newtonian(0.5), G, H)
    y = np.linspace(0.0, H, 11)
    assert np.abs(u(y) - G / (2 * 0.5) * y * (H - y)).max() < 1e-13 * G * H ** 2
    assert u.mean_velocity == pytest.approx(G * H ** 2 / (12 * 0.5), rel=1e-13)
    uc = channel_profile(CARREAU, G, H)
    gw = uc.wall_shear_rate
    assert CARREAU.stress_at_shear_rate(gw) == pytest.approx(G * H / 2, rel=1e-12)
    assert shear_rate_at_stress(CARREAU, np.array([0.0]))[0] == 0.0
    # shear thinning carries more flow than the zero-shear Newtonian fluid
    assert uc(np.array([H / 2]))[0] > channel_profile(Newtonian(CARREAU.eta_0), G, H)(
        np.array([H / 2]))[0]


# ---------------------------------------------------------------------------- cut solver
def _shear_channel(model, kappa=None, N=8):
    """A cylinder in a driven channel (cut interface, GW weak no-slip), state after a few
    Newton iterations (not converged: the FD check wants a generic state)."""
    msh, ft = box_mesh((0, 0), (1, 1), (N, N), comm=MPI.COMM_SELF)

    def inflow(x):
        return np.stack([4.0 * x[1] * (1 - x[1]), 0 * x[0]])
    st = CutStokes(msh, SolidBoundary.circle((0.513, 0.487), 0.21), model, kappa=kappa,
                   dirichlet=(ft, {LEFT: inflow, TOP: inflow, BOTTOM: inflow}),
                   interface_continuity=True, max_newton=2)
    rng = np.random.default_rng(3)
    st.w.x.array[:] = rng.standard_normal(st.w.x.array.size)
    return st


@pytest.mark.parametrize("kappa", ["local", "zero_shear", 0.3])
def test_cut_newton_jacobian_is_the_fd_derivative(kappa):
    """Jacobian of the cut Carreau system (volume, consistency traction, ghost penalty with
    the local viscosity, the cell-local GW term with a local kappa_K(u)) equals the central
    finite difference of the residual."""
    st = _shear_channel(CARREAU, kappa)
    st._apply_bc_values()
    J = st.jacobian()
    rng = np.random.default_rng(0)
    d = J.createVecRight()
    vals = rng.standard_normal(d.getLocalSize())
    vals[st._bc_mask[: vals.size]] = 0.0  # constrained dofs keep their values
    d.setArray(vals)
    Jd = J.createVecLeft()
    J.mult(d, Jd)
    x0 = st.w.x.array.copy()
    eps = 1e-6
    out = []
    for sgn in (1.0, -1.0):
        st.w.x.array[: vals.size] = x0[: vals.size] + sgn * eps * vals
        r = st.residual()
        out.append(r.getArray().copy())
        r.destroy()
    st.w.x.array[:] = x0
    fd = (out[0] - out[1]) / (2 * eps)
    rel = np.linalg.norm(fd - Jd.getArray()) / np.linalg.norm(Jd.getArray())
    # central differences: O(eps^2 |r'''|) ~ 1e-12 relative plus round-off 1e-16 |r| / eps
    assert rel < 1e-7, rel


def test_local_kappa_derivative_fd():
    """d kappa_K / d u_K of the local choice equals the finite difference of kappa_K."""
    st = _shear_channel(CARREAU, "local")
    gw = st._gw()
    from fsi_cutfem.assembly.gerstenberger_wall import velocity_cell_dofs
    vd = velocity_cell_dofs(st.W, gw.cells).reshape(-1, 12)
    u = st.w.x.array[vd]
    k0, dk = interface_kappa(CARREAU, gw, u)
    rng = np.random.default_rng(1)
    du = rng.standard_normal(u.shape)
    eps = 1e-6
    kp, _ = interface_kappa(CARREAU, gw, u + eps * du)
    km, _ = interface_kappa(CARREAU, gw, u - eps * du)
    fd = (kp - km) / (2 * eps)
    an = np.einsum("ci,ci->c", dk, du)
    assert np.abs(fd - an).max() <= 1e-7 * max(np.abs(an).max(), 1e-300)
    assert np.all(k0 > CARREAU.eta_inf) and np.all(k0 <= CARREAU.eta_0)


def test_kappa_term_vanishes_for_a_consistent_trace():
    """The GW term 2 kappa_K H^T M^-1 H(u - u_fs) and the kappa derivative term vanish when
    the interface velocity equals the trace of the fluid velocity, for a Carreau fluid with
    the local kappa (a linear shear flow: the P2 velocity is exact, gamma_dot = 2)."""
    msh, ft = box_mesh((0, 0), (1, 1), (8, 8), comm=MPI.COMM_SELF)

    def shear(x):
        return np.stack([2.0 * x[1], 0 * x[0]])
    st = CutStokes(msh, SolidBoundary.circle((0.5, 0.5), 0.23), CARREAU, kappa="local",
                   u_fs=lambda x: np.stack([2.0 * x[..., 1], 0 * x[..., 0]], axis=-1),
                   dirichlet=(ft, {LEFT: shear, RIGHT: shear, TOP: shear, BOTTOM: shear}))
    Vu, vmap = st.W.sub(0).collapse()
    from dolfinx import fem
    f = fem.Function(Vu)
    f.interpolate(shear)
    st.w.x.array[vmap] = f.x.array
    vd, res, K = st.gw_residual_terms()
    kap, dkap = st.gw_kappa()
    assert np.allclose(kap, CARREAU.viscosity(4.0, CARREAU.parameters), rtol=1e-12)
    assert np.abs(res).max() < 1e-13 * max(np.abs(K).max(), 1.0)
    # without the kappa term the weak traction is n . sigma(u, p): the GW correction is zero
    assert np.abs(st._gw_traction_correction()).max() < 1e-13


def test_channel_flow_converges_at_p2_rate():
    """Fitted channel (walls = mesh boundary), Carreau: relative L2 velocity error against the
    semi-analytic profile <= 1e-4 at N = 16 and rate >= 2.8 (P2: 3), Newton quadratic."""
    G, H = 10.0, 1.0
    prof = channel_profile(CARREAU, G, H)

    def ex(x):
        return np.stack([prof(np.clip(x[1], 0.0, H)), 0 * x[0]])
    errs = []
    for N in (8, 16):
        msh, ft = box_mesh((0, 0), (1.0, H), (N, N), comm=MPI.COMM_SELF)
        st = CutStokes(msh, SolidBoundary.circle((5.0, 5.0), 0.1), CARREAU,
                       dirichlet=(ft, {t: ex for t in (BOTTOM, TOP, LEFT, RIGHT)}),
                       body_force=(G, 0.0))
        res = st.solve()
        errs.append(_err_u(st, ex))
        h = res.newton
        # quadratic: each residual below C r^2 of the previous, once in the basin
        assert h[-1] < 1e-10 * h[0]
    rate = np.log2(errs[0] / errs[1])
    # measured 5.8e-4, 7.3e-5 (rate 3.0): bounds with ~40 % margin
    assert errs[1] <= 1e-4 and rate >= 2.8, (errs, rate)


def _err_u(st, exact):
    from dolfinx import fem
    V = fem.functionspace(st.msh, ("Lagrange", 6, (2,)))
    ue = fem.Function(V)
    ue.interpolate(exact)
    uh = ufl.split(st.w)[0]
    ci = st.ci
    e2 = ci.form(ufl.inner(uh - ue, uh - ue) * ci.dx, follow=False).assemble_scalar()
    n2 = ci.form(ufl.inner(ue, ue) * ci.dx, follow=False).assemble_scalar()
    return float(np.sqrt(e2 / n2))


# ---------------------------------------------------------------------------- monolithic FSI
@pytest.mark.parametrize("kappa", ["local", "zero_shear"])
def test_fsi_jacobian_with_carreau_is_the_fd_derivative(kappa):
    """The hand-built cross-mesh blocks with a Carreau fluid (the traction tangent at the
    interface points from the model, the local kappa_K(u) in the GW terms on both sides of
    Gamma) equal the finite-difference derivative of the monolithic residual (geometry frozen,
    as the Newton Jacobian)."""
    from test_fsi import fd_jacobian_error, make
    fsi = make(eta=CARREAU, kappa=kappa)
    fsi.step(fsi.dt)
    # the beam case is shear-thinned (kappa_K ~ 0.17 ... 0.29 eta_0 over the cut cells,
    # measured): the viscosity varies along Gamma, so every derivative term is exercised
    kap, _ = fsi.fluid.gw_kappa()
    if kappa == "local":
        assert kap.max() > 1.5 * kap.min() and kap.max() < 0.5 * CARREAU.eta_0
    # central differences of the nonlinear terms: O(eps^2) ~ 1e-12 relative plus round-off
    assert fd_jacobian_error(fsi) < 1e-6


@pytest.mark.mpi
def test_carreau_parallel_equals_serial(comm):
    """2 ranks equal serial for a Carreau fluid: the tilted cut-wall channel (Newton to
    1e-10) and one monolithic FSI step of the beam with the local kappa (tip to 1e-9)."""
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "shear_thinning", Path(__file__).resolve().parents[1] / "demos" / "shear_thinning.py")
    st = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(st)
    e, hist, _ = st.channel_tilted(8, comm=comm)
    from test_fsi import make
    fsi = make(comm, N=16, rtol=1e-10, eta=CARREAU)
    fsi.step(fsi.dt)
    tip = fsi.tip_displacement([0.5, 0.5])
    if comm.size > 1:
        e1, _, _ = st.channel_tilted(8, comm=MPI.COMM_SELF)
        # Newton stops at 1e-10 relative: the errors agree far below their size (2e-3)
        assert abs(e - e1) < 1e-9 * e1
        ref = make(MPI.COMM_SELF, N=16, rtol=1e-10, eta=CARREAU)
        ref.step(ref.dt)
        assert np.allclose(tip, ref.tip_displacement([0.5, 0.5]), rtol=0,
                           atol=1e-9 * abs(tip[0]))
    # the P2 error of the N = 8 tilted channel (measured 2.1e-3): the solve is right
    assert e < 3e-3 and tip[0] > 0


def test_saliva_cilium_newton_through_the_start_and_a_stroke_switch():
    """The chapter-7 cilium in saliva (eta_0 / eta_inf = 7e4, n = 0.2; ``demos/
    shear_thinning.py``'s ``CILIUM_STEP_SCENE`` with the saliva preset), steps of 1e-5 s from
    rest with the two-stroke force switched after three steps (dt1 = 3e-5 s).

    * From rest (step 1) Newton converges (measured 13 iterations at max_newton 40).
    * Step 3: the quadratic predictor extrapolates through the impulsive start to an iterate
      where Newton diverges (residual 357 after 40 iterations, measured); the "auto" starts
      retry from the last state, which converges in 2.
    * Step 4, after the switch: from the last state (the forward stroke's flow) Newton
      diverges at any dt (measured down to 8e-8 s on the ch7 scene); from rest it converges
      in about 5, as the runner starts it after a jump (start="rest"); the step after it
      starts from the last state (no extrapolation through the jump)."""
    import importlib.util
    import json
    import tempfile
    from pathlib import Path

    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import validate_scene
    from fsi_cutfem.solvers.monolithic import FSINewtonError
    spec = importlib.util.spec_from_file_location(
        "shear_thinning", Path(__file__).resolve().parents[1] / "demos" / "shear_thinning.py")
    st = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(st)
    sc = json.loads(json.dumps(st.CILIUM_STEP_SCENE))
    sc["fluid"] = {"model": "carreau", "preset": "saliva"}
    sc["actuation"].update({"dt1": 3e-5, "dt2": 6e-5})
    sc["time"].update({"max_newton": 20, "dt_max": 1e-5})
    sc["output"].update({"field_interval": 1e-5, "checkpoint_interval": 1e-5})
    sim = Simulation(validate_scene(sc), out=Path(tempfile.mkdtemp()) / "run",
                     comm=MPI.COMM_SELF, progress=False)
    fsi = sim.fsi
    reps = [fsi.step(k * 1e-5) for k in (1, 2, 3)]
    # bounds: measured 13, 3, 2; they fail on a stalled or diverging Newton
    assert reps[0].iterations <= 20 and reps[1].iterations <= 6
    assert reps[2].iterations <= 6 and reps[2].retried_iterations > 0
    tip = sim.scene["cilium"][0]
    X_tip = [tip["x"], tip["length"]]
    x3 = fsi.tip_displacement(X_tip)[0]
    assert x3 > 0  # the forward stroke (+x) moved the tip forward
    state = fsi.get_state()
    with pytest.raises(FSINewtonError):
        fsi.step(4e-5, start="last")
    fsi.set_state(state)
    rep = fsi.step(4e-5, start="rest")
    assert rep.retried_iterations == 0 and rep.iterations <= 10, rep.iterations
    # (converged by the solver's own test: else it raises FSINewtonError)
    # the next step does not extrapolate through the jump (its predicted start failed)
    nxt = fsi.step(5e-5)
    assert nxt.retried_iterations == 0 and nxt.iterations <= 6, nxt.iterations
    # the force reversed (the return stroke along -x): the tip moves back at once
    assert fsi.tip_displacement(X_tip)[0] < x3
