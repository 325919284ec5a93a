"""Chaotic cilium motion? The one-degree-of-freedom nonlinear-spring model of thesis section 5.3.

Model (thesis eq. 5.3): a dashpot d (fluid drag), a spring with stiffness k = k0 (x - 1)
(stiffer in tension than in compression) and a driving force f = f0 sin(2 pi omega t)::

    d x' + k0 (x - 1) x = f0 sin(2 pi omega t).

Explicit Euler with step dt (eq. 5.4) gives the map (eq. 5.5, re-derived)::

    x_{i+1} = x_i - R (x_i - 1) x_i + F sin(2 pi Omega i),   R = k0 dt / d,  F = f0 dt / d,
                                                              Omega = omega dt.

The thesis prints R = k0 / (d dt); rearranging eq. 5.4 gives R = k0 dt / d (the printed form is
not dimensionless). With F = 0 the map is conjugate to the logistic map y -> r y (1 - y) through
x = (1 + R) y / R, r = 1 + R. Hence, from the equations:

* fixed points x* = 0 (multiplier 1 + R, unstable for R > 0) and x* = 1 (multiplier 1 - R,
  stable for 0 < R < 2);
* first period doubling at R = 2 (r = 3), i.e. dt > 2 d / k0 -- exactly the explicit-Euler
  stability limit of the linearisation about x = 1 (eigenvalue -k0 / d). The thesis's "R > 2 ...
  means dt < d / (2 k0)" has the inequality and the factor inverted;
* 2-cycle x = (R + 2 +- sqrt(R^2 - 4)) / (2 R) with multiplier 5 - R^2: second doubling at
  R = sqrt(6) = 2.449490;
* the cascade accumulates at R_inf = r_inf - 1 = 2.5699457 (Feigenbaum), where the Lyapunov
  exponent becomes positive (chaos, with periodic windows, e.g. period 3 from R = sqrt(8));
* fully developed chaos at R = 3 (r = 4, Lyapunov exponent ln 2); for R > 3 almost every orbit
  diverges, so there is no bounded (chaotic or periodic) motion at all. The thesis's "for
  2 < R < 4 more bifurcations, for R > 4 chaos" uses the thresholds of the logistic parameter
  r = 1 + R, not of R.

The continuous model (5.3) is a scalar first-order ODE with periodic forcing: its period map is
monotone (trajectories of a scalar ODE cannot cross), so it can only have stable/unstable
period-1 responses, never period doubling or chaos. The bifurcations of (5.5) are therefore
artefacts of an explicit time step beyond its stability limit; the demo checks this by
integrating (5.3) accurately (scipy ``solve_ivp``, DOP853) for the same parameters.

What is measured (numerically, not from the formulas above):

* period-doubling parameters R_k (k = 1..n) of the unforced map: the 2^{k-1}-cycle is found by
  iteration + Newton on f^p(x) = x and its multiplier by the chain rule; R_k is the root of
  multiplier + 1 (``scipy.optimize.brentq``); Feigenbaum ratios and a geometric extrapolation
  give R_inf;
* the Lyapunov exponent lambda(R) = <log |1 - R (2 x - 1)|> on a fine R grid (vectorised over R);
  the onset of chaos is the first grid R with lambda > ``lyap_tol``, refined on a finer grid;
* the escape threshold (bisection on whether the orbit of the critical point stays bounded);
* the same Lyapunov scan and escape threshold for the forced map (F, Omega below);
* for the continuous ODE: the stroboscopic spread of the response (0 = period-1 response).

Usage:
    .venv/bin/python demos/logistic_cilium.py [--quick] [--json PATH]

``--quick`` (< 30 s) uses coarser grids and shorter orbits; the default is the full study.
Outputs: JSON (default ``results/logistic_cilium.json``) and ``logistic_cilium.png`` beside it
(bifurcation diagrams and Lyapunov exponents of the unforced and forced map, Euler map vs the
continuous ODE).

JSON keys:

- ``model``: ``equation``, ``map``, ``R``, ``F``, ``Omega`` (definitions), ``thesis_R_note``.
- ``analytic``: thresholds from the equations: ``R_period_doubling_1`` (2),
  ``R_period_doubling_2`` (sqrt 6), ``R_inf_literature`` (Feigenbaum accumulation, r_inf - 1),
  ``R_period3_window`` (sqrt 8), ``R_escape`` (3), ``lyapunov_R3`` (ln 2), ``fixed_points``,
  ``multiplier_x1`` ("1 - R"), ``multiplier_2cycle`` ("5 - R^2").
- ``measured``: ``period_doublings`` (list of {``period_before``, ``R``}), ``feigenbaum_ratios``,
  ``R_inf_extrapolated``, ``R_first_period_doubling`` (= R_1), ``R_first_period_doubling_iteration``
  (first grid R whose iterated attractor is not a fixed point to 1e-4 after 20 / dR_bif
  iterations; grid spacing ``grid.dR_bifurcation``; the bifurcation point itself counts as not
  period 1 because of its algebraic convergence),
  ``R_chaos_lyapunov`` (first R with lambda > ``lyap_tol`` on the refined grid),
  ``R_chaos_lyapunov_coarse``, ``lyap_tol``, ``lyapunov_R3``, ``R_escape``,
  ``widest_periodic_window`` ({``R_start``, ``R_end``, ``period``}) in (R_inf, 3),
  ``fraction_chaotic_above_R_inf`` (share of grid points in (R_chaos, 3] with lambda > tol).
- ``forced``: ``F``, ``Omega``, ``R_chaos_lyapunov``, ``R_escape``, ``lyapunov_R_at_escape_minus``.
- ``continuous``: ``d``, ``dt``, ``F``, ``Omega`` (k0 = R d / dt), ``runs`` (list of {``R``,
  ``strobe_spread`` (max - min of x at the last 20 forcing periods), ``response_period``
  (in forcing periods, 1 for a period-1 response), ``lyapunov`` (time-average of
  -(k0/d)(2x - 1)), ``euler_period`` (period of the forced Euler map's response in forcing
  periods, or null), ``euler_status`` ("periodic", "aperiodic" or "diverged")}), ``conclusion``.
- ``thesis_claims``: the statements of section 5.3 and what was found.
- ``grid``: scan parameters; ``files``, ``wall_time_s``, ``quick``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

# --- parameters ------------------------------------------------------------------------------
R_MAX = 3.0                  # bounded motion only up to R = 3 (see the docstring)
FORCE_F = 0.05               # forced map: F = f0 dt / d
FORCE_OMEGA = 1.0 / 21.0     # forced map: Omega = omega dt (21 steps per forcing period; odd, so a
                             # step-to-step period-2 oscillation shows as 2 forcing periods)
LYAP_TOL = 1e-3              # chaos: lambda > LYAP_TOL (periodic orbits: lambda <= O(1/n_avg))
ESCAPE = 1e3                 # |x| beyond this counts as divergence
R_INF_LIT = 3.5699456718709449 - 1.0   # Feigenbaum accumulation point of the logistic map - 1

FULL = dict(n_R=6001, n_transient=4000, n_avg=8000, n_plot=120, n_refine=4001,
            refine_halfwidth=2e-3, n_refine_iter=60000, n_pd=8, dR_bif=1e-4)
QUICK = dict(n_R=1201, n_transient=1500, n_avg=3000, n_plot=60, n_refine=801,
             refine_halfwidth=4e-3, n_refine_iter=15000, n_pd=6, dR_bif=1e-3)


# --- the model -------------------------------------------------------------------------------
def euler_step(x, t, dt, d, k0, f0, omega):
    """One explicit Euler step of eq. (5.3), written as eq. (5.4): returns x^{i+1}."""
    return x + dt / d * (f0 * np.sin(2 * np.pi * omega * t) - k0 * (x - 1.0) * x)


def euler_map(x, R, F=0.0, Omega=0.0, i=0):
    """Eq. (5.5) with R = k0 dt / d, F = f0 dt / d, Omega = omega dt at step i."""
    return x - R * (x - 1.0) * x + F * np.sin(2 * np.pi * Omega * i)


def map_derivative(x, R):
    """d x_{i+1} / d x_i = 1 - R (2 x - 1) (independent of the forcing)."""
    return 1.0 - R * (2.0 * x - 1.0)


def critical_point(R):
    """The point where the map's derivative vanishes, x_c = (1 + R) / (2 R)."""
    return (1.0 + R) / (2.0 * R)


