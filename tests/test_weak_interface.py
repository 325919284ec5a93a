"""Weak no-slip on cut interfaces (thesis 4.2): forms, GW elimination, cylinder convergence.

The cylinder problem of demos/cylinder.py (R = 0.2 in [-1, 1]^2, exact solution 4.57) on a
short mesh sequence; the full study is the demo.
"""

import sys
from pathlib import Path

import basix.ufl
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem as fem
from fsi_cutfem.assembly.gerstenberger_wall import GWLocal, add_cell_matrices, velocity_cell_dofs
from fsi_cutfem.cut import SolidBoundary
from fsi_cutfem.forms.interface import (consistency_traction, gw_local_forms,
                                        interface_continuity, nitsche_terms)
from fsi_cutfem.forms.rheology import Newtonian, cauchy_stress, fluid_volume_residual
from fsi_cutfem.fluid import CutStokes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos"))
import cylinder as cyl  # noqa: E402


def _dense(A):
    ai, aj, av = A.getValuesCSR()
    import scipy.sparse

    return scipy.sparse.csr_matrix((av, aj, ai), shape=A.getSize()).toarray()


# ---------------------------------------------------------------------------------- form level
def test_form_structure():
    """Arguments, coefficients and integral types of the interface forms."""
    dom = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    V = ufl.FunctionSpace(dom, basix.ufl.element("Lagrange", "triangle", 2, shape=(2,)))
    E = ufl.FunctionSpace(dom, basix.ufl.element("DG", "triangle", 1, shape=(2, 2),
                                                 symmetry=True))
    N = ufl.FunctionSpace(dom, basix.ufl.quadrature_element("triangle", (2,), degree=2))
    n = ufl.Coefficient(N)
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    phi, psi = ufl.TestFunction(E), ufl.TrialFunction(E)
    dK = ufl.Measure("dx", domain=dom, subdomain_id=1)
    dG = ufl.Measure("dx", domain=dom, subdomain_id=2)
    f = gw_local_forms(phi, psi, u, v, n, 1.5, dK, dG)
    assert [a.ufl_function_space() for a in f["M"].arguments()] == [E, E]
    assert [a.ufl_function_space() for a in f["H"].arguments()] == [E, V]
    assert [a.ufl_function_space() for a in f["G"].arguments()] == [V, E]
    for k, sid in (("M", 1), ("H", 2), ("G", 2)):
        ints = f[k].integrals()
        assert [i.integral_type() for i in ints] == ["cell"] and ints[0].subdomain_id() == sid
    assert n in f["H"].coefficients() and n in f["G"].coefficients()
    assert n not in f["M"].coefficients()
    # Jacobians equal ufl.derivative of the residuals (Stokes + consistency traction)
    W = ufl.FunctionSpace(dom, basix.ufl.mixed_element(
        [basix.ufl.element("Lagrange", "triangle", 2, shape=(2,)),
         basix.ufl.element("Lagrange", "triangle", 1)]))
    w, dw = ufl.Coefficient(W), ufl.TrialFunction(W)
    uk, pk = ufl.split(w)
    vv, qq = ufl.TestFunctions(W)
    du, dp = ufl.split(dw)
    nm, P = Newtonian(1.0), {"viscosity": 1.0}
    F = (fluid_volume_residual(nm, uk, pk, vv, qq, P, dK)
         + consistency_traction(vv, cauchy_stress(nm, uk, pk, P), n, dG))
    J = ufl.algorithms.expand_derivatives(ufl.derivative(F, w, dw))
    a = (fluid_volume_residual(nm, du, dp, vv, qq, P, dK)
         + consistency_traction(vv, cauchy_stress(nm, du, dp, P), n, dG))
    assert J.signature() == ufl.algorithms.expand_derivatives(a).signature()
    an, Ln = nitsche_terms(du, vv, qq, cauchy_stress(nm, du, dp, P), 1.0, n, dG, 10.0,
                           ufl.CellDiameter(dom), u_fs=None)
    assert Ln is None and len(an.arguments()) == 2
    # the interface continuity term: pressure test x velocity trial on the interface
    # measure, the interface velocity on the right-hand side (none without u_fs)
    ac, Lc = interface_continuity(qq, du, n, dG, u_fs=n)
    assert [a.number() for a in ac.arguments()] == [0, 1] and len(Lc.arguments()) == 1
    assert [i.subdomain_id() for i in ac.integrals()] == [2] and n in Lc.coefficients()
    assert interface_continuity(qq, du, n, dG)[1] is None


