"""Runtime-quadrature assembly (fsi_cutfem.quadrature): exactness against dolfinx, polygon
moments, point data, updates/recompiles, input validation, Jacobian consistency, and the
shape of the FFCx output the rewriting relies on.

Tolerances: when the runtime rule equals the standard one, the runtime kernel performs the same
arithmetic except that tables are tabulated at run time without FFCx's compile-time snapping of
values within 1e-9 of 0/±1; the observed differences are ~1e-15 relative, so 1e-13 (relative to
the norm of the reference) leaves two orders of margin. Polygon moments are sums of O(100)
positive terms of size O(1e-2), exact up to rounding (~1e-16 each), hence 1e-13.
"""

import fsi_cutfem  # noqa: F401  (dolfinx_solver before dolfinx)
import basix
import basix.ufl
import dolfinx
import dolfinx.fem.petsc
import ffcx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from fsi_cutfem.quadrature import (CutForm, KernelShapeError, RuleError, RuntimeRule,
                                   point_data, standard_rule)
from fsi_cutfem.quadrature import ffcx_kernels as fk

TRI = basix.CellType.triangle


def _mesh(comm, n=4):
    return dolfinx.mesh.create_unit_square(comm, n, n, ghost_mode=dolfinx.mesh.GhostMode.shared_facet)


def _owned(mesh):
    return np.arange(mesh.topology.index_map(2).size_local, dtype=np.int32)


def _mat_rel_diff(A, B):
    A.axpy(-1.0, B)
    return A.norm() / B.norm()


def _stokes(mesh, dxm):
    P2 = basix.ufl.element("Lagrange", "triangle", 2, shape=(2,))
    P1 = basix.ufl.element("Lagrange", "triangle", 1)
    W = dolfinx.fem.functionspace(mesh, basix.ufl.mixed_element([P2, P1]))
    w = dolfinx.fem.Function(W)
    w.sub(0).interpolate(lambda x: np.vstack([np.sin(2 * x[0]) + x[1], x[0] * x[1] ** 2]))
    w.sub(1).interpolate(lambda x: 1 + x[0] ** 2 - x[1])
    nu = dolfinx.fem.Constant(mesh, 1.3)
    u, p = ufl.TrialFunctions(W)
    v, q = ufl.TestFunctions(W)
    uk, pk = ufl.split(w)
    x = ufl.SpatialCoordinate(mesh)

    def a(d):
        return (nu * ufl.inner(ufl.grad(u), ufl.grad(v)) - p * ufl.div(v) - q * ufl.div(u)
                + ufl.inner(ufl.grad(uk) * u, v) + pk * ufl.dot(uk, u) * q) * d

    def L(d):
        return (ufl.inner(ufl.grad(uk), ufl.grad(v)) * pk + x[0] * q + ufl.dot(uk, v)) * d

    def M(d):
        return (ufl.inner(ufl.grad(uk), ufl.grad(uk)) * pk + nu * x[1]) * d

    return W, a, L, M


@pytest.mark.mpi
def test_standard_rule_reproduces_dolfinx_stokes(comm):
    mesh = _mesh(comm)
    deg = 5
    W, a, L, M = _stokes(mesh, None)
    dxs = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": deg})
    cells = _owned(mesh)
    # half the cells standard (id 0), the other half runtime with the standard rule (id 1)
    std, rt = cells[::2], cells[1::2]
    dxm = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": deg})
    rules = {1: standard_rule(TRI, rt, deg)}
    A0 = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(a(dxs)))
    A0.assemble()
    cfa = CutForm(a(dxm(0)) + a(dxm(1)), rules, standard_cells={0: std})
    assert _mat_rel_diff(cfa.assemble_matrix(), A0) < 1e-13
    b0 = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(L(dxs)))
    b0.ghostUpdate(addv=dolfinx.fem.petsc.PETSc.InsertMode.ADD,
                   mode=dolfinx.fem.petsc.PETSc.ScatterMode.REVERSE)
    b1 = CutForm(L(dxm(0)) + L(dxm(1)), rules, standard_cells={0: std}).assemble_vector()
    b1.axpy(-1.0, b0)
    assert b1.norm() < 1e-13 * b0.norm()
    m0 = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(M(dxs))), op=MPI.SUM)
    m1 = CutForm(M(dxm(0)) + M(dxm(1)), rules, standard_cells={0: std}).assemble_scalar()
    assert abs(m1 - m0) < 1e-13 * abs(m0)
    if comm.size > 1:  # the parallel functional equals the serial recomputation
        mesh_s = _mesh(MPI.COMM_SELF)
        _, _, _, Ms = _stokes(mesh_s, None)
        dxm_s = ufl.Measure("dx", domain=mesh_s, metadata={"quadrature_degree": deg})
        ms = CutForm(Ms(dxm_s(1)), {1: standard_rule(TRI, _owned(mesh_s), deg)}).assemble_scalar()
        assert abs(ms - m1) < 1e-13 * abs(ms)


