"""Fluid inertia on cut domains (issue 22, the fixed-interface part): the BDF weights, the
Navier-Stokes solve with the convection CIP (Newton, manufactured accuracy), Stokes' second
problem on a tilted cut wall, inertia off = unchanged, bad input, 2 ranks = serial."""

import sys
from pathlib import Path

import numpy as np
import pytest
import ufl
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "demos"))

import inertia as demo  # noqa: E402  (demos/inertia.py)
from fsi_cutfem.cut import SolidBoundary  # noqa: E402
from fsi_cutfem.fluid import CutStokes  # noqa: E402
from fsi_cutfem.forms.inertia import (bdf_weights, cell_reynolds_number,  # noqa: E402
                                      reynolds_number)
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh  # noqa: E402


@pytest.mark.parametrize("ratio", [0.3, 1.0, 2.5])
def test_bdf2_weights_differentiate_quadratics_exactly(ratio):
    """(a_0 f(t1) + a_1 f(t0) + a_2 f(t_-1)) / dt = f'(t1) for f quadratic, any step ratio;
    the first step and backward Euler are (1, -1, 0); steady has no derivative."""
    dt_prev, dt = 0.7, 0.7 * ratio
    t1, t0, tm = 1.3, 1.3 - dt, 1.3 - dt - dt_prev
    a = bdf_weights("bdf2", dt, dt_prev)
    f = lambda t: 2.0 - 3.0 * t + 5.0 * t * t  # noqa: E731
    fp = -3.0 + 10.0 * t1
    assert abs((a[0] * f(t1) + a[1] * f(t0) + a[2] * f(tm)) / dt - fp) < 1e-12 * abs(fp)
    assert abs(sum(a)) < 1e-14  # constants have no derivative
    assert bdf_weights("bdf2", dt, None) == (1.0, -1.0, 0.0)
    assert bdf_weights("backward_euler", dt, dt_prev) == (1.0, -1.0, 0.0)
    assert bdf_weights("steady", dt) == (0.0, 0.0, 0.0)
    assert bdf_weights("bdf2", 1.0, 1.0) == pytest.approx((1.5, -2.0, 0.5), abs=1e-15)


def test_reynolds_numbers():
    assert reynolds_number(1e3, 1e-3, 1e-3, 1e-3) == pytest.approx(1.0)
    assert cell_reynolds_number(1e3, 1e-3, 1e-3, 1e-3) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="viscosity"):
        reynolds_number(1.0, 1.0, 1.0, 0.0)


def _cylinder_stokes(density=0.0, **kw):
    import cylinder as cyl
    msh, ft = box_mesh((-1, -1), (1, 1), (8, 8), comm=MPI.COMM_SELF)

    def g(x):
        return cyl.exact_np(x)[0]
    return CutStokes(msh, SolidBoundary.circle((0.0, 0.0), cyl.R), 1.0,
                     dirichlet=(ft, {t: g for t in (LEFT, RIGHT, BOTTOM, TOP)}),
                     density=density, **kw)


def test_density_zero_builds_no_inertia_and_changes_nothing():
    """density = 0 (the default): the linear Stokes solve, no inertia form, the same solution
    as without the argument to round-off (1e-13 of max |u|: two identical assemblies)."""
    a = _cylinder_stokes()
    b = _cylinder_stokes(density=0.0, inertia_scheme="backward_euler", cip_gamma=1.0)
    assert not b.inertia and b.linear and b.cip_gamma == 0.0 and not hasattr(b, "rho")
    assert not b.time_dependent and b.inertia_scheme is None
    a.solve()
    b.solve()
    assert np.abs(a.w.x.array - b.w.x.array).max() <= 1e-13 * np.abs(a.w.x.array).max()
    with pytest.raises(TypeError, match="no time derivative"):
        b.step(0.1)


