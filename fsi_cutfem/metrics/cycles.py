"""Per-cycle post-processing of recorded time series (pure numpy).

The time stepper is adaptive, so every series is sampled at non-uniform, strictly increasing
times ``t``; between samples a signal is taken piecewise linear (the only interpolant that
needs no extra assumption on the data), unless ``rule = "steps"`` says otherwise (below). All
integrals below are exact for the chosen reading.

Definitions (thesis text, ``/work/shared/seeds/000_57735f289d6856fc.txt``):

* actuation cycle: the forcing of eq. (5.2), ``f = f0 (cos(2 pi omega t) e_x -
  sin(2 pi omega t) e_y)``, has period ``T = 1/omega``; cycle ``k`` (0-based) is
  ``[t0 + k T, t0 + (k+1) T]``.
* flow per cycle (section 5.1.2): ``Q = int_0^H n.u ds`` through a section, then
  ``q = int Q dt`` over one cycle ``1/omega``.
* average flow rate (section 2.5): "the total flow during a cycle divided by the cycle
  time"; section 5.1.2: "by multiplying the flow per cycle with the frequency of actuation,
  the flow-rate is obtained", i.e. ``q omega = q / T``.
* efficiency (section 7.1): "the ratio of the net flow over the total amount of fluid which
  was moved (so both forward and backward)", i.e. ``|int Q dt| / int |Q| dt`` per cycle.

Two readings of a sampled Q (``rule``): ``"linear"`` (the default, above: Q piecewise linear
between samples) and ``"steps"``: Q piecewise constant, ``Q_n`` on ``(t_{n-1}, t_n]``, the
reading of a backward-Euler run, whose step to t_n moves the fluid with the velocity of t_n
(the volume through a section in that step is ``Q_n (t_n - t_{n-1})``). The two differ by
O(dt) (the trapezoidal and the right-point sums of the same samples) and, where the load
jumps, by half a step times the jump of Q (an inertialess flow jumps with the force). The
"steps" sum is the discretely consistent one: for a linear response (small deflections) to a
force of zero net impulse, backward Euler gives sum_n Q_n dt_n = 0 over a periodic cycle
exactly, whatever the steps (if they land on the force's switches), so a net flow measured
this way comes from the nonlinearity alone. Use it when the net flow is a small difference
of large forward and backward flows (thesis chapter 7: efficiency ~ 0.5 %).
* swept area (section 3.4): "the size of the area enclosed by both paths" (rolling and
  rolling-back path of the tip over one cycle), a measure of the asymmetry of the motion;
  tip paths per cycle are figure 5.4.
* periodicity (section 5.1.2): the tip motion "becomes periodic after several cycles";
  measured here as the change of the phase-resampled tip path between consecutive cycles.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "RULES",
    "cycle_boundaries",
    "integrate",
    "flow_per_cycle",
    "mean_flow_rate",
    "displaced_flow_per_cycle",
    "efficiency",
    "resample_cycle",
    "periodicity",
    "shoelace_area",
    "enclosed_area",
    "swept_area",
    "cycle_summary",
]

_CYCLE_TOL = 1e-9  # relative (to the period) round-off tolerance on a cycle's end time

#: readings of a sampled signal between its samples (see the module docstring)
RULES = ("linear", "steps")


# ----------------------------------------------------------------------------- helpers
def _times(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must be one-dimensional, got shape {t.shape}")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing (drop repeated samples first)")
    return t


def _series(t: np.ndarray, y, name: str = "y") -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim == 0 or y.shape[0] != t.size:
        raise ValueError(f"{name} must have len(t) = {t.size} rows, got shape {y.shape}")
    return y


def _check_period(period: float) -> float:
    period = float(period)
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"period must be positive and finite, got {period}")
    return period


def _limits(t: np.ndarray, s) -> np.ndarray | None:
    """The integration limits ``s`` checked against the samples ``t`` and clipped to them
    (None: a single sample and every limit on it); see :func:`_antiderivative`."""
    s = np.asarray(s, dtype=float)
    if t.size < 2:
        if t.size == 1 and np.all(s == t[0]):
            return None
        raise ValueError("integration needs at least two samples")
    tol = _CYCLE_TOL * (t[-1] - t[0])
    if np.any(s < t[0] - tol) or np.any(s > t[-1] + tol):
        raise ValueError(f"integration limits outside the sampled range [{t[0]}, {t[-1]}]")
    return np.clip(s, t[0], t[-1])


def _antiderivative(t: np.ndarray, y: np.ndarray, s_in) -> np.ndarray:
    """F(s) = int_{t[0]}^{s} y dt of the piecewise-linear interpolant (exact), vectorised.

    ``s`` may have any shape; the result has shape ``s.shape + y.shape[1:]``. Points outside
    ``[t[0], t[-1]]`` by more than 1e-9 of the time span raise; smaller excursions (cycle ends
    accepted by the round-off tolerance of :func:`cycle_boundaries`) are clipped.
    """
    s = _limits(t, s_in)
    if s is None:  # one sample, integrated from it to itself
        return np.zeros(np.shape(s_in) + y.shape[1:])
    h = np.diff(t)
    hb = h.reshape(h.shape + (1,) * (y.ndim - 1))
    F = np.concatenate([np.zeros((1,) + y.shape[1:]),
                        np.cumsum(0.5 * hb * (y[1:] + y[:-1]), axis=0)])
    i = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.size - 2)
    ds = (s - t[i]).reshape(s.shape + (1,) * (y.ndim - 1))
    w = ds / hb[i]
    ys = y[i] + w * (y[i + 1] - y[i])
    return F[i] + 0.5 * ds * (y[i] + ys)


def _antiderivative_steps(t: np.ndarray, y: np.ndarray, s_in) -> np.ndarray:
    """F(s) = int_{t[0]}^{s} y dt with y = y[n] on (t[n-1], t[n]] (y[0] unused), vectorised;
    the same range checks as :func:`_antiderivative`."""
    s = _limits(t, s_in)
    if s is None:  # one sample, integrated from it to itself
        return np.zeros(np.shape(s_in) + y.shape[1:])
    h = np.diff(t)
    hb = h.reshape(h.shape + (1,) * (y.ndim - 1))
    F = np.concatenate([np.zeros((1,) + y.shape[1:]), np.cumsum(hb * y[1:], axis=0)])
    i = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.size - 2)
    ds = (s - t[i]).reshape(s.shape + (1,) * (y.ndim - 1))
    return F[i] + ds * y[i + 1]


def _check_rule(rule: str) -> str:
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
    return rule


def _boundaries(t: np.ndarray, period: float, t0: float) -> np.ndarray:
    """Complete-cycle boundaries covered by the samples ``t`` (at least ``[t0]``)."""
    if t.size == 0:
        return np.array([float(t0)])
    if t[0] > t0 + _CYCLE_TOL * period:
        raise ValueError(f"the series starts at t = {t[0]} > t0 = {t0}: the cycles "
                         "are counted from t0, so the first one would be incomplete")
    return cycle_boundaries(t[-1], period, t0)


# ------------------------------------------------------------------------------ cycles
def cycle_boundaries(t_end: float, period: float, t0: float = 0.0) -> np.ndarray:
    """Start/end times ``t0 + k T``, k = 0..N, of the N complete cycles in ``[t0, t_end]``.

    The cycle length ``T = 1/omega`` is the period of the forcing, eq. (5.2). A cycle that
    ends within ``1e-9 T`` of ``t_end`` (round-off of an adaptive stepper landing on the
    period) counts as complete. With no complete cycle (or ``t_end < t0``) the result is
    ``[t0]``: always N + 1 entries.
    """
    period = _check_period(period)
    n = math.floor((float(t_end) - float(t0)) / period + _CYCLE_TOL)
    return float(t0) + period * np.arange(max(n, 0) + 1, dtype=float)


def integrate(t, y, a, b):
    """``int_a^b y dt`` of the piecewise-linear signal through the samples ``(t, y)``.

    ``t`` strictly increasing, non-uniform; ``a``, ``b`` arbitrary (broadcastable arrays or
    scalars) inside ``[t[0], t[-1]]``, not necessarily sample times: the signal is linearly
    interpolated there, so the result is exact (up to round-off) for piecewise-linear data.
    This is the time integral ``q = int Q dt`` of thesis section 5.1.2. ``y`` may carry
    extra trailing axes (several signals); the result has shape
    ``broadcast(a, b).shape + y.shape[1:]`` (a float for scalar limits and 1-D ``y``).
    """
    t = _times(t)
    y = _series(t, y)
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    out = _antiderivative(t, y, b) - _antiderivative(t, y, a)
    return float(out) if out.ndim == 0 else out


def flow_per_cycle(t, Q, period: float, t0: float = 0.0, rule: str = "linear") -> np.ndarray:
    """Flow per cycle ``q_k = int_{t0+kT}^{t0+(k+1)T} Q dt`` for every complete cycle.

    Thesis section 5.1.2: "computing the flowrate Q = int_0^H n.u ds on the right boundary
    ... and then integrating q = int Q dt over 1/omega". ``rule = "linear"``: exact for
    piecewise-linear Q (see :func:`integrate`); ``"steps"``: Q_n on (t_{n-1}, t_n], the
    backward-Euler reading (module docstring). Returns an array of length N (number of
    complete cycles; ``Q`` with trailing axes gives ``(N, ...)``).
    """
    period = _check_period(period)
    rule = _check_rule(rule)
    t = _times(t)
    Q = _series(t, Q, "Q")
    b = _boundaries(t, period, t0)
    if b.size < 2:
        return np.zeros((0,) + Q.shape[1:])
    F = _antiderivative if rule == "linear" else _antiderivative_steps
    return np.diff(F(t, Q, b), axis=0)


def mean_flow_rate(q, period: float):
    """Average flow rate ``q omega = q / T`` of each cycle.

    Thesis section 2.5: "the average flow rate, which is defined as the total flow during a
    cycle divided by the cycle time"; section 5.1.2: "by multiplying the flow per cycle with
    the frequency of actuation, the flow-rate is obtained" (figure 5.8).
    """
    period = _check_period(period)
    out = np.asarray(q, dtype=float) / period
    return float(out) if out.ndim == 0 else out


def _abs_with_crossings(t: np.ndarray, Q: np.ndarray):
    """Samples of |Q| with the zero crossings of the piecewise-linear Q inserted exactly,
    so that |Q| is again piecewise linear on the refined grid."""
    i = np.flatnonzero(Q[:-1] * Q[1:] < 0)
    tc = t[i] + (t[i + 1] - t[i]) * (Q[i] / (Q[i] - Q[i + 1]))
    # a crossing rounded onto a sample time carries |Q| at that sample of round-off size:
    # dropping it costs O(eps |Q| h)
    ok = (tc > t[i]) & (tc < t[i + 1])
    tt = np.concatenate([t, tc[ok]])
    vv = np.concatenate([np.abs(Q), np.zeros(int(ok.sum()))])
    order = np.argsort(tt, kind="stable")
    return tt[order], vv[order]


def displaced_flow_per_cycle(t, Q, period: float, t0: float = 0.0,
                             rule: str = "linear") -> np.ndarray:
    """Displaced flow per cycle ``d_k = int_cycle |Q| dt`` (forward plus backward flow).

    This is "the total amount of fluid which was moved (so both forward and backward)" of
    thesis section 7.1. ``rule = "linear"``: ``|Q|`` of the piecewise-linear Q is integrated
    exactly (the zero crossings of each sample interval are inserted before integrating);
    ``"steps"``: ``sum |Q_n| dt_n`` (module docstring). ``Q`` one-dimensional.
    """
    period = _check_period(period)
    rule = _check_rule(rule)
    t = _times(t)
    Q = _series(t, Q, "Q")
    if Q.ndim != 1:
        raise ValueError("displaced_flow_per_cycle needs a one-dimensional Q")
    b = _boundaries(t, period, t0)
    if b.size < 2:
        return np.zeros(0)
    if rule == "steps":
        return np.diff(_antiderivative_steps(t, np.abs(Q), b))
    tt, aQ = _abs_with_crossings(t, Q)
    return np.diff(_antiderivative(tt, aQ, b))


def efficiency(t, Q, period: float, t0: float = 0.0, rule: str = "linear") -> np.ndarray:
    """Pumping efficiency per cycle ``|q_k| / d_k = |int Q dt| / int |Q| dt`` in [0, 1].

    Thesis section 7.1 (figure 7.6): "the efficiency was computed by taking the ratio of the
    net flow over the total amount of fluid which was moved (so both forward and backward)".
    The thesis gives no equation number; the net flow is the flow per cycle q of section
    5.1.2 (:func:`flow_per_cycle`) and the fluid moved both ways is ``int |Q| dt``
    (:func:`displaced_flow_per_cycle`). The absolute value of the net flow makes the
    efficiency independent of the pumping direction (the thesis reports 0.55 % for a
    Newtonian fluid whose net flow is negative). NaN for a cycle without any flow. ``rule``:
    how Q is read between samples (module docstring), for both parts.
    """
    return _efficiency(flow_per_cycle(t, Q, period, t0, rule),
                       displaced_flow_per_cycle(t, Q, period, t0, rule))


def _efficiency(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """|q| / d where d > 0, NaN elsewhere (:func:`efficiency` from its two parts)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, np.abs(q) / np.where(d > 0, d, 1.0), np.nan)