@pytest.mark.mpi
def test_standard_rule_reproduces_dolfinx_vector_laplacian_with_bcs(comm):
    mesh = _mesh(comm, 6)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2, (2,)))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    f = dolfinx.fem.Constant(mesh, np.array([1.0, -2.0]))
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.isclose(x[0], 0.0))
    g = dolfinx.fem.Function(V)
    g.interpolate(lambda x: np.vstack([x[1], 1 + x[1] ** 2]))
    bc = dolfinx.fem.dirichletbc(g, dolfinx.fem.locate_dofs_topological(V, 1, facets))

    def a(d):
        return ufl.inner(ufl.grad(u), ufl.grad(v)) * d

    def L(d):
        return ufl.dot(f, v) * d

    A0 = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(a(ufl.dx)), bcs=[bc])
    A0.assemble()
    a0 = dolfinx.fem.form(a(ufl.dx))
    b0 = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(L(ufl.dx)))
    dolfinx.fem.petsc.apply_lifting(b0, [a0], bcs=[[bc]])
    b0.ghostUpdate(addv=dolfinx.fem.petsc.PETSc.InsertMode.ADD,
                   mode=dolfinx.fem.petsc.PETSc.ScatterMode.REVERSE)
    dolfinx.fem.petsc.set_bc(b0, [bc])
    dxm = ufl.Measure("dx", domain=mesh)
    rules = {3: standard_rule(TRI, _owned(mesh), 2)}
    ca, cL = CutForm(a(dxm(3)), rules), CutForm(L(dxm(3)), rules)
    assert _mat_rel_diff(ca.assemble_matrix(bcs=[bc]), A0) < 1e-13
    b1 = cL.assemble_vector(bcs=[bc], a=ca)
    b1.axpy(-1.0, b0)
    assert b1.norm() < 1e-13 * b0.norm()


# ----------------------------------------------------------------------------- polygons
def _clip(poly, nrm, c):
    """Clip polygon (k, 2) to {x : nrm . x <= c} (Sutherland-Hodgman)."""
    out = []
    for i in range(len(poly)):
        P, Q = poly[i], poly[(i + 1) % len(poly)]
        dp, dq = nrm @ P - c, nrm @ Q - c
        if dp <= 0:
            out.append(P)
        if dp * dq < 0:
            out.append(P + dp / (dp - dq) * (Q - P))
    return np.array(out)


def _green_moment(poly, a, b):
    """int_poly x^a y^b dA = oint x^(a+1) y^b / (a+1) dy, exact Gauss-Legendre per edge."""
    t, wt = np.polynomial.legendre.leggauss(6)
    t, wt = 0.5 * (t + 1), 0.5 * wt
    s = 0.0
    for i in range(len(poly)):
        P, Q = poly[i], poly[(i + 1) % len(poly)]
        X = P[None] + t[:, None] * (Q - P)[None]
        s += np.sum(wt * X[:, 0] ** (a + 1) * X[:, 1] ** b) / (a + 1) * (Q[1] - P[1])
    return s


def _cut_rules(mesh, nrm, c, deg=4):
    """Rule for the part {nrm.x <= c} of cut cells; returns (inside cells, cut rule)."""
    x = mesh.geometry.x[:, :2]
    dm = mesh.geometry.dofmaps[0]
    qp, qw = basix.make_quadrature(TRI, deg)
    inside, cut_cells, pts, wts = [], [], [], []
    for cell in _owned(mesh):
        V = x[dm[cell]]
        s = V @ nrm - c
        if np.all(s <= 0):
            inside.append(cell)
        elif np.any(s < 0):
            poly = _clip(V, nrm, c)
            J = np.column_stack([V[1] - V[0], V[2] - V[0]])
            R = np.linalg.solve(J, (poly - V[0]).T).T  # reference coordinates
            P, W = [], []
            for k in range(1, len(R) - 1):  # fan triangulation in the reference cell
                A = np.column_stack([R[k] - R[0], R[k + 1] - R[0]])
                P.append(R[0] + qp @ A.T)
                W.append(qw * abs(np.linalg.det(A)))
            cut_cells.append(cell)
            pts.append(np.vstack(P))
            wts.append(np.concatenate(W))
    n = max([len(w) for w in wts], default=0)
    P = np.zeros((len(cut_cells), n, 2))
    W = np.zeros((len(cut_cells), n))
    for i, (p, w) in enumerate(zip(pts, wts)):
        P[i, :len(w)], W[i, :len(w)], P[i, len(w):] = p, w, p[0]
    return np.array(inside, np.int32), RuntimeRule(np.array(cut_cells, np.int32), P, W)


