"""Material lines (blob interfaces) and their length stretch (thesis sections 2.5 and 5.2).

The local mixing measure of the thesis is the length stretch lambda = l / l_0 of a material
line: "placing a drop in the flow and recording its circumferential length in time"
(section 2.5, stretch lambda = l_1 / l_0); in section 5.2 the drop is a circle of radius 0.2 L
centred at (0.75 H, 0.6 H) and the stretch is written l / l_0 = l / (0.8 pi L) (figures
5.11-5.13). These two statements disagree: a circle of radius 0.2 L has circumference
0.4 pi L (0.8 pi L belongs to radius 0.4 L), so l / (0.8 pi L) would start at 0.5, not 1. Here
``l_0`` defaults to the initial polyline length (lambda(0) = 1); pass ``l0`` explicitly for
another normalisation.
Exponential growth of lambda indicates chaotic (efficient) mixing; :func:`fit_exponential_rate`
measures the growth rate.

The line is a polyline whose vertices are material points. Because a stretched line would soon
be under-resolved, :meth:`MaterialLine.advance` inserts points adaptively after each step.

Insertion rule (documented choice)
----------------------------------
A new point is *not* interpolated on the advected polyline (that would put it where the fluid
was never tracked). Instead the step is redone for it: the polyline of the previous time level
is kept, the new material point is taken at the parameter midpoint of the marked segment on the
centripetal Catmull-Rom spline (alpha = 1/2) through the four previous positions around that
segment (Barry-Goldman evaluation; centripetal knots avoid cusps and self-intersections
within a segment, and the spline is C1, so on a smooth line the initial error of the new point
is higher order than the straight midpoint's), and that point is advected over the same step
[t0, t1] with the same integrator. Refinement marks a segment when it is longer than
``max_segment`` or when the turning angle at one of its ends exceeds ``max_angle`` (then both
segments at that vertex are marked, unless shorter than ``min_segment``). Marked segments are
halved, and the marking is repeated on the refined line ("passes") until nothing is marked, or
``max_points`` is reached (then only the longest marked segments are split, a warning is logged
and the report says ``capped``), or ``max_passes`` passes were made.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fsi_cutfem.logging import get_logger
from fsi_cutfem.tracking.particles import VelocityFn, advect

__all__ = ["MaterialLine", "circle", "thesis_blob", "fit_exponential_rate", "ExponentialFit",
           "catmull_rom_midpoints"]

log = get_logger(__name__)


def circle(center, radius: float, n: int) -> np.ndarray:
    """``n`` points on a circle, counter-clockwise, first point at angle 0: (n, 2) array."""
    if n < 3:
        raise ValueError(f"n = {n}; a closed line needs n >= 3 points")
    if radius <= 0:
        raise ValueError(f"radius = {radius}; must be > 0")
    th = 2.0 * np.pi * np.arange(n) / n
    c = np.asarray(center, dtype=float).reshape(2)
    return np.column_stack([c[0] + radius * np.cos(th), c[1] + radius * np.sin(th)])


def thesis_blob(L: float, H: float, n: int = 256) -> np.ndarray:
    """The blob of thesis section 5.2 (fig. 5.10): radius 0.2 L, centre (0.75 H, 0.6 H).

    Its exact circumference is 0.4 pi L (the polygon of ``n`` points: 0.4 pi L sin(pi/n)/(pi/n)).
    The thesis normalises the stretch by "l_0 = 0.8 pi L", which is twice that (see the module
    docstring); :class:`MaterialLine` uses the initial polygon length unless ``l0`` is given.
    """
    return circle((0.75 * H, 0.6 * H), 0.2 * L, n)


def _segments(x: np.ndarray, closed: bool) -> np.ndarray:
    nxt = np.roll(x, -1, axis=0) if closed else x[1:]
    return (nxt - x) if closed else (nxt - x[:-1])


def catmull_rom_midpoints(x: np.ndarray, seg: np.ndarray, closed: bool,
                          alpha: float = 0.5) -> np.ndarray:
    """Parameter midpoints of segments ``seg`` (i -> i+1) on the Catmull-Rom spline through x.

    Args:
        x: (N, 2) polyline vertices.
        seg: indices i of segments (i, i+1) (``i + 1`` modulo N if ``closed``).
        closed: closed polyline (wrap around) or open (ends extended by reflection,
            P_{-1} = 2 P_0 - P_1, P_N = 2 P_{N-1} - P_{N-2}).
        alpha: knot exponent (0 uniform, 0.5 centripetal, 1 chordal).

    Returns:
        (len(seg), 2) points at the knot-parameter midpoint of each segment.
    """
    n = x.shape[0]
    seg = np.asarray(seg, dtype=np.int64)
    if closed:
        p0, p1, p2, p3 = (x[(seg + k) % n] for k in (-1, 0, 1, 2))
    else:
        ext = np.vstack([2 * x[0] - x[1], x, 2 * x[-1] - x[-2]])
        p0, p1, p2, p3 = (ext[seg + k] for k in (0, 1, 2, 3))

    def knot(a, b):
        return np.hypot(*(b - a).T) ** alpha

    d01, d12, d23 = knot(p0, p1), knot(p1, p2), knot(p2, p3)
    lin = 0.5 * (p1 + p2)
    tiny = 1e-300
    ok = (d01 > tiny) & (d12 > tiny) & (d23 > tiny)
    out = lin.copy()
    if np.any(ok):
        P0, P1, P2, P3 = p0[ok], p1[ok], p2[ok], p3[ok]
        t0 = np.zeros(np.count_nonzero(ok))
        t1 = t0 + d01[ok]
        t2 = t1 + d12[ok]
        t3 = t2 + d23[ok]
        t = 0.5 * (t1 + t2)

        def lerp(a, b, ta, tb):
            w = ((t - ta) / (tb - ta))[:, None]
            return (1.0 - w) * a + w * b

        A1, A2, A3 = lerp(P0, P1, t0, t1), lerp(P1, P2, t1, t2), lerp(P2, P3, t2, t3)
        B1, B2 = lerp(A1, A2, t0, t2), lerp(A2, A3, t1, t3)
        out[ok] = lerp(B1, B2, t1, t2)
    return out


class MaterialLine:
    """A closed or open polyline of material points with adaptive point insertion.

    Args:
        points: (N, 2) initial vertices, in order (copied).
        closed: True for a closed curve (the last vertex connects to the first).
        max_segment: insertion threshold for segment lengths (None: no length criterion).
        max_angle: insertion threshold for the turning angle at a vertex, radians (None: none).
        min_segment: segments shorter than this are not split for the angle criterion
            (default ``1e-3 * max_segment`` if given, else ``1e-6`` x the initial length).
        max_points: cap on the number of vertices (warning and ``capped`` in the report).
        max_passes: refinement passes per step.
        l0: reference length of :meth:`stretch`; default the initial polyline length.
    """

    def __init__(self, points: np.ndarray, closed: bool = True, *, max_segment: float | None = None,
                 max_angle: float | None = None, min_segment: float | None = None,
                 max_points: int = 200_000, max_passes: int = 40, l0: float | None = None):
        x = np.array(points, dtype=float, copy=True)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"points must have shape (N, 2), got {x.shape}")
        if x.shape[0] < (3 if closed else 2):
            raise ValueError(f"{x.shape[0]} points; need >= {3 if closed else 2}")
        if max_segment is not None and max_segment <= 0:
            raise ValueError(f"max_segment = {max_segment}; must be > 0")
        if max_angle is not None and not (0 < max_angle < math.pi):
            raise ValueError(f"max_angle = {max_angle}; allowed range (0, pi)")
        if max_points < x.shape[0]:
            raise ValueError(f"max_points = {max_points} < initial number of points {x.shape[0]}")
        self.points = x
        self.closed = bool(closed)
        self.max_segment = max_segment
        self.max_angle = max_angle
        self.max_points = int(max_points)
        self.max_passes = int(max_passes)
        self.l0 = self.length() if l0 is None else float(l0)
        if self.l0 <= 0:
            raise ValueError(f"l0 = {self.l0}; must be > 0")
        if min_segment is None:
            min_segment = 1e-3 * max_segment if max_segment is not None else 1e-6 * self.l0
        self.min_segment = float(min_segment)
        self.t = 0.0
        self.total_inserted = 0
        self.capped = False

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    def segment_lengths(self) -> np.ndarray:
        s = _segments(self.points, self.closed)
        return np.hypot(s[:, 0], s[:, 1])

    def length(self) -> float:
        """Polyline length l."""
        return float(np.sum(self.segment_lengths()))

    def stretch(self) -> float:
        """Length stretch lambda = l / l_0 (thesis section 2.5; l_0: see the module docstring)."""
        return self.length() / self.l0

    def turning_angles(self) -> np.ndarray:
        """Turning angle (radians, in [0, pi]) at every vertex (open line: 0 at both ends)."""
        return _turning(self.points, self.closed)

    # -- refinement ------------------------------------------------------------------------
    def _marked(self, x: np.ndarray) -> np.ndarray:
        seg = _segments(x, self.closed)
        ls = np.hypot(seg[:, 0], seg[:, 1])
        mark = np.zeros(ls.shape[0], dtype=bool)
        if self.max_segment is not None:
            mark |= ls > self.max_segment
        if self.max_angle is not None:
            ang = _turning(x, self.closed)
            hot = ang > self.max_angle  # vertex j joins segments j-1 and j
            am = np.zeros_like(mark)
            if self.closed:
                am |= hot
                am |= np.roll(hot, -1)
            else:
                am |= hot[:-1]      # segment j (j -> j+1) has vertex j at its start
                am |= hot[1:]       # ... and vertex j+1 at its end
            mark |= am & (ls > self.min_segment)
        return np.flatnonzero(mark), ls

    def advance(self, velocity: VelocityFn, t0: float, t1: float, method: str = "rk4",
                n_sub: int | None = None, rtol: float = 1e-8, atol: float | None = None,
                comm=None) -> dict:
        """Advect the line from t0 to t1 and refine it (see the module docstring).

        Args:
            velocity, t0, t1, method, n_sub, rtol, atol, comm: as in
                :func:`fsi_cutfem.tracking.particles.advect`. With ``comm`` (replicated use on
                several ranks) rank 0's advected points are broadcast before every refinement
                decision, so all ranks insert the same points and call ``velocity`` equally
                often.

        Returns:
            ``{"n_points", "inserted", "passes", "capped", "resolved", "length", "stretch"}``.
        """
        kw = dict(method=method, n_sub=n_sub, rtol=rtol, atol=atol, comm=comm)

        def sync(a):  # rank 0's points everywhere, so the refinement takes the same branches
            a = np.ascontiguousarray(a)
            if comm is not None and comm.size > 1:
                comm.Bcast(a, root=0)
            return a

        prev = self.points
        new = sync(advect(prev, velocity, t0, t1, **kw))
        inserted, passes, capped, resolved = 0, 0, False, True
        if self.max_segment is not None or self.max_angle is not None:
            resolved = False
            while passes < self.max_passes:
                seg, ls = self._marked(new)
                if seg.size == 0:
                    resolved = True
                    break
                room = self.max_points - new.shape[0]
                if room <= 0:
                    capped = True
                    break
                if seg.size > room:
                    capped = True
                    seg = np.sort(seg[np.argsort(-ls[seg], kind="stable")[:room]])
                mid_prev = catmull_rom_midpoints(prev, seg, self.closed)
                mid_new = sync(advect(mid_prev, velocity, t0, t1, **kw))
                prev = np.insert(prev, seg + 1, mid_prev, axis=0)
                new = np.insert(new, seg + 1, mid_new, axis=0)
                inserted += seg.size
                passes += 1
                if capped:
                    break
            if capped:
                log.warning("MaterialLine: point cap max_points = %d reached at t = %g; the line "
                            "is under-resolved (length is a lower bound)", self.max_points, t1)
            elif not resolved:
                log.warning("MaterialLine: not resolved after max_passes = %d passes at t = %g",
                            self.max_passes, t1)
        self.points = new
        self.t = float(t1)
        self.total_inserted += inserted
        self.capped = self.capped or capped
        return {"n_points": self.n_points, "inserted": inserted, "passes": passes,
                "capped": capped, "resolved": resolved, "length": self.length(),
                "stretch": self.stretch()}


def _turning(x: np.ndarray, closed: bool) -> np.ndarray:
    if closed:
        a = x - np.roll(x, 1, axis=0)       # incoming segment at vertex j
        b = np.roll(x, -1, axis=0) - x      # outgoing segment
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = np.einsum("ij,ij->i", a, b)
        return np.abs(np.arctan2(cross, dot))
    ang = np.zeros(x.shape[0])
    if x.shape[0] > 2:
        a = x[1:-1] - x[:-2]
        b = x[2:] - x[1:-1]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        ang[1:-1] = np.abs(np.arctan2(cross, np.einsum("ij,ij->i", a, b)))
    return ang


class ExponentialFit(NamedTuple):
    """Result of :func:`fit_exponential_rate`: lambda(t) ~ exp(intercept + rate t)."""

    rate: float          # growth rate (1 / time unit)
    intercept: float     # log of the prefactor
    r2: float            # coefficient of determination of the fit of log(lambda)
    exponential: bool    # r2 > 0.95 and rate > 0
    n: int               # number of samples used
    r2_linear: float     # R^2 of a straight-line fit of lambda itself, for comparison


def _r2(y: np.ndarray, yhat: np.ndarray) -> float:
    ss_res = float(np.sum((y - yhat) ** 2))
    ss_tot = float(np.sum((y - np.mean(y)) ** 2))
    if ss_tot == 0.0:
        return 1.0 if ss_res == 0.0 else 0.0
    return 1.0 - ss_res / ss_tot


def fit_exponential_rate(t, stretch, window: tuple[float, float] | None = None,
                         r2_threshold: float = 0.95) -> ExponentialFit:
    """Growth rate of the stretch from a least-squares fit of log(lambda) = a + rate t.

    Exponential growth is said to apply when the log-linear fit explains the data
    (R^2 > ``r2_threshold``, default 0.95) and the rate is positive. Over a short window a
    linearly growing stretch also has a log-linear R^2 close to 1; ``r2_linear`` (a straight
    fit of lambda) is returned so both can be compared (exponential growth is the better model
    when r2 > r2_linear).

    Args:
        t: sample times.
        stretch: lambda(t) > 0 at those times.
        window: optional (t_start, t_end), inclusive, restricting the fit.
        r2_threshold: R^2 threshold of the ``exponential`` flag.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    lam = np.asarray(stretch, dtype=float).reshape(-1)
    if t.shape != lam.shape:
        raise ValueError(f"t has {t.size} samples, stretch {lam.size}")
    if window is not None:
        sel = (t >= window[0]) & (t <= window[1])
        t, lam = t[sel], lam[sel]
    if t.size < 3:
        raise ValueError(f"{t.size} samples in the fit window {window}; need >= 3")
    if np.any(~np.isfinite(lam)) or np.any(lam <= 0):
        raise ValueError("stretch must be finite and > 0")
    y = np.log(lam)
    A = np.column_stack([np.ones_like(t), t])
    (a, rate), *_ = np.linalg.lstsq(A, y, rcond=None)
    r2 = _r2(y, A @ np.array([a, rate]))
    (c0, c1), *_ = np.linalg.lstsq(A, lam, rcond=None)
    r2_lin = _r2(lam, A @ np.array([c0, c1]))
    return ExponentialFit(float(rate), float(a), float(r2),
                          bool(r2 > r2_threshold and rate > 0), int(t.size), float(r2_lin))
