"""Declarative actuation force programs for the cilia, evaluated at time t.

A force program is built from a plain dict (e.g. read from a scene TOML) by
:func:`force_program` and evaluated by the solid at each time level. Every program is the sum of
a spatially uniform body force ``uniform(t)`` (N m^-3, a 2-vector) and an optional
electrostatic parallel-plate force whose strength ``electrostatic(t)`` = eps dV^2 / (2 T_c)
(N m^-1) multiplies ``-e_y / h^2`` with h the current gap to the floor (thesis eq. 3.6; the
h-dependence is a UFL expression in :func:`fsi_cutfem.forms.solid.electrostatic_body_force`).

Programs (``type`` key; all other keys listed with their allowed range):

- ``"none"``: no force.
- ``"constant"``: ``f`` = [fx, fy] (N m^-3, finite), always on.
- ``"step"`` (thesis eq. 5.1): ``f0`` (N m^-3, finite), ``direction`` = [ex, ey] (non-zero,
  normalised; default [1, 0]), ``t0`` (s, default 0): f = 0 for t <= t0, f0 e for t > t0.
- ``"rotating"`` (thesis eq. 5.2): ``f0`` (N m^-3, finite), ``omega`` (Hz, >= 0),
  ``phase`` (rad, default 0): f = f0 (cos(2 pi omega t + phase), -sin(2 pi omega t + phase)).
- ``"two_stroke"`` (thesis section 7.1): ``f1`` (N m^-3, > 0), ``dt1`` (s, > 0), ``dt2``
  (s, > 0), optional ``f2`` (N m^-3, must equal f1 dt1 / dt2 to 1e-9 relative, the thesis'
  f1/f2 = dt2/dt1), ``direction`` = [ex, ey] of the forward stroke (non-zero, normalised;
  default [1, 0], the thesis' horizontal force), ``t0`` (s, default 0): periodic with period
  dt1 + dt2 from t0, forward stroke +f1 e on (t0 + k P, t0 + k P + dt1], return stroke -f2 e
  on (t0 + k P + dt1, t0 + (k+1) P] (zero net impulse); zero for t <= t0.
- ``"electrostatic"`` (thesis eq. 3.6): ``epsilon`` (F m^-1, > 0), ``voltage`` (V, finite),
  ``thickness`` T_c (m, > 0), ``floor_y`` (m, default 0), ``dielectric`` (m, >= 0, default 0),
  ``h_min`` (m, > 0, default 1e-3 * thickness), ``schedule`` = list of [t_on, t_off] intervals
  with t_on < t_off (default: always on); on for t_on < t <= t_off.
- ``"sum"``: ``terms`` = list of program dicts (at most one electrostatic term).

Invalid input raises ``ValueError`` naming the key and the allowed range.

Switch times. ``step``, ``two_stroke`` and a scheduled ``electrostatic`` force jump at known
times; :meth:`ForceProgram.next_switch` gives the next one, so that a time stepper can end a
step there instead of smearing the jump over a step. The intervals are closed on the right:
at a switch time the program returns the force *before* the jump, which is the load of a
backward-Euler step ending there (the loads of a step are evaluated at its end time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ForceProgram", "ElectrostaticGeometry", "force_program", "PROGRAM_TYPES",
           "SWITCH_RTOL"]

PROGRAM_TYPES = ("none", "constant", "step", "rotating", "two_stroke", "electrostatic", "sum")

#: times closer than this (relative to the program's time scale: the period of a two-stroke
#: force, else max(|t|, |t_switch|)) to a switch time count as the switch time
SWITCH_RTOL = 1e-9


def _first_after(times, t: float) -> float:
    """Smallest of ``times`` after t beyond round-off (SWITCH_RTOL relative), else inf."""
    later = [b for b in times if b - t > SWITCH_RTOL * max(abs(b), abs(t), 1e-300)]
    return min(later, default=math.inf)


@dataclass(frozen=True)
class ElectrostaticGeometry:
    """Geometry of the parallel-plate force: floor height, dielectric layer, gap cap (m)."""

    floor_y: float = 0.0
    dielectric: float = 0.0
    h_min: float = 1e-9


class ForceProgram:
    """A time-dependent actuation force; subclasses implement ``uniform`` and ``electrostatic``.

    Attributes:
        spec: the validated dict the program was built from (defaults filled in).
        geometry: :class:`ElectrostaticGeometry` if the program has an electrostatic part, else
            ``None``.
    """

    geometry: ElectrostaticGeometry | None = None

    def __init__(self, spec: dict):
        self.spec = dict(spec)

    def uniform(self, t: float) -> np.ndarray:
        """Spatially uniform body force at time t (N m^-3), shape (2,)."""
        return np.zeros(2)

    def electrostatic(self, t: float) -> float:
        """Electrostatic strength eps dV^2 / (2 T_c) at time t (N m^-1); 0 when off."""
        return 0.0

    def next_switch(self, t: float) -> float:
        """The first time after ``t`` at which the force jumps (s); ``inf`` if there is none.

        A switch within round-off of ``t`` (:data:`SWITCH_RTOL` of the program's time scale)
        counts as reached: the next one is returned, never a sliver after ``t``.
        """
        return math.inf

    def __call__(self, t: float) -> tuple[np.ndarray, float]:
        return self.uniform(t), self.electrostatic(t)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec})"


# ---------------------------------------------------------------------------------------------
# validation helpers

def _ctx(kind: str) -> str:
    return f"force program {kind!r}"


def _check_keys(spec: dict, kind: str, required: tuple, optional: tuple) -> None:
    allowed = set(required) | set(optional) | {"type"}
    for k in spec:
        if k not in allowed:
            raise ValueError(f"{_ctx(kind)}: unknown key {k!r}; allowed keys are "
                             f"{sorted(allowed - {'type'})}")
    for k in required:
        if k not in spec:
            raise ValueError(f"{_ctx(kind)}: missing required key {k!r}")


def _num(spec: dict, key: str, kind: str, default=None, lo=None, lo_strict=False) -> float:
    if key not in spec:
        if default is None:
            raise ValueError(f"{_ctx(kind)}: missing required key {key!r}")
        return float(default)
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{_ctx(kind)}: key {key!r} must be a real number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{_ctx(kind)}: key {key!r} must be finite, got {v}")
    if lo is not None and (v <= lo if lo_strict else v < lo):
        rng = f"> {lo}" if lo_strict else f">= {lo}"
        raise ValueError(f"{_ctx(kind)}: key {key!r} must be {rng}, got {v}")
    return v


def _vec2(spec: dict, key: str, kind: str, default=None, nonzero=False) -> np.ndarray:
    v = spec.get(key, default)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{_ctx(kind)}: key {key!r} must be a list of two finite numbers, "
                         f"got {v!r}")
    if nonzero and np.linalg.norm(a) == 0.0:
        raise ValueError(f"{_ctx(kind)}: key {key!r} must be a non-zero vector")
    return a


# ---------------------------------------------------------------------------------------------
# programs

class _NoForce(ForceProgram):
    pass


class _Constant(ForceProgram):
    def __init__(self, spec):
        _check_keys(spec, "constant", ("f",), ())
        self.f = _vec2(spec, "f", "constant")
        super().__init__({"type": "constant", "f": self.f.tolist()})

    def uniform(self, t):
        return self.f.copy()


class _Step(ForceProgram):
    """Thesis eq. 5.1: f = 0 for t <= t0, f0 e for t > t0."""

    def __init__(self, spec):
        _check_keys(spec, "step", ("f0",), ("direction", "t0"))
        self.f0 = _num(spec, "f0", "step")
        e = _vec2(spec, "direction", "step", default=[1.0, 0.0], nonzero=True)
        self.e = e / np.linalg.norm(e)
        self.t0 = _num(spec, "t0", "step", default=0.0)
        super().__init__({"type": "step", "f0": self.f0, "direction": self.e.tolist(),
                          "t0": self.t0})

    def uniform(self, t):
        return self.f0 * self.e if t > self.t0 else np.zeros(2)

    def next_switch(self, t):
        return _first_after([self.t0], t)


class _Rotating(ForceProgram):
    """Thesis eq. 5.2: f = f0 (cos(2 pi omega t), -sin(2 pi omega t))."""

    def __init__(self, spec):
        _check_keys(spec, "rotating", ("f0", "omega"), ("phase",))
        self.f0 = _num(spec, "f0", "rotating")
        self.omega = _num(spec, "omega", "rotating", lo=0.0)
        self.phase = _num(spec, "phase", "rotating", default=0.0)
        super().__init__({"type": "rotating", "f0": self.f0, "omega": self.omega,
                          "phase": self.phase})

    def uniform(self, t):
        a = 2.0 * math.pi * self.omega * t + self.phase
        return self.f0 * np.array([math.cos(a), -math.sin(a)])


class _TwoStroke(ForceProgram):
    """Thesis section 7.1: +f1 e for dt1, then -f2 e for dt2, f1 dt1 = f2 dt2, periodic.

    Attributes: ``f1``, ``f2`` (N m^-3), ``dt1``, ``dt2``, ``period`` = dt1 + dt2, ``t0`` (s),
    ``e`` (unit forward direction).
    """

    def __init__(self, spec):
        k = "two_stroke"
        _check_keys(spec, k, ("f1", "dt1", "dt2"), ("f2", "t0", "direction"))
        self.f1 = _num(spec, "f1", k, lo=0.0, lo_strict=True)
        self.dt1 = _num(spec, "dt1", k, lo=0.0, lo_strict=True)
        self.dt2 = _num(spec, "dt2", k, lo=0.0, lo_strict=True)
        self.t0 = _num(spec, "t0", k, default=0.0)
        e = _vec2(spec, "direction", k, default=[1.0, 0.0], nonzero=True)
        self.e = e / np.linalg.norm(e)
        f2 = self.f1 * self.dt1 / self.dt2
        if "f2" in spec:
            given = _num(spec, "f2", k, lo=0.0, lo_strict=True)
            if abs(given - f2) > 1e-9 * f2:
                raise ValueError(f"{_ctx(k)}: key 'f2' must equal f1*dt1/dt2 = {f2} "
                                 f"(f1/f2 = dt2/dt1, thesis section 7.1), got {given}")
        self.f2 = f2
        self.period = self.dt1 + self.dt2
        self._a = self.dt1 / self.period      # forward stroke, in periods
        super().__init__({"type": k, "f1": self.f1, "f2": self.f2, "dt1": self.dt1,
                          "dt2": self.dt2, "t0": self.t0, "direction": self.e.tolist()})

    def forward(self, t: float) -> bool | None:
        """True in a forward stroke, False in a return stroke, None before t0 (the stroke
        whose interval (start, end] holds t; within SWITCH_RTOL periods of a switch, the
        stroke that ends there)."""
        x = (t - self.t0) / self.period
        if x <= SWITCH_RTOL:
            return None
        s = x - (math.ceil(x - SWITCH_RTOL) - 1)  # phase in (0, 1] (up to the tolerance)
        return s <= self._a + SWITCH_RTOL

    def uniform(self, t):
        fwd = self.forward(t)
        if fwd is None:
            return np.zeros(2)
        return self.f1 * self.e if fwd else -self.f2 * self.e

    def next_switch(self, t):
        x = (t - self.t0) / self.period
        if x < -SWITCH_RTOL:
            return self.t0
        k = math.floor(x + SWITCH_RTOL)  # the period that holds t (k + 1 > x + tol)
        c = k + self._a                   # its switch to the return stroke ...
        if c <= x + SWITCH_RTOL:
            c = k + 1.0                   # ... or the next forward stroke
        return self.t0 + c * self.period


class _Electrostatic(ForceProgram):
    """Thesis eq. 3.6: f = -eps/(2 T_c) (dV/h)^2 e_y, switched by a schedule."""

    def __init__(self, spec):
        k = "electrostatic"
        _check_keys(spec, k, ("epsilon", "voltage", "thickness"),
                    ("floor_y", "dielectric", "h_min", "schedule"))
        self.epsilon = _num(spec, "epsilon", k, lo=0.0, lo_strict=True)
        self.voltage = _num(spec, "voltage", k)
        self.thickness = _num(spec, "thickness", k, lo=0.0, lo_strict=True)
        floor_y = _num(spec, "floor_y", k, default=0.0)
        dielectric = _num(spec, "dielectric", k, default=0.0, lo=0.0)
        h_min = _num(spec, "h_min", k, default=1e-3 * self.thickness, lo=0.0, lo_strict=True)
        self.geometry = ElectrostaticGeometry(floor_y, dielectric, h_min)
        sched = spec.get("schedule", None)
        if sched is None:
            self.schedule = None
        else:
            try:
                arr = np.asarray(sched, dtype=float)
            except (TypeError, ValueError):
                arr = None
            if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0 \
                    or not np.all(np.isfinite(arr)) or np.any(arr[:, 0] >= arr[:, 1]):
                raise ValueError(f"{_ctx(k)}: key 'schedule' must be a non-empty list of "
                                 f"[t_on, t_off] pairs of finite times with t_on < t_off, "
                                 f"got {sched!r}")
            self.schedule = arr
        self.strength = self.epsilon * self.voltage**2 / (2.0 * self.thickness)
        super().__init__({"type": k, "epsilon": self.epsilon, "voltage": self.voltage,
                          "thickness": self.thickness, "floor_y": floor_y,
                          "dielectric": dielectric, "h_min": h_min,
                          "schedule": None if sched is None else self.schedule.tolist()})

    def is_on(self, t: float) -> bool:
        """True if the voltage is applied at time t."""
        if self.schedule is None:
            return True
        return bool(np.any((self.schedule[:, 0] < t) & (t <= self.schedule[:, 1])))

    def electrostatic(self, t):
        return self.strength if self.is_on(t) else 0.0

    def next_switch(self, t):
        return math.inf if self.schedule is None else _first_after(self.schedule.ravel(), t)


class _Sum(ForceProgram):
    def __init__(self, spec):
        _check_keys(spec, "sum", ("terms",), ())
        terms = spec["terms"]
        if not isinstance(terms, (list, tuple)) or len(terms) == 0:
            raise ValueError(f"{_ctx('sum')}: key 'terms' must be a non-empty list of "
                             f"program dicts, got {terms!r}")
        self.terms = [force_program(t) for t in terms]
        geos = [t.geometry for t in self.terms if t.geometry is not None]
        if len(geos) > 1:
            raise ValueError(f"{_ctx('sum')}: key 'terms' may hold at most one electrostatic "
                             f"program, got {len(geos)}")
        self.geometry = geos[0] if geos else None
        super().__init__({"type": "sum", "terms": [t.spec for t in self.terms]})

    def uniform(self, t):
        return sum((p.uniform(t) for p in self.terms), np.zeros(2))

    def electrostatic(self, t):
        return sum(p.electrostatic(t) for p in self.terms)

    def next_switch(self, t):
        return min(p.next_switch(t) for p in self.terms)


_BUILDERS = {"none": _NoForce, "constant": _Constant, "step": _Step, "rotating": _Rotating,
             "two_stroke": _TwoStroke, "electrostatic": _Electrostatic, "sum": _Sum}


def force_program(spec: dict | ForceProgram | None) -> ForceProgram:
    """Build a force program from a declarative dict (see the module docstring).

    Args:
        spec: dict with a ``type`` key in :data:`PROGRAM_TYPES`, an existing program (returned
            as is) or ``None`` (no force).

    Raises:
        ValueError: unknown type or key, missing key, or a value outside its allowed range.
    """
    if spec is None:
        return _NoForce({"type": "none"})
    if isinstance(spec, ForceProgram):
        return spec
    if not isinstance(spec, dict):
        raise ValueError(f"force program must be a dict with a 'type' key, got {spec!r}")
    kind = spec.get("type")
    if kind not in _BUILDERS:
        raise ValueError(f"force program key 'type' must be one of {PROGRAM_TYPES}, "
                         f"got {kind!r}")
    if kind == "none":
        _check_keys(spec, "none", (), ())
        return _NoForce({"type": "none"})
    return _BUILDERS[kind](spec)
