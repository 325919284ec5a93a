"""Per-cycle metrics on non-uniformly sampled series (fsi_cutfem.metrics.cycles).

Interpolation error bound used below: the piecewise-linear interpolant L y of a smooth y
on steps h_i <= h satisfies |y - L y| <= h^2 max|y''| / 8, so over a cycle of length T
    |int (L y - y) dt| <= T h^2 max|y''| / 8,
and, since ||L y| - |y|| <= |L y - y|, the same bound holds for int |L y| dt (the metrics
integrate L y and |L y| exactly).
"""

import json
import math

import numpy as np
import pytest

from fsi_cutfem.metrics import (
    cycle_boundaries,
    cycle_summary,
    displaced_flow_per_cycle,
    efficiency,
    enclosed_area,
    flow_per_cycle,
    integrate,
    mean_flow_rate,
    periodicity,
    resample_cycle,
    shoelace_area,
    swept_area,
)

RNG = np.random.default_rng(20240607)


def _times(t_end, n, rng=RNG):
    """n + 1 strictly increasing, non-uniform times from 0 to t_end (steps vary 1:3)."""
    h = rng.uniform(0.5, 1.5, n)
    return np.concatenate([[0.0], np.cumsum(h)]) * (t_end / h.sum())


def test_cycle_boundaries_roundoff():
    T = 0.1
    assert np.allclose(cycle_boundaries(0.30000000000000004, T), [0, 0.1, 0.2, 0.3])
    assert cycle_boundaries(3 * T * (1 - 1e-12), T).size == 4  # within 1e-9 T: complete
    assert cycle_boundaries(3 * T * (1 - 1e-6), T).size == 3  # 3e-7 T short: incomplete
    assert np.allclose(cycle_boundaries(2.5, 1.0, t0=0.5), [0.5, 1.5, 2.5])
    assert np.array_equal(cycle_boundaries(0.05, T), [0.0])
    assert np.array_equal(cycle_boundaries(-1.0, T), [0.0])


def test_integrate_exact_piecewise_linear():
    t = _times(2.0, 37)
    y = RNG.normal(size=t.size)  # arbitrary piecewise-linear signal with kinks at t_i
    a = RNG.uniform(0.0, 2.0, 50)
    b = RNG.uniform(0.0, 2.0, 50)
    got = integrate(t, y, a, b)
    # reference: insert a and b as nodes (values by linear interpolation), then the
    # trapezoidal rule on the refined nodes is exact for the piecewise-linear signal
    for ak, bk, gk in zip(a, b, got):
        lo, hi = min(ak, bk), max(ak, bk)
        tt = np.unique(np.concatenate([t[(t > lo) & (t < hi)], [lo, hi]]))
        ref = np.trapezoid(np.interp(tt, t, y), tt) * (1 if bk >= ak else -1)
        assert gk == pytest.approx(ref, abs=1e-13)  # round-off only (|y| ~ 1, span 2)
    # linear data: exact integral c0 (b - a) + c1 (b^2 - a^2) / 2, several columns at once
    Y = np.stack([3.0 - 2.0 * t, 0.5 * t], axis=1)
    out = integrate(t, Y, 0.13, 1.91)
    assert out.shape == (2,)
    assert out[0] == pytest.approx(3 * 1.78 - (1.91**2 - 0.13**2), rel=1e-13)
    assert out[1] == pytest.approx(0.25 * (1.91**2 - 0.13**2), rel=1e-13)
    assert integrate(t, y, 0.7, 0.7) == 0.0
    with pytest.raises(ValueError, match="outside"):
        integrate(t, y, 0.0, 2.1)
    with pytest.raises(ValueError, match="increasing"):
        integrate([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], 0.0, 1.0)