# ---------------------------------------------------------------------------- tip path
def _resample(t: np.ndarray, xy: np.ndarray, starts: np.ndarray, period: float,
              n: int) -> np.ndarray:
    """Paths (len(starts), n, d) at the phases j/n of the cycles starting at ``starts``."""
    ts = starts[:, None] + period * (np.arange(n) / n)[None, :]
    ts = np.clip(ts, t[0], t[-1])  # only round-off excursions reach here
    return np.stack([np.interp(ts, t, xy[:, c]) for c in range(xy.shape[1])], axis=-1)


def _path_series(t, xy, n: int):
    t = _times(t)
    xy = _series(t, xy, "xy")
    if xy.ndim != 2:
        raise ValueError(f"xy must have shape (len(t), d), got {xy.shape}")
    if int(n) < 1:
        raise ValueError("n must be positive")
    return t, xy, int(n)


def resample_cycle(t, xy, period: float, k: int, n: int = 256,
                   t0: float = 0.0) -> np.ndarray:
    """Tip path of complete cycle ``k`` at the ``n`` equally spaced phases ``j/n``.

    ``k`` is 0-based (cycle ``[t0 + kT, t0 + (k+1)T]``); negative ``k`` counts from the last
    complete cycle (``k = -1``: the last one). The phases j = 0..n-1 exclude the end of the
    cycle (it is the start of the next one); the path is the closed polygon through the
    returned points. Linear interpolation of the samples ``xy[len(t), d]`` (figure 5.4
    shows such per-cycle tip paths). Shape ``(n, d)``.
    """
    period = _check_period(period)
    t, xy, n = _path_series(t, xy, n)
    b = _boundaries(t, period, t0)
    ncyc = b.size - 1
    if not -ncyc <= k < ncyc:
        raise IndexError(f"cycle {k} is not complete: {ncyc} complete cycles in the data")
    return _resample(t, xy, b[[k % ncyc]], period, n)[0]


