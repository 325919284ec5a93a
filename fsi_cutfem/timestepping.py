"""Time-step control for the inertialess FSI (thesis sections 5.1.1 and 5.4).

An actuated cilium first moves on the fast viscous time scale eta / (f0 L) (the force is
balanced by drag alone while the solid is stress free), then on the slow scales t3 = eta / G_s
and the actuation period. A fixed step small enough for the start wastes most of the run, so
the default is an adaptive step controlled by

* the interface motion per step: the largest solid-node displacement in a step must stay below
  ``tolerance x thickness`` (a step that moves more than 1.5 x that is rejected and repeated
  with a smaller step; otherwise the next step is scaled by 0.9 x target / move, limited to
  [0.5, growth]);
* the Newton behaviour: a step that fails to converge is rejected and halved; a step that
  needs more than ``newton_target`` iterations does not let the step grow.

Steps are shortened so that output times (fields, checkpoints) and the switch times of the
actuation (:meth:`fsi_cutfem.actuation.ForceProgram.next_switch`: a force that jumps, e.g.
between the strokes of a two-stroke force) are hit exactly (:meth:`StepController.next_time`),
so that a jump of the load is never smeared over a step. After such a jump the adaptive step
starts again from the first step ``dt`` (:meth:`StepController.restart`): an inertialess
cilium's velocity jumps with the load, and the fast viscous time scale eta / (f0 L) of the
start (thesis section 5.1.1) is back.

Step factors are rounded down to powers of 2^(1/8) (steps ~4 % shorter on average). A factor
computed from the motion inherits the Newton stopping error of the step (~1e-6 relative);
unrounded, the step sequence of a run then differs by that much between rank counts (or runs),
and the results differ by it times the time-discretisation error. Rounded, two runs take the
same steps unless a factor lies within that error of a level (measured on the default
scene: serial and 2 ranks take identical steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["StepController", "StepTooSmallError", "quantize"]


#: step factors are rounded down to integer powers of 2 ** (1 / LEVELS_PER_OCTAVE)
LEVELS_PER_OCTAVE = 8


def quantize(fac: float) -> float:
    """``fac`` rounded down to an integer power of 2^(1/LEVELS_PER_OCTAVE) (exact levels,
    e.g. 0.5 and 1, map to themselves)."""
    k = math.floor(LEVELS_PER_OCTAVE * math.log2(fac) + 1e-9)
    return 2.0 ** (k / LEVELS_PER_OCTAVE)


class StepTooSmallError(RuntimeError):
    """The controller would need a step below ``dt_min``."""


@dataclass
class StepController:
    """Propose, accept or reject time steps.

    Args:
        dt: first (or, with ``adaptive=False``, every) step [s].
        adaptive: control the step (True) or keep it fixed.
        tolerance: largest solid displacement per step, as a fraction of ``length_scale``.
        length_scale: the cilium thickness [m] (the smallest feature the cut must follow).
        dt_min, dt_max: bounds [s].
        growth: largest factor between consecutive steps.
        newton_target: iterations above which the step is not allowed to grow.
    """

    dt: float
    adaptive: bool = True
    tolerance: float = 0.05
    length_scale: float = 1.0
    dt_min: float = 0.0
    dt_max: float = math.inf
    growth: float = 1.5
    newton_target: int = 6
    rejected: int = 0

    def __post_init__(self):
        self.dt_first = self.dt
        for k in ("dt", "tolerance", "length_scale", "growth"):
            v = getattr(self, k)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"StepController.{k} must be positive and finite, got {v}")
        if not (0 <= self.dt_min <= self.dt <= self.dt_max):
            raise ValueError(f"need dt_min <= dt <= dt_max, got {self.dt_min}, {self.dt}, "
                             f"{self.dt_max}")

    @property
    def target(self) -> float:
        return self.tolerance * self.length_scale

    def propose(self, t: float, t_stop: float) -> float:
        """Step from t, shortened to land on t_stop (and not leaving a sliver before it)."""
        dt = self.dt
        rest = t_stop - t
        if rest <= dt * (1 + 1e-9):
            return rest
        if rest < 1.5 * dt:  # two comparable steps instead of one full and a sliver
            return 0.5 * rest
        return dt

    def next_time(self, t: float, t_stop: float) -> float:
        """End time of the next step from t: :meth:`propose`'s step, and exactly ``t_stop``
        (not t + (t_stop - t), which may differ from it by round-off) when it lands there."""
        dt = self.propose(t, t_stop)
        return t_stop if dt == t_stop - t else t + dt

    def accept(self, move: float, iterations: int, dt_used: float) -> bool:
        """After a converged step of size dt_used: True to accept; updates the next dt."""
        if not self.adaptive:
            return True
        target = self.target
        if move > 1.5 * target and dt_used > self.dt_min * (1 + 1e-12):
            self.rejected += 1
            self._set(dt_used * quantize(max(0.2, 0.9 * target / move)))
            return False
        fac = 0.9 * target / max(move, 1e-300)
        fac = quantize(min(max(fac, 0.5), self.growth))
        if iterations > self.newton_target:
            fac = min(fac, 1.0)
        # a step shortened to hit an output time must not shrink the controller's step
        self._set(max(dt_used, self.dt) * fac if dt_used < self.dt else dt_used * fac)
        return True

    def restart(self) -> None:
        """After a jump of the load (adaptive only): the next step is at most the first one,
        ``dt`` as constructed (the controller grows it again from there)."""
        if self.adaptive:
            self._set(min(self.dt, self.dt_first))

    def failed(self, dt_used: float) -> None:
        """After a Newton failure: halve (raises StepTooSmallError below dt_min)."""
        self.rejected += 1
        if not self.adaptive:
            raise StepTooSmallError(
                f"Newton failed with the fixed step dt = {dt_used:.3g} s: reduce time.dt or set "
                "time.adaptive = true")
        if dt_used <= self.dt_min * (1 + 1e-12):
            raise StepTooSmallError(
                f"Newton failed with dt = {dt_used:.3g} s <= dt_min = {self.dt_min:.3g} s: lower "
                "time.dt_min, refine the mesh near the cilium, or reduce the actuation force")
        self._set(0.5 * dt_used)

    def _set(self, dt: float) -> None:
        self.dt = min(max(dt, self.dt_min), self.dt_max)

    def state(self) -> dict:
        return {"dt": self.dt, "rejected": self.rejected}

    def load(self, st: dict) -> None:
        self.dt = float(st["dt"])
        self.rejected = int(st["rejected"])