def test_inertia_input_checks():
    with pytest.raises(ValueError, match="density"):
        _cylinder_stokes(density=-1.0)
    with pytest.raises(ValueError, match="density"):
        _cylinder_stokes(density=float("nan"))
    with pytest.raises(ValueError, match="inertia_scheme"):
        _cylinder_stokes(density=1.0, inertia_scheme="crank_nicolson")
    with pytest.raises(ValueError, match="cip_gamma"):
        _cylinder_stokes(density=1.0, cip_gamma=-0.1)
    st = _cylinder_stokes(density=1.0, inertia_scheme="steady")
    assert st.inertia and not st.linear and not st.time_dependent
    with pytest.raises(TypeError, match="steady"):
        st.step(0.1)
    with pytest.raises(TypeError, match="set_initial_velocity"):
        st.set_initial_velocity(lambda x: 0 * x[:2])
    st = _cylinder_stokes(density=1.0, inertia_scheme="backward_euler")
    with pytest.raises(ValueError, match="bdf2"):
        st.set_initial_velocity(lambda x: 0 * x[:2], lambda x: 0 * x[:2], 0.1)
    st = _cylinder_stokes(density=1.0)
    with pytest.raises(ValueError, match="dt_prev"):
        st.set_initial_velocity(lambda x: 0 * x[:2], lambda x: 0 * x[:2], None)
    with pytest.raises(ValueError, match="dt"):
        st.step(0.0)


def test_navier_stokes_newton_is_quadratic_with_the_cip():
    """The steady Navier-Stokes cylinder at Re = 200 (cell Reynolds number 25 on the 8 x 8
    mesh) with the CIP: Newton (UFL's exact Jacobian of the convection and of the smoothed
    |u . n| of the CIP) converges quadratically: r_(k+1) <= C r_k^2 once r_k < 1e-2 of r_0.
    C = 10 / r_0 is loose (measured ratios r_(k+1) r_0 / r_k^2 below 1)."""
    import cylinder as cyl
    msh, ft = box_mesh((-1, -1), (1, 1), (8, 8), comm=MPI.COMM_SELF)
    x = ufl.SpatialCoordinate(msh)
    ue, _ = cyl.exact_ufl(x)
    st = CutStokes(msh, SolidBoundary.circle((0.0, 0.0), cyl.R), 1.0,
                   dirichlet=(ft, {t: (lambda x: cyl.exact_np(x)[0])
                                   for t in (LEFT, RIGHT, BOTTOM, TOP)}),
                   density=100.0, inertia_scheme="steady", body_force=100.0 * ufl.grad(ue) * ue)
    hist = st.solve().newton
    assert len(hist) - 1 <= 10  # measured 6-7 from rest at Re = 200
    r0 = hist[0]
    tail = [(a, b) for a, b in zip(hist, hist[1:]) if a < 1e-2 * r0 and b > 1e-13 * r0]
    assert tail, hist
    for a, b in tail:
        assert b <= 10.0 / r0 * a * a, hist


def test_manufactured_navier_stokes_converges_with_the_cip():
    """The exact Navier-Stokes flow around the cut cylinder (demos/inertia.py manufactured) at
    Re = 200 with the CIP on: err_u falls at P2's rate from n = 16 to 32 (measured 3.0; 8 -> 16
    is pre-asymptotic at 2.1: cell Reynolds number 12.5 -> 6), and the CIP costs at most 15 %
    of the error at n = 32 (measured 7 %)."""
    on = [demo.manufactured_run(n, 100.0, 0.01, comm=MPI.COMM_SELF) for n in (16, 32)]
    off = demo.manufactured_run(32, 100.0, 0.0, comm=MPI.COMM_SELF)
    rate = np.log2(on[0]["err_u"] / on[1]["err_u"])
    assert rate > 2.7, (on, rate)
    assert on[1]["err_u"] < 1.15 * off["err_u"]
    assert on[1]["err_p"] < 5e-3  # measured 2.9e-3 (P1 pressure)


def test_stokes_layer_on_a_tilted_cut_wall():
    """Stokes' second problem on the 20-degree cut wall (demos/inertia.py stokes-layer), BDF2,
    one period of 20 steps: against the time-discrete Stokes layer the error is spatial only
    and falls at rate > 2.5 from n = 16 to 32 (measured 2.87; P2: 3); the run starts with two
    exact states, so a step takes one Newton update and its check (measured 2.0 iterations
    per step on these meshes, 2.2 on n = 8)."""
    r = [demo.stokes_layer_run(n, "bdf2", 20, comm=MPI.COMM_SELF) for n in (16, 32)]
    rate = np.log2(r[0]["err_u"] / r[1]["err_u"])
    assert rate > 2.5, (r, rate)
    assert r[1]["err_u"] < 2e-5  # measured 9.5e-6
    assert r[1]["newton_per_step"] <= 2.5


