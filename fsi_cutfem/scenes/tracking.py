"""Tracking of a scene's material line and tracer particles in the computed flow.

Used by :class:`fsi_cutfem.scenes.runner.Simulation` (one call per accepted step) and by
:func:`fsi_cutfem.scenes.replay.replay` (one call per stored interval). The kinematics
(integrators, refinement, remedies, mixing measures) are those of :mod:`fsi_cutfem.tracking`;
this module connects them to the FSI states: the velocity between two time levels, the
current solid outline, frames and checkpoints.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fsi_cutfem.fluid.sampling import VelocitySampler
from fsi_cutfem.io.fields import write_polyline_vtp, write_pvd
from fsi_cutfem.tracking.lines import MaterialLine, circle
from fsi_cutfem.tracking.mixing import intensity_of_segregation, mixing_entropy
from fsi_cutfem.tracking.particles import ParticleSet

__all__ = ["SceneTracking"]


class SceneTracking:
    """The material line (blob) and/or tracer particles of a scene, advected in the flow.

    Over each accepted step [t_n, t_n+1] the velocity is interpolated linearly in time
    between the fluid states of the two steps (for inertialess Stokes the velocity at a time
    level is the instantaneous field), and the points are integrated with RK4 substeps or
    dopri5, so every stage sees the velocity at its own time. The line is refined as in
    :class:`fsi_cutfem.tracking.MaterialLine`; particles that end inside a cilium or outside
    the box are repaired and counted as in :class:`fsi_cutfem.tracking.ParticleSet`. Points
    are replicated on every rank (rank 0's points are broadcast at every stage), so 2 ranks
    follow the serial points. In a periodic channel the points keep unwrapped coordinates
    (a line's length stays right); velocity, solid checks and binning use their images in
    the box.
    """

    def __init__(self, cfg: dict, W, comm, out: Path, periodic: bool, box):
        self.cfg, self.comm, self.out, self.box = cfg, comm, out, box
        self.periodic = bool(periodic)
        self._x0, self._Lx = float(box[0][0]), float(box[0][1] - box[0][0])
        self.sampler = VelocitySampler(W, periodic_x=periodic)
        # particles may leave a periodic channel sideways: only the walls bound them
        pbox = ((self._x0 - 1e6 * self._Lx, self._x0 + 1e6 * self._Lx), box[1]) \
            if self.periodic else box
        self.line = self.particles = None
        if cfg.get("blob") is not None:
            x, y, r = map(float, cfg["blob"])
            pts = circle((x, y), r, int(cfg["points"]))
            seg = cfg.get("max_segment")
            seg = float(seg) if seg is not None else 2.0 * float(np.hypot(*(pts[1] - pts[0])))
            self.line = MaterialLine(pts, closed=True, max_segment=seg,
                                     max_angle=float(cfg["max_angle"]),
                                     max_points=int(cfg["max_points"]))
        if cfg.get("particles") is not None:
            x0, x1, y0, y1 = map(float, cfg["particles"])
            nx, ny = map(int, cfg["particles_n"])
            # cell-centred grid of the block; species 1 = right half
            xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
            ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
            X, Y = np.meshgrid(xs, ys, indexing="xy")
            pts = np.column_stack([X.ravel(), Y.ravel()])
            species = (pts[:, 0] > 0.5 * (x0 + x1)).astype(np.int64)
            self.particles = ParticleSet(pts, pbox, species=species, comm=comm)
            self.bins = tuple(map(int, cfg["bins"]))
            self.S0 = self._entropy()
        self.entries: list = []  # (t, file) of the line frames
        self.frames = 0
        self.in_solid = 0
        self.timing = 0.0

    @property
    def columns(self) -> list[str]:
        cols = []
        if self.line is not None:
            cols += ["line_points", "line_stretch", "line_in_solid"]
        if self.particles is not None:
            cols += ["entropy_S", "segregation_I", "particles_in_solid", "particles_left_box",
                     "particles_unresolved"]
        return cols + ["t_tracking"]

    def _image(self, x: np.ndarray) -> np.ndarray:
        """Points mapped into the box (periodic channel), else unchanged."""
        if not self.periodic:
            return x
        y = np.array(x, dtype=float, copy=True)
        y[:, 0] = self._x0 + np.mod(y[:, 0] - self._x0, self._Lx)
        return y

    def _entropy(self) -> float:
        return mixing_entropy(self._image(self.particles.points), bins=self.bins, box=self.box)

    def advance(self, w_prev: np.ndarray, w_new: np.ndarray, t0: float, t1: float, boundary):
        t_start = time.perf_counter()
        dt = t1 - t0

        def velocity(x, t):
            th = min(max((t - t0) / dt, 0.0), 1.0)
            return self.sampler((w_prev, w_new), (1.0 - th, th), x)

        method = self.cfg["method"]
        kw = dict(method=method, n_sub=int(self.cfg["substeps"]) if method == "rk4" else None)
        if self.line is not None:
            self.line.advance(velocity, t0, t1, comm=self.comm, **kw)
            # points inside the solid: the fluid velocity there is an extension (cut cells)
            # or not defined (covered cells); counted, not moved
            self.in_solid = int(np.count_nonzero(boundary.contains(self._image(self.line.points))))
        if self.particles is not None:
            self.particles.advance(
                velocity, t0, t1, inside_solid=lambda x, t: boundary.contains(self._image(x)),
                **kw)
        self.timing = time.perf_counter() - t_start

    def values(self) -> dict:
        v = {"t_tracking": self.timing}
        if self.line is not None:
            v.update(line_points=self.line.n_points, line_stretch=self.line.stretch(),
                     line_in_solid=self.in_solid)
        if self.particles is not None:
            ps = self.particles
            v.update(entropy_S=self._entropy(),
                     segregation_I=intensity_of_segregation(points=self._image(ps.points),
                                                            species=ps.species, bins=self.bins,
                                                            box=self.box),
                     particles_in_solid=ps.violations["in_solid"],
                     particles_left_box=ps.violations["left_box"],
                     particles_unresolved=ps.remedies["unresolved"])
        return v

    def write(self, t: float):
        if self.comm.rank == 0 and self.line is not None:
            k = len(self.entries)
            f = f"frames/line_{k:05d}.vtp"
            write_polyline_vtp(self.out / f, self.line.points, closed=True)
            self.entries.append((float(t), f))
            write_pvd(self.out / "line.pvd", self.entries)
        if self.comm.rank == 0:  # the tracked points, to restart tracking from (replay)
            (self.out / "frames").mkdir(parents=True, exist_ok=True)
            arrays = {"t": np.array(t)}
            if self.line is not None:
                arrays["line"] = self.line.points
            if self.particles is not None:
                arrays["particles"] = self.particles.points
                arrays["species"] = self.particles.species
            np.savez(self.out / "frames" / f"tracking_{self.frames:05d}.npz", **arrays)
        self.frames += 1

    def state(self) -> dict:
        st: dict = {"entries": self.entries, "frames": self.frames}
        if self.line is not None:
            ln = self.line
            st["line"] = {"points": ln.points.tolist(), "t": ln.t,
                          "total_inserted": ln.total_inserted, "capped": ln.capped}
        if self.particles is not None:
            ps = self.particles
            st["particles"] = {"points": ps.points.tolist(), "t": ps.t,
                               "violations": ps.violations, "remedies": ps.remedies}
        return st

    def load(self, st: dict):
        self.entries = [tuple(e) for e in st["entries"]]
        self.frames = int(st["frames"])
        if self.line is not None:
            ln, d = self.line, st["line"]
            ln.points = np.array(d["points"], dtype=float)
            ln.t, ln.total_inserted, ln.capped = d["t"], d["total_inserted"], d["capped"]
        if self.particles is not None:
            ps, d = self.particles, st["particles"]
            ps.points = np.ascontiguousarray(np.array(d["points"], dtype=float))
            ps.t = d["t"]
            ps.violations.update(d["violations"])
            ps.remedies.update(d["remedies"])