def periodicity(t, xy, period: float, scale: float, tol: float, t0: float = 0.0,
                n: int = 256) -> dict:
    """Cycle-to-cycle change of the tip path and the cycle from which it is periodic.

    For every pair of consecutive complete cycles (k-1, k) the change is
    ``max_phase |xy_k(phase) - xy_{k-1}(phase)| / scale`` (Euclidean norm, ``n`` phases as in
    :func:`resample_cycle`). Thesis section 5.1.2 judges the motion "periodic after one
    actuation period" or "after several cycles" from the per-cycle tip paths (figure 5.4);
    this makes that judgement quantitative.

    Returns ``{"change": [c_2, c_3, ...], "periodic_after_cycle": K or None}``: ``change[i]``
    compares cycle i+2 with cycle i+1 (1-based cycle numbers), and ``periodic_after_cycle``
    is the first 1-based cycle number K whose change from cycle K-1 is below ``tol`` (so
    K >= 2; the first match, later cycles are not re-checked), None if there is none.
    """
    period = _check_period(period)
    t, xy, n = _path_series(t, xy, n)
    b = _boundaries(t, period, t0)
    if b.size < 3:
        return {"change": [], "periodic_after_cycle": None}
    P = _resample(t, xy, b[:-1], period, n)
    change = np.max(np.linalg.norm(np.diff(P, axis=0), axis=-1), axis=1) / float(scale)
    below = np.flatnonzero(change < tol)
    return {"change": [float(c) for c in change],
            "periodic_after_cycle": int(below[0]) + 2 if below.size else None}


