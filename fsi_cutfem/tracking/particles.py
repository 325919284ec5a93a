"""Passive tracer particles advected by a given velocity (thesis sections 2.5 and 3.4).

In the convection-dominated limit (Pe -> infinity, thesis section 2.5) a material point moves
affinely with the flow, dx/dt = u(x, t). This module integrates that ODE for a whole point set
at once; the velocity is any callable

    ``velocity(x: ndarray (N, 2), t: float) -> ndarray (N, 2)``

for instance the FSI solver's callable that interpolates linearly in time between the stored
fields of consecutive time steps. Every stage of the Runge-Kutta schemes evaluates the velocity
at the stage time ``t + c_j h`` (never a frozen field), so a time-dependent flow is followed at
the right times. With a velocity that is only piecewise linear in time, call :func:`advect`
once per stored interval (as :meth:`ParticleSet.advance` is meant to be used) so no step
straddles the kink at a stored time.

Integrators
-----------
* ``"rk4"``: classical 4th-order Runge-Kutta with ``n_sub`` equal substeps (default 1).
* ``"dopri5"``: embedded Dormand-Prince 5(4) with FSAL and per-step error control over the
  whole point set: a step is accepted when ``max_{points, components} |e| / (atol + rtol *
  max(|y_n|, |y_{n+1}|)) <= 1`` (``e`` = difference of the 5th- and 4th-order solutions), so
  all points share one step sequence (vectorised, and identical on every rank).

Parallel use
------------
Points are replicated: every rank holds all points. Velocity callables that evaluate a
distributed finite-element field are collective, so they must be called the same number of
times, in the same order, with the same arguments on every rank. The call sequence here depends
only on replicated data: the number of RK4 substeps is fixed, and dopri5's accept/reject and
step-size decisions use the error all-reduced with MPI.MAX over ``comm`` (so they agree even if
the velocity differs by round-off between ranks). :class:`ParticleSet` additionally broadcasts
rank 0's positions after every integration stage (``Bcast``), so all ranks hold bit-identical
arrays and the remedies below (which use masks computed from the positions) take the same
branches everywhere. ``inside_solid`` must be deterministic (same answer for the same input);
it is called a rank-independent number of times as well.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from fsi_cutfem.logging import get_logger

__all__ = ["advect", "ParticleSet", "VelocityFn", "InsideFn"]

log = get_logger(__name__)

VelocityFn = Callable[[np.ndarray, float], np.ndarray]
InsideFn = Callable[[np.ndarray, float], np.ndarray]

# Dormand-Prince 5(4) tableau (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODEs I,
# table 5.2). Row j of _A holds a_{j+1, 1..j}; _B is the 5th-order solution (= last row, FSAL),
# _E = b5 - b4 the embedded error estimate.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)

METHODS = ("rk4", "dopri5")


def _eval(velocity: VelocityFn, x: np.ndarray, t: float) -> np.ndarray:
    u = np.asarray(velocity(x, float(t)), dtype=float)
    if u.shape != x.shape:
        raise ValueError(f"velocity returned shape {u.shape}, expected {x.shape} (points (N, 2))")
    if not np.all(np.isfinite(u)):
        raise FloatingPointError(f"velocity returned non-finite values at t = {t}")
    return u


def _global_max(value: float, comm) -> float:
    if comm is None or comm.size == 1:
        return value
    from mpi4py import MPI

    return comm.allreduce(value, op=MPI.MAX)


def _rk4(x, velocity, t0, t1, n_sub, info):
    h = (t1 - t0) / n_sub
    for i in range(n_sub):
        t = t0 + i * h
        k1 = _eval(velocity, x, t)
        k2 = _eval(velocity, x + 0.5 * h * k1, t + 0.5 * h)
        k3 = _eval(velocity, x + 0.5 * h * k2, t + 0.5 * h)
        k4 = _eval(velocity, x + h * k3, t + h)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    info["n_steps"] += n_sub
    info["n_evals"] += 4 * n_sub
    info["h_last"] = h
    return x


def _dopri5(x, velocity, t0, t1, n_sub, rtol, atol, max_steps, comm, info):
    span = t1 - t0
    direction = 1.0 if span > 0 else -1.0
    t = t0
    k1 = _eval(velocity, x, t)
    info["n_evals"] += 1

    def scaled(v, sc):
        return _global_max(float(np.max(np.abs(v) / sc)) if v.size else 0.0, comm)

    if n_sub is not None:
        h = abs(span) / n_sub
    else:
        # Initial step after Hairer, Norsett & Wanner (II.4): h0 from |y|/|f|, refined with
        # one explicit Euler probe (one extra velocity call).
        sc = atol + rtol * np.abs(x)
        d0, d1 = scaled(x, sc), scaled(k1, sc)
        h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
        h0 = min(h0, abs(span))
        f1 = _eval(velocity, x + direction * h0 * k1, t + direction * h0)
        info["n_evals"] += 1
        d2 = scaled(f1 - k1, sc) / h0
        big = max(d1, d2)
        h1 = max(1e-6, h0 * 1e-3) if big <= 1e-15 else (0.01 / big) ** (1 / 5)
        h = min(100 * h0, h1, abs(span))
    h_min = 1e-14 * abs(span)
    rejected_last = False
    while direction * (t1 - t) > 0:
        if info["n_steps"] + info["n_rejected"] >= max_steps:
            raise RuntimeError(f"dopri5: max_steps = {max_steps} reached at t = {t} "
                               f"(t1 = {t1}); loosen rtol or raise max_steps")
        h = min(h, abs(t1 - t))
        # avoid a sliver of a last step
        if abs(t1 - t) - h < 1e-10 * abs(span):
            h = abs(t1 - t)
        hs = direction * h
        ks = [k1]
        for j in range(1, 7):
            a = _A[j]
            y = x.copy()
            for m, am in enumerate(a):
                if am != 0.0:
                    y += hs * am * ks[m]
            if j == 6:
                x_new = y
            ks.append(_eval(velocity, y, t + _C[j] * hs))
        info["n_evals"] += 6
        errv = np.zeros_like(x)
        for m, em in enumerate(_E):
            if em != 0.0:
                errv += hs * em * ks[m]
        sc = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
        err = scaled(errv, sc)
        if err <= 1.0:
            t = t1 if h == abs(t1 - t) else t + hs
            x = x_new
            k1 = ks[6]  # FSAL: f(t + h, y_{n+1})
            info["n_steps"] += 1
            info["h_last"] = h
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** (-0.2)))
            if rejected_last:
                fac = min(fac, 1.0)
            h *= fac
            rejected_last = False
        else:
            info["n_rejected"] += 1
            h *= max(0.2, 0.9 * err ** (-0.2))
            rejected_last = True
            if h < h_min:
                raise RuntimeError(f"dopri5: step size {h:.3e} underflow at t = {t}; the velocity "
                                   "is probably not smooth in time on this interval")
    return x


def advect(points: np.ndarray, velocity: VelocityFn, t0: float, t1: float, method: str = "rk4",
           n_sub: int | None = None, rtol: float = 1e-8, atol: float | None = None,
           max_steps: int = 100_000, comm=None, return_info: bool = False):
    """Integrate dx/dt = velocity(x, t) from t0 to t1 for all points at once.

    Args:
        points: (N, 2) start positions at ``t0`` (not modified).
        velocity: ``velocity(x (M, 2), t) -> (M, 2)``; called at the Runge-Kutta stage times.
        t0, t1: start and end time (``t1 < t0`` integrates backwards).
        method: ``"rk4"`` (fixed substeps) or ``"dopri5"`` (adaptive Dormand-Prince 5(4)).
        n_sub: rk4: number of equal substeps (default 1). dopri5: optional initial step
            ``|t1 - t0| / n_sub`` (default: automatic choice, one extra velocity call).
        rtol: dopri5 relative tolerance (positions).
        atol: dopri5 absolute tolerance in length units; default ``rtol * L`` with ``L`` the
            largest of the coordinate magnitudes and the point cloud's extent (or 1 if all zero),
            so the control is scale-invariant (works for metres as for dimensionless units).
        max_steps: dopri5 limit on accepted + rejected steps (RuntimeError beyond).
        comm: optional mpi4py communicator; dopri5 error norms are all-reduced (MAX) over it
            so every rank takes the same steps (see the module docstring).
        return_info: also return ``{"n_steps", "n_rejected", "n_evals", "h_last"}``.

    Returns:
        (N, 2) positions at ``t1`` (and the info dict if ``return_info``).
    """
    x = np.array(points, dtype=float, copy=True)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points contain non-finite coordinates")
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; allowed: {METHODS}")
    if n_sub is not None and (int(n_sub) != n_sub or n_sub < 1):
        raise ValueError(f"n_sub = {n_sub}; must be an integer >= 1 or None")
    if not (0.0 < rtol < 1.0):
        raise ValueError(f"rtol = {rtol}; allowed range (0, 1)")
    info = {"n_steps": 0, "n_rejected": 0, "n_evals": 0, "h_last": 0.0}
    t0, t1 = float(t0), float(t1)
    if x.shape[0] == 0 or t1 == t0:
        return (x, info) if return_info else x
    if method == "rk4":
        x = _rk4(x, velocity, t0, t1, 1 if n_sub is None else int(n_sub), info)
    else:
        if atol is None:
            scale = max(float(np.max(np.abs(x))), float(np.max(np.ptp(x, axis=0))))
            scale = _global_max(scale, comm)
            atol = rtol * (scale if scale > 0 else 1.0)
        elif atol <= 0:
            raise ValueError(f"atol = {atol}; must be > 0")
        x = _dopri5(x, velocity, t0, t1, None if n_sub is None else int(n_sub), rtol, atol,
                    max_steps, comm, info)
    return (x, info) if return_info else x


def _normalise_box(box) -> tuple[float, float, float, float]:
    b = np.asarray(box, dtype=float).reshape(-1)
    if b.size != 4:
        raise ValueError(f"box must be ((x0, x1), (y0, y1)) or (x0, x1, y0, y1), got {box!r}")
    x0, x1, y0, y1 = (float(v) for v in b)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"box {box!r}: need x0 < x1 and y0 < y1")
    return x0, x1, y0, y1


class ParticleSet:
    """Replicated tracer particles in the box [x0, x1] x [y0, y1] with optional moving solids.

    After every :meth:`advance` the positions are checked and violations are repaired; the
    counters ``violations`` (cumulative, per kind) and ``remedies`` (cumulative, per remedy)
    report how often. A particle should never leave the fluid: when it does, it is an
    integration error (too long a step) or an error of the discrete velocity (it is not
    exactly tangent to walls and to the moving interface), cf. the accumulation of particles
    on the cilium and the floor in thesis section 3.4 (figure 3.5).

    Remedies, in this order:

    1. **left the box** (``violations["left_box"]``): projected to the nearest point of the box
       (coordinate clipping; ``remedies["clipped"]``).
    2. **inside a solid at t1** (``violations["in_solid"]``, needs ``inside_solid``): the step of
       just those particles is re-integrated from their previous (valid) positions with the
       substep halved, up to ``max_halvings`` = 8 times (RK4 with ``n_base * 2**k`` substeps,
       ``n_base`` = the rk4 ``n_sub`` or dopri5's number of accepted steps); a particle that is
       outside after the k-th halving counts as ``remedies["reintegrated"]``.
    3. **still inside**: pushed out along the ray from its position towards its previous
       (last valid) position: the first outside point on that ray (searched at s = 1, 2, 4, ...
       times the distance to the previous position, then bisected to ``push_tol``) replaces it,
       so it ends within ``push_tol`` outside the solid boundary (``remedies["pushed_out"]``).
       If no outside point is found on the ray (or the particle did not move), it stays where it
       is and is counted in ``remedies["unresolved"]`` (logged as a warning).

    Args:
        points: (N, 2) initial positions (copied); must lie in the box.
        box: ``((x0, x1), (y0, y1))`` or ``(x0, x1, y0, y1)``.
        inside_solid: optional ``inside_solid(x (M, 2), t) -> bool (M,)``.
        species: optional integer label per particle (default all 0); carried along.
        comm: optional mpi4py communicator; rank 0's arrays are broadcast at construction and
            after each integration stage so all ranks hold identical arrays.
        max_halvings: number of substep halvings of remedy 2 (default 8).
        push_tol: bisection tolerance of remedy 3 in length units (default 1e-10 x box diagonal).
        t: time of the initial positions (only stored, ``self.t`` advances with ``advance``).
    """

    VIOLATION_KINDS = ("left_box", "in_solid")
    REMEDY_KINDS = ("clipped", "reintegrated", "pushed_out", "unresolved")

    def __init__(self, points: np.ndarray, box, inside_solid: InsideFn | None = None,
                 species: np.ndarray | None = None, comm=None, max_halvings: int = 8,
                 push_tol: float | None = None, t: float = 0.0):
        self.box = _normalise_box(box)
        x = np.array(points, dtype=float, copy=True)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"points must have shape (N, 2), got {x.shape}")
        self.comm = comm
        self.points = np.ascontiguousarray(x)
        self._sync(self.points)
        n_out = int(np.count_nonzero(~self._in_box(self.points)))
        if n_out:
            raise ValueError(f"{n_out} of {len(x)} initial points lie outside the box {self.box}")
        if species is None:
            sp = np.zeros(len(x), dtype=np.int64)
        else:
            sp = np.array(species, dtype=np.int64, copy=True).reshape(-1)
            if sp.shape[0] != x.shape[0]:
                raise ValueError(f"species has {sp.shape[0]} entries for {x.shape[0]} points")
        self.species = np.ascontiguousarray(sp)
        self._sync(self.species)
        self.inside_solid = inside_solid
        if int(max_halvings) != max_halvings or max_halvings < 0:
            raise ValueError(f"max_halvings = {max_halvings}; must be an integer >= 0")
        self.max_halvings = int(max_halvings)
        x0, x1, y0, y1 = self.box
        diag = math.hypot(x1 - x0, y1 - y0)
        self.push_tol = 1e-10 * diag if push_tol is None else float(push_tol)
        if self.push_tol <= 0:
            raise ValueError(f"push_tol = {push_tol}; must be > 0")
        self.t = float(t)
        self.violations = dict.fromkeys(self.VIOLATION_KINDS, 0)
        self.remedies = dict.fromkeys(self.REMEDY_KINDS, 0)

    # -- helpers ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.points.shape[0]

    def _sync(self, arr: np.ndarray) -> None:
        if self.comm is not None and self.comm.size > 1:
            self.comm.Bcast(arr, root=0)

    def _in_box(self, x: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1 = self.box
        return (x[:, 0] >= x0) & (x[:, 0] <= x1) & (x[:, 1] >= y0) & (x[:, 1] <= y1)

    def _clip(self, x: np.ndarray) -> None:
        x0, x1, y0, y1 = self.box
        np.clip(x[:, 0], x0, x1, out=x[:, 0])
        np.clip(x[:, 1], y0, y1, out=x[:, 1])

    def _inside(self, x: np.ndarray, t: float, fn: InsideFn) -> np.ndarray:
        if x.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        m = np.asarray(fn(x, float(t)), dtype=bool).reshape(-1)
        if m.shape[0] != x.shape[0]:
            raise ValueError(f"inside_solid returned {m.shape[0]} values for {x.shape[0]} points")
        return m

    def is_identical_across_ranks(self) -> bool:
        """True if every rank holds the same positions and species (collective)."""
        if self.comm is None or self.comm.size == 1:
            return True
        ref_x = self.points.copy()
        ref_s = self.species.copy()
        self.comm.Bcast(ref_x, root=0)
        self.comm.Bcast(ref_s, root=0)
        ok = bool(np.array_equal(ref_x, self.points) and np.array_equal(ref_s, self.species))
        return bool(self.comm.allreduce(int(ok), op=_mpi_min()) == 1)

    # -- time step -------------------------------------------------------------------------
    def advance(self, velocity: VelocityFn, t0: float, t1: float, method: str = "rk4",
                n_sub: int | None = None, rtol: float = 1e-8, atol: float | None = None,
                inside_solid: InsideFn | None = None) -> dict:
        """Advect all particles from t0 to t1, then detect and repair violations.

        Args:
            velocity, t0, t1, method, n_sub, rtol, atol: as in :func:`advect`.
            inside_solid: overrides the set's ``inside_solid`` for this step (e.g. a callable
                built for the solid configuration at t1).

        Returns:
            This step's counts: ``left_box``, ``in_solid`` (violations) and ``clipped``,
            ``reintegrated``, ``pushed_out``, ``unresolved`` (remedies), plus ``n_steps``,
            ``n_evals`` of the main integration.
        """
        fn = self.inside_solid if inside_solid is None else inside_solid
        prev = self.points
        new, info = advect(prev, velocity, t0, t1, method=method, n_sub=n_sub, rtol=rtol,
                           atol=atol, comm=self.comm, return_info=True)
        new = np.ascontiguousarray(new)
        self._sync(new)
        rep = dict.fromkeys(self.VIOLATION_KINDS + self.REMEDY_KINDS, 0)
        rep["n_steps"], rep["n_evals"] = info["n_steps"], info["n_evals"]

        out = ~self._in_box(new)
        rep["left_box"] = rep["clipped"] = int(np.count_nonzero(out))
        self._clip(new)

        if fn is not None:
            idx = np.flatnonzero(self._inside(new, t1, fn))
            rep["in_solid"] = int(idx.size)
            n_base = max(1, info["n_steps"]) if method == "dopri5" else (n_sub or 1)
            for k in range(1, self.max_halvings + 1):
                if idx.size == 0:
                    break
                sub = np.ascontiguousarray(advect(prev[idx], velocity, t0, t1, method="rk4",
                                                  n_sub=n_base * 2 ** k))
                self._sync(sub)
                self._clip(sub)
                new[idx] = sub
                still = self._inside(sub, t1, fn)
                rep["reintegrated"] += int(np.count_nonzero(~still))
                idx = idx[still]
            if idx.size:
                pushed, unresolved = self._push_out(new[idx], prev[idx], t1, fn)
                new[idx] = pushed
                rep["pushed_out"] = int(idx.size - np.count_nonzero(unresolved))
                rep["unresolved"] = int(np.count_nonzero(unresolved))
                if rep["unresolved"]:
                    log.warning("ParticleSet: %d particle(s) remain inside a solid at t = %g "
                                "(no outside point on the ray to the previous position)",
                                rep["unresolved"], t1)

        self.points = new
        self.t = float(t1)
        for k in self.VIOLATION_KINDS:
            self.violations[k] += rep[k]
        for k in self.REMEDY_KINDS:
            self.remedies[k] += rep[k]
        if rep["left_box"] or rep["in_solid"]:
            log.debug("ParticleSet step %g -> %g: %s", t0, t1, rep)
        return rep

    def _push_out(self, p: np.ndarray, q: np.ndarray, t: float, fn: InsideFn):
        """Move points p (inside) along p + s (q - p), s > 0, to just outside; see class doc."""
        d = q - p
        dist = np.hypot(d[:, 0], d[:, 1])
        x0, x1, y0, y1 = self.box
        diag = math.hypot(x1 - x0, y1 - y0)
        movable = dist > 0
        s_in = np.zeros(len(p))
        s_out = np.full(len(p), np.inf)
        # geometric search s = 1, 2, 4, ... until every movable point found an outside point
        # or the ray is longer than the box diagonal (the number of calls depends only on the
        # replicated data, so it is the same on every rank)
        s = 1.0
        todo = movable.copy()
        while np.any(todo):
            ii = np.flatnonzero(todo)
            y = p[ii] + s * d[ii]
            self._clip(y)
            ins = self._inside(y, t, fn)
            s_out[ii[~ins]] = s
            s_in[ii[ins]] = s
            todo[ii[~ins]] = False
            todo &= s * dist < 2.0 * diag
            s *= 2.0
        found = np.isfinite(s_out)
        ii = np.flatnonzero(found)
        for _ in range(200):
            if ii.size == 0 or np.max((s_out[ii] - s_in[ii]) * dist[ii]) <= self.push_tol:
                break
            sm = 0.5 * (s_in[ii] + s_out[ii])
            y = p[ii] + sm[:, None] * d[ii]
            self._clip(y)
            ins = self._inside(y, t, fn)
            s_in[ii[ins]] = sm[ins]
            s_out[ii[~ins]] = sm[~ins]
        res = p.copy()
        res[ii] = p[ii] + s_out[ii][:, None] * d[ii]
        res = np.ascontiguousarray(res)
        self._clip(res)
        self._sync(res)
        # the clip can only matter where the ray was cut by the box; check the final positions
        still = self._inside(res, t, fn)
        return res, ~found | still


def _mpi_min():
    from mpi4py import MPI

    return MPI.MIN