@pytest.mark.mpi
def test_polygon_area_and_moments(comm):
    mesh = _mesh(comm, 5)
    nrm, c = np.array([1.0, 0.7]), 0.83
    inside, rule = _cut_rules(mesh, nrm, c)
    assert comm.allreduce(rule.num_cells) > 0
    x = ufl.SpatialCoordinate(mesh)
    ab = [(i, j) for i in range(5) for j in range(5) if i + j <= 4]
    cs = [dolfinx.fem.Constant(mesh, 0.0) for _ in ab]
    integrand = sum(ck * x[0] ** i * x[1] ** j for ck, (i, j) in zip(cs, ab))
    dxm = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 4})
    cf = CutForm(integrand * dxm(0) + integrand * dxm(1), {1: rule}, standard_cells={0: inside},
                 mesh=mesh)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    poly = _clip(square, nrm, c)
    for k, (i, j) in enumerate(ab):
        for m, ck in enumerate(cs):
            ck.value = 1.0 if m == k else 0.0
        exact = _green_moment(poly, i, j)
        assert abs(cf.assemble_scalar() - exact) < 1e-13, (i, j)


# ----------------------------------------------------------------------------- point data
@pytest.mark.mpi
def test_point_data_normals(comm):
    mesh = _mesh(comm, 3)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (2,)))
    v = ufl.TestFunction(V)
    n = point_data(mesh, (2,), "n")
    cells = _owned(mesh)[::3]
    rng = np.random.default_rng(7 + comm.rank)
    N = 5
    bary = rng.dirichlet(np.ones(3), size=(len(cells), N))
    P = bary[..., 1:]
    W = rng.random((len(cells), N)) * 0.1
    W[:, -1] = 0.0  # a padded point
    nq = rng.normal(size=(len(cells), N, 2))
    cf = CutForm(ufl.dot(n, v) * ufl.dx(2), {2: RuntimeRule(cells, P, W)}, point_data={n: nq})
    b = cf.assemble_vector()
    f = dolfinx.fem.Function(V)
    f.interpolate(lambda x: np.vstack([1 + x[0], 2 - 3 * x[1]]))
    bf = b.dot(f.x.petsc_vec)
    # hand computation: sum_q w |det J| n_q . f(x_q), f linear so f(x_q) is exact
    X = mesh.geometry.x[:, :2][mesh.geometry.dofmaps[0][cells]]
    J = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=2)
    xq = X[:, None, 0] + np.einsum("cij,cqj->cqi", J, P)
    fq = np.stack([1 + xq[..., 0], 2 - 3 * xq[..., 1]], axis=-1)
    hand = comm.allreduce(np.sum(W * np.abs(np.linalg.det(J))[:, None]
                                 * np.sum(nq * fq, axis=-1)), op=MPI.SUM)
    assert abs(bf - hand) < 1e-13 * max(1.0, abs(hand))