def periodic_orbit(R, p, n_transient=20000, tol=1e-14):
    """A period-p orbit of the unforced map near its attractor: (points, multiplier).

    Iterates from the critical point, then takes the midpoint of x_n and f^p(x_n) (which
    brackets the p-cycle when the attractor is its 2p-cycle) and polishes with Newton on
    g(x) = f^p(x) - x, g' = prod f'(x_j) - 1.
    """
    x = critical_point(R)
    for _ in range(n_transient):
        x = euler_map(x, R)
    y = x
    for _ in range(p):
        y = euler_map(y, R)
    x = 0.5 * (x + y)
    for _ in range(100):
        y, m = x, 1.0
        for _ in range(p):
            m *= map_derivative(y, R)
            y = euler_map(y, R)
        g, dg = y - x, m - 1.0
        if dg == 0.0:
            break
        dx = g / dg
        x -= dx
        if abs(dx) < tol:
            break
    orbit = [x]
    m = 1.0
    for _ in range(p):
        m *= map_derivative(orbit[-1], R)
        orbit.append(euler_map(orbit[-1], R))
    return np.array(orbit[:-1]), m


def period_doubling_parameters(n: int, xtol: float = 1e-14) -> list[float]:
    """R_1 < R_2 < ... < R_n where the 2^{k-1}-cycle's multiplier passes -1.

    For each period p = 2^{k-1} the sign change of (multiplier + 1) is bracketed by stepping up
    from R_{k-1} in steps of a tenth of the previous interval (period doublings shrink by
    delta ~ 4.67 each time, so the bracket ends below R_{k+2}), then ``brentq`` finds the root.
    """
    out = []
    lo, interval = 1.0, 1.0
    for k in range(n):
        p = 2 ** k
        f = lambda R, p=p: periodic_orbit(R, p, n_transient=2000 * p)[1] + 1.0
        step = interval / 10.0
        a, fa = lo + 1e-12, f(lo + 1e-12)
        for _ in range(100):
            b = a + step
            fb = f(b)
            if fa > 0 >= fb:
                break
            a, fa = b, fb
        else:
            raise RuntimeError(f"no period doubling of the {p}-cycle found above R = {lo}")
        Rk = brentq(f, a, b, xtol=xtol, rtol=4 * np.finfo(float).eps, maxiter=200)
        if out:
            interval = Rk - out[-1]
        out.append(Rk)
        lo = Rk
    return out