@pytest.fixture(scope="module")
def small_problem():
    st = cyl.make("gw_modified", 8, (0.013, -0.021), gp=None)
    return st


def test_gw_elimination_matches_ufl_local_forms(small_problem):
    """2 kappa G M^-1 H from UFL forms on a DG E space == the numpy cell elimination."""
    st = small_problem
    msh, ci, W = st.msh, st.ci, st.W
    kappa = 1.7
    E = fem.functionspace(msh, basix.ufl.element("DG", "triangle", 1, shape=(2, 2),
                                                 symmetry=True))
    Vu, vmap = W.sub(0).collapse()
    phi, psi = ufl.TestFunction(E), ufl.TrialFunction(E)
    u, v = ufl.TrialFunction(Vu), ufl.TestFunction(Vu)
    dK = ufl.Measure("dx", domain=msh, subdomain_id=1)  # CUT_ID: runtime volume rule
    f = gw_local_forms(phi, psi, u, v, ci.n, kappa, dK, ci.dGamma)
    M = _dense(ci.form(f["M"], follow=False).assemble_matrix())
    H = _dense(ci.form(f["H"], follow=False).assemble_matrix())
    G = _dense(ci.form(f["G"], follow=False).assemble_matrix())
    used = np.flatnonzero(np.abs(M).sum(axis=1) > 0)  # E dofs of cut cells
    Mi = np.zeros_like(M)
    Mi[np.ix_(used, used)] = np.linalg.inv(M[np.ix_(used, used)])
    K_ufl = 2.0 * G @ Mi @ H  # (v, u) on the collapsed velocity space
    # numpy elimination, inserted into a matrix on W, restricted to the velocity dofs
    gw = GWLocal(msh, ci.cut.volume, ci.cut.interface)
    K, _ = gw.modified(kappa)
    cells = ci.cut.volume.cells
    nW = W.dofmap.index_map.size_local
    A = PETSc.Mat().createAIJ([nW, nW], nnz=60, comm=PETSc.COMM_SELF)
    A.setLGMap(PETSc.LGMap().create(np.arange(nW, dtype=PETSc.IntType)))
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    add_cell_matrices(A, velocity_cell_dofs(W, cells).reshape(cells.size, 12), K,
                      np.zeros(nW, bool))
    K_np = _dense(A)[np.ix_(vmap[0], vmap[0])]
    scale = np.abs(K_ufl).max()
    # both are sums of the same ~1e2 products per entry: round-off level
    assert np.abs(K_np - K_ufl).max() < 1e-11 * scale


def test_kappa_eta_reproduces_original_gw():
    """Modified GW with kappa = eta == original GW (eliminated) for a Newtonian fluid, with
    the thesis' exact local mass (no floor: the floor enters only the modified scheme's E
    mass, and moves it by floor / cut fraction, 1e-5 here)."""
    st = cyl.make("gw_modified", 8, (0.013, -0.021), gp=None)
    orig = cyl.make("gw_original", 8, (0.013, -0.021), gp=None)
    st.gw_mass_floor = orig.gw_mass_floor = 0.0
    A1, b1 = st.assemble()
    A2, b2 = orig.assemble()
    D1, D2 = _dense(A1), _dense(A2)
    assert np.abs(D1 - D2).max() < 1e-11 * np.abs(D1).max()  # same matrix up to round-off
    assert np.abs(b1.getArray() - b2.getArray()).max() < 1e-11 * np.abs(b1.getArray()).max()