def test_flow_per_cycle_and_displaced():
    T, a, b = 0.37, 0.3, 1.7
    t = _times(3 * T + 0.2 * T, 2000)  # 3 complete cycles plus part of a 4th
    Q = a + b * np.sin(2 * np.pi * t / T)
    h = np.max(np.diff(t))
    bound = T * h**2 * b * (2 * np.pi / T) ** 2 / 8  # module docstring, y'' <= b (2pi/T)^2
    assert bound < 1e-3 * a * T  # the test is not vacuous
    q = flow_per_cycle(t, Q, T)
    assert q.shape == (3,)
    assert np.all(np.abs(q - a * T) <= bound)
    assert np.allclose(mean_flow_rate(q, T), q / T)  # q * omega, omega = 1/T
    # displaced flow of sin: int_cycle |sin| dt = 2T/pi
    d = displaced_flow_per_cycle(t, np.sin(2 * np.pi * t / T), T)
    assert np.all(np.abs(d - 2 * T / np.pi) <= bound / b)
    # a + b sin with |a| < b: negative on (pi + al, 2pi - al), al = arcsin(a/b), hence
    # int_0^{2pi} |a + b sin| = 4 a al + 4 b cos(al); efficiency = 2 pi a / that
    al = math.asin(a / b)
    d_ex = (4 * a * al + 4 * b * math.cos(al)) * T / (2 * np.pi)
    dQ = displaced_flow_per_cycle(t, Q, T)
    assert np.all(np.abs(dQ - d_ex) <= bound)
    eff = efficiency(t, Q, T)
    # |q/d - q_ex/d_ex| <= (|q - q_ex| + q_ex |d - d_ex| / d_ex) / d, with d > d_ex - bound
    tol_eff = (bound + a * T * bound / d_ex) / (d_ex - bound)
    assert np.all(np.abs(eff - a * T / d_ex) <= tol_eff)
    # the sign of the net flow does not matter; nothing flowing gives NaN
    assert np.allclose(efficiency(t, -Q, T), eff, rtol=1e-14)
    assert np.all(np.isnan(efficiency(t, 0 * Q, T)))


def test_displaced_exact_for_piecewise_linear_with_crossings():
    # Q = t - 0.25 on [0, 1] (one zero crossing between samples): int |Q| = (0.25^2+0.75^2)/2
    t = np.array([0.0, 0.1, 0.4, 1.0])
    d = displaced_flow_per_cycle(t, t - 0.25, 1.0)
    assert d[0] == pytest.approx(0.3125, rel=1e-14)


def test_efficiency_of_a_two_stroke_flow_exact():
    # thesis section 7.1: efficiency = |net flow| / fluid moved both ways, per cycle. A
    # two-stroke-like flow rate, piecewise linear, period 3 (forward stroke on (0, 1], return
    # on (1, 3]): up to Q = 2 in 0.1, hold, then straight down to -1.1 over [0.9, 1.1] (a zero
    # crossing between samples, at 0.9 + 0.2 * 2 / 3.1), hold, back to 0 at the period end
    base_t = np.array([0.0, 0.1, 0.9, 1.1, 2.9])
    base_Q = np.array([0.0, 2.0, 2.0, -1.1, -1.1])
    t = np.concatenate([base_t + 3.0 * k for k in range(4)] + [[12.0]])
    Q = np.concatenate([base_Q] * 4 + [[0.0]])
    # by hand: net = 0.1 + 1.6 + 0.2 (2 - 1.1) / 2 - 1.98 - 0.055 = -0.245; moved both ways
    # = 0.1 + 1.6 + (2^2 + 1.1^2) 0.2 / (2 * 3.1) + 1.98 + 0.055
    q_ex = -0.245
    d_ex = 3.735 + (4.0 + 1.21) * 0.2 / 6.2
    assert np.allclose(flow_per_cycle(t, Q, 3.0), q_ex, rtol=1e-13)
    assert np.allclose(displaced_flow_per_cycle(t, Q, 3.0), d_ex, rtol=1e-13)
    assert np.allclose(efficiency(t, Q, 3.0), -q_ex / d_ex, rtol=1e-13)   # 0.06277
    # the run summary reports the same per-cycle values under "efficiency"
    s = cycle_summary(t, Q, None, 3.0, scale=1.0, tol=1e-3)
    assert s["cycles"] == 4
    assert np.allclose(s["efficiency"], -q_ex / d_ex, rtol=1e-13)
    assert np.allclose(s["q_per_cycle"], q_ex, rtol=1e-13)
    # and read as steps (Q_n on (t_{n-1}, t_n]): 2 x 0.1 + 2 x 0.8 - 1.1 x 0.2 - 1.1 x 1.8
    # + 0 x 0.1 = -0.4 net, 1.8 + 2.2 = 4.0 moved
    assert np.allclose(s["q_per_cycle_steps"], -0.4, rtol=1e-13)
    assert np.allclose(s["displaced_per_cycle_steps"], 4.0, rtol=1e-13)
    assert np.allclose(s["efficiency_steps"], 0.1, rtol=1e-13)
    # a constant flow moves every bit of fluid forward: efficiency 1; a symmetric back-and-
    # forth flow has none: 0 (to round-off)
    tt = np.linspace(0.0, 6.0, 61)
    assert np.allclose(efficiency(tt, np.full(tt.size, -0.3), 3.0), 1.0, rtol=1e-14)
    sq = np.where((tt % 3.0) < 1.5, 1.0, -1.0)
    sq[np.isclose(tt % 3.0, 1.5) | np.isclose(tt % 3.0, 0.0)] = 0.0   # switch samples
    assert np.all(efficiency(tt, sq, 3.0) < 1e-14)