@pytest.mark.mpi
def test_inertia_parallel_equals_serial(comm):
    """One period (20 BDF2 steps) of the oscillating cut wall on the 12 x 12 mesh: the
    velocity error (a functional of the whole state) on 2 ranks equals serial to 1e-9."""
    e = demo.stokes_layer_run(12, "bdf2", 20, comm=comm)["err_u"]
    if comm.size > 1:
        ref = demo.stokes_layer_run(12, "bdf2", 20, comm=MPI.COMM_SELF)["err_u"]
        assert abs(e - ref) <= 1e-9 * ref
    assert 1e-5 < e < 1e-1


def test_steady_navier_stokes_continues_in_the_density():
    """A lid-driven cavity around a cut disk at Re = 2000 (rho = 2000, eta = 1, lid speed
    <= 1, 12 x 12 cells): Newton from rest diverges, the continuation in the density (from
    1e-3 of it) reaches the steady flow (measured stages 5.6, 178, 422, 1000 of rho / 1e-3)."""
    msh, ft = box_mesh((0, 0), (1, 1), (12, 12), comm=MPI.COMM_SELF)

    def lid(x):
        return np.vstack([16 * x[0] ** 2 * (1 - x[0]) ** 2, 0 * x[0]])

    def zero(x):
        return np.zeros((2, x.shape[1]))
    st = CutStokes(msh, SolidBoundary.circle((0.5, 0.45), 0.15), 1.0,
                   dirichlet=(ft, {TOP: lid, BOTTOM: zero, LEFT: zero, RIGHT: zero}),
                   density=2000.0, inertia_scheme="steady")
    r = st.solve()
    assert r.continuation and r.continuation[-1] == pytest.approx(1000.0)
    assert float(st.rho.value) == 2000.0  # the density is back at its value
    # converged at the full density: the residual is at the Newton tolerance
    J, res = st.linearize()
    st._with_multiplier(res)  # the mean-pressure multiplier's share, as Newton counts it
    assert st._residual_norm(res) <= 1e-8 * r.newton[0] + 1e-10


# ------------------------------------------------------------------ moving interface
def _band_cylinder(n, layers, R=0.2):
    import cylinder as cyl
    msh, ft = box_mesh((-1, -1), (1, 1), (n, n), comm=MPI.COMM_SELF)
    return CutStokes(msh, SolidBoundary.circle((0.0, 0.0), R), 1.0,
                     dirichlet=(ft, {t: (lambda x: cyl.exact_np(x)[0])
                                     for t in (LEFT, RIGHT, BOTTOM, TOP)}),
                     pressure_mean=0.0, extension_layers=layers)


def test_extension_band_cells_facets_and_dofs():
    """extension_layers = 1: the band is the solid cells sharing a facet with a cut cell;
    their facets join the ghost-penalty set and their dofs stay active, while the cells
    that carry fluid (and so the volume integrals) are unchanged."""
    from fsi_cutfem.cut import CUT, SOLID
    a, b = _band_cylinder(16, 0, R=0.4), _band_cylinder(16, 1, R=0.4)
    cc = b.ci.cell_class
    band = b.ci.extension_cells
    assert band.any() and np.all(cc[band] == SOLID) and (cc[~band] == SOLID).any()
    msh = b.msh
    msh.topology.create_connectivity(2, 1)
    c2f, f2c = msh.topology.connectivity(2, 1), msh.topology.connectivity(1, 2)
    for c in np.flatnonzero(cc == SOLID):
        nbrs = {int(n) for f in c2f.links(c) for n in f2c.links(f)} - {int(c)}
        assert band[c] == any(cc[n] == CUT for n in nbrs)
    assert set(a.ci.ghost_penalty_facets) < set(b.ci.ghost_penalty_facets)
    assert b.inactive.size < a.inactive.size
    assert np.array_equal(a.ci.fluid_cells, b.ci.fluid_cells)
    with pytest.raises(ValueError, match="extension_layers"):
        _cylinder_stokes(extension_layers=-1)
    with pytest.raises(ValueError, match="ghost_penalty"):
        _cylinder_stokes(extension_layers=1, ghost_penalty=None)


def test_extension_band_keeps_the_steady_accuracy():
    """The band's penalty facets lie outside the fluid, so the Stokes cylinder converges as
    without: with one layer err_u falls at rate > 2.7 from n = 16 to 32 (measured 2.93;
    2.79 without) and is within 10 % of the band-free error at n = 32 (measured +2.5 %,
    +13 % at n = 16)."""
    import cylinder as cyl
    import dolfinx.fem as fem
    errs = {}
    for n, layers in ((16, 1), (32, 1), (32, 0)):
        st = _band_cylinder(n, layers)
        x = ufl.SpatialCoordinate(st.msh)
        ue, pe = cyl.exact_ufl(x)
        ci = st.ci
        st.pressure_mean = (ci.form(pe * ci.dx, follow=False).assemble_scalar()
                            / ci.form(fem.Constant(st.msh, 1.0) * ci.dx,
                                      follow=False).assemble_scalar())
        st.solve()
        errs[n, layers] = st.l2_errors(ue, pe)[0]
    assert np.log2(errs[16, 1] / errs[32, 1]) > 2.7, errs
    assert errs[32, 1] < 1.1 * errs[32, 0], errs