def test_kappa_term_vanishes_when_E_equals_D(small_problem):
    """H(u - u_fs) = 0 when u_fs is the trace of u: the GW term K u - f is zero."""
    st = small_problem
    gw = GWLocal(st.msh, st.ci.cut.volume, st.ci.cut.interface)
    cells = st.ci.cut.volume.cells
    Vu, vmap = st.W.sub(0).collapse()
    uq = fem.Function(Vu)
    uq.interpolate(lambda x: np.vstack([x[0] ** 2 - x[1], 3 * x[0] * x[1] + 1]))
    w = fem.Function(st.W)
    w.x.array[vmap[0]] = uq.x.array
    r = st.ci.cut.interface
    from fsi_cutfem.cut.checks import to_physical

    xq = to_physical(st.msh, r.cells, r.points)
    ufs = np.stack([xq[..., 0] ** 2 - xq[..., 1], 3 * xq[..., 0] * xq[..., 1] + 1], -1)
    K, f = gw.modified(2.5, ufs)
    uloc = w.x.array[velocity_cell_dofs(st.W, cells).reshape(cells.size, 12)]
    res = np.einsum("cij,cj->ci", K, uloc) - f
    assert np.abs(res).max() < 1e-11 * np.abs(f).max()  # P2 reproduces the quadratic exactly
    # and the weak traction correction E - D vanishes too
    Hu = np.einsum("cei,ci->ce", gw.H, uloc) - gw.h_of(ufs)
    scale = np.abs(gw.e_minus_d(np.einsum("cei,ci->ce", gw.H, uloc))).max()
    assert np.abs(gw.e_minus_d(Hu)).max() < 1e-9 * scale


# ------------------------------------------------------------------------------- cylinder runs
def _rates(method, ns, **kw):
    e = [cyl.run_one(method, n, **kw)[1] for n in ns]
    h = [2.0 / n for n in ns]
    ru = np.log(e[-2]["err_u"] / e[-1]["err_u"]) / np.log(h[-2] / h[-1])
    rp = np.log(e[-2]["err_p"] / e[-1]["err_p"]) / np.log(h[-2] / h[-1])
    return e, ru, rp


@pytest.mark.parametrize("method", ["gw_modified", "gw_original", "nitsche"])
def test_cylinder_convergence_rates(method):
    """Optimal P2/P1 rates on h = 2/32 -> 2/64: velocity >= 2.8, pressure >= 1.8 (issue 4)."""
    e, ru, rp = _rates(method, [32, 64])
    assert ru >= 2.8 and rp >= 1.8, (method, ru, rp, e)
    # force on the cylinder: the exact solution's drag is 4 pi eta (x), 0 (y)
    if method != "nitsche":
        F = e[-1]["force"]
        assert abs(F[0] - 4 * np.pi) < 2e-3 * 4 * np.pi and abs(F[1]) < 2e-3 * 4 * np.pi


def test_interface_continuity_keeps_rates():
    """(q, (u - u_fs) . n)_Gamma in the continuity equation (the FSI default; its volume
    conservation is tested in test_fsi.py) keeps the optimal rates and the errors."""
    e0 = [cyl.run_one("gw_modified", n)[1] for n in (32, 64)]
    e, ru, rp = _rates("gw_modified", [32, 64], interface_continuity=True)
    assert ru >= 2.8 and rp >= 1.8, (ru, rp, e)
    # a consistent term: errors within 1.5x of the thesis scheme on the same meshes
    for a, b in zip(e, e0):
        assert a["err_u"] < 1.5 * b["err_u"] and a["err_p"] < 1.5 * b["err_p"], (a, b)


def test_lagrange_multiplier_baseline_is_first_order():
    """The fictitious-domain baseline converges, but only at about first order (section 4.2.1)."""
    e, ru, rp = _rates("lagrange_multiplier", [16, 32])
    assert 0.6 < ru < 1.8, ru  # kink of u across Gamma not representable: O(h) at best
    assert e[-1]["err_u"] > 10 * cyl.run_one("gw_modified", 32)[1]["err_u"]