def shoelace_area(path_xy, signed: bool = False) -> float:
    """Shoelace area of the closed polygon through ``path_xy[m, 2]`` (last point joined to
    the first).

    The signed shoelace sum is ``sum over loops of winding number x loop area``: for a
    simple path it is +-(enclosed area), but for a self-intersecting path loops traversed in
    opposite senses cancel (a figure eight gives about 0) and doubly wound regions count
    twice. Hence :func:`swept_area` does not use it; kept for comparison (absolute value
    unless ``signed``; positive = counter-clockwise).
    """
    P = np.asarray(path_xy, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"path_xy must have shape (m, 2), got {P.shape}")
    if P.shape[0] < 3:
        return 0.0
    P = P - P.mean(axis=0)  # translation invariant; limits cancellation
    x, y = P[:, 0], P[:, 1]
    a = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return a if signed else abs(a)


def _segment_crossings_x(x1, y1, x2, y2, slope, block: int = 512) -> np.ndarray:
    """x of the proper crossings of the non-vertical segments (x1 < x2), pairwise."""
    m = x1.size
    out = []
    for s in range(0, m, block):
        i = np.arange(s, min(s + block, m))[:, None]
        j = np.arange(m)[None, :]
        lo = np.maximum(x1[i], x1[j])
        hi = np.minimum(x2[i], x2[j])
        ok = (j > i) & (hi > lo)
        # difference of the two lines at both ends of the common x range
        dlo = (y1[i] + slope[i] * (lo - x1[i])) - (y1[j] + slope[j] * (lo - x1[j]))
        dhi = (y1[i] + slope[i] * (hi - x1[i])) - (y1[j] + slope[j] * (hi - x1[j]))
        ok &= dlo * dhi < 0  # a zero at lo/hi lies on a vertex abscissa already
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = lo + (hi - lo) * (dlo / (dlo - dhi))
        out.append(xc[ok])
    return np.concatenate(out) if out else np.zeros(0)


