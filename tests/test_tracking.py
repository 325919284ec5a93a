"""Particle tracking and material lines (thesis sections 2.5, 3.4, 5.2) on analytic flows.

Every flow here has an exact solution, so each check compares with it; each tolerance is
justified next to its assert.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI
from scipy.special import ellipe

from fsi_cutfem.tracking import (MaterialLine, ParticleSet, advect, circle, fit_exponential_rate,
                                 thesis_blob)

PI = np.pi


def rotation(omega, xc, yc):
    def u(x, t):
        return omega * np.column_stack([-(x[:, 1] - yc), x[:, 0] - xc])
    return u


def extension(a):
    def u(x, t):
        return np.column_stack([a * x[:, 0], -a * x[:, 1]])
    return u


def shear(g):
    def u(x, t):
        return np.column_stack([g * x[:, 1], np.zeros(len(x))])
    return u


def cellular(x, t):
    """psi = sin(pi x) sin(pi y), u = (psi_y, -psi_x): divergence-free, tangent to the walls."""
    return np.column_stack([PI * np.sin(PI * x[:, 0]) * np.cos(PI * x[:, 1]),
                            -PI * np.cos(PI * x[:, 0]) * np.sin(PI * x[:, 1])])


def psi(x):
    return np.sin(PI * x[:, 0]) * np.sin(PI * x[:, 1])


# --- integrators ------------------------------------------------------------------------------

def test_stage_times_time_dependent_velocity():
    """u = (cos t, 2 t): x(t) = (sin t, t^2); RK4 integrates the quadratic exactly and needs the
    velocity at the stage times (a velocity frozen at t0 would give x = (h, 0))."""
    u = lambda x, t: np.column_stack([np.full(len(x), math.cos(t)), np.full(len(x), 2 * t)])
    x0 = np.zeros((3, 2))
    x = advect(x0, u, 0.0, 1.0, method="rk4", n_sub=1)
    assert np.allclose(x[:, 1], 1.0, rtol=0, atol=1e-14)          # exact for a polynomial of degree 2
    # one RK4 step of sin: Simpson's rule, error h^5 / 2880 max |cos^(4)| <= 3.5e-4
    assert np.allclose(x[:, 0], math.sin(1.0), rtol=0, atol=3.5e-4)
    y, info = advect(x0, u, 0.0, 1.0, method="dopri5", rtol=1e-12, return_info=True)
    # dopri5 at rtol 1e-12 (atol = rtol * 1): global error a few 1e-12 over a handful of steps
    assert np.allclose(y, [[math.sin(1.0), 1.0]] * 3, rtol=0, atol=1e-10)
    assert info["n_steps"] >= 2 and info["n_evals"] == 6 * (info["n_steps"] + info["n_rejected"]) + 2
    # backwards integration returns to the start
    z = advect(y, u, 1.0, 0.0, method="dopri5", rtol=1e-12)
    assert np.allclose(z, 0.0, atol=1e-10)


def test_advect_validation():
    u = lambda x, t: np.zeros_like(x)
    with pytest.raises(ValueError, match="method"):
        advect(np.zeros((2, 2)), u, 0, 1, method="euler")
    with pytest.raises(ValueError, match="n_sub"):
        advect(np.zeros((2, 2)), u, 0, 1, n_sub=0)
    with pytest.raises(ValueError, match="shape"):
        advect(np.zeros((2, 2)), lambda x, t: np.zeros(2), 0, 1)
    assert advect(np.zeros((0, 2)), u, 0, 1).shape == (0, 2)


# --- material lines -------------------------------------------------------------------------

@pytest.mark.parametrize("method,kw", [("dopri5", {"rtol": 1e-10}), ("rk4", {"n_sub": 5})])
def test_solid_body_rotation_circle(method, kw):
    """A circle of radius 0.2 off the rotation centre, 10 turns of u = omega (-(y-yc), x-xc)."""
    omega, xc, yc = 2 * PI, 0.5, 0.5                    # period 1
    ml = MaterialLine(circle((0.7, 0.5), 0.2, 64), max_segment=0.05)
    steps_per_turn = 40
    for i in range(10 * steps_per_turn):
        ml.advance(rotation(omega, xc, yc), i / steps_per_turn, (i + 1) / steps_per_turn,
                   method=method, **kw)
    assert ml.n_points == 64                            # rigid motion: nothing to insert
    centre = ml.points.mean(axis=0)                     # equally spaced points: the mean is the centre
    radial = np.abs(np.hypot(*(ml.points - centre).T) - 0.2)
    # dopri5: local error <= rtol * 0.7 per step, ~10^3 steps -> <= 1e-7 absolute; RK4 with
    # omega h = 2 pi / 200: amplitude error per step (omega h)^6 / 144, 2000 steps -> 1.3e-8
    # relative. Both well inside 1e-6 relative for the shape and the length.
    assert radial.max() < 1e-6 * 0.2
    assert abs(ml.length() / ml.l0 - 1) < 1e-6
    # after whole turns the blob is back where it started (phase error: RK4 2000 (omega h)^5/120
    # = 5e-7 rad at radius 0.2 -> 1e-7)
    assert np.allclose(centre, [0.7, 0.5], atol=1e-6)


def test_extensional_flow_straight_segment():
    """u = (a x, -a y): x = x0 e^{at}, y = y0 e^{-at}, a segment at angle phi stretches by
    sqrt(cos^2 phi e^{2at} + sin^2 phi e^{-2at}) (exactly e^{at} when horizontal)."""
    a, T = 1.0, 2.0
    for phi in (0.0, PI / 3):
        p0 = np.array([0.1, 0.3])
        pts = p0 + np.outer(np.linspace(0, 1, 5), 0.1 * np.array([math.cos(phi), math.sin(phi)]))
        ml = MaterialLine(pts, closed=False)
        ts = np.linspace(0, T, 21)
        lam = [1.0]
        for t0, t1 in zip(ts[:-1], ts[1:]):
            ml.advance(extension(a), t0, t1, method="rk4", n_sub=10)
            lam.append(ml.stretch())
        exact = np.sqrt(math.cos(phi) ** 2 * np.exp(2 * a * ts) + math.sin(phi) ** 2
                        * np.exp(-2 * a * ts))
        # RK4 on x' = a x: relative error per step (a h)^5 / 120 = 8e-13 at h = 0.01, 200 steps
        # -> 2e-10; 1e-4 (the brief's bound) has ample margin
        assert np.allclose(lam, exact, rtol=1e-4, atol=0)
        if phi == 0.0:
            fit = fit_exponential_rate(ts, lam)
            # exact exponential e^{at}: log-linear fit recovers a to the integration error
            assert abs(fit.rate - a) < 1e-6 and fit.r2 > 0.999999 and fit.exponential


def test_extensional_flow_circle_becomes_ellipse_and_insertion():
    """A circle becomes the exact ellipse (semi-axes r e^{aT}, r e^{-aT}); with adaptive
    insertion every segment stays below max_segment and the length converges to the ellipse
    perimeter 4 A E(1 - B^2/A^2) at second order in the resolution."""
    a, T, r0, c = 1.0, 1.5, 0.2, np.array([0.3, 0.4])
    A, B = r0 * math.exp(a * T), r0 * math.exp(-a * T)
    perimeter = 4 * A * ellipe(1 - B ** 2 / A ** 2)
    errors, residuals = [], []
    for level in range(3):
        h, ang, n0 = 0.02 / 2 ** level, 0.1 / 2 ** level, 128 * 2 ** level
        ml = MaterialLine(circle(c, r0, n0), max_segment=h, max_angle=ang, l0=2 * PI * r0)
        n = 30
        for i in range(n):
            rep = ml.advance(extension(a), i * T / n, (i + 1) * T / n, method="rk4", n_sub=4)
            assert rep["resolved"] and not rep["capped"]
            # the refinement loop runs until no segment is longer than max_segment
            assert ml.segment_lengths().max() <= h
        assert ml.total_inserted > 0
        x = ml.points
        res = (((x[:, 0] - c[0] * math.exp(a * T)) / A) ** 2
               + ((x[:, 1] - c[1] * math.exp(-a * T)) / B) ** 2 - 1)
        errors.append(abs(ml.length() / perimeter - 1))
        residuals.append(np.max(np.abs(res)))
    # the inserted points carry the Catmull-Rom interpolation error of the previous polyline
    # (the original points lie on the ellipse to 1e-10): observed 1.2e-4, 2.9e-5, 7e-6; the
    # residual is normalised by the semi-axes, so it is ~2 x the relative radial error
    assert residuals[0] < 5e-4 and residuals[2] < residuals[0] / 8
    # polygon length error ~ sum h theta^2 / 24: halving h and max_angle divides it by ~4
    # (observed 6.1e-6, 1.4e-6, 3.4e-7); require a ratio > 3 and the finest below 1e-6
    assert errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3 and errors[2] < 1e-6


def test_linear_shear_segment_length():
    """u = (g y, 0): a segment of length L at angle phi becomes (L cos phi + g t L sin phi,
    L sin phi), so l / l0 = sqrt(1 + g t sin 2 phi + (g t sin phi)^2); vertical: sqrt(1+(gt)^2)."""
    g = 3.0
    for phi in (PI / 2, PI / 4, 2.0):
        pts = np.array([0.2, 0.1]) + np.outer(np.linspace(0, 1, 4),
                                               0.5 * np.array([math.cos(phi), math.sin(phi)]))
        ml = MaterialLine(pts, closed=False)
        for i in range(10):
            t0, t1 = 0.1 * i, 0.1 * (i + 1)
            ml.advance(shear(g), t0, t1)
            gt = g * t1
            exact = math.sqrt(1 + gt * math.sin(2 * phi) + (gt * math.sin(phi)) ** 2)
            # x(t) is linear in t, which RK4 integrates exactly: round-off only
            assert abs(ml.stretch() - exact) < 1e-12 * exact


def test_point_cap_is_reported():
    a = 1.0
    ml = MaterialLine(circle((0.3, 0.4), 0.2, 32), max_segment=0.005, max_points=100)
    rep = ml.advance(extension(a), 0.0, 1.0, n_sub=10)
    assert rep["capped"] and not rep["resolved"] and ml.n_points == 100 and ml.capped


def test_thesis_blob_and_exponential_fit():
    L, H = 0.5, 1.0
    x = thesis_blob(L, H, n=400)
    c = x.mean(axis=0)
    assert np.allclose(c, [0.75 * H, 0.6 * H], atol=1e-14)
    assert np.allclose(np.hypot(*(x - c).T), 0.2 * L, rtol=1e-14)
    # the exact circumference of the thesis blob is 2 pi 0.2 L = 0.4 pi L (the thesis writes
    # l_0 = 0.8 pi L, which would make l / l_0 start at 0.5); polygon of n sides:
    # l / l_exact = sin(pi/n) / (pi/n), to round-off
    ml = MaterialLine(x, l0=0.4 * math.pi * L)
    assert abs(ml.stretch() - math.sin(PI / 400) / (PI / 400)) < 1e-12
    assert MaterialLine(x).stretch() == 1.0             # default l_0: the initial polygon
    t = np.linspace(0, 2, 30)
    lin = fit_exponential_rate(t, 1 + 0.05 * t)         # slow linear growth: log-linear looks fine ...
    assert lin.r2_linear > lin.r2                       # ... but the linear model fits better
    flat = fit_exponential_rate(t, np.ones_like(t))
    assert flat.rate == 0 and not flat.exponential
    w = fit_exponential_rate(t, np.where(t < 1, 1.0, np.exp(2 * (t - 1))), window=(1.0, 2.0))
    assert abs(w.rate - 2) < 1e-12 and w.exponential


# --- particles ----------------------------------------------------------------------------

@pytest.mark.parametrize("method,kw", [("rk4", {"n_sub": 2}), ("dopri5", {"rtol": 1e-7})])
def test_cellular_flow_particles_stay_in_cavity(method, kw):
    """psi = sin(pi x) sin(pi y) is tangent at the walls; particles never leave the unit square.
    ~31 revolutions of the central orbits (period 2 pi / pi^2 = 0.64) for rk4."""
    rng = np.random.default_rng(1)
    p0 = rng.uniform(0, 1, (1000, 2))
    ps = ParticleSet(p0, ((0, 1), (0, 1)))
    T, dt = (20.0, 0.05) if method == "rk4" else (5.0, 0.1)
    for i in range(int(round(T / dt))):
        rep = ps.advance(cellular, i * dt, (i + 1) * dt, method=method, **kw)
        assert rep["left_box"] == 0
    assert ps.violations == {"left_box": 0, "in_solid": 0}
    assert sum(ps.remedies.values()) == 0
    # psi is conserved along trajectories; RK4 (pi^2 h = 0.25 per substep) drifts by ~1e-2
    # near the corners over 400 steps (observed 8e-3), dopri5 at rtol 1e-7 by ~1e-6
    drift = np.max(np.abs(psi(ps.points) - psi(p0)))
    assert drift < (2e-2 if method == "rk4" else 1e-5)


def test_outward_flow_is_clipped_and_counted():
    rng = np.random.default_rng(3)
    p0 = rng.uniform(0, 1, (400, 2))
    ps = ParticleSet(p0, ((0, 1), (0, 1)))
    u = lambda x, t: np.tile([1.0, 0.5], (len(x), 1))
    rep = ps.advance(u, 0.0, 0.3)
    expected = int(np.count_nonzero((p0[:, 0] + 0.3 > 1) | (p0[:, 1] + 0.15 > 1)))
    assert expected > 0 and rep["left_box"] == rep["clipped"] == expected
    assert ps.violations["left_box"] == expected and ps.remedies["clipped"] == expected
    # clipping is the projection onto the box: min(x + u t, 1) exactly
    assert np.allclose(ps.points, np.minimum(p0 + [0.3, 0.15], 1.0), rtol=0, atol=1e-15)
    rep2 = ps.advance(u, 0.3, 0.6)
    assert ps.violations["left_box"] == expected + rep2["left_box"]


def disk(c, R):
    return lambda x, t: np.hypot(x[:, 0] - c[0], x[:, 1] - c[1]) < R


def test_inside_solid_pushed_out():
    """Radial inflow u = -k (x - c) drives particles into a disk of radius 0.2: the exact
    trajectory enters it, so re-integration cannot help and every violator is pushed out along
    the ray to its previous position, i.e. onto the disk boundary."""
    c, R, k, dt = np.array([0.5, 0.5]), 0.2, 1.0, 0.5
    rng = np.random.default_rng(4)
    n = 500
    th = rng.uniform(0, 2 * PI, n)
    r = rng.uniform(0.25, 0.45, n)
    r = r[np.abs(r * math.exp(-k * dt) - R) > 1e-3]      # none within RK4 error of the threshold
    th = th[: r.size]
    p0 = c + np.column_stack([r * np.cos(th), r * np.sin(th)])
    ps = ParticleSet(p0, ((0, 1), (0, 1)), inside_solid=disk(c, R))
    rep = ps.advance(lambda x, t: -k * (x - c), 0.0, dt, n_sub=4)
    entering = int(np.count_nonzero(r * math.exp(-k * dt) < R))
    assert 0 < entering < r.size
    assert rep["in_solid"] == entering == rep["pushed_out"] and rep["reintegrated"] == 0
    assert rep["unresolved"] == 0
    assert not np.any(disk(c, R)(ps.points, dt))        # the remedy leaves no point inside
    rr = np.hypot(*(ps.points - c).T)
    pushed = r * math.exp(-k * dt) < R
    # pushed to within push_tol (1e-10 x diagonal) outside the boundary, radially (the ray to
    # the previous position is radial in this flow)
    assert np.all(rr[pushed] >= R) and np.all(rr[pushed] - R < 1e-9)
    ang = np.arctan2(*(ps.points - c)[pushed][:, ::-1].T)
    assert np.allclose(np.cos(ang - th[pushed]), 1.0, atol=1e-12)


def test_inside_solid_reintegrated():
    """Rotation about the disk centre with omega dt = 2.5: one RK4 step contracts the radius by
    |R(2.5 i)| = 0.508 (0.25 -> 0.127, inside), two substeps by 0.9575 (-> 0.2393, outside):
    the first halving repairs every particle."""
    c, R = np.array([0.5, 0.5]), 0.2
    th = np.linspace(0, 2 * PI, 50, endpoint=False)
    p0 = c + 0.25 * np.column_stack([np.cos(th), np.sin(th)])
    ps = ParticleSet(p0, ((0, 1), (0, 1)), inside_solid=disk(c, R))
    rep = ps.advance(rotation(2.5, *c), 0.0, 1.0)
    assert rep["in_solid"] == 50 and rep["reintegrated"] == 50 and rep["pushed_out"] == 0
    z = 1.25j                                            # omega h for one of the two substeps
    gain = abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24) ** 2
    assert np.allclose(np.hypot(*(ps.points - c).T), 0.25 * gain, rtol=1e-12)


def test_particle_set_validation():
    with pytest.raises(ValueError, match="outside the box"):
        ParticleSet(np.array([[2.0, 0.5]]), ((0, 1), (0, 1)))
    with pytest.raises(ValueError, match="x0 < x1"):
        ParticleSet(np.array([[0.5, 0.5]]), ((1, 0), (0, 1)))
    with pytest.raises(ValueError, match="species"):
        ParticleSet(np.array([[0.5, 0.5]]), ((0, 1), (0, 1)), species=[0, 1])


@pytest.mark.mpi
def test_particles_replicated_parallel_equals_serial(comm):
    """Replicated particles with dopri5 (global error control) and a solid: the COMM_WORLD run
    equals the COMM_SELF run, and all ranks hold identical arrays."""
    rng = np.random.default_rng(5)
    p0 = rng.uniform(0.05, 0.95, (300, 2))
    c, R = np.array([0.5, 0.5]), 0.1
    p0 = p0[np.hypot(*(p0 - c).T) > R]
    inflow = lambda x, t: cellular(x, t) - 0.5 * (x - c)
    runs = []
    for cm in (MPI.COMM_SELF, comm):
        # 4 halvings keep the futile re-integrations of the inflowing particles cheap
        ps = ParticleSet(p0, ((0, 1), (0, 1)), inside_solid=disk(c, R), comm=cm, max_halvings=4)
        for i in range(10):
            ps.advance(inflow, 0.1 * i, 0.1 * (i + 1), method="dopri5", rtol=1e-8)
        assert ps.is_identical_across_ranks()
        runs.append(ps)
    assert np.array_equal(runs[0].points, runs[1].points)
    assert runs[0].violations == runs[1].violations and runs[0].remedies == runs[1].remedies
    assert runs[0].violations["in_solid"] > 0
    assert not np.any(disk(c, R)(runs[1].points, 1.0))
    allpts = comm.allgather(runs[1].points)
    assert all(np.array_equal(allpts[0], q) for q in allpts)


@pytest.mark.mpi
def test_material_line_replicated_parallel_equals_serial(comm):
    lines = []
    for cm in (MPI.COMM_SELF, comm):
        ml = MaterialLine(circle((0.3, 0.4), 0.2, 64), max_segment=0.02, max_angle=0.1)
        for i in range(10):
            ml.advance(extension(1.0), 0.1 * i, 0.1 * (i + 1), method="dopri5", rtol=1e-9, comm=cm)
        lines.append(ml)
    assert lines[0].n_points == lines[1].n_points > 64
    assert np.array_equal(lines[0].points, lines[1].points)
    allpts = comm.allgather(lines[1].points)
    assert all(np.array_equal(allpts[0], q) for q in allpts)


@pytest.mark.mpi
def test_velocity_sampler_exact_on_p2_fields(comm):
    """VelocitySampler (tracers in the computed flow): P2 fields are reproduced exactly at
    replicated points, time weights combine two states, each point is counted once on 2
    ranks, and a periodic channel evaluates a point at its image."""
    import dolfinx.fem as fem
    import dolfinx.mesh

    from fsi_cutfem.fluid.sampling import VelocitySampler
    from fsi_cutfem.fluid.stokes import taylor_hood_space

    msh = dolfinx.mesh.create_rectangle(comm, [[0.0, 0.0], [1.5, 1.0]], [12, 8])
    W = taylor_hood_space(msh)
    f1 = lambda x: np.stack([x[0] ** 2 + x[1], x[0] * x[1]])  # noqa: E731  quadratic: in P2
    f2 = lambda x: np.stack([1 - x[1] ** 2, x[0] - 2 * x[0] * x[1]])  # noqa: E731
    states = []
    for f in (f1, f2):
        w = fem.Function(W)
        w.sub(0).interpolate(f)
        w.x.scatter_forward()
        states.append(w.x.array.copy())
    rng = np.random.default_rng(3)  # same points on every rank
    pts = rng.random((300, 2)) * [1.5, 1.0]
    pts[:3] = [[0.0, 0.0], [1.5, 1.0], [0.75, 0.5]]  # corners and a vertex: shared by ranks
    s = VelocitySampler(W)
    v = s(states, (0.3, 0.7), pts)
    exact = 0.3 * f1(pts.T).T + 0.7 * f2(pts.T).T
    # exact up to round-off (values and gradients are O(1)); the corner points are pulled
    # into the mesh by 1e-12 of its size, which moves their values by ~3e-12
    assert np.max(np.abs(v[3:] - exact[3:])) < 1e-12
    assert np.max(np.abs(v[:3] - exact[:3])) < 1e-11
    # a point a little outside is evaluated at the nearest point of the box
    out = s(states, (1.0, 0.0), np.array([[1.5 + 1e-9, 0.5]]))
    assert np.allclose(out, f1(np.array([[1.5], [0.5]])).T, atol=1e-8)
    sp = VelocitySampler(W, periodic_x=True)
    shifted = sp(states, (0.3, 0.7), pts[3:] + [1.5, 0.0])
    assert np.max(np.abs(shifted - exact[3:])) < 1e-12
    with pytest.raises(ValueError, match="no cell"):
        VelocitySampler(W)(states, (1.0, 0.0), np.array([[np.nan, 0.5]]))


@pytest.mark.mpi
def test_scene_tracking_periodic_channel(comm, tmp_path_shared):
    """In a periodic channel tracked points cross the periodic side instead of being
    clipped: a uniform flow u = (1, 0) over t = 0.3 moves every point by exactly 0.3
    (RK4 is exact for a constant velocity), also through x = 1; the entropy bins the
    images of the points, so it is unchanged by the shift of a whole number of bins."""
    import dolfinx.fem as fem
    import dolfinx.mesh
    from pathlib import Path

    from fsi_cutfem.fluid.stokes import taylor_hood_space
    from fsi_cutfem.scenes.tracking import SceneTracking

    msh = dolfinx.mesh.create_rectangle(comm, [[0.0, 0.0], [1.0, 1.0]], [8, 8])
    W = taylor_hood_space(msh)
    w = fem.Function(W)
    w.sub(0).interpolate(lambda x: np.stack([np.ones_like(x[0]), np.zeros_like(x[0])]))
    w.x.scatter_forward()
    cfg = {"blob": [0.85, 0.5, 0.1], "points": 32, "max_angle": 0.3, "max_points": 1000,
           "method": "rk4", "substeps": 2, "particles": [0.6, 0.9, 0.2, 0.4],
           "particles_n": [6, 4], "bins": [10, 5]}
    tr = SceneTracking(cfg, W, comm, Path(tmp_path_shared), True, ((0.0, 1.0), (0.0, 1.0)))
    line0, p0 = tr.line.points.copy(), tr.particles.points.copy()
    S0 = tr.values()["entropy_S"]

    class NoSolid:
        def contains(self, x):
            return np.zeros(len(x), bool)

    tr.advance(w.x.array, w.x.array, 0.0, 0.3, NoSolid())
    assert np.max(np.abs(tr.particles.points - (p0 + [0.3, 0.0]))) < 1e-12
    assert tr.particles.violations == {"left_box": 0, "in_solid": 0}
    assert np.max(np.abs(tr.line.points - (line0 + [0.3, 0.0]))) < 1e-12
    assert tr.line.stretch() == pytest.approx(1.0, abs=1e-12)
    assert np.max(tr.particles.points[:, 0]) > 1.0  # they did cross the side
    assert tr.values()["entropy_S"] == pytest.approx(S0, abs=1e-12)  # 0.3 = 3 bins of 0.1