def lyapunov_scan(R, n_transient, n_avg, n_plot=0, F=0.0, Omega=0.0, x0=None):
    """Lyapunov exponents (and the last n_plot iterates) of the map for an array of R.

    Returns (lam, tail, diverged): lam is NaN only where the orbit diverged (flagged in
    ``diverged``), tail is (n_plot, len(R)).
    """
    R = np.asarray(R, dtype=float)
    x = 0.37 * (1 + R) / np.maximum(R, 1e-12) if x0 is None else np.full_like(R, x0)
    x = np.where(R > 0, x, 0.37)
    diverged = np.zeros(R.shape, dtype=bool)
    acc = np.zeros_like(R)
    tail = np.full((n_plot, R.size), np.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n_transient + n_avg):
            if i >= n_transient:
                acc += np.log(np.abs(map_derivative(x, R)) + 1e-300)
                j = i - (n_transient + n_avg - n_plot)
                if j >= 0:
                    tail[j] = x
            x = euler_map(x, R, F, Omega, i)
            bad = ~np.isfinite(x) | (np.abs(x) > ESCAPE)
            if np.any(bad):
                diverged |= bad
                x = np.where(bad, 0.37, x)
    lam = acc / n_avg
    lam[diverged] = np.nan
    tail[:, diverged] = np.nan
    return lam, tail, diverged


def attractor_period(tail, tol=1e-7, p_max=32):
    """Smallest p <= p_max with |x_{n+p} - x_n| < tol over the tail (0 if none) per column."""
    n = tail.shape[0]
    per = np.zeros(tail.shape[1], dtype=int)
    for p in range(1, p_max + 1):
        if p >= n:
            break
        ok = np.all(np.abs(tail[p:] - tail[:-p]) < tol, axis=0) & (per == 0)
        per[ok] = p
    return per


