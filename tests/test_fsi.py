"""Monolithic FSI on cut cells (thesis 4.2.4, 4.4): Jacobian, conservation, extremes, MPI.

A beam of length 0.5 and thickness 0.15 clamped to the floor of a unit channel, driven by a
pressure drop between traction boundaries left/right, no-slip top/bottom; coarse enough for
the fast suite. The thesis case (thickness 0.02 H) is demos/beam_pressure_drop.py.
"""

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.solvers.monolithic import MonolithicFSI, ThinSolidError
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh, rounded_cilium
from fsi_cutfem.metrics import SectionFlux, flow_rate_vertical
from fsi_cutfem.solid import SolidProblem


def _zero(x):
    return np.zeros((2, x.shape[1]))


def make(comm=MPI.COMM_WORLD, N=24, G=1e3, eta=1.0, dp=20.0, dt=1e-2, T=0.15, **kw):
    sm = rounded_cilium(0.5, T, base=(0.5, 0.0), h=T / 2, comm=MPI.COMM_SELF)
    sp = SolidProblem(sm, G_I=G)
    msh, ft = box_mesh((0, 0), (1, 1), (N, N), comm=comm)
    return MonolithicFSI(msh, sp, eta, dt=dt, dirichlet=(ft, {BOTTOM: _zero, TOP: _zero}),
                         pressure_bcs=(ft, {LEFT: dp, RIGHT: 0.0}), **kw)


@pytest.fixture(scope="module")
def stepped():
    fsi = make()
    rep = fsi.step(fsi.dt)
    return fsi, rep


def test_newton_converges_and_beam_bends_downstream(stepped):
    fsi, rep = stepped
    # the residual falls by rtol within the iteration limit (frozen-geometry Jacobian:
    # linear convergence; observed 5-7 iterations)
    assert rep.iterations <= fsi.max_iterations
    last = rep.residuals[-1]
    assert max(last) <= 1e-6 * max(max(r) for r in rep.residuals)
    tip = fsi.tip_displacement([0.5, 0.5])
    assert tip[0] > 0 and abs(tip[1]) < abs(tip[0])  # pushed downstream, bending


def _state_vec(fsi, J):
    return J.createVecRight()


def fd_jacobian_error(fsi) -> float:
    """||J d - FD(d)|| / ||J d|| for a random direction d (central differences of the
    residual with the geometry frozen, as the Newton Jacobian)."""
    J, r0, store, extra = fsi._system()
    rng = np.random.default_rng(0)
    d = J.createVecRight()
    vals = rng.standard_normal(d.getLocalSize())
    # no perturbation of constrained dofs (their rows are identities; a nonlinear fluid's
    # residual is evaluated with their constrained values). Serial layout of the monolithic
    # vector: the fluid's owned dofs, then the solid's
    assert fsi.comm.size == 1 and fsi.periodic is None
    nf = fsi.fluid.W.dofmap.index_map.size_local
    vals[np.concatenate([fsi.fluid._bc_mask[:nf], fsi._sbc])] = 0.0
    d.setArray(vals)
    Jd = J.createVecLeft()
    J.mult(d, Jd)

    def residual():
        Jx, rx, _, ex = fsi._system()
        out = rx.copy()
        for m in [Jx, rx, *ex]:
            m.destroy()
        return out

    scale = np.abs(vals).max()
    eps = 1e-6 / scale
    d.scale(eps)
    store(d)
    rp = residual()
    d.scale(-2.0)
    store(d)
    rm = residual()
    d.scale(-0.5)
    store(d)  # back to the original state
    fd = rp.copy()
    fd.axpy(-1.0, rm)
    fd.scale(1.0 / (2 * eps))
    # compare on the non-constrained rows (constrained ones: identity in J, 0 in r)
    diff = fd.copy()
    diff.axpy(-1.0, Jd)
    rel = diff.norm() / Jd.norm()
    for m in [J, r0, d, Jd, rp, rm, fd, diff, *extra]:
        m.destroy()
    return rel


def test_finite_difference_jacobian(stepped):
    """Hand-assembled coupling blocks (frozen geometry) equal the FD derivative of the residual."""
    fsi, _ = stepped
    # central differences of the (nonlinear) solid terms: O(eps^2) ~ 1e-12 relative, plus
    # round-off ~ 1e-16 |r| / eps: 1e-6 is a safe bound
    rel = fd_jacobian_error(fsi)
    assert rel < 1e-6, rel