# ----------------------------------------------------------------------------- updates
def test_update_same_and_larger_capacity():
    mesh = _mesh(MPI.COMM_SELF, 4)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    n = point_data(mesh, (), "s")
    a = (ufl.inner(ufl.grad(u), ufl.grad(v)) + n * u * v) * ufl.dx(1)
    cells = _owned(mesh)
    r1 = standard_rule(TRI, cells[:10], 2)  # 3 points
    cf = CutForm(a, {1: r1}, point_data={n: np.ones((10, 3))})
    cap0 = cf.capacity[1]
    r2 = standard_rule(TRI, cells[5:20], 3)  # 6 points: fits capacity 8
    s2 = np.full((15, 6), 2.0)
    cf.update(rules={1: r2}, point_data={n: s2})
    assert cf.capacity[1] == cap0
    A = cf.assemble_matrix()
    Aref = CutForm(a, {1: r2}, point_data={n: s2}).assemble_matrix()
    assert _mat_rel_diff(A, Aref) < 1e-13
    r3 = standard_rule(TRI, cells[:30], 10)  # 25 points: recompiles
    s3 = np.full((30, r3.num_points), -1.0)
    cf.update(rules={1: r3}, point_data={n: s3})
    assert cf.capacity[1] >= r3.num_points > cap0
    ct = dolfinx.mesh.meshtags(mesh, 2, cells[:30], np.ones(30, np.int32))
    dxt = ufl.Measure("dx", domain=mesh, subdomain_data=ct, metadata={"quadrature_degree": 10})
    A0 = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(
        (ufl.inner(ufl.grad(u), ufl.grad(v)) - u * v) * dxt(1)))
    A0.assemble()
    assert _mat_rel_diff(cf.assemble_matrix(), A0) < 1e-13
    # stale point data (shape of the old rule) is rejected
    with pytest.raises(RuleError, match="shape"):
        cf.update(rules={1: r2})


def test_bad_input_raises():
    mesh = _mesh(MPI.COMM_SELF, 2)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    v = ufl.TestFunction(V)
    nc = mesh.topology.index_map(2).size_local
    good = standard_rule(TRI, [0, 1], 2)
    with pytest.raises(RuleError, match="weights must have shape"):
        RuntimeRule([0, 1], good.points, good.weights[:, :2])
    with pytest.raises(RuleError, match="NaN"):
        RuntimeRule([0, 1], good.points, np.where(good.weights > 0, np.nan, 0))
    with pytest.raises(RuleError, match="duplicate"):
        RuntimeRule([0, 0], good.points, good.weights)
    with pytest.raises(RuleError, match="owned"):
        CutForm(v * ufl.dx(1), {1: standard_rule(TRI, [0, nc], 2)})
    P = good.points.copy()
    P[1, 0] = [0.7, 0.3 + 1e-9]
    with pytest.raises(RuleError, match="outside the reference cell"):
        CutForm(v * ufl.dx(1), {1: RuntimeRule([0, 1], P, good.weights)})
    with pytest.raises(RuleError, match="not the subdomain id"):
        CutForm(v * ufl.dx(1), {2: good})
    n = point_data(mesh, (2,), "n")
    with pytest.raises(RuleError, match="no runtime rule"):
        CutForm(n[0] * v * ufl.dx(0) + v * ufl.dx(1), {1: good})
    with pytest.raises(RuleError, match="no values"):
        CutForm(n[0] * v * ufl.dx(1), {1: good})
    with pytest.raises(RuleError, match="shape"):
        CutForm(n[0] * v * ufl.dx(1), {1: good}, point_data={n: np.zeros((2, 3))})
    with pytest.raises(RuleError, match="tdim"):
        CutForm(v * ufl.dx(1), {1: RuntimeRule([0], np.zeros((1, 2, 3)), np.zeros((1, 2)))})


# ----------------------------------------------------------------------------- Jacobian
def test_runtime_jacobian_matches_fd_of_runtime_residual():
    mesh = _mesh(MPI.COMM_SELF, 3)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    uh = dolfinx.fem.Function(V)
    uh.interpolate(lambda x: 0.5 + x[0] * x[1])
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    g = point_data(mesh, (2,), "g")
    inside, rule = _cut_rules(mesh, np.array([0.3, 1.0]), 0.6)
    gq = np.random.default_rng(3).normal(size=(rule.num_cells, rule.num_points, 2))
    F = ((1 + uh ** 2) * ufl.inner(ufl.grad(uh), ufl.grad(v)) + uh ** 3 * v) * ufl.dx(1) \
        + ufl.sin(uh) * ufl.dot(g, ufl.grad(v)) * ufl.dx(1)
    J = ufl.derivative(F, uh, du)
    cF = CutForm(F, {1: rule}, point_data={g: gq})
    cJ = CutForm(J, {1: rule}, point_data={g: gq})
    A = cJ.assemble_matrix()
    d = dolfinx.fem.Function(V)
    d.x.array[:] = np.random.default_rng(4).normal(size=d.x.array.size)
    Jd = A.createVecLeft()
    A.mult(d.x.petsc_vec, Jd)
    u0 = uh.x.array.copy()
    eps = 1e-6
    res = []
    for s in (1, -1):
        uh.x.array[:] = u0 + s * eps * d.x.array
        res.append(cF.assemble_vector().array.copy())
    fd = (res[0] - res[1]) / (2 * eps)
    # central differences: O(eps^2 * |F'''|) truncation + O(1e-16 / eps) rounding ~ 1e-9
    assert np.linalg.norm(fd - Jd.array) < 1e-7 * np.linalg.norm(Jd.array)