def escapes(R, F=0.0, Omega=0.0, n_iter=100000, x0=None):
    """True if the orbit (from the critical point, or x0) leaves |x| < ESCAPE in n_iter steps."""
    x = critical_point(R) if x0 is None else x0
    for i in range(n_iter):
        x = x - R * (x - 1.0) * x + F * math.sin(2 * math.pi * Omega * i)
        if not abs(x) < ESCAPE:
            return True
    return False


def escape_threshold(lo, hi, F=0.0, Omega=0.0, n_iter=100000, tol=1e-7):
    """Bisection for the smallest R whose critical orbit escapes (assumes lo bounded, hi escapes)."""
    if escapes(lo, F, Omega, n_iter) or not escapes(hi, F, Omega, n_iter):
        raise ValueError(f"escape threshold not bracketed by [{lo}, {hi}]")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if escapes(mid, F, Omega, n_iter):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def ode_response(R, F, Omega, d=1.0, dt=1.0, n_periods=60):
    """Integrate eq. (5.3) with k0 = R d / dt, f0 = F d / dt, omega = Omega / dt from x = 1.

    Returns the stroboscopic samples x(n T), the dense solution and the time-averaged Lyapunov
    exponent -(k0/d) <2 x - 1> over the last 10 periods.
    """
    k0, f0, omega = R * d / dt, F * d / dt, Omega / dt
    T = 1.0 / omega
    rhs = lambda t, x: (f0 * np.sin(2 * np.pi * omega * t) - k0 * (x - 1.0) * x) / d
    sol = solve_ivp(rhs, (0.0, n_periods * T), [1.0], method="DOP853", rtol=1e-11, atol=1e-13,
                    dense_output=True)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed at R = {R}: {sol.message}")
    strobe = sol.sol(np.arange(n_periods + 1) * T)[0]
    tt = np.linspace((n_periods - 10) * T, n_periods * T, 4001)
    lam = float(np.mean(-(k0 / d) * (2.0 * sol.sol(tt)[0] - 1.0)))
    return strobe, sol, lam


def euler_response_period(R, F, Omega, n_periods=400, tol=1e-8):
    """Response of the forced Euler map from x = 1: (period in forcing periods or None, status).

    status is "periodic", "aperiodic" (no period <= 32 forcing periods) or "diverged".
    """
    steps = int(round(1.0 / Omega))
    x = 1.0
    hist = []
    for i in range(n_periods * steps):
        x = euler_map(x, R, F, Omega, i)
        if not abs(x) < ESCAPE:
            return None, "diverged"
        if (i + 1) % steps == 0:
            hist.append(x)
    h = np.array(hist[-64:])
    for q in range(1, 33):
        if np.all(np.abs(h[q:] - h[:-q]) < tol):
            return q, "periodic"
    return None, "aperiodic"