def test_flux_conservation(stepped):
    """Flux through vertical lines left and right of the beam and at the outlet agree."""
    fsi, _ = stepped
    u = fsi.fluid.w.sub(0).collapse()
    q = [flow_rate_vertical(u, x) for x in (0.2137, 0.8113, 1.0 - 1e-9)]
    assert q[0] > 0
    # right of the beam to the outlet: no solid in between; the line integrals differ by
    # the pointwise divergence of the Taylor-Hood velocity (measured 6e-7 relative)
    assert abs(q[1] - q[2]) < 1e-5 * abs(q[2])
    # the conservative section flux removes it: the weight between two sections is a
    # pressure test function, so the difference is the continuity residual (Newton
    # tolerance; measured 1e-15)
    sf = SectionFlux(fsi.fluid.W, ["left", 0.2137, 0.8113, "right"])
    assert sf.valid(fsi.fluid.ci.cell_class) == [True] * 4
    Q = sf(fsi.fluid.w)
    assert abs(Q[0] - Q[1]) < 1e-10 * abs(Q[3])
    assert abs(Q[2] - Q[3]) < 1e-10 * abs(Q[3])
    # it converges to the line flux (measured difference 3e-6 at the outlet, this mesh)
    assert abs(Q[3] - q[2]) < 1e-4 * abs(q[2])
    # across the beam: the continuity equation carries (q, (u - u_s*) . n)_Gamma, so the
    # difference is int_Gamma u_s* . n, which the geometrically conservative u_s* makes
    # the change of the (exactly conserved) solid area: zero to the Newton tolerance
    # (measured 2e-10)
    assert abs(Q[1] - Q[2]) < 1e-6 * abs(Q[3])


def test_section_flux_next_to_cut_cells(stepped):
    """A section whose ramp cells touch ghost-penalty facets (x = 0.39, next to the beam at
    0.425): the pressure ghost penalty is part of the continuity rows there, and the flux
    functional must include it. Without it the section differs from the inlet by 2.6e-5 of
    the flow (measured), with it by round-off (measured 2.4e-15)."""
    fsi, _ = stepped
    secs = ["left", 0.39, "right"]
    plain = SectionFlux(fsi.fluid.W, secs)
    full = SectionFlux(fsi.fluid.W, secs, stabilization=fsi.fluid.stabilization_flux_form)
    assert full.valid(fsi.fluid.ci.cell_class) == [True] * 3
    Q0, Q = plain(fsi.fluid.w), full(fsi.fluid.w)
    assert abs(Q0[0] - Q0[1]) > 1e-6 * abs(Q0[2])  # the ramp does touch stabilised facets
    assert abs(Q[0] - Q[1]) < 1e-12 * abs(Q[2])
    assert abs(Q[1] - Q[2]) < 1e-6 * abs(Q[2])  # across the beam: Newton tolerance


def test_interface_force(stepped):
    """MonolithicFSI.interface_force: the weak traction the solid sees, integrated.

    With the solid's interface velocity set to zero (d_n = d) it is the rigid-body force of
    the fluid solver (CutStokes.interface_force, an independent implementation of the GW
    term): equal to round-off. On the moving beam it is downstream and agrees with the force
    read from the solid's stress at the clamp, -int_clamp P N dS (the quasi-static beam's
    balance), to that derived stress's discretisation error: measured 4.21 vs 3.29 N/m here,
    the gap falling 0.91 -> 0.61 -> 0.42 N/m for solid cells T/2, T/3, T/4 (the traction on
    the wet faces next to the base goes to the clamped nodes directly, not through the
    beam's stress)."""
    import ufl

    import dolfinx.fem as fem
    from fsi_cutfem.geometry import CLAMPED
    fsi, _ = stepped
    F = fsi.interface_force()
    d_n = fsi.d_n.copy()
    try:
        fsi.d_n[:] = fsi.solid.w.x.array
        rest, rigid = fsi.interface_force(), fsi.fluid.interface_force(assume_rest=True)
    finally:
        fsi.d_n[:] = d_n
    assert np.allclose(rest, rigid, rtol=0, atol=1e-12 * np.abs(rigid).max())
    # the fluid's own method refuses inside the coupled solver (it would return `rigid`)
    with pytest.raises(RuntimeError, match="MonolithicFSI.interface_force"):
        fsi.fluid.interface_force()
    # one cilium: the force of its id is the total
    (sid, Fs), = fsi.forces().items()
    assert np.allclose(Fs, F, rtol=1e-13, atol=0)
    # the moving beam's velocity matters: the rigid-body formula is off by orders of magnitude
    assert np.abs(rigid[0]) > 100 * np.abs(F[0])
    sp = fsi.solid
    Fd = ufl.Identity(2) + ufl.grad(sp.d)
    P = ufl.det(Fd) * sp.stress_expression() * ufl.inv(Fd).T
    clamp = np.array([fem.assemble_scalar(fem.form(P[i, 1] * sp.ds(CLAMPED))) for i in range(2)])
    assert 0 < clamp[0] < F[0] < 20.0  # downstream, part of the driving force dp H = 20 N/m
    assert abs(F[0] - clamp[0]) < 0.3 * F[0]


