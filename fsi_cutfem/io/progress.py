"""Progress of a run: a terminal bar that log lines do not break, and an ETA seeded by the cost
model of ``fsi-cutfem info``.

The bar is `tqdm <https://tqdm.github.io>`_'s; while it is shown, the console handler of the
``fsi_cutfem`` loggers is redirected through ``tqdm.write`` (``tqdm.contrib.logging``), which
clears the bar, prints the record on its own line and redraws the bar below it. On a stream
that is not a terminal (CI, output redirected to a file) no bar is drawn: a plain line is
printed every ``interval`` seconds and at the end. Only the caller decides the rank: the runner
makes one on rank 0 only.

ETA. ``fsi-cutfem info`` estimates a run's cost as (steps) x (Newton iterations per step, 4) x
(cost of one Newton iteration), the steps being ``end / dt_max`` for an adaptive run
(:func:`cost_estimate`). Extrapolating the elapsed time linearly in simulated time instead
overestimates badly at the start, where the adaptive steps are small (the default scene's
first ETA was about 20x the run's length). :class:`EtaEstimator` starts from the cost model,
with the iteration cost and the iterations per step measured on the steps taken so far, and
blends in the linear extrapolation of the measured wall time as the run advances.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time

__all__ = ["NEWTON_ITERATIONS_PRIOR", "model_step", "cost_estimate", "EtaEstimator",
           "RunProgress"]

#: Newton iterations per step assumed before any step is measured (the default scene takes
#: about 2.5 on average, more in its start-up phase)
NEWTON_ITERATIONS_PRIOR = 4.0


def model_step(time_cfg: dict) -> float:
    """The step size of the cost model, s: ``dt_max`` for an adaptive run, ``dt`` else."""
    return float(time_cfg["dt_max"] if time_cfg["adaptive"] else time_cfg["dt"])


def cost_estimate(time_cfg: dict, iteration_cost_s: float, t_from: float = 0.0) -> dict:
    """The cost model of ``fsi-cutfem info``: steps x iterations per step x iteration cost.

    Args:
        time_cfg: the scene's validated ``time`` table (``end``, ``dt``, ``dt_max``,
            ``adaptive``).
        iteration_cost_s: wall time of one Newton iteration (assembly, factorisation,
            solve), s.
        t_from: simulated time already done, s.

    Returns:
        ``{"steps": expected remaining steps, "seconds": expected remaining wall time}``; an
        adaptive run is assumed to step at ``dt_max`` (it takes more, smaller steps in its
        start-up phase, so this is a lower bound on the steps).
    """
    steps = max(float(time_cfg["end"]) - t_from, 0.0) / model_step(time_cfg)
    return {"steps": steps, "seconds": steps * NEWTON_ITERATIONS_PRIOR * iteration_cost_s}


class EtaEstimator:
    """Remaining wall time of a run from the cost model and the steps measured so far.

    With ``n`` steps of this invocation taking ``W`` s and ``I`` Newton iterations from
    simulated time ``t0`` to ``t``, the model predicts
    ``(t_end - t) / dt_model * i_step * W / I`` (``i_step`` blends the prior
    :data:`NEWTON_ITERATIONS_PRIOR`, weight ``prior_steps``, with the measured ``I / n``) and
    the extrapolation ``W (t_end - t) / (t - t0)``; the ETA is their blend with weight
    ``w = (t - t0) / (t_end - t0)`` on the extrapolation.

    Args:
        t0: simulated time at the start of this invocation, s.
        t_end: end time, s.
        dt_model: step size of the model, s (:func:`model_step`).
        prior_steps: weight of the prior iterations per step, in steps.
    """

    def __init__(self, t0: float, t_end: float, dt_model: float, prior_steps: float = 3.0):
        self.t0, self.t_end, self.dt_model = float(t0), float(t_end), float(dt_model)
        self.prior_steps = float(prior_steps)
        self.t, self.steps, self.iterations, self.wall = self.t0, 0, 0, 0.0

    def update(self, t: float, newton: int, wall: float) -> None:
        """Record one accepted step: time reached (s), its Newton iterations, and the wall
        time (s) elapsed since ``t0`` (so rejected attempts and output count)."""
        self.t, self.wall = float(t), float(wall)
        self.steps += 1
        self.iterations += max(int(newton), 1)

    def eta(self) -> float:
        """Remaining wall time, s (nan before the first step)."""
        if self.steps == 0:
            return float("nan")
        rest = max(self.t_end - self.t, 0.0)
        per_it = self.wall / self.iterations
        its = ((NEWTON_ITERATIONS_PRIOR * self.prior_steps + self.iterations)
               / (self.prior_steps + self.steps))
        model = rest / self.dt_model * its * per_it
        span = self.t_end - self.t0
        w = min(max((self.t - self.t0) / span, 0.0), 1.0) if span > 0 else 1.0
        extrap = self.wall * rest / (self.t - self.t0) if self.t > self.t0 else model
        return (1 - w) * model + w * extrap


class RunProgress:
    """Progress display of one run invocation (use on one rank only).

    Args:
        t0: simulated time at the start, s.
        t_end: end time, s.
        dt_model: step size of the ETA model, s (see :class:`EtaEstimator`).
        stream: where to write (default ``sys.stderr``).
        interval: seconds between plain lines when ``stream`` is not a terminal.
        logger: logger whose console handler is redirected while the bar is shown.
    """

    def __init__(self, t0: float, t_end: float, dt_model: float, stream=None,
                 interval: float = 30.0, logger: str = "fsi_cutfem"):
        self.stream = stream if stream is not None else sys.stderr
        self.t_end, self.interval = float(t_end), float(interval)
        self.eta = EtaEstimator(t0, t_end, dt_model)
        self._start = time.perf_counter()
        self._last_line = -float("inf")
        self._bar = None
        self._stack = contextlib.ExitStack()
        isatty = getattr(self.stream, "isatty", None)
        if isatty is not None and isatty():
            from tqdm import tqdm
            from tqdm.contrib.logging import logging_redirect_tqdm
            self._bar = tqdm(total=self.t_end, initial=float(t0), file=self.stream, leave=True,
                             dynamic_ncols=True, mininterval=0.0,
                             bar_format="{desc} |{bar}| {postfix}")
            self._bar.set_description_str(self._time_text(t0), refresh=False)
            self._stack.enter_context(
                logging_redirect_tqdm(loggers=[logging.getLogger(logger)], tqdm_class=tqdm))

    def _time_text(self, t: float) -> str:
        return f"t = {t:.4g}/{self.t_end:.4g} s"

    def update(self, t: float, step: int, dt: float, newton: int) -> None:
        """Record and show an accepted step (time reached s, step number, size s,
        Newton iterations)."""
        el = time.perf_counter() - self._start
        self.eta.update(t, newton, el)
        eta = self.eta.eta()
        info = f"step {step}  dt {dt:.2e} s  newton {newton}  elapsed {el:.0f} s  ETA {eta:.0f} s"
        if self._bar is not None:
            self._bar.n = min(float(t), self.t_end)
            self._bar.set_description_str(self._time_text(t), refresh=False)
            self._bar.set_postfix_str(info, refresh=True)
        elif el - self._last_line >= self.interval or t >= self.t_end * (1 - 1e-12):
            self._last_line = el
            pct = 100.0 * min(t / self.t_end, 1.0) if self.t_end > 0 else 100.0
            self.stream.write(f"progress: {self._time_text(t)} ({pct:.0f}%)  {info}\n")
            self.stream.flush()

    def close(self) -> None:
        """End the bar (its last state stays on screen) and restore the log handlers."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._stack.close()

    def __enter__(self) -> RunProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
