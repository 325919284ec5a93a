"""Mixing measures (thesis eqs. 2.37-2.39) and the logistic cilium model (section 5.3).

Limits of thesis figs. 2.6-2.7: I = 1 segregated, I = 0 homogeneous; S = 0 when all particles
share one cell, S = log n_c (= S_max) when every cell holds the same number; kappa_S = 0 at
t = 0. For random distributions the finite-N expectations and tolerances are derived in
``fsi_cutfem.tracking.mixing`` (chi-square statistics) and quoted at each assert.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from fsi_cutfem.tracking import (bin_counts, entropy_rate, intensity_of_segregation,
                                 max_mixing_entropy, mixing_entropy, random_mixing_statistics)

BOX = ((0.0, 2.0), (0.0, 1.0))     # 30 x 15 cells of 1/15 x 1/15
BINS = (30, 15)
NC = 30 * 15


def lattice(nx, ny, box=BOX, per_cell=1):
    """per_cell^2 points at the centres of sub-cells of an nx x ny grid: equal counts per cell."""
    (x0, x1), (y0, y1) = box
    m = per_cell
    xs = x0 + (np.arange(nx * m) + 0.5) * (x1 - x0) / (nx * m)
    ys = y0 + (np.arange(ny * m) + 0.5) * (y1 - y0) / (ny * m)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()])


# --- intensity of segregation, eq. 2.37 -----------------------------------------------------

def test_intensity_field_limits_and_exact_value():
    c = np.zeros((40, 20))
    c[:13] = 1.0                                           # completely segregated, c_bar = 13/40
    assert abs(intensity_of_segregation(c) - 1.0) < 1e-14
    assert intensity_of_segregation(np.full((10, 10), 0.3)) == 0.0       # homogeneous
    # c = x on n midpoint cells of [0, 1]: mean (x_i - 1/2)^2 = (1 - h^2) / 12, c_bar = 1/2, so
    # I = (1 - h^2) / 3 exactly (round-off only)
    n = 50
    x = (np.arange(n) + 0.5) / n
    assert abs(intensity_of_segregation(x) - (1 - 1 / n ** 2) / 3) < 1e-14
    # weights and masks: the masked-out solid cells do not count (Omega_f only)
    w = np.ones(n)
    w[:10] = 0.5
    cbar = np.sum(w * x) / np.sum(w)
    ref = np.sum(w * (x - cbar) ** 2) / (np.sum(w) * cbar * (1 - cbar))
    assert abs(intensity_of_segregation(x, weights=w) - ref) < 1e-14
    mask = x > 0.5
    assert abs(intensity_of_segregation(np.where(mask, 1.0, 0.7), mask=mask | (x < 0.1))
               - intensity_of_segregation(np.r_[np.full(5, 0.7), np.ones(25)])) < 1e-14
    with pytest.raises(ValueError, match="only one species"):
        intensity_of_segregation(np.ones(5))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        intensity_of_segregation(np.array([0.2, 1.5]))


def test_intensity_particles_segregated_and_random():
    # segregated: species 1 in the right half; the interface x = 1 is a cell boundary
    pts = lattice(30, 15, per_cell=3)
    sp = (pts[:, 0] > 1.0).astype(int)
    assert abs(intensity_of_segregation(points=pts, species=sp, bins=BINS, box=BOX) - 1) < 1e-14
    # randomly mixed: N I is Pearson's chi-square of the 2 x k table with k - 1 degrees of
    # freedom: E[I] = (k-1)/N, sd = sqrt(2(k-1))/N (k = 450, N = 40000: 0.0112 +- 0.00075).
    rng = np.random.default_rng(7)
    N = 40000
    pts = np.column_stack([rng.uniform(0, 2, N), rng.uniform(0, 1, N)])
    sp = rng.integers(0, 2, N)
    I = intensity_of_segregation(points=pts, species=sp, bins=BINS, box=BOX)
    st = random_mixing_statistics(N, NC)
    assert abs(I - st["I_mean"]) < 5 * st["I_std"]         # 5 sigma: false alarm < 1e-6
    assert I < 0.02                                         # "I -> 0" up to the finite-N bias
    # the limit is approached as 1/N: 4x the particles -> ~1/4 of I
    N4 = 4 * N
    pts4 = np.column_stack([rng.uniform(0, 2, N4), rng.uniform(0, 1, N4)])
    I4 = intensity_of_segregation(points=pts4, species=rng.integers(0, 2, N4), bins=BINS, box=BOX)
    st4 = random_mixing_statistics(N4, NC)
    assert abs(I4 - st4["I_mean"]) < 5 * st4["I_std"]


# --- mixing entropy, eq. 2.38, and kappa_S, eq. 2.39 ---------------------------------------

def test_entropy_limits():
    one_cell = np.full((500, 2), [0.01, 0.01])
    assert mixing_entropy(one_cell, bins=BINS, box=BOX) == 0.0     # fig. 2.7(a) limit
    uni = lattice(30, 15, per_cell=4)                               # 16 particles in every cell
    S = mixing_entropy(uni, bins=BINS, box=BOX)
    assert abs(S - math.log(NC)) < 1e-12                            # fig. 2.7(b) limit
    assert abs(max_mixing_entropy(len(uni), NC) - math.log(NC)) < 1e-12
    # a block filling the right half evenly: log(225)
    half = uni[uni[:, 0] > 1.0]
    assert abs(mixing_entropy(half, bins=BINS, box=BOX) - math.log(NC / 2)) < 1e-12
    # species selection: the tracked block among background particles
    sp = (uni[:, 0] > 1.0).astype(int)
    assert mixing_entropy(uni, sp, BINS, BOX, which=1) == mixing_entropy(half, bins=BINS, box=BOX)
    with pytest.raises(ValueError, match="which"):
        mixing_entropy(uni, sp, BINS, BOX)
    assert max_mixing_entropy(7, NC) == pytest.approx(math.log(7), abs=1e-14)
    # uneven split 451 particles in 450 cells: one cell holds 2
    p1, p2 = 1 / 451, 2 / 451
    assert max_mixing_entropy(451, NC) == pytest.approx(-(449 * p1 * math.log(p1)
                                                          + p2 * math.log(p2)), abs=1e-14)


def test_entropy_uniform_random():
    """Uniform random particles: S = log n_c - chi^2 / (2 N) with chi^2 ~ chi^2_{n_c - 1}
    (second-order expansion of S at the uniform distribution), so E[S] = log n_c - (n_c - 1)/(2N)
    and sd = sqrt(2 (n_c - 1)) / (2 N); the cubic term is ~ n_c^2 / (6 N^2) = 2e-5 here."""
    rng = np.random.default_rng(11)
    N = 40000
    pts = np.column_stack([rng.uniform(0, 2, N), rng.uniform(0, 1, N)])
    S = mixing_entropy(pts, bins=BINS, box=BOX)
    st = random_mixing_statistics(N, NC)
    assert abs(S - st["S_mean"]) < 5 * st["S_std"] + NC ** 2 / (6 * N ** 2)
    assert S < math.log(NC) and math.log(NC) - S < 0.01


def test_kappa_S():
    rng = np.random.default_rng(3)
    N = 2500                                 # the block of thesis fig. 3.5
    block = np.column_stack([rng.uniform(1.2, 1.8, N), rng.uniform(0.2, 0.8, N)])
    uniform = np.column_stack([rng.uniform(0, 2, N), rng.uniform(0, 1, N)])
    t = np.linspace(0, 1, 6)
    S = []
    for f in t:                              # a growing fraction f of the block is spread out
        take = rng.random(N) < f
        S.append(mixing_entropy(np.where(take[:, None], uniform, block), bins=BINS, box=BOX))
    S_max = max_mixing_entropy(N, NC)
    k = entropy_rate(t, S, S_max=S_max)
    assert k[0] == 0.0                       # kappa_S = 0 at t = 0 by definition (S = S_0)
    assert np.all(np.diff(k) > 0) and 0.9 < k[-1] < 1.0     # random spreading: below 1 (finite N)
    assert entropy_rate([0, 1], [S[2], S[0]], S_max=S_max)[1] < 0      # demixing: negative
    assert entropy_rate([1, 0], [S_max, S[0]], S_max=S_max)[0] == 1.0  # S_0 = S at the earliest t
    with pytest.raises(ValueError, match="S_max"):
        entropy_rate([0, 1], [1.0, 2.0], S_max=0.5)


def test_bin_counts_edges():
    pts = np.array([[0.0, 0.0], [2.0, 1.0], [1.0, 0.5], [3.0, 0.5]])  # corners, centre, outside
    H = bin_counts(pts, BINS, BOX)
    assert H.shape == BINS and H.sum() == 3 and H[0, 0] == 1 and H[-1, -1] == 1
    with pytest.raises(ValueError, match="box"):
        bin_counts(pts, BINS, None)


# --- logistic cilium model, section 5.3 ------------------------------------------------------

@pytest.fixture(scope="module")
def lc():
    path = Path(__file__).resolve().parents[1] / "demos" / "logistic_cilium.py"
    spec = importlib.util.spec_from_file_location("logistic_cilium_demo", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_euler_step_is_the_map(lc):
    """Eq. 5.4 rearranged is eq. 5.5 with R = k0 dt / d, F = f0 dt / d (not k0 / (d dt))."""
    d, k0, f0, omega, dt = 2.0, 5.0, 0.3, 0.7, 0.9
    x = np.linspace(-0.5, 1.5, 11)
    for i in range(3):
        t = i * dt
        step = lc.euler_step(x, t, dt, d, k0, f0, omega)
        mapped = lc.euler_map(x, k0 * dt / d, f0 * dt / d, omega * dt, i)
        assert np.allclose(step, mapped, rtol=0, atol=1e-14)       # round-off


def test_fixed_point_and_period_doubling(lc):
    for R in (0.5, 1.0, 1.9):
        assert lc.euler_map(1.0, R) == 1.0 and lc.euler_map(0.0, R) == 0.0
        orbit, m = lc.periodic_orbit(R, 1)
        assert abs(orbit[0] - 1.0) < 1e-12 and abs(m - (1 - R)) < 1e-12
    # 2-cycle x = (R + 2 +- sqrt(R^2 - 4)) / (2 R), multiplier 5 - R^2 (conjugacy r = 1 + R)
    R = 2.2
    orbit, m = lc.periodic_orbit(R, 2)
    exact = sorted([(R + 2 + s * math.sqrt(R * R - 4)) / (2 * R) for s in (-1, 1)])
    assert np.allclose(sorted(orbit), exact, atol=1e-12) and abs(m - (5 - R * R)) < 1e-10
    # measured doublings (brentq on multiplier + 1, xtol 1e-14) at the analytic R = 2, sqrt 6
    R1, R2 = lc.period_doubling_parameters(2)
    assert abs(R1 - 2.0) < 1e-6 and abs(R2 - math.sqrt(6)) < 1e-6


def test_lyapunov_limits(lc):
    lam, tail, div = lc.lyapunov_scan(np.array([1.0, 1.5, 2.2, 3.0, 3.05]), 500, 50000, 4)
    # periodic attractors: lambda = log |multiplier| (fixed point 1 - R, 2-cycle 5 - R^2)
    assert lam[0] < -100                       # superstable R = 1: f'(1) = 0 (log floored)
    assert abs(lam[1] - math.log(0.5)) < 1e-3 and abs(lam[2] - 0.5 * math.log(abs(5 - 2.2 ** 2))) < 1e-3
    # R = 3 (r = 4): lambda = ln 2; time average of log|f'| with sd 0.91 / sqrt(n) = 0.004
    assert abs(lam[3] - math.log(2)) < 0.02
    # R > 3: divergence is flagged (no silent NaN)
    assert div[4] and np.isnan(lam[4]) and not np.any(div[:4])