@pytest.mark.parametrize("gcl, continuity, lo, hi", [
    # the thesis scheme: backward-Euler d_dot on the current boundary plus the leak of the
    # weak condition; measured 0.81-0.97% over the three steps
    (False, False, 3e-3, 3e-2),
    # geometric conservation alone: the weak-condition leak int (u_h - u_s*) . n remains,
    # measured 3.7e-6 .. 1.2e-5 on this coarse mesh (O(h^3))
    (True, False, 1e-7, 1e-4),
    # both: measured 1.5e-10, 4.6e-8, 1.2e-9 (Newton tolerance 1e-6 of the residual)
    (True, True, 0.0, 1e-6)])
def test_flux_across_beam_every_step(gcl, continuity, lo, hi):
    """Issue 6 conservation check on the fast mesh: flux left and right of a moving beam."""
    fsi = make(gcl=gcl, interface_continuity=continuity)
    sf = None
    mism = []
    for k in range(1, 4):
        fsi.step(k * fsi.dt)
        sf = sf or SectionFlux(fsi.fluid.W, ["left", 0.2137, 0.8113, "right"])
        assert sf.valid(fsi.fluid.ci.cell_class) == [True] * 4
        Q = sf(fsi.fluid.w)
        mism.append(abs(Q[1] - Q[2]) / abs(Q[3]))
    assert all(lo <= m < hi for m in mism), mism


@pytest.mark.parametrize("G, eta", [(1e3, 1e-3), (1e8, 1e-3), (1e3, 1e1), (1e8, 1e1)])
def test_extreme_moduli_and_viscosities(G, eta):
    """The monolithic solve converges with the same dt for G_s 1e3..1e8 Pa, eta 1e-3..1e1 Pa s
    (a partitioned scheme would not: the added-mass-like ratio spans 11 decades)."""
    fsi = make(N=16, G=G, eta=eta, dp=20.0, dt=1e-2)
    rep = fsi.step(fsi.dt)
    assert rep.iterations <= fsi.max_iterations
    tip = fsi.tip_displacement([0.5, 0.5])
    assert np.all(np.isfinite(tip)) and tip[0] > 0


@pytest.mark.mpi
def test_parallel_equals_serial(comm):
    # Newton to rtol 1e-10: 1 and 2 ranks then agree to 3.7e-10 (measured); the residual
    # stalls near 7e-11 of its scale (round-off of the stiff GW terms of small cuts), and at
    # the default rtol 1e-6 the two stop at different iterates (measured 1.4e-9 apart)
    fsi = make(comm, N=16, rtol=1e-10)
    fsi.step(fsi.dt)
    tip = fsi.tip_displacement([0.5, 0.5])
    F = fsi.interface_force()  # the coupled force (collective), at the same Newton error
    if comm.size > 1:
        ref = make(MPI.COMM_SELF, N=16, rtol=1e-10)
        ref.step(ref.dt)
        assert np.allclose(tip, ref.tip_displacement([0.5, 0.5]), rtol=0, atol=1e-9 * abs(tip[0]))
        assert np.allclose(F, ref.interface_force(), rtol=0, atol=1e-9 * abs(F[0]))
    assert tip[0] > 0 and F[0] > 0  # pushed downstream by the pressure drop


def test_thin_solid_is_refused():
    with pytest.raises(ThinSolidError, match="Refine"):
        make(N=9, T=0.04)  # h = 0.111 > 2.5 T: 8 split cells along the beam (limit 4)


