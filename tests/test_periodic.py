"""Periodic left/right constraint operator (fsi_cutfem.assembly.periodic)."""

import fsi_cutfem  # noqa: F401  (orders MPI before dolfinx)

import basix.ufl
import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.fem.petsc as fpetsc
from fsi_cutfem.assembly.periodic import PeriodicConstraint, PeriodicMismatchError
from fsi_cutfem.fluid.stokes import taylor_hood_space
from fsi_cutfem.geometry import BOTTOM, TOP, box_mesh


# ------------------------------------------------------------------------------------------
def _global_values(u: fem.Function, gidx: np.ndarray) -> np.ndarray:
    """Values of u at global (unrolled) dof indices gidx, identical on every rank."""
    V = u.function_space
    imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    r0, n = imap.local_range[0] * bs, imap.size_local * bs
    own = (gidx >= r0) & (gidx < r0 + n)
    vals = np.zeros(gidx.size)
    vals[own] = u.x.array[gidx[own] - r0]
    V.mesh.comm.Allreduce(MPI.IN_PLACE, vals, op=MPI.SUM)
    return vals


def _sorted_nodal(u: fem.Function) -> np.ndarray:
    """(x, y, value) of the owned dofs of a scalar u on all ranks, sorted by coordinates."""
    V = u.function_space
    n = V.dofmap.index_map.size_local
    X = V.tabulate_dof_coordinates()[:n, :2]
    data = np.concatenate(V.mesh.comm.allgather(np.column_stack([X, u.x.array[:n]])))
    order = np.lexsort((np.round(data[:, 1], 10), np.round(data[:, 0], 10)))
    return data[order]


def _wall_bcs(V, ft, sub=None):
    """Homogeneous Dirichlet on TOP and BOTTOM (on V or on V.sub(sub))."""
    facets = np.concatenate([ft.find(BOTTOM), ft.find(TOP)])
    if sub is None:
        dofs = fem.locate_dofs_topological(V, 1, facets)
        return [fem.dirichletbc(0.0, dofs, V)]
    Vs, _ = V.sub(sub).collapse()
    g = fem.Function(Vs)
    dofs = fem.locate_dofs_topological((V.sub(sub), Vs), 1, facets)
    return [fem.dirichletbc(g, dofs, V.sub(sub))]


def _poisson(comm, n=16, periodic=True):
    """-Lap u = f on the unit square, periodic in x, u = 0 on top/bottom, P2."""
    msh, ft = box_mesh((0.0, 0.0), (1.0, 1.0), (n, n), comm=comm)
    V = fem.functionspace(msh, ("Lagrange", 2))
    x = ufl.SpatialCoordinate(msh)
    # x-periodic with all derivatives; the sin(2 pi x) part has du/dx != 0 at x = 0, 1, so the
    # natural (Neumann) left/right conditions would give a visibly wrong answer
    u_ex = ufl.sin(ufl.pi * x[1]) * (1.0 + 0.5 * ufl.cos(2 * ufl.pi * x[0])
                                      + 0.3 * ufl.sin(2 * ufl.pi * x[0]))
    f = -ufl.div(ufl.grad(u_ex))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx)
    L = fem.form(f * v * ufl.dx)
    bcs = _wall_bcs(V, ft)
    A = fpetsc.assemble_matrix(a, bcs=bcs)
    A.assemble()
    b = fpetsc.assemble_vector(L)
    fpetsc.apply_lifting(b, [a], [bcs])
    b.ghostUpdate(addv=fpetsc.PETSc.InsertMode.ADD, mode=fpetsc.PETSc.ScatterMode.REVERSE)
    fpetsc.set_bc(b, bcs)
    uh = fem.Function(V)
    pc = PeriodicConstraint(V, ft)
    if periodic:
        # the wall bcs are pair-consistent (corners on both walls): plain P^T A P, P^T b
        Ar, br = pc.reduce_matrix(A), pc.reduce_vector(b)
        xr = pc.create_reduced_vector()
        ksp = fpetsc.PETSc.KSP().create(comm)
        ksp.setOperators(Ar)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        ksp.solve(br, xr)
        pc.expand(xr, uh)
        ksp.destroy(), Ar.destroy(), br.destroy(), xr.destroy()
    else:
        x0 = A.createVecRight()
        ksp = fpetsc.PETSc.KSP().create(comm)
        ksp.setOperators(A)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        ksp.solve(b, x0)
        uh.x.petsc_vec.array[:] = x0.array
        uh.x.scatter_forward()
        ksp.destroy(), x0.destroy()
    A.destroy(), b.destroy()
    err = np.sqrt(msh.comm.allreduce(fem.assemble_scalar(fem.form((uh - u_ex) ** 2 * ufl.dx)),
                                     MPI.SUM))
    return uh, pc, err