def test_steps_rule_exact():
    # Q read as the steps' flow rates: Q_n on (t_{n-1}, t_n]; cycles of 1.5 that end between
    # samples split the step across them
    t = np.array([0.0, 0.5, 1.2, 2.0, 3.0])
    Q = np.array([9.0, 1.0, -2.0, 3.0, 4.0])             # Q[0] (t = 0) is no step's
    q = flow_per_cycle(t, Q, 1.5, rule="steps")
    assert np.allclose(q, [1 * 0.5 - 2 * 0.7 + 3 * 0.3, 3 * 0.5 + 4 * 1.0], rtol=0, atol=1e-15)
    d = displaced_flow_per_cycle(t, Q, 1.5, rule="steps")
    assert np.allclose(d, [0.5 + 1.4 + 0.9, 5.5], rtol=0, atol=1e-15)
    assert np.allclose(efficiency(t, Q, 1.5, rule="steps"), np.abs(q) / d, rtol=1e-15)
    with pytest.raises(ValueError, match="rule must be one of"):
        flow_per_cycle(t, Q, 1.5, rule="midpoint")


def test_steps_rule_no_net_flow_from_a_linear_backward_euler_response():
    # module docstring: backward Euler on a linear system x' = A x + B f, Q = C x + D f, driven
    # by a two-stroke force of zero impulse (f1 dt1 = f2 dt2) with steps that land on the
    # switches, has sum_n Q_n dt_n = 0 over a periodic cycle exactly, whatever the steps;
    # the trapezoidal reading of the same samples is off by O(dt) x the jumps of Q
    rng = np.random.default_rng(7)
    A = np.array([[-30.0, 5.0], [0.0, -400.0]])          # slow and fast modes (1/s)
    B, C, D = np.array([1.0, 3.0]), np.array([2.0, -0.5]), 0.7
    dt1, dt2, f1 = 0.02, 0.04, 4.0
    f2, P = f1 * dt1 / dt2, dt1 + dt2
    # one random step pattern, landing on dt1 and P, repeated every cycle
    pattern = []
    for a, b in ((0.0, dt1), (dt1, P)):
        cuts = np.sort(rng.uniform(a, b, rng.integers(5, 40)))
        pattern.append(np.diff(np.concatenate([[a], cuts, [b]])))
    steps = np.concatenate(pattern)
    force = np.concatenate([np.full(pattern[0].size, f1), np.full(pattern[1].size, -f2)])
    x, t, ts, Qs = np.zeros(2), 0.0, [0.0], [0.0]
    for k in range(60):                                  # contraction exp(-30 P) per cycle
        for h, f in zip(steps, force):
            x = np.linalg.solve(np.eye(2) - h * A, x + h * B * f)
            t += h
            ts.append(t)
            Qs.append(C @ x + D * f)
    ts, Qs = np.array(ts), np.array(Qs)
    ts[-1] = 60 * P                                      # the last cycle ends on the sample
    q_steps = flow_per_cycle(ts, Qs, P, rule="steps")[-1]
    q_lin = flow_per_cycle(ts, Qs, P)[-1]
    gross = displaced_flow_per_cycle(ts, Qs, P, rule="steps")[-1]
    assert abs(q_steps) <= 1e-12 * gross                  # round-off (60 x ~40 steps)
    assert abs(q_lin) >= 1e-3 * gross                    # the linear reading is not


def _ngon(n, r=1.0, c=(0.0, 0.0), phase=0.0, sense=1):
    th = phase + sense * 2 * np.pi * np.arange(n) / n
    return np.c_[c[0] + r * np.cos(th), c[1] + r * np.sin(th)]


