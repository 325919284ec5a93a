"""Track for many more cycles by replaying a stored cycle of a run's flow (thesis chapter 3).

Once the cilia beat periodically, the velocity field is periodic too, and the tracers and
material lines of a scene can be followed for many more cycles without solving the FSI
problem again: the run stores the fluid and solid states of every step from
``tracking.store_velocity_from`` on (``DIR/velocity/``), and :func:`replay` advances the
tracked points through one stored cycle [A, A + T] over and over. The velocity at time t is
that of the stored cycle at the same phase, u(t) ~ u_stored(A + ((t - A) mod T)),
interpolated linearly in time between the stored steps exactly as during the run, and the
solid outline at the end of each interval tells which points entered a cilium. The error
this introduces is the non-periodicity of the flow (the jump between the states at A + T
and A); ``benchmarks/replay_error.py`` measures it against re-solving.

Replaying the very cycle that was solved, from the start of that cycle, reproduces the run's
tracking to round-off (a test checks this).

Usage: ``fsi-cutfem replay DIR --cycles N [--cycle-start A] [--start-time T0] [--out OUT]``
(with the rank count of the run). Writes ``OUT/replay.csv`` (t and the tracking columns),
``OUT/replay_summary.json`` and ``OUT/tracking_final.npz``; ``OUT`` defaults to
``DIR/replay``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fsi_cutfem.cut.boundary import SolidBoundary
from fsi_cutfem.io.fields import write_json
from fsi_cutfem.logging import get_logger

__all__ = ["StoredHistory", "replay"]

_log = get_logger(__name__)


class StoredHistory:
    """The stored time levels of a run (``DIR/velocity``), read lazily.

    Args:
        run_dir: the run folder.
        comm: communicator; its size must equal the run's rank count (the states are the
            ranks' local dof arrays).
    """

    def __init__(self, run_dir: str | Path, comm=MPI.COMM_WORLD):
        self.dir = Path(run_dir) / "velocity"
        meta_p = self.dir / "times.json"
        if not meta_p.exists():
            raise FileNotFoundError(f"{meta_p} not found: the run stored no velocity; run the "
                                    "scene with tracking.store_velocity_from set")
        meta = json.loads(meta_p.read_text())
        if meta["ranks"] != comm.size:
            raise ValueError(f"the velocity was stored by {meta['ranks']} ranks; replay with "
                             f"'mpiexec -n {meta['ranks']}' (got {comm.size})")
        self.comm = comm
        self.times = np.asarray(meta["times"], dtype=float)
        self.period = meta.get("period")
        self._cache: dict[int, tuple] = {}

    def state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(fluid, solid) dof arrays of stored level k (this rank's)."""
        if k not in self._cache:
            if len(self._cache) > 3:
                self._cache.pop(next(iter(self._cache)))
            d = np.load(self.dir / f"state_r{self.comm.rank}_{k:06d}.npz")
            self._cache[k] = (d["fluid"], d["solid"])
        return self._cache[k]

    def index(self, t: float, tol: float) -> int:
        """Index of the stored level at time t (within tol)."""
        i = int(np.argmin(np.abs(self.times - t)))
        if abs(self.times[i] - t) > tol:
            raise ValueError(f"no stored time level at t = {t:.9g} s (nearest "
                             f"{self.times[i]:.9g} s); stored from {self.times[0]:.9g} to "
                             f"{self.times[-1]:.9g} s")
        return i


def _tracking_frames(run_dir: Path) -> list[tuple[float, Path]]:
    frames = sorted((run_dir / "frames").glob("tracking_*.npz"))
    return [(float(np.load(f)["t"]), f) for f in frames]