def _stokes(comm, n=(12, 6), G=3.0, eta=0.7, H=1.0, Lx=2.0, pressure_point=(0.0, 0.0),
            assemble_bcs=True):
    """Periodic P2/P1 channel [0, Lx] x [0, H] driven by f = (G, 0), no-slip top/bottom.

    ``assemble_bcs=False`` assembles A, b without bcs and lets the constraint impose them.
    """
    msh, ft = box_mesh((0.0, 0.0), (Lx, H), n, comm=comm)
    W = taylor_hood_space(msh)
    u, p = ufl.TrialFunctions(W)
    v, q = ufl.TestFunctions(W)
    a = fem.form(eta * ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx - p * ufl.div(v) * ufl.dx
                 - q * ufl.div(u) * ufl.dx)
    L = fem.form(ufl.inner(fem.Constant(msh, np.array([G, 0.0])), v) * ufl.dx)
    bcs = _wall_bcs(W, ft, sub=0)
    Q, _ = W.sub(1).collapse()
    pdofs = fem.locate_dofs_geometrical(
        (W.sub(1), Q), lambda x: np.isclose(x[0], pressure_point[0])
        & np.isclose(x[1], pressure_point[1]))
    bcs.append(fem.dirichletbc(fem.Function(Q), pdofs, W.sub(1)))
    A = fpetsc.assemble_matrix(a, bcs=bcs if assemble_bcs else None)
    A.assemble()
    b = fpetsc.assemble_vector(L)
    if assemble_bcs:
        fpetsc.apply_lifting(b, [a], [bcs])
    b.ghostUpdate(addv=fpetsc.PETSc.InsertMode.ADD, mode=fpetsc.PETSc.ScatterMode.REVERSE)
    if assemble_bcs:
        fpetsc.set_bc(b, bcs)
    # the pressure point at the corner (0, 0) is one-sided (its image (Lx, 0) is free): pass
    # the bcs so they are re-imposed on the reduced system
    pc = PeriodicConstraint(W, ft, bcs=bcs)
    w = fem.Function(W)
    pc.solve(A, b, w)
    if assemble_bcs and pressure_point[0] == 0.0:
        # one-sided bc: the lifting needs A, so reduce_vector(b) alone refuses
        with pytest.raises(ValueError, match="only one dof"):
            pc.reduce_vector(b)
    A.destroy(), b.destroy()
    return w, pc


def _stokes_errors(w, G=3.0, eta=0.7, H=1.0):
    W = w.function_space
    out = []
    for i, exact in ((0, lambda x: G / (2 * eta) * x[1] * (H - x[1])), (1, lambda x: 0 * x[0])):
        Vi, m = W.sub(0).sub(i).collapse()
        X = Vi.tabulate_dof_coordinates()
        out.append(np.abs(w.x.array[m] - exact(X.T)).max())
    Q, m = W.sub(1).collapse()
    out.append(np.abs(w.x.array[m]).max())
    return [W.mesh.comm.allreduce(e, MPI.MAX) for e in out]


# ------------------------------------------------------------------------------------------
def test_poisson_periodic_p2():
    uh, pc, err = _poisson(MPI.COMM_SELF, n=16)
    # observed L2 error 1.553e-4 (P2, h = 1/16; 1.23e-3 at h = 1/8, 1.95e-5 at h = 1/32: O(h^3)).
    # The bound 2e-4 (~1.3x) fails on any O(h^2) defect of the periodic coupling; the
    # non-periodic (natural left/right conditions) solve misses by 0.196 (> 1000x)
    assert err < 2e-4, err
    _, _, err_nat = _poisson(MPI.COMM_SELF, n=16, periodic=False)
    assert err_nat > 100 * err
    # traces: x = P x_r copies the master value exactly, so equality is to round-off
    vs, vm = _global_values(uh, pc.slaves), _global_values(uh, pc.masters)
    assert pc.slaves.size == 2 * 16 + 1
    assert np.abs(vs - vm).max() <= 1e-12
    # reduced size: full minus the right-side dofs
    assert pc.size_global == uh.function_space.dofmap.index_map.size_global - (2 * 16 + 1)