def enclosed_area(path_xy) -> float:
    """Area of the region enclosed by the closed path ``path_xy[m, 2]`` (union of its loops).

    The region is the set of points with non-zero winding number, so every loop counts
    once, whatever its sense of traversal and however often it is wound (a figure eight
    gives the sum of both loop areas, where the shoelace formula gives their difference).

    Exact for the polygon (up to round-off), by a vertical slab decomposition: the slab
    abscissae are all vertex abscissae plus those of all proper segment crossings, so inside
    a slab no two segments cross, their vertical order is fixed and the winding number
    between consecutive segments is constant; the enclosed length is then linear across the
    slab and its midpoint value times the slab width is the exact slab area. Cost
    O(m^2) for the crossings plus O(slabs x m); fine for the few hundred to few thousand
    points of a resampled tip path. Vertical and zero-length edges lie on slab boundaries
    and contribute nothing; retraced (overlapping) edges enclose zero area.
    """
    P = np.asarray(path_xy, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"path_xy must have shape (m, 2), got {P.shape}")
    if P.shape[0] < 3:
        return 0.0
    P = P - P.mean(axis=0)
    A, B = P, np.roll(P, -1, axis=0)
    keep = A[:, 0] != B[:, 0]
    A, B = A[keep], B[keep]
    if A.shape[0] < 2:
        return 0.0
    sgn = np.where(B[:, 0] > A[:, 0], 1, -1).astype(np.int64)  # sense of traversal in x
    left = np.where((sgn > 0)[:, None], A, B)
    right = np.where((sgn > 0)[:, None], B, A)
    x1, y1, x2, y2 = left[:, 0], left[:, 1], right[:, 0], right[:, 1]
    slope = (y2 - y1) / (x2 - x1)
    xs = np.unique(np.concatenate([x1, x2, _segment_crossings_x(x1, y1, x2, y2, slope)]))
    xl, xr = xs[:-1], xs[1:]
    m = x1.size
    area = 0.0
    block = max(1, 2_000_000 // m)
    for s in range(0, xl.size, block):
        a, b = xl[s:s + block, None], xr[s:s + block, None]
        xm = 0.5 * (a + b)
        # a segment spans a slab or misses it: its end abscissae are slab boundaries
        active = (x1[None, :] <= a) & (x2[None, :] >= b)
        y = np.where(active, y1[None, :] + slope[None, :] * (xm - x1[None, :]), np.inf)
        order = np.argsort(y, axis=1, kind="stable")
        ys = np.take_along_axis(y, order, axis=1)
        wind = np.cumsum(np.where(active, sgn[None, :], 0)[np.arange(ys.shape[0])[:, None],
                                                         order], axis=1)
        with np.errstate(invalid="ignore"):
            gap = ys[:, 1:] - ys[:, :-1]
        inside = (wind[:, :-1] != 0) & np.isfinite(gap)
        area += float(np.sum((b - a)[:, 0] * np.sum(np.where(inside, gap, 0.0), axis=1)))
    return area


def swept_area(path_xy) -> float:
    """Swept area of one cycle's tip path (thesis section 3.4): "the size of the area
    enclosed by both paths" (rolling and rolling-back), i.e. the area enclosed by the closed
    tip path.

    Returns the robust :func:`enclosed_area` (union of all loops, exact for the polygon),
    not the shoelace value: a tip path that crosses itself (figure-eight strokes, a
    recovery stroke crossing the effective stroke) would make the shoelace loops cancel.
    For a simple (non-self-intersecting) path both agree.
    """
    return enclosed_area(path_xy)


# ----------------------------------------------------------------------------- summary
def _num(x):
    """JSON-safe float: NaN/inf -> None."""
    x = float(x)
    return x if math.isfinite(x) else None


def cycle_summary(t, Q, tip_xy, period: float, scale: float, tol: float, t0: float = 0.0,
                  n_phase: int = 256, n_area: int = 1024) -> dict:
    """JSON-serialisable per-cycle metrics of a run.

    Keys: ``cycles`` (number N of complete cycles), ``q_per_cycle`` (flow per cycle, section
    5.1.2), ``mean_flow_rate`` (q omega of the last complete cycle, section 2.5, or None),
    ``displaced_per_cycle`` (``int |Q| dt``, section 7.1), ``efficiency`` (``|q|/displaced`` per
    cycle, section 7.1; None where nothing flowed), the same three with Q read as the
    backward-Euler steps' flow rates (``rule = "steps"``, module docstring):
    ``q_per_cycle_steps``, ``displaced_per_cycle_steps``, ``efficiency_steps``,
    ``periodicity_change`` and
    ``periodic_after_cycle`` (:func:`periodicity` with ``n_phase`` phases), ``swept_area``
    (:func:`swept_area` of the last complete cycle's tip path resampled at ``n_area``
    phases, or None), ``period``. With no complete cycle the lists are empty and the scalars
    None. ``Q`` or ``tip_xy`` may be None to skip their metrics.
    """
    period = _check_period(period)
    t = _times(t)
    b = _boundaries(t, period, t0)
    ncyc = int(b.size - 1)
    out = {"cycles": ncyc, "period": period, "q_per_cycle": [], "mean_flow_rate": None,
           "displaced_per_cycle": [], "efficiency": [], "q_per_cycle_steps": [],
           "displaced_per_cycle_steps": [], "efficiency_steps": [], "periodicity_change": [],
           "periodic_after_cycle": None, "swept_area": None}
    if ncyc == 0:
        return out
    if Q is not None:
        q = flow_per_cycle(t, Q, period, t0)
        d = displaced_flow_per_cycle(t, Q, period, t0)
        eff = _efficiency(q, d)
        out["q_per_cycle"] = [_num(v) for v in q]
        out["mean_flow_rate"] = _num(q[-1] / period)
        out["displaced_per_cycle"] = [_num(v) for v in d]
        out["efficiency"] = [_num(v) for v in eff]
        qs = flow_per_cycle(t, Q, period, t0, "steps")
        ds = displaced_flow_per_cycle(t, Q, period, t0, "steps")
        out["q_per_cycle_steps"] = [_num(v) for v in qs]
        out["displaced_per_cycle_steps"] = [_num(v) for v in ds]
        out["efficiency_steps"] = [_num(v) for v in _efficiency(qs, ds)]
    if tip_xy is not None:
        per = periodicity(t, tip_xy, period, scale, tol, t0, n_phase)
        out["periodicity_change"] = per["change"]
        out["periodic_after_cycle"] = per["periodic_after_cycle"]
        out["swept_area"] = _num(swept_area(resample_cycle(t, tip_xy, period, -1, n_area, t0)))
    return out