def test_moving_solid_beyond_the_band_fails_loudly():
    """A disk large enough to cover whole cells jumps by two cells: without an extension
    band the uncovered dofs have no previous state, so step refuses, names the fix, and
    keeps the last state and time; with a band of two layers the same step runs."""
    def make(layers):
        msh, ft = box_mesh((0, 0), (2.0, 1.0), (16, 8), comm=MPI.COMM_SELF)
        st = CutStokes(msh, SolidBoundary.circle((1.0, 0.45), 0.3), 1.0,
                       dirichlet=(ft, {BOTTOM: lambda x: 0 * x[:2], TOP: lambda x: 0 * x[:2]}),
                       density=10.0, inertia_scheme="backward_euler", extension_layers=layers)
        st.step(0.01)
        st.recut(SolidBoundary.circle((1.0, 0.55), 0.3))  # 0.1 = 0.8 h up
        return st
    st = make(0)
    keep = st.w.x.array.copy()
    with pytest.raises(RuntimeError, match="extension_layers"):
        st.step(0.01)
    assert st.steps == 1 and st.t == pytest.approx(0.01)
    assert np.array_equal(st.w.x.array, keep)
    st = make(2)
    st.step(0.01)
    assert st.steps == 2


def test_temporal_order_with_a_moving_disk():
    """The rigid disk crossing the channel (demos/inertia.py temporal-order --quick: 16 x 8
    cells, cells covered and uncovered every step) against a dt / 8 reference: backward Euler
    converges at rate >= 0.9 and BDF2 at >= 1.8 (the issue's thresholds; measured 1.05 and
    1.92)."""
    r = demo.study_temporal_order(quick=True)
    assert r["rate_be"] >= 0.9, r["schemes"]
    assert r["rate_bdf2"] >= 1.8, r["schemes"]
    be, bdf2 = r["schemes"]["backward_euler"], r["schemes"]["bdf2"]
    assert bdf2["err_u"][-1] < be["err_u"][-1]


@pytest.mark.mpi
def test_moving_disk_parallel_equals_serial(comm):
    """Six BDF2 steps of the crossing disk (re-cut every step, extension band of two layers)
    on 2 ranks: the velocity difference to the serial run is <= 1e-9 of its norm."""
    p = dict(demo.DISK, n=8, t_end=0.15)

    def run(c):
        msh = box_mesh((0, 0), (p["L"], p["H"]), (16, 8), comm=c)
        st = demo.disk_run("bdf2", 6, p, comm=c, msh=msh)["solver"]
        V, vmap = st.W.sub(0).collapse()
        vals = st.w.x.array[np.asarray(vmap).ravel()].reshape(-1, 2)
        X = V.tabulate_dof_coordinates()
        nown = V.dofmap.index_map.size_local
        g = c.allgather((vals[:nown], X[:nown]))
        vals = np.concatenate([a for a, _ in g])
        X = np.concatenate([b for _, b in g])
        order = np.lexsort((X[:, 1].round(12), X[:, 0].round(12)))
        return vals[order]
    v = run(comm)
    assert np.abs(v).max() > 1e-3  # the fluid moves
    if comm.size > 1:
        ref = run(MPI.COMM_SELF)
        assert np.abs(v - ref).max() <= 1e-9 * np.abs(ref).max()


def test_galilean_invariance_through_uncovered_cells():
    """A disk translating with the walls of a periodic channel (demos/inertia.py galilean
    --quick, 16 x 8 cells, 5 BDF2 steps of 0.3 cells): the lab-frame flow equals the
    body frame's steady flow + U to within the mesh's spatial error (ratio < 1; measured
    0.58 here and 0.65 at twice the resolution, where both errors are 7x smaller)."""
    r = demo.study_galilean(quick=True)
    assert r["ratio"] < 1.0, r
    assert r["lab_vs_body"] < 1e-2  # measured 5.9e-3 of the body-frame flow