# --- the study -------------------------------------------------------------------------------
def run(quick: bool = False) -> tuple[dict, dict]:
    P = QUICK if quick else FULL
    t_start = time.perf_counter()

    # period-doubling cascade (Newton + brentq on the multiplier)
    R_pd = period_doubling_parameters(P["n_pd"])
    deltas = [(R_pd[k] - R_pd[k - 1]) / (R_pd[k + 1] - R_pd[k]) for k in range(1, len(R_pd) - 1)]
    # geometric extrapolation with the last measured ratio
    R_inf_ex = R_pd[-1] + (R_pd[-1] - R_pd[-2]) / (deltas[-1] - 1.0)

    # Lyapunov scan of the unforced map
    R = np.linspace(0.0, R_MAX, P["n_R"])
    lam, tail, div = lyapunov_scan(R, P["n_transient"], P["n_avg"], P["n_plot"])
    if np.any(div):
        raise RuntimeError(f"unforced map diverged for R <= 3 at {R[div][:5]}")
    chaotic = lam > LYAP_TOL
    R_chaos_coarse = float(R[np.argmax(chaotic)])
    # refine around the coarse onset with longer orbits
    Rf = np.linspace(R_chaos_coarse - P["refine_halfwidth"], R_chaos_coarse + P["refine_halfwidth"],
                     P["n_refine"])
    lam_f, _, _ = lyapunov_scan(Rf, P["n_refine_iter"] // 3, P["n_refine_iter"])
    R_chaos = (round(float(Rf[np.argmax(lam_f > LYAP_TOL)]), 10) if np.any(lam_f > LYAP_TOL)
               else None)
    lam3, _, _ = lyapunov_scan(np.array([3.0]), 1000, 400000)
    # first period doubling seen by plain iteration: the first R of the scan whose attractor is
    # not a fixed point (coarse, from the scan's tail), refined on a grid of spacing dR_bif with
    # a transient long enough that the critical slowing down (|1 - R|^n) has died out one grid
    # step below the threshold
    per_coarse = attractor_period(tail, tol=1e-4)
    R_coarse = float(R[np.argmax((per_coarse != 1) & (R > 0))])
    Rb = np.arange(R_coarse - 0.01, R_coarse + 0.01 + 1e-12, P["dR_bif"])
    n_tr = int(20.0 / P["dR_bif"])
    _, tb, _ = lyapunov_scan(Rb, n_tr, 200, 200)
    per_b = attractor_period(tb, tol=1e-4)
    R_pd_iter = round(float(Rb[np.argmax(per_b != 1)]), 10)   # grid value without arange noise
    # periodic windows beyond the onset
    above = R > R_chaos_coarse
    win, best = None, (0, 0)
    regular = (~chaotic) & above
    i = 0
    idx = np.flatnonzero(above)
    while i < idx.size:
        j = i
        if regular[idx[i]]:
            while j + 1 < idx.size and regular[idx[j + 1]]:
                j += 1
            if j - i > best[1] - best[0]:
                best = (i, j)
        i = j + 1
    if best[1] > best[0]:
        i0, i1 = idx[best[0]], idx[best[1]]
        per = attractor_period(tail[:, i0:i1 + 1], tol=1e-6)
        vals, cnt = np.unique(per[per > 0], return_counts=True)
        win = {"R_start": float(R[i0]), "R_end": float(R[i1]),
               "period": int(vals[np.argmax(cnt)]) if vals.size else None}
    frac = float(np.mean(chaotic[R > R_chaos_coarse])) if np.any(R > R_chaos_coarse) else None
    n_esc = 20000 if quick else 200000
    R_esc = escape_threshold(2.99, 3.01, n_iter=n_esc, tol=1e-6 if quick else 1e-8)

    # forced map
    lamF, tailF, divF = lyapunov_scan(R, P["n_transient"], P["n_avg"], P["n_plot"],
                                      F=FORCE_F, Omega=FORCE_OMEGA, x0=1.0)
    okF = ~divF
    chaosF = np.nan_to_num(lamF, nan=-np.inf) > LYAP_TOL
    R_chaos_F = float(R[np.argmax(chaosF)]) if np.any(chaosF) else None
    R_div_F = float(R[np.argmax(divF)]) if np.any(divF) else None
    R_esc_F = None
    if R_div_F is not None:
        lo = float(R[np.argmax(divF) - 1])

        def esc_F(r):
            return escapes(r, FORCE_F, FORCE_OMEGA, n_iter=n_esc // 4, x0=1.0)
        hi = R_div_F
        if not esc_F(lo) and esc_F(hi):
            while hi - lo > 1e-6:
                mid = 0.5 * (lo + hi)
                hi, lo = (mid, lo) if esc_F(mid) else (hi, mid)
        R_esc_F = 0.5 * (lo + hi)

    # continuous ODE vs Euler map (same k0, f0, omega; dt only enters the map)
    runs = []
    series = {}
    for Rv in (0.5, 1.5, 2.3, 2.5, 2.8, 3.0):
        strobe, sol, lam_ode = ode_response(Rv, FORCE_F, FORCE_OMEGA,
                                            n_periods=30 if quick else 60)
        last = strobe[-20:]
        spread = float(np.max(last) - np.min(last))
        e_per, e_status = euler_response_period(Rv, FORCE_F, FORCE_OMEGA,
                                                n_periods=150 if quick else 400)
        runs.append({"R": Rv, "strobe_spread": spread,
                     "response_period": 1 if spread < 1e-8 else None, "lyapunov": lam_ode,
                     "euler_period": e_per, "euler_status": e_status})
        if Rv in (2.3, 2.8):
            steps = int(round(1 / FORCE_OMEGA))
            n = 3 * steps
            x = np.empty(n + 1)
            x[0] = 1.0
            for i in range(20 * steps):       # settle
                x[0] = euler_map(x[0], Rv, FORCE_F, FORCE_OMEGA, i)
            for i in range(n):
                x[i + 1] = euler_map(x[i], Rv, FORCE_F, FORCE_OMEGA, 20 * steps + i)
            tt = (20 * steps + np.arange(n + 1))
            series[Rv] = (tt, x, sol.sol(tt.astype(float))[0])

    data = {
        "model": {
            "equation": "d x' + k0 (x - 1) x = f0 sin(2 pi omega t)  (thesis eq. 5.3)",
            "map": "x_{i+1} = x_i - R (x_i - 1) x_i + F sin(2 pi Omega i)  (eq. 5.5, explicit Euler)",
            "R": "k0 dt / d", "F": "f0 dt / d", "Omega": "omega dt",
            "thesis_R_note": "the thesis prints R = k0/(d dt) and 'dt < d/(2 k0)'; rearranging "
                             "eq. 5.4 gives R = k0 dt / d, so R > 2 means dt > 2 d / k0 (the "
                             "explicit-Euler stability limit)",
        },
        "analytic": {
            "fixed_points": [0.0, 1.0], "multiplier_x1": "1 - R", "multiplier_2cycle": "5 - R^2",
            "R_period_doubling_1": 2.0, "R_period_doubling_2": math.sqrt(6.0),
            "R_inf_literature": R_INF_LIT, "R_period3_window": math.sqrt(8.0),
            "R_escape": 3.0, "lyapunov_R3": math.log(2.0),
        },
        "measured": {
            "period_doublings": [{"period_before": 2 ** k, "R": r} for k, r in enumerate(R_pd)],
            "feigenbaum_ratios": deltas,
            "R_inf_extrapolated": R_inf_ex,
            "R_first_period_doubling": R_pd[0],
            "R_first_period_doubling_iteration": R_pd_iter,
            "R_chaos_lyapunov": R_chaos,
            "R_chaos_lyapunov_coarse": R_chaos_coarse,
            "lyap_tol": LYAP_TOL,
            "lyapunov_R3": float(lam3[0]),
            "R_escape": R_esc,
            "widest_periodic_window": win,
            "fraction_chaotic_above_R_inf": frac,
        },
        "forced": {"F": FORCE_F, "Omega": FORCE_OMEGA, "R_chaos_lyapunov": R_chaos_F,
                   "R_escape": R_esc_F,
                   "lyapunov_R_at_escape_minus": (float(lamF[okF][-1]) if np.any(okF) else None)},
        "continuous": {
            "d": 1.0, "dt": 1.0, "F": FORCE_F, "Omega": FORCE_OMEGA, "runs": runs,
            "conclusion": "the ODE (5.3) settles on a period-1 response with negative Lyapunov "
                          "exponent for every R; period doubling and chaos occur only in the "
                          "explicit-Euler map with dt > 2 d / k0",
        },
        "thesis_claims": {
            "bifurcation_at_R_gt_2": "confirmed (R = k0 dt / d): first period doubling at R = 2",
            "more_bifurcations_2_lt_R_lt_4": "period doublings at R = 2, sqrt 6, 2.5441, ... "
                                             "accumulating at R = 2.5699; not up to 4",
            "chaos_for_R_gt_4": "not reproduced: chaos (lambda > 0, with periodic windows) for "
                                "2.5699 < R <= 3, fully developed at R = 3 (lambda = ln 2); every "
                                "orbit except a measure-zero set diverges for R > 3",
            "physical_meaning": "the thresholds are stability limits of the explicit time step, "
                                "the continuous model cannot bifurcate",
        },
        "grid": {"R_min": 0.0, "R_max": R_MAX, **P, "dR_bifurcation": P["dR_bif"]},
        "quick": quick,
    }
    plot = {"R": R, "tail": tail, "lam": lam, "tailF": tailF, "lamF": lamF, "series": series,
            "R_pd": R_pd, "R_chaos": R_chaos if R_chaos is not None else R_chaos_coarse,
            "R_chaos_F": R_chaos_F}
    data["wall_time_s"] = time.perf_counter() - t_start
    return data, plot


def make_plot(plot: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R = plot["R"]
    fig, ax = plt.subplots(3, 2, figsize=(12, 11), constrained_layout=True)
    for col, (tail, lam, title, r_chaos) in enumerate(
            [(plot["tail"], plot["lam"], "unforced map (F = 0)", plot["R_chaos"]),
             (plot["tailF"], plot["lamF"],
              f"forced map (F = {FORCE_F}, Omega = 1/{round(1 / FORCE_OMEGA)})",
              plot["R_chaos_F"])]):
        a = ax[0, col]
        RR = np.broadcast_to(R, tail.shape)
        a.plot(RR.ravel(), tail.ravel(), ",", color="k", alpha=0.4)
        a.set(xlabel="R = k0 dt / d", ylabel="x (attractor)", title=title, xlim=(0, R_MAX))
        b = ax[1, col]
        b.plot(R, lam, lw=0.6)
        b.axhline(0, color="k", lw=0.5)
        b.set(xlabel="R", ylabel="Lyapunov exponent", ylim=(-2, 1), xlim=(0, R_MAX))
        for a_ in (a, b):
            for j, r in enumerate(plot["R_pd"][:2]):
                a_.axvline(r, color="C1", lw=0.6, ls="--",
                           label="unforced period doublings R = 2, sqrt 6" if j == 0 else None)
            if r_chaos is not None:
                a_.axvline(r_chaos, color="C3", lw=0.6, ls="--",
                           label=f"lambda > {LYAP_TOL:g} from R = {r_chaos:.5f}")
        b.legend(loc="lower left", fontsize=8)
    ax[1, 0].plot([3.0], [math.log(2)], "o", color="C3", label="ln 2 at R = 3")
    ax[1, 0].legend(loc="lower left", fontsize=8)
    for col, Rv in enumerate(sorted(plot["series"])):
        tt, xe, xo = plot["series"][Rv]
        c = ax[2, col]
        c.plot(tt, xe, ".-", lw=0.6, ms=3, label="explicit Euler map (5.5)")
        c.plot(tt, xo, lw=1.5, label="continuous ODE (5.3)")
        c.set(xlabel="t / dt", ylabel="x", title=f"R = {Rv}")
        c.legend(loc="upper right")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarse grids, < 30 s")
    ap.add_argument("--json", default="results/logistic_cilium.json")
    a = ap.parse_args()
    t0 = time.perf_counter()
    data, plot = run(quick=a.quick)
    jpath = Path(a.json)
    png = jpath.with_suffix(".png")
    jpath.parent.mkdir(parents=True, exist_ok=True)
    make_plot(plot, png)
    data["files"] = {"json": str(jpath), "png": str(png)}
    data["wall_time_s"] = time.perf_counter() - t0
    from fsi_cutfem.io import write_json  # (the package imports dolfinx_solver first)
    from mpi4py import MPI

    write_json(jpath, data, MPI.COMM_SELF)
    m = data["measured"]
    print(f"first period doubling R = {m['R_first_period_doubling']:.10f} (iteration: "
          f"{m['R_first_period_doubling_iteration']:.4f}); second {m['period_doublings'][1]['R']:.10f}")
    print(f"R_inf extrapolated {m['R_inf_extrapolated']:.7f} (literature {R_INF_LIT:.7f}); "
          f"chaos (lambda > {LYAP_TOL}) from R = {m['R_chaos_lyapunov']}")
    print(f"lambda(3) = {m['lyapunov_R3']:.4f} (ln 2 = {math.log(2):.4f}); escape R = {m['R_escape']:.7f}")
    print(f"forced: chaos from R = {data['forced']['R_chaos_lyapunov']}, escape R = "
          f"{data['forced']['R_escape']}")
    print("ODE vs Euler (R, ODE strobe spread, Euler period, status):",
          [(r["R"], f"{r['strobe_spread']:.1e}", r["euler_period"], r["euler_status"])
           for r in data["continuous"]["runs"]])
    print(f"wrote {jpath} and {png} in {data['wall_time_s']:.1f} s")


if __name__ == "__main__":
    main()