@pytest.mark.parametrize("where", ["boundary", "cut"])
def test_geometry_failure_of_an_iterate_is_a_failed_step(where, monkeypatch):
    """An iterate that inverts solid boundary elements (boundary linking fails) or that the
    cutter cannot resolve (DegenerateCutError, e.g. self-contact) ends the step with
    FSINewtonError, which the time stepper answers by halving the step, instead of
    ending the run. Seen in the mixing scene A1 (t = 0.15 s, buckled cilia)."""
    from fsi_cutfem.solvers.monolithic import FSINewtonError
    from fsi_cutfem.cut.cutter import DegenerateCutError
    fsi = make(N=16)
    fsi.step(fsi.dt)  # a first step, so the next starts from the predictor (re-cut at it = 0)
    st = fsi.get_state()

    def fail(*a, **k):
        if where == "boundary":
            raise ValueError("solid boundary is not closed")
        raise DegenerateCutError("chain entries and exits do not alternate")

    if where == "boundary":
        monkeypatch.setattr(fsi, "_boundary", fail)
    else:
        monkeypatch.setattr(fsi.fluid, "recut", fail)
    with pytest.raises(FSINewtonError, match="inverts solid boundary" if where == "boundary"
                       else "cannot be cut"):
        fsi.step(2 * fsi.dt)
    monkeypatch.undo()
    fsi.set_state(st)  # the runner's recovery: restore and retry (here the same step)
    rep = fsi.step(2 * fsi.dt)
    assert rep.iterations >= 1


def test_final_correction_reduces_the_newton_error():
    """The back-substitution after convergence (final_correction, default) brings the state
    closer to the tightly converged one: measured 3.9e-8 -> 1.0e-9 of the tip displacement
    after two steps at the default rtol 1e-6 (reference: rtol 1e-10)."""
    tips = {}
    for name, kw in (("off", {"final_correction": False}), ("on", {}),
                     ("tight", {"rtol": 1e-10, "max_iterations": 40})):
        f = make(MPI.COMM_SELF, N=16, **kw)
        f.step(f.dt)
        f.step(2 * f.dt)
        tips[name] = f.tip_displacement([0.5, 0.5])
    err = {k: np.abs(tips[k] - tips["tight"]).max() / abs(tips["tight"][0]) for k in ("off", "on")}
    assert err["off"] > 1e-8  # the stopping error the correction removes (measured 3.9e-8)
    assert err["on"] < 5e-9  # measured 1.0e-9; the rtol 1e-10 reference itself is ~4e-10 off


@pytest.mark.parametrize("order", [1, 2])
def test_predictor_extrapolation(order):
    """The Newton start x_n + dt * rate is the quadratic extrapolation through the last three
    time levels (exact, to round-off, for a state quadratic in time, with three different
    step sizes), and the linear one with ``predictor_order`` 1 or one level of history."""
    fsi = object.__new__(MonolithicFSI)  # only the predictor's state is needed
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 7))

    def x(t):
        return a + b * t + c * t ** 2

    t0, hp, h, dt = 0.3, 0.02, 0.035, 0.05
    t1, t2 = t0 + hp, t0 + hp + h
    r_prev, r = (x(t1) - x(t0)) / hp, (x(t2) - x(t1)) / h
    fsi.predictor_order, fsi._h, fsi._h_prev = order, h, hp
    fsi._rate, fsi._rate_prev = (r, 2 * r), (r_prev, 2 * r_prev)
    rf, rs = fsi._predictor_rates(dt)
    linear = x(t2) + dt * r
    want = x(t2 + dt) if order == 2 else linear
    # round-off of differences of O(1) values divided by steps of O(0.01): ~1e-13
    assert np.abs(x(t2) + dt * rf - want).max() <= 1e-12
    assert np.allclose(rs, 2 * rf, rtol=1e-14, atol=0)
    # the quadratic term matters here: the linear start is off by c dt (h + dt) ~ 0.004
    assert np.abs(linear - x(t2 + dt)).max() > 1e-3
    fsi._rate_prev = None  # first step after a start or an old checkpoint: linear
    assert np.array_equal(fsi._predictor_rates(dt)[0], r)


def test_predictor_order_is_checked():
    with pytest.raises(ValueError, match="predictor_order must be 1 or 2, got 3"):
        make(MPI.COMM_SELF, N=8, predictor_order=3)