# ----------------------------------------------------------------------------- FFCx output shape
def test_generated_code_shape_is_as_rewritten():
    """Fails loudly if FFCx changes what the rewriting relies on."""
    assert ffcx.__version__.startswith(fk.FFCX_VERSION)
    mesh = _mesh(MPI.COMM_SELF, 2)
    W, a, L, M = _stokes(mesh, None)
    n = point_data(mesh, (2,), "n")
    u, p = ufl.TrialFunctions(W)
    v, q = ufl.TestFunctions(W)
    rule = standard_rule(TRI, [0, 1], 3)
    form = a(ufl.dx(4)) + ufl.dot(n, v) * p * ufl.dx(4)
    cf = CutForm(form, {4: rule}, point_data={n: np.ones((2, rule.num_points, 2))})
    comp = cf._compiled
    k = comp.runtime[4]
    cap = cf.capacity[4]
    # extra data starts exactly after the coefficient data: mixed Function w, then n (2 x cap)
    coeff_dims = [int(c.ufl_element().dim) for c in cf._compiled_ufl.coefficients()]
    assert comp.coefficient_width == sum(coeff_dims) == W.element.space_dimension + 2 * cap
    assert k.weights_offset == comp.coefficient_width
    assert k.weights_name.startswith("weights_")
    # tables: P2 vector value + two reference derivatives, P1 pressure value
    assert sorted(t.ndofs for t in k.tables) == [3, 6, 6, 6]
    assert all(t.name.startswith("FE") for t in k.tables)
    assert len(k.static_quadrature_tables) == 1  # the point-data identity table stays static
    offs = sorted((t.offset, t.ndofs) for t in k.tables)
    pos = k.weights_offset + cap
    for off, nd in offs:
        assert off == pos
        pos += cap * nd
    assert pos == k.row_width
    src = comp.source
    assert f"const double* restrict {k.weights_name} = w + {k.weights_offset};" in src
    for t in k.tables:
        assert f"(w + {t.offset})" in src
    with pytest.raises(KernelShapeError):
        fk.check_kernel_shape("static const double weights_x[3] = {1, 2, 3};\n", 4, 10)
    with pytest.raises(KernelShapeError, match="beyond"):
        fk.check_kernel_shape("static const double weights_x[4] = {1, 2, 3, 4};\n w[12]", 4, 10)


@pytest.mark.mpi
def test_facet_integrals_pass_through(comm):
    """ds and dS (tagged and untagged) stay standard dolfinx integrals inside a CutForm."""
    mesh = _mesh(comm, 5)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    k = dolfinx.fem.Function(V)
    k.interpolate(lambda x: 1 + x[0] * x[1])
    mesh.topology.create_connectivity(1, 2)
    fmap = mesh.topology.index_map(1)
    facets = np.arange(fmap.size_local + fmap.num_ghosts, dtype=np.int32)
    mid = dolfinx.mesh.compute_midpoints(mesh, 1, facets)
    ft = dolfinx.mesh.meshtags(mesh, 1, facets, np.where(mid[:, 0] < 0.5, 1, 2).astype(np.int32))
    h = ufl.CellDiameter(mesh)
    n = ufl.FacetNormal(mesh)

    def a(dx, ds, dS):
        return (k * ufl.inner(ufl.grad(u), ufl.grad(v)) * dx + k * u * v * ds(1) + u * v * ds
                + h("+") * ufl.inner(ufl.jump(ufl.grad(u), n), ufl.jump(ufl.grad(v), n)) * dS(1)
                + ufl.avg(k) * ufl.jump(u) * ufl.jump(v) * dS)

    ds = ufl.Measure("ds", domain=mesh, subdomain_data=ft)
    dS = ufl.Measure("dS", domain=mesh, subdomain_data=ft)
    A0 = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(a(ufl.dx, ds, dS)))
    A0.assemble()
    cf = CutForm(a(ufl.dx(5), ds, dS), {5: standard_rule(TRI, _owned(mesh), 4)})  # k in P2: degree 4
    assert _mat_rel_diff(cf.assemble_matrix(), A0) < 1e-13