@pytest.mark.parametrize("ratio", [0.1, 200.0])
def test_kappa_range_accurate(ratio):
    """kappa/eta in [0.1, 200] stays accurate (figure 4.9, read on its log scale: within one
    decade of the error at kappa = eta). Measured at h = 1/16: 5.2x (u) and 1.9x (p) at 0.1,
    1.8x and 1.2x at 200; the kappa study of the demo reports the 2x range as well."""
    ref = cyl.run_one("gw_modified", 32)[1]
    r = cyl.run_one("gw_modified", 32, kappa=ratio * cyl.ETA)[1]
    assert r["err_u"] < 10 * ref["err_u"] and r["err_p"] < 10 * ref["err_p"]


@pytest.mark.parametrize("ratio", [1e-3, 1e4])
def test_kappa_extremes_solve(ratio):
    """At the extremes of kappa the solve still succeeds (finite, bounded errors)."""
    r = cyl.run_one("gw_modified", 16, kappa=ratio * cyl.ETA)[1]
    assert np.isfinite(r["err_u"]) and r["err_u"] < 1.0 and r["err_p"] < 10.0


def test_small_cut_robustness():
    """Tiny cut fractions (down to 1e-10 h offsets) leave the errors within 3x of the best."""
    pos = cyl.small_cut_positions(16, quick=True)
    errs = []
    for c in pos[::3]:
        st, r = cyl.run_one("gw_modified", 16, tuple(c))
        errs.append((r["err_u"], r["err_p"], st.ci.cut.fluid_fraction.min()))
    e = np.array(errs)
    assert e[:, 2].min() < 1e-8  # the positions include tiny cuts
    assert e[:, 0].max() < 3 * e[:, 0].min() and e[:, 1].max() < 3 * e[:, 1].min()


@pytest.mark.mpi
def test_cylinder_parallel_equals_serial(comm):
    _, r = cyl.run_one("gw_modified", 16, (0.013, -0.021), comm=comm)
    if comm.size > 1:
        _, s = cyl.run_one("gw_modified", 16, (0.013, -0.021), comm=MPI.COMM_SELF)
        assert abs(r["err_u"] - s["err_u"]) < 1e-10 and abs(r["err_p"] - s["err_p"]) < 1e-10
        assert np.allclose(r["force"], s["force"], atol=1e-9)
    assert r["err_u"] < 3e-3


def test_bad_input():
    msh = cyl.make("gw_modified", 4).msh
    b = SolidBoundary.circle((0, 0), 0.2)
    with pytest.raises(ValueError, match="method"):
        CutStokes(msh, b, 1.0, method="penalty")
    with pytest.raises(ValueError, match="kappa"):
        CutStokes(msh, b, 1.0, kappa=-1.0)
    with pytest.raises(ValueError, match="viscosity"):
        CutStokes(msh, b, 0.0)
    with pytest.raises(ValueError, match="ghost_penalty"):
        CutStokes(msh, b, 1.0, ghost_penalty="strong")


@pytest.mark.mpi
def test_singular_local_mass_is_a_collective_error(comm):
    """A cut cell whose fluid part has zero area makes its local GW mass singular. The error
    is raised on every rank (a rank-local LinAlgError left the other rank of a mixing run
    waiting in the next collective call); the FSI step turns it into a failed step."""
    from dataclasses import replace

    from fsi_cutfem.cut.cutter import DegenerateCutError
    st = cyl.make("gw_modified", 8, (0.013, -0.021), gp=None, comm=comm)
    vol = st.ci.cut.volume
    w = vol.weights.copy()
    if comm.rank == 0 and w.shape[0]:
        w[0] = 0.0  # the first cut cell of rank 0 only
    with pytest.raises(DegenerateCutError, match="singular local Gerstenberger-Wall mass"):
        GWLocal(st.msh, replace(vol, weights=w), st.ci.cut.interface)