def test_swept_area_circle():
    n, r = 512, 0.8
    P = _ngon(n, r, c=(3.0, -2.0), phase=0.1)
    exact_polygon = 0.5 * n * r**2 * math.sin(2 * math.pi / n)
    assert swept_area(P) == pytest.approx(exact_polygon, rel=1e-12)  # exact up to round-off
    # the inscribed n-gon misses pi r^2 (1 - sin(2pi/n) n / 2pi) <= pi r^2 (2pi/n)^2 / 6
    assert abs(swept_area(P) - math.pi * r**2) <= math.pi * r**2 * (2 * math.pi / n) ** 2 / 6
    assert shoelace_area(P) == pytest.approx(exact_polygon, rel=1e-12)  # simple path
    assert shoelace_area(P[::-1], signed=True) < 0  # clockwise


def test_swept_area_figure_eight_and_multiple_winding():
    n, r = 256, 1.0
    # two n-gons touching at the origin, traversed in opposite senses
    left = _ngon(n, r, c=(-r, 0.0), phase=0.0, sense=1)
    right = _ngon(n, r, c=(r, 0.0), phase=np.pi) * [1, -1]  # mirrored: clockwise
    eight = np.vstack([left, right])
    loop = 0.5 * n * r**2 * math.sin(2 * math.pi / n)
    assert abs(shoelace_area(eight, signed=True)) < 1e-12  # the loops cancel
    assert swept_area(eight) == pytest.approx(2 * loop, rel=1e-12)
    # lemniscate of Gerono x = cos s, y = sin s cos s, self-crossing inside a segment;
    # each loop encloses 2/3. Inscribed polygon error <= perimeter * max sagitta
    # = L * kappa_max h^2 / 8 (h: longest chord)
    m = 2000
    s = 2 * np.pi * np.arange(m) / m + 0.0123  # the crossing (s = pi/2) is not a vertex
    G = np.c_[np.cos(s), np.sin(s) * np.cos(s)]
    ss = np.linspace(0, 2 * np.pi, 20001)
    dx, dy = -np.sin(ss), np.cos(2 * ss)
    ddx, ddy = -np.cos(ss), -2 * np.sin(2 * ss)
    kappa = np.max(np.abs(dx * ddy - dy * ddx) / (dx**2 + dy**2) ** 1.5)
    chords = np.linalg.norm(np.diff(np.vstack([G, G[:1]]), axis=0), axis=1)
    bound = chords.sum() * kappa * chords.max() ** 2 / 8
    assert bound < 1e-3
    assert abs(enclosed_area(G) - 4 / 3) <= bound
    assert abs(shoelace_area(G)) < 1e-12
    # a circle wound twice: union area once (shoelace counts it twice)
    P = _ngon(300)
    assert enclosed_area(np.vstack([P, P])) == pytest.approx(enclosed_area(P), rel=1e-12)
    assert shoelace_area(np.vstack([P, P])) == pytest.approx(2 * enclosed_area(P), rel=1e-12)
    # pentagram {5/2}: the inner pentagon has winding number 2; union = 10 triangles
    # (centre, tip, inner vertex) = 5 R r_i sin 36 deg, r_i = R cos 72 / cos 36
    ang = np.pi / 2 + np.arange(5) * 4 * np.pi / 5
    star = np.c_[np.cos(ang), np.sin(ang)]
    ri = math.cos(math.radians(72)) / math.cos(math.radians(36))
    assert enclosed_area(star) == pytest.approx(5 * ri * math.sin(math.radians(36)), rel=1e-12)
    # a stroke retracing its own path encloses nothing
    arc = np.c_[np.linspace(0, 1, 40), np.linspace(0, 1, 40) ** 2]
    assert enclosed_area(np.vstack([arc, arc[::-1]])) == pytest.approx(0.0, abs=1e-14)


def _converging_tip(T, ncyc, R, delta, r, nsamp):
    """Tip on a circle of radius R plus delta * r**(t/T) e_x: cycle K (1-based) differs
    from cycle K-1 by delta (1 - r) r**(K - 2 + phase) e_x, largest at phase 0."""
    t = _times(ncyc * T, nsamp)
    w = 2 * np.pi / T
    xy = np.c_[R * np.cos(w * t) + delta * r ** (t / T), R * np.sin(w * t)]
    return t, xy