def replay(run_dir: str | Path, cycles: float, cycle_start: float | None = None,
           start_time: float | None = None, out: str | Path | None = None,
           comm=MPI.COMM_WORLD, progress: bool = False) -> dict:
    """Track the scene's line/particles for ``cycles`` more cycles in a stored cycle's flow.

    Args:
        run_dir: a finished (or interrupted) run folder with ``velocity/`` and tracking frames.
        cycles: number of cycles to replay (> 0; fractions end inside a cycle, rounded to
            the stored steps).
        cycle_start: start A of the stored cycle [A, A + T] that is replayed; default the
            last complete stored cycle (end of storage - T).
        start_time: time of the tracking frame to start from (the points saved at an
            output time); default the last frame.
        out: output folder (default ``run_dir/replay``).
        comm: communicator (the run's rank count).
        progress: print one line per replayed cycle on rank 0.

    Returns:
        The summary dict (also written to ``out/replay_summary.json``).
    """
    from fsi_cutfem.io.timeseries import TimeSeriesWriter
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import load_scene

    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "replay"
    if not cycles > 0:
        raise ValueError(f"cycles must be > 0, got {cycles!r}")
    if not (run_dir / "scene.json").exists():
        raise FileNotFoundError(f"{run_dir / 'scene.json'} not found: '{run_dir}' is not a "
                                "run folder")
    scene = load_scene(json.loads((run_dir / "scene.json").read_text()))
    sim = Simulation(scene, out=out, comm=comm, progress=False)
    if sim.tracking is None:
        raise ValueError("the scene tracks nothing ([tracking] has neither blob nor particles)")
    T = sim.period
    if not T:
        raise ValueError("replay needs a periodic actuation (the scene has no period)")
    hist = StoredHistory(run_dir, comm)
    tol = 1e-9 * T
    t_last = float(hist.times[-1])
    A = t_last - T if cycle_start is None else float(cycle_start)
    ia, ib = hist.index(A, tol), hist.index(A + T, tol)
    frames = _tracking_frames(run_dir)
    if not frames:
        raise FileNotFoundError(f"no tracking frames (frames/tracking_*.npz) in {run_dir}")
    if start_time is None:
        t0, fpath = frames[-1]
    else:
        cand = [f for f in frames if abs(f[0] - start_time) <= tol]
        if not cand:
            raise ValueError(f"no tracking frame at t = {start_time!r} s; frames at "
                             f"{[round(f[0], 9) for f in frames]}")
        t0, fpath = cand[0]
    # phase of the start time inside the stored cycle
    phase = A + np.mod(t0 - A, T)
    if abs(phase - (A + T)) <= tol:
        phase = A
    j = hist.index(phase, tol)
    if not ia <= j < ib:
        raise ValueError(f"the start time's phase {phase:.9g} s is not inside the stored "
                         f"cycle [{A:.9g}, {A + T:.9g}] s")
    tr = sim.tracking
    pts = np.load(fpath)
    if tr.line is not None:
        tr.line.points = np.array(pts["line"], dtype=float)
    if tr.particles is not None:
        tr.particles.points = np.ascontiguousarray(pts["particles"], dtype=float)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    ts = TimeSeriesWriter(out / "replay.csv", ["t", "phase"] + tr.columns, comm=comm)
    ts.append({"t": t0, "phase": phase, **tr.values()})
    n_int = int(round(cycles * (ib - ia)))  # stored intervals to replay
    if n_int < 1:
        raise ValueError(f"cycles = {cycles!r} is less than one stored step of the cycle "
                         f"({ib - ia} steps per cycle)")
    t, wall0 = t0, time.perf_counter()
    outlines: dict[int, SolidBoundary] = {}  # solid outline per stored level, built once
    for n in range(n_int):
        j1 = j + 1
        (f0, _), (f1, s1) = hist.state(j), hist.state(j1)
        dt = float(hist.times[j1] - hist.times[j])
        if j1 not in outlines:
            sim.sp.w.x.array[:] = s1
            outlines[j1] = SolidBoundary.from_solid_mesh(sim.sp, sim.sp.displacement())
        tr.advance(f0, f1, t, t + dt, outlines[j1])
        t += dt
        j = ia if j1 == ib else j1
        ts.append({"t": t, "phase": float(hist.times[j]), **tr.values()})
        if progress and comm.rank == 0 and j == ia:
            print(f"[replay] cycle {round((n + 1) / (ib - ia))} done, t = {t:.6g} s, "
                  f"{time.perf_counter() - wall0:.1f} s", flush=True)
    final = {"t": np.array(t)}
    if tr.line is not None:
        final["line"] = tr.line.points
    if tr.particles is not None:
        final["particles"], final["species"] = tr.particles.points, tr.particles.species
    if comm.rank == 0:
        np.savez(out / "tracking_final.npz", **final)
    summary = {"run": str(run_dir), "cycle_start": A, "period": T, "start_time": t0,
               "end_time": t, "cycles": cycles, "intervals": n_int,
               "stored_levels": int(ib - ia + 1), "wall_time_s": time.perf_counter() - wall0,
               "final": {k: v for k, v in tr.values().items() if k != "t_tracking"}}
    write_json(out / "replay_summary.json", summary, comm)
    return summary