def test_mass_floor_bounds_the_penalty_of_a_sliver(small_problem):
    """A cut whose fluid part shrinks like a corner sliver (area e^2, interface length e) keeps
    an O(1) GW penalty without a mass floor, however small e (the stall of the cilium scene's
    Newton iteration, see fluid.stokes.GW_MASS_FLOOR); the default floor 1e-6 fades it out,
    and leaves an ordinary cut's matrix within 1e-6 / fraction of the thesis' scheme."""
    from dataclasses import replace

    from fsi_cutfem.fluid.stokes import GW_MASS_FLOOR
    st = small_problem
    vol, itf = st.ci.cut.volume, st.ci.cut.interface
    k = 0  # shrink the first cut cell's fluid part by e in length
    w, wi = vol.weights.copy(), itf.weights.copy()
    frac = w[k].sum() / 0.5  # fluid fraction of that cell (reference weights)
    norms = {}
    for e in (1.0, 1e-3, 1e-5):
        w[k], wi[k] = vol.weights[k] * e**2, itf.weights[k] * e
        for floor in (0.0, GW_MASS_FLOOR):
            gw = GWLocal(st.msh, replace(vol, weights=w), replace(itf, weights=wi), floor)
            norms[e, floor] = np.linalg.norm(gw.modified(1.0)[0][k])
    # thesis' scheme: the scaled sliver's penalty does not decay (it is scale invariant)
    assert norms[1e-5, 0.0] == pytest.approx(norms[1.0, 0.0], rel=1e-3)
    # with the floor it decays like e^2 / floor once e^2 frac << floor
    assert norms[1e-5, GW_MASS_FLOOR] < 1e-3 * norms[1.0, GW_MASS_FLOOR]
    # an ordinary cut (fraction frac = 0.73 here) moves by about floor / frac (measured 2e-6;
    # 10x headroom)
    assert frac > 1e-2
    assert abs(norms[1.0, GW_MASS_FLOOR] / norms[1.0, 0.0] - 1) < 10 * GW_MASS_FLOOR / frac


def test_recut_zeroes_the_dofs_the_solid_covers():
    """Dofs left without fluid by a re-cut get their constrained value 0 at once (their
    constraint rows would otherwise show their old velocity as a residual); active dofs keep
    their values."""
    st = cyl.make("gw_modified", 32, (0.013, -0.021), gp=None)  # cells inside the disk
    rng = np.random.default_rng(3)
    st.w.x.array[:] = rng.normal(size=st.w.x.array.size)
    before = st.w.x.array.copy()
    st.recut(SolidBoundary.circle((0.2, -0.021), cyl.R))  # the disk moves right by 0.187
    inactive = np.asarray(st.inactive)
    active = np.setdiff1d(np.arange(before.size), inactive)
    assert inactive.size > 0 and np.all(st.w.x.array[inactive] == 0.0)
    assert np.array_equal(st.w.x.array[active], before[active])


@pytest.mark.mpi
@pytest.mark.parametrize("gp", [None, "default"])
def test_reused_matrix_equals_fresh_assembly(comm, gp):
    """assemble(reuse=True) fills one persistent matrix whose sparsity covers every cut (all
    cells plus the ghost-penalty facets seen so far): its entries equal a fresh assembly's for
    each of three cuts, and it is replaced only when a cut brings ghost-penalty facets
    outside its pattern (moving back to the first cut does not). On 2 ranks the decision to
    grow is collective (a rank without new facets grows with the others)."""
    kw = {} if gp == "default" else {"gp": None}
    st = cyl.make("gw_modified", 32, (0.013, -0.021), comm=comm, **kw)
    versions = []
    for k, centre in enumerate([(0.013, -0.021), (0.2, -0.021), (0.013, -0.021)]):
        if k:
            st.recut(SolidBoundary.circle(centre, cyl.R))
        A0, b0 = st.assemble()
        A1, b1 = st.assemble(reuse=True)
        assert A1 is st._reusable_matrix()
        versions.append(st.pattern_version)
        D = A1.copy()
        D.axpy(-1.0, A0, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        # the same element matrices added in the same order: equal to round-off
        assert D.norm() <= 1e-13 * A0.norm()
        b1.axpy(-1.0, b0)
        assert b1.norm() <= 1e-13 * b0.norm()
        for m in (A0, b0, b1, D):
            m.destroy()
    assert versions[2] == versions[1]
    if gp is None:  # nothing to grow: one pattern for all cuts
        assert versions == [1, 1, 1]
    else:  # the moved disk has ghost-penalty facets of its own
        assert versions[1] == 2