def test_poisson_convergence_order():
    e = [_poisson(MPI.COMM_SELF, n=n)[2] for n in (8, 16)]
    rate = np.log2(e[0] / e[1])
    assert 2.7 < rate < 3.3, rate  # P2: O(h^3) in L2 (observed ~3.0)


def test_stokes_poiseuille():
    w, pc = _stokes(MPI.COMM_SELF)
    eu, ev, ep = _stokes_errors(w)
    # the parabola lies in P2 and p = const in P1: the discrete solution is exact up to the
    # LU round-off (observed: u 4e-15, v 8e-15, p 4e-13); 1e-10 leaves margin for other
    # pivoting orders and partitions
    assert eu < 1e-10 and ev < 1e-10 and ep < 1e-10, (eu, ev, ep)
    vs, vm = _global_values(w, pc.slaves), _global_values(w, pc.masters)
    assert np.abs(vs - vm).max() <= 1e-12
    # 2 velocity components (P2) + pressure (P1) on the right side of a 12 x 6 mesh
    assert pc.slaves.size == 2 * (2 * 6 + 1) + (6 + 1)
    # same answer when A, b are assembled without bcs and only the constraint imposes them,
    # and with the pressure fixed at an interior vertex (all bcs pair-consistent)
    for kw in ({"assemble_bcs": False}, {"pressure_point": (1.0, 0.5)}):
        assert max(_stokes_errors(_stokes(MPI.COMM_SELF, **kw)[0])) < 1e-10, kw


def test_reduce_matrix_reuse():
    msh, ft = box_mesh((0.0, 0.0), (1.0, 1.0), (6, 6), comm=MPI.COMM_SELF)
    V = fem.functionspace(msh, ("Lagrange", 2))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx + u * v * ufl.dx)
    bcs = _wall_bcs(V, ft)
    A = fpetsc.assemble_matrix(a, bcs=bcs)
    A.assemble()
    pc = PeriodicConstraint(V, ft, bcs=bcs)
    Ar = pc.reduce_matrix(A)
    A.scale(3.0)
    Ar2 = pc.reduce_matrix(A, out=Ar)
    ref = pc.reduce_matrix(A)
    assert Ar2 is Ar
    ref.axpy(-1.0, Ar2)
    assert ref.norm() == 0.0


def test_vector_and_mixed_pairs():
    """Pairs match sub-space/component-wise and their coordinates differ by the period."""
    msh, ft = box_mesh((0.0, 0.0), (1.5, 1.0), (6, 4), comm=MPI.COMM_SELF,
                       grading={"x": (0.75, 3.0), "y": (0.2, 2.0)})  # graded, still periodic
    el = basix.ufl.element("Lagrange", msh.basix_cell(), 2, shape=(2,))
    for V, leaves, nside in (
            (fem.functionspace(msh, el), [(0,), (1,)], 2 * (2 * 4 + 1)),
            (taylor_hood_space(msh), [(0, 0), (0, 1), (1,)], 2 * (2 * 4 + 1) + 4 + 1)):
        pc = PeriodicConstraint(V, ft)
        nloc = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        leaf_of, X = np.full(nloc, -1), np.zeros((nloc, 2))
        for k, path in enumerate(leaves):
            S = V
            for i in path:
                S = S.sub(i)
            Sc, m = S.collapse()
            leaf_of[m], X[m] = k, Sc.tabulate_dof_coordinates()[:, :2]
        s, m = pc.slaves, pc.masters
        assert s.size == nside
        assert (leaf_of[s] == leaf_of[m]).all()
        assert np.allclose(X[s] - X[m], [1.5, 0.0], atol=1e-14)
        assert np.allclose(X[s, 0], 1.5) and np.allclose(X[m, 0], 0.0)
        # one 1.0 per row of P; corners map onto corners
        assert np.allclose(pc.P.getRowSum().array, 1.0)
        corner = np.isclose(X[s, 1], 1.0) | np.isclose(X[s, 1], 0.0)
        assert corner.sum() == 2 * len(leaves)
        # without facet tags the sides are located geometrically: same pairs
        pg = PeriodicConstraint(V)
        assert (pg.slaves == s).all() and (pg.masters == m).all()