def test_periodicity_geometric_convergence():
    T, R, delta, r = 2.0, 1.0, 0.2, 0.5
    t, xy = _converging_tip(T, 10, R, delta, r, 4000)
    # interpolation error per point <= R (w h)^2 / 8 (circle; the exponential part is far
    # smoother), hence <= (w h)^2 / 4 on a difference of two cycles, relative to R
    err = (2 * np.pi / T * np.max(np.diff(t))) ** 2 / 4
    expected = [delta / R * (1 - r) * r ** (K - 2) for K in range(2, 11)]
    # 0.1, 0.05, ..., 0.00625 (K = 6), 0.003125 (K = 7): tol 0.0045 is > err from both
    tol = 0.0045
    assert min(expected[4] - tol, tol - expected[5]) > 4 * err
    res = periodicity(t, xy, T, scale=R, tol=tol)
    assert len(res["change"]) == 9
    assert np.all(np.abs(np.array(res["change"]) - expected) <= err)
    assert res["periodic_after_cycle"] == 7
    assert periodicity(t, xy, T, scale=R, tol=1e-9)["periodic_after_cycle"] is None
    # resampling: phase 0 of cycle k (0-based) is the sample at t = kT
    P = resample_cycle(t, xy, T, 3, n=64)
    assert P.shape == (64, 2)
    assert np.linalg.norm(P[0] - [R + delta * r**3, 0.0]) <= R * err
    assert np.allclose(resample_cycle(t, xy, T, -1), resample_cycle(t, xy, T, 9))
    with pytest.raises(IndexError):
        resample_cycle(t, xy, T, 10)


def test_cycle_summary():
    T, R = 2.0, 1.0
    t, xy = _converging_tip(T, 10, R, 0.2, 0.5, 4000)
    Q = 0.3 + np.sin(2 * np.pi * t / T)
    s = cycle_summary(t, Q, xy, T, scale=R, tol=0.0045)
    json.dumps(s, allow_nan=False)  # strictly JSON-serialisable
    assert s["cycles"] == 10 and len(s["q_per_cycle"]) == 10
    assert s["periodic_after_cycle"] == 7
    h = np.max(np.diff(t))
    bound = T * h**2 * (2 * np.pi / T) ** 2 / 8
    assert abs(s["mean_flow_rate"] - 0.3) <= bound / T
    assert len(s["efficiency"]) == len(s["displaced_per_cycle"]) == 10
    # last cycle: a circle of radius R shifted by < 0.2 * 2**-9, so the enclosed area is
    # pi R^2 minus the chord deficits: sample chords (pi R^2 (w h)^2 / 8 from the sagitta
    # R (w h)^2 / 8 over the perimeter, doubled for safety) and the 1024-phase polygon
    # (pi R^2 (2 pi / 1024)^2 / 6); the drift of the centre during the cycle changes the
    # area by at most its length times the diameter
    drift = 0.2 * (0.5**9 - 0.5**10)
    tol = (math.pi * R**2 * ((2 * np.pi / T * h) ** 2 / 4 + (2 * np.pi / 1024) ** 2 / 6)
           + 2 * R * drift)
    assert abs(s["swept_area"] - math.pi * R**2) <= tol


def test_summary_without_complete_cycle():
    T = 1.0
    for t in (np.linspace(0.0, 0.7, 20), np.array([0.0]), np.zeros(0)):
        Q = np.sin(t)
        xy = np.c_[t, t]
        s = cycle_summary(t, Q, xy, T, scale=1.0, tol=1e-3)
        assert s["cycles"] == 0
        for key in ("q_per_cycle", "efficiency", "displaced_per_cycle", "periodicity_change"):
            assert s[key] == []
        for key in ("mean_flow_rate", "periodic_after_cycle", "swept_area"):
            assert s[key] is None
        json.dumps(s, allow_nan=False)
    t = np.linspace(0, 0.7, 20)
    assert flow_per_cycle(t, t, T).shape == (0,)
    assert displaced_flow_per_cycle(t, t, T).shape == (0,)
    assert periodicity(t, np.c_[t, t], T, 1.0, 1e-3) == {"change": [],
                                                         "periodic_after_cycle": None}
    with pytest.raises(ValueError, match="starts"):
        flow_per_cycle(t + 0.1, t, T)  # cycles count from t0 = 0: the first is incomplete