@pytest.mark.mpi
def test_parallel_equals_serial(comm):
    uh, pc, err = _poisson(comm, n=16)
    vs, vm = _global_values(uh, pc.slaves), _global_values(uh, pc.masters)
    assert np.abs(vs - vm).max() <= 1e-12
    w, pcs = _stokes(comm)
    eu, ev, ep = _stokes_errors(w)
    assert max(eu, ev, ep) < 1e-10
    assert np.abs(_global_values(w, pcs.slaves) - _global_values(w, pcs.masters)).max() <= 1e-12
    if comm.size > 1:
        # different partitions give different reduced numberings; compare the nodal values by
        # coordinates. Both are MUMPS solutions of the same 1089-dof SPD system (cond ~ 1e3),
        # so they agree to ~1e-15; 1e-12 is the required tolerance
        uh_s, pc_s, err_s = _poisson(MPI.COMM_SELF, n=16)
        a, b = _sorted_nodal(uh), _sorted_nodal(uh_s)
        assert a.shape == b.shape
        assert np.abs(a[:, :2] - b[:, :2]).max() < 1e-14
        assert np.abs(a[:, 2] - b[:, 2]).max() <= 1e-12
        assert abs(err - err_s) <= 1e-12
        assert pc.size_global == pc_s.size_global
        # reduced numbering contiguous per rank, covering all reduced dofs
        offs = comm.allgather((pc.offset, pc.size_local))
        assert all(o0 + n0 == o1 for (o0, n0), (o1, _) in zip(offs[:-1], offs[1:]))
        assert offs[-1][0] + offs[-1][1] == pc.size_global
        # some master/slave pairs straddle the ranks (rank ranges of both ends differ)
        imap = uh.function_space.dofmap.index_map
        ranges = np.array(comm.allgather(imap.local_range[1]))
        cross = np.searchsorted(ranges, pc.slaves, side="right") != \
            np.searchsorted(ranges, pc.masters, side="right")
        assert cross.any()


@pytest.mark.mpi
def test_non_periodic_mesh_raises(comm):
    msh, ft = box_mesh((0.0, 0.0), (1.0, 1.0), (8, 8), comm=comm)
    # move interior and right nodes vertically by up to 0.2 h, walls fixed, left side fixed:
    # x = 1 nodes no longer match x = 0 nodes
    X = msh.geometry.x
    X[:, 1] += 0.2 * (1 / 8) * X[:, 0] * 4 * X[:, 1] * (1 - X[:, 1])
    V = fem.functionspace(msh, ("Lagrange", 1))
    with pytest.raises(PeriodicMismatchError, match="do not match"):
        PeriodicConstraint(V, ft)
    with pytest.raises(PeriodicMismatchError, match="do not match"):
        PeriodicConstraint(taylor_hood_space(msh), ft)
    # a periodic mesh with a wrong period also raises
    msh2, ft2 = box_mesh((0.0, 0.0), (1.0, 1.0), (8, 8), comm=comm)
    with pytest.raises(PeriodicMismatchError):
        PeriodicConstraint(fem.functionspace(msh2, ("Lagrange", 1)), ft2, period=0.9)


def test_inconsistent_bcs_raise():
    msh, ft = box_mesh((0.0, 0.0), (1.0, 1.0), (4, 4), comm=MPI.COMM_SELF)
    V = fem.functionspace(msh, ("Lagrange", 1))
    left = fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[0], 0) & np.isclose(x[1], 0))
    right = fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[0], 1) & np.isclose(x[1], 0))
    bcs = [fem.dirichletbc(1.0, left, V), fem.dirichletbc(2.0, right, V)]
    with pytest.raises(ValueError, match="different Dirichlet values"):
        PeriodicConstraint(V, ft, bcs=bcs)
