"""Run a validated scene: build only what it needs, step in time, record, checkpoint, resume.

One run writes everything into one folder ``DIR``:

* ``run.json``        the run id (time + random, made when the run starts from t = 0), start
                      time, code version, ranks; the id is also in ``checkpoint/meta.json``,
                      ``summary.json`` and the ``# run_id=...`` first line of
                      ``timeseries.csv``, and ``resume`` refuses a checkpoint of another run
* ``scene.json``      the fully validated scene (defaults filled in; ``resume`` rebuilds from it)
* ``timeseries.csv``  one row per accepted step (t, dt, Newton iterations, tip position and
                      velocity, forcing, flow rates Q through the left/right boundaries and
                      the sections, phase timings), flushed and fsync'ed every step. The
                      Q columns are the discretely conservative section flux
                      (:class:`fsi_cutfem.metrics.SectionFlux`; nan while the solid covers a
                      section); ``*_line`` columns are line integrals of u_x (they differ by
                      the pointwise divergence of the Taylor-Hood velocity)
* ``summary.json``    cycles, q per cycle, mean flow rate, periodicity, swept area, efficiency,
                      wall time, dofs, status (``finished``, ``interrupted``, ``failed: ...``)
* ``fluid.pvd``       ParaView index of the fluid frames (u, p, vorticity, shear rate and the
                      cell fluid fraction: threshold ``fluid_fraction > 0`` hides the solid);
                      ``fluid.xdmf`` / ``fluid.bp`` with ``output.format = "xdmf"`` / ``"vtx"``
                      (see :mod:`fsi_cutfem.io.fields`)
* ``solid.pvd``       ParaView index of the solid frames (displacement d on the reference
                      mesh: *Warp By Vector* shows the deformed cilium; solid pressure)
* ``frames/``         the frame files (binary VTU, or XDMF + HDF5); ``checkpoint/`` the last
                      checkpoint (written every ``output.checkpoint_interval`` of simulated
                      time, every ``output.checkpoint_wall_interval`` of wall time, after the
                      first field output, at the end and when stopped); ``run.log``;
* ``tip_path.png``, ``flow_rate.png``, ``field.png`` (if ``output.plots``).

A run from t = 0 refuses a folder that already holds a run (:class:`RunFolderError`) unless
asked to overwrite it, which empties the folder first; a non-empty folder that holds no run is
always refused.

Physics built (only what the scene asks for): inertialess Stokes on the cut background mesh
(Navier-Stokes when ``fluid.density`` > 0: :class:`~fsi_cutfem.solvers.monolithic.
MonolithicFSI` ``fluid_density``),
incompressible neo-Hookean / Mooney-Rivlin cilium, monolithic coupling
(:class:`fsi_cutfem.solvers.monolithic.MonolithicFSI`); a ``channel`` is periodic in x with
no-slip top and bottom and the pressure pinned at the top-wall vertex nearest x = W/2; a
``box`` has no-slip walls and the same pressure pin. Several cilia are
the components of one solid mesh with a modulus per cilium (one monolithic system).
With ``mesh.refine_levels`` > 0 the box mesh is first refined conformingly within
``mesh.refine_width`` of the cilia's boundary at t = 0
(:func:`fsi_cutfem.geometry.refinement.refine_band`, periodic-compatible in a channel); the
cell counts and h_min before and after are ``Simulation.mesh_info`` and ``summary.json``'s
``mesh``.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import shutil
import signal
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem as fem
from fsi_cutfem import __version__
from fsi_cutfem.solvers.monolithic import FSINewtonError, MonolithicFSI, ThinSolidError
from fsi_cutfem.cut.cutter import SOLID as SOLID_CLASS
from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, SOLID, TOP, box_mesh, cilia
from fsi_cutfem.io.fields import FieldWriter, write_json
from fsi_cutfem.io.progress import RunProgress, model_step
from fsi_cutfem.logging import get_logger
from fsi_cutfem.metrics import SectionFlux, flow_rate_vertical
from fsi_cutfem.scenes.schema import fluid_model, program_spec
from fsi_cutfem.scenes.tracking import SceneTracking
from fsi_cutfem.solid import SolidProblem
from fsi_cutfem.timestepping import StepController, StepTooSmallError
from fsi_cutfem.tracking.lines import fit_exponential_rate
from fsi_cutfem.tracking.mixing import max_mixing_entropy

_log = get_logger(__name__)

__all__ = ["Simulation", "RunInterrupted", "RunFolderError", "NumericalFailure", "stored_run",
           "extended_scene", "finished_summary", "fresh_folder_problem", "resume_check",
           "RESULT_KEYS", "RUN_FILES"]

COLUMNS_BASE = ["step", "t", "dt", "newton", "tip_x", "tip_y", "tip_u", "tip_v", "fx", "fy",
                "max_move", "split_cells", "Q_left", "Q_right", "Q_right_line"]
PHASES = ["cut", "assemble", "factor", "solve"]


#: the scene sections that decide a run's numbers (``scene`` names it, ``output`` says what is
#: written and when)
RESULT_KEYS = ("domain", "mesh", "fluid", "cilium", "actuation", "time", "tracking", "metrics")
#: keys that say how a run is carried out, not what it computes: left out when run folders
#: are compared (a folder written before they existed is still the same run)
_HOW_KEYS = {"scene": ("allow_large",), "output": ("checkpoint_wall_interval",)}
#: the files and folders that make a folder a run folder
RUN_FILES = ("run.json", "scene.json", "timeseries.csv", "summary.json", "checkpoint")


class RunFolderError(Exception):
    """A run folder cannot be used as asked: it already holds a run (a fresh run needs
    ``overwrite``), is not empty and holds no run, has no checkpoint to resume from, or holds
    a checkpoint of another run (run id) or of another rank count."""


class NumericalFailure(RuntimeError):
    """The time stepping failed numerically (Newton, step size, singular or non-finite
    system); raised from the original error (``__cause__``) after the summary is written."""


def _comparable(name: str, section):
    drop = _HOW_KEYS.get(name, ())
    if isinstance(section, dict) and drop:
        return {k: v for k, v in section.items() if k not in drop}
    return section


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def finished_summary(folder: str | Path, t_end: float | None = None) -> dict | None:
    """The summary of the finished run in ``folder`` (status ``finished``, and its end
    reached ``t_end`` if given), else None. Serial: call it on one rank."""
    s = _read_json(Path(folder) / "summary.json")
    if not isinstance(s, dict) or s.get("status") != "finished":
        return None
    if t_end is not None and not float(s.get("t_end_reached", -1.0)) >= t_end * (1 - 1e-12):
        return None
    return s


def fresh_folder_problem(folder: str | Path, overwrite: bool = False) -> str | None:
    """Why a run from t = 0 cannot write into ``folder`` (None if it can): it is a file, it
    holds a run (one of :data:`RUN_FILES`) and ``overwrite`` is not given, or it is not empty
    and holds no run (never emptied: it may hold anything). Serial: call it on one rank."""
    out = Path(folder)
    if out.exists() and not out.is_dir():
        return f"'{out}' is a file, not a folder"
    if not out.exists() or not any(out.iterdir()):
        return None
    if not any((out / f).exists() for f in RUN_FILES):
        return (f"'{out}' is not empty and holds no run (none of {', '.join(RUN_FILES)}): give "
                "a new or empty folder (--out)")
    if overwrite:
        return None
    s = _read_json(out / "summary.json")
    what = (f" (status {s.get('status')!r}, t = {s.get('t_end_reached')} s)"
            if isinstance(s, dict) else "")
    return (f"'{out}' already holds a run{what}: continue it with 'fsi-cutfem resume {out}', "
            "or start again from t = 0 with --overwrite (which deletes the folder's contents "
            "first)")


def resume_check(folder: str | Path, ranks: int, warn: bool = True) -> str | None:
    """Check that ``folder`` holds a checkpoint of its own run, written by ``ranks`` ranks;
    returns the run id (None for a folder written before run ids existed: a warning if
    ``warn``). Serial: call it on one rank.

    Raises:
        RunFolderError: no ``scene.json`` or no checkpoint; a checkpoint of another rank
            count; run ids of the checkpoint, ``timeseries.csv`` and ``run.json`` that differ.
    """
    from fsi_cutfem.io.timeseries import read_timeseries_meta
    out = Path(folder)
    if not (out / "scene.json").exists():
        raise RunFolderError(f"{out / 'scene.json'} not found: '{out}' is not a run folder")
    meta = _read_json(out / "checkpoint" / "meta.json")
    if not isinstance(meta, dict):
        raise RunFolderError(f"no checkpoint in {out / 'checkpoint'}: the run stopped before "
                             f"its first checkpoint; start it again with 'fsi-cutfem run "
                             f"SCENE --out {out} --overwrite'")
    if meta.get("ranks") != ranks:
        raise RunFolderError(f"the checkpoint in {out / 'checkpoint'} was written by "
                             f"{meta.get('ranks')} MPI ranks; resume with 'mpiexec -n "
                             f"{meta.get('ranks')}' (got {ranks})")
    try:
        series = read_timeseries_meta(out / "timeseries.csv").get("run_id")
    except (OSError, UnicodeDecodeError) as e:
        raise RunFolderError(f"cannot resume {out}: its time series is unreadable ({e})") \
            from e
    own = (_read_json(out / "run.json") or {}).get("run_id")
    ids = {"checkpoint/meta.json": meta.get("run_id"), "timeseries.csv": series,
           "run.json": own}
    if all(v is None for v in ids.values()):
        if warn:
            _log.warning("%s was written before run ids existed: its checkpoint cannot be "
                         "checked against its time series; resuming", out)
        return None
    if len(set(ids.values())) != 1:
        got = ", ".join(f"{k}: {v}" for k, v in ids.items())
        raise RunFolderError(
            f"the checkpoint in {out} belongs to another run than the folder's time series "
            f"(run ids {got}): resuming would continue one run into another's records; "
            f"start again with 'fsi-cutfem run SCENE --out {out} --overwrite'")
    return meta["run_id"]


def _new_run_id() -> str:
    """Start time (UTC) and 12 random hex digits, e.g. ``20270101T120000Z-1f2e3d4c5b6a``."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + uuid.uuid4().hex[:12]


def stored_run(folder: str | Path, scene: dict, keys: tuple[str, ...] = RESULT_KEYS,
               comm=MPI.COMM_WORLD) -> tuple[str, dict | None, bool]:
    """What an existing run folder holds for ``scene``: ``(state, summary, resumable)``.

    ``state`` is ``"finished"``, ``"failed"`` (a run of this scene that ended so; its summary),
    ``"stopped"`` (interrupted, or killed before it wrote a summary) or ``"fresh"`` (no run of
    this scene there). ``resumable``: a checkpoint written by ``comm.size`` ranks is present.
    The folder's ``scene.json`` must equal ``scene`` in the sections ``keys`` (but for the
    keys that only say how a run is carried out, ``scene.allow_large`` and
    ``output.checkpoint_wall_interval``), compared as written: re-validating a stored scene would fill keys added to the schema since with today's
    defaults (e.g. ``fluid.interface_scheme``) and let a run of an older method pass for one of
    today's. Collective; rank 0 reads.
    """
    folder = Path(folder)
    res = ("fresh", None, False)
    if comm.rank == 0:
        def read(path):
            try:
                return json.loads(path.read_text())
            except (OSError, ValueError):
                return None
        old = read(folder / "scene.json")
        ref = json.loads(json.dumps(scene))  # as it would be written
        if isinstance(old, dict) and all(_comparable(k, old.get(k)) == _comparable(k, ref.get(k))
                                         for k in keys):
            summ, meta = read(folder / "summary.json"), read(folder / "checkpoint" / "meta.json")
            status = str((summ or {}).get("status"))
            state = ("finished" if status == "finished" else
                     "failed" if status.startswith("failed") else "stopped")
            res = (state, summ, meta is not None and meta.get("ranks") == comm.size)
    return comm.bcast(res, root=0)


def extended_scene(folder: str | Path, cycles: float | None = None,
                   end: float | None = None, allow_large: bool = False) -> dict:
    """The scene of run folder ``folder`` with a later end time, to continue the run past the
    end it was started with (``fsi-cutfem resume DIR --cycles N`` / ``--end T``).

    Give exactly one of ``cycles`` (actuation periods from t = 0; needs a periodic actuation)
    and ``end`` (s); ``allow_large`` sets ``scene.allow_large`` (the size guard is checked
    again: the machine may have less memory now). Only the end time changes: every other value, including those derived
    when the run started (``time.dt_max``, ``output.field_interval`` of a scene without a
    period), keeps its stored value, so the continued run steps exactly as one started with
    the new end when the first end is a multiple of ``output.field_interval`` (whole cycles
    are): both runs then end a step there. Otherwise the first run's last step was shortened
    to meet its end, and the continuation starts from that state.

    Raises:
        FileNotFoundError: no ``scene.json`` or no checkpoint in ``folder``.
        ValueError: not exactly one of cycles/end, or the new end is not after the last
            checkpoint.
        SceneError: the new value is invalid for the scene (e.g. cycles without a period).
    """
    from fsi_cutfem.scenes.schema import load_scene
    folder = Path(folder)
    if (cycles is None) == (end is None):
        raise ValueError("give exactly one of --cycles and --end")
    sj, mj = folder / "scene.json", folder / "checkpoint" / "meta.json"
    for f in (sj, mj):
        if not f.exists():
            raise FileNotFoundError(f"{f} not found: '{folder}' is not a run folder with a "
                                    "checkpoint")
    stored = json.loads(sj.read_text())
    key = f"time.cycles={cycles!r}" if cycles is not None else f"time.end={end!r}"
    scene = load_scene(stored, overrides=[key] + (["scene.allow_large=true"] if allow_large
                                                  else []))
    t_ck = float(json.loads(mj.read_text())["t"])
    new_end = float(scene["time"]["end"])
    if new_end <= t_ck * (1 + 1e-12):
        what = (f"{cycles!r} cycles end at t = {new_end:.6g} s" if cycles is not None
                else f"end = {new_end:.6g} s")
        raise ValueError(f"{what}, not after the last checkpoint of '{folder}' at "
                         f"t = {t_ck:.6g} s: give a later end to continue the run")
    return scene


class RunInterrupted(KeyboardInterrupt):
    """Raised after a checkpoint when a run is stopped (Ctrl-C / SIGTERM / stop_after)."""


def _zero(x):
    return np.zeros((2, x.shape[1]))


def _h_range(msh) -> tuple[float, float]:
    """(min, max) longest cell edge of an affine triangle mesh over all ranks, from the
    geometry alone (creates no topology: the mesh of a run without refinement is untouched)."""
    imap = msh.topology.index_map(msh.topology.dim)
    X = msh.geometry.x[msh.geometry.dofmaps[0][:imap.size_local, :3], :2]
    h = np.max([np.linalg.norm(X[:, i] - X[:, j], axis=1) for i, j in ((1, 2), (0, 2), (0, 1))],
               axis=0) if X.shape[0] else np.array([np.inf])
    lo = msh.comm.allreduce(float(h.min()) if X.shape[0] else np.inf, MPI.MIN)
    hi = msh.comm.allreduce(float(h.max()) if X.shape[0] else 0.0, MPI.MAX)
    return lo, hi


#: errors of a run that are not numerical failures (resources, files, programming errors)
_NOT_NUMERICAL = (MemoryError, OSError, TypeError, AttributeError, NameError, LookupError,
                  AssertionError, NotImplementedError, ImportError, RunFolderError)


class Simulation:
    """A scene (validated dict, see :mod:`fsi_cutfem.scenes.schema`) ready to run.

    Args:
        scene: the dict returned by ``load_scene``.
        out: output folder (default ``scene['output']['dir']``).
        comm: communicator of the fluid mesh.
        stop_after: stop (as if interrupted, with a checkpoint) after this many steps of this
            invocation (tests of resume; None = run to the end).
        progress: print a progress line (rank 0).
    """

    def __init__(self, scene: dict, out: str | Path | None = None, comm=MPI.COMM_WORLD,
                 stop_after: int | None = None, progress: bool = True):
        self.scene = scene
        self.comm = comm
        self.out = Path(out if out is not None else scene["output"]["dir"])
        self.stop_after = stop_after
        self.progress = progress
        self.run_id = None  # set by run()
        t0 = time.perf_counter()
        self._build()
        self.setup_time = time.perf_counter() - t0

    # ------------------------------------------------------------------------------ build
    def _build(self):
        sc, comm = self.scene, self.comm
        dom, mesh, fl = sc["domain"], sc["mesh"], sc["fluid"]
        cil = sc["cilium"]
        self.cilia = cil
        self.cilium = cil[0]  # the reference cilium of the metrics (tip path, R4)
        W, H = float(dom["width"]), float(dom["height"])
        grading = {}
        for ax in "xy":
            if mesh.get(f"grading_{ax}") is not None:
                grading[ax] = tuple(mesh[f"grading_{ax}"])
            if mesh.get(f"band_{ax}") is not None:
                grading[ax] = ("band", *mesh[f"band_{ax}"])
        self.msh, self.ft = box_mesh((0.0, 0.0), (W, H), tuple(mesh["n"]), comm=comm,
                                     grading=grading or None)
        # all cilia are the components of one solid mesh (cilium i: cell tag SOLID + i), so
        # one solid problem and one monolithic system hold them; moduli are set per cilium
        self.solid_mesh = cilia([dict(length=float(ci["length"]), thickness=float(ci["thickness"]),
                                      tip_radius=ci.get("tip_radius"), base=(float(ci["x"]), 0.0),
                                      h=float(ci["thickness"]) / int(ci["cells_across"]))
                                 for ci in cil], comm=MPI.COMM_SELF)
        act = program_spec(sc)
        G1 = [float(ci["modulus"]) for ci in cil]
        G2 = [float(ci.get("modulus_II", 0.0)) if ci["model"] == "mooney_rivlin" else 0.0
              for ci in cil]
        solid_kw = {"density": float(cil[0]["density"]), "dt": float(sc["time"]["dt"])}
        if len(cil) == 1:
            law = "svk" if cil[0]["model"] == "svk" else "neo_hookean"
            self.sp = SolidProblem(self.solid_mesh, G_I=G1[0], G_II=G2[0], force=act, law=law,
                                   poisson_ratio=float(cil[0]["poisson_ratio"]), **solid_kw)
        else:
            self.sp = SolidProblem(self.solid_mesh, G_I={SOLID + i: g for i, g in enumerate(G1)},
                                   G_II={SOLID + i: g for i, g in enumerate(G2)}, force=act,
                                   **solid_kw)
        self.periodic = periodic = dom["kind"] == "channel"
        self._refine_mesh(mesh, periodic)
        walls = {BOTTOM: _zero, TOP: _zero}
        if not periodic:
            walls.update({LEFT: _zero, RIGHT: _zero})
        # pressure pin: the top-wall vertex nearest x = W/2 (away from the solid and the
        # periodic sides; the pressure level does not act on the incompressible, clamped
        # solid). Its continuity equation is not imposed; the others sum to -int_Gamma
        # u_s* . n = 0 (MonolithicFSI's interface continuity term and geometrically
        # conservative interface velocity), so the pinned one holds as well and the pin is
        # no sink (with the thesis' scheme it absorbed the leak int_Gamma u_h . n).
        x = self.msh.geometry.x
        top = np.flatnonzero(np.isclose(x[:, 1], H))
        cand = x[top[np.argmin(np.abs(x[top, 0] - 0.5 * W))]] if top.size else np.array([np.inf] * 3)
        best = comm.allreduce((float(abs(cand[0] - 0.5 * W)), float(cand[0])), MPI.MIN)
        tm = sc["time"]
        self.fsi = MonolithicFSI(
            self.msh, self.sp, fluid_model(sc), dt=float(tm["dt"]), dirichlet=(self.ft, walls),
            periodic=self.ft if periodic else None, pressure_point=((best[1], H), 0.0),
            degree=int(mesh["quadrature_degree"]), rtol=float(tm["newton_rtol"]),
            max_iterations=int(tm["max_newton"]), max_split_cells=4 * len(cil),
            gcl=fl["interface_scheme"] == "conservative",
            interface_continuity=fl["interface_scheme"] == "conservative",
            fluid_density=float(fl["density"]), inertia_scheme=fl["inertia_scheme"])
        self.period = sc["actuation"].get("period")
        self.t_end = float(tm["end"])
        self.ctrl = StepController(
            dt=float(tm["dt"]), adaptive=bool(tm["adaptive"]), tolerance=float(tm["tolerance"]),
            length_scale=min(float(ci["thickness"]) for ci in cil), dt_min=float(tm["dt_min"]),
            dt_max=float(tm["dt_max"]))
        # metric points and sections
        # tip reference points: on each axis, inside the tip
        self.X_tips = np.array([[float(ci["x"]), float(ci["length"]) - 0.25 * float(ci["thickness"])]
                                for ci in cil])
        self.X_tip = self.X_tips[0]
        self.sections = [float(s) for s in sc["metrics"]["sections"]]
        xv = np.unique(np.round(x[:, 0], 12))
        xv = np.unique(np.concatenate(comm.allgather(xv)))
        self._sec_eval = []  # sections on a vertex line are moved by 1e-9 W (see flow_rate_vertical)
        for s in self.sections:
            self._sec_eval.append(s + 1e-9 * W if np.min(np.abs(xv - s)) < 1e-12 * W else s)
        # Q_left, Q_right, Q_x{i}: the discretely conservative section flux (SectionFlux);
        # Q_right_line, Q_x{i}_line: line integrals of u_x, which differ from it by the
        # pointwise divergence of the Taylor-Hood velocity (a diagnostic of resolution)
        self._sflux = SectionFlux(self.fsi.fluid.W, ["left", "right", *self.sections],
                                  pinned_point=(best[1], H),
                                  stabilization=self.fsi.fluid.stabilization_flux_form)
        self._sflux_warned = set()
        ds = ufl.Measure("ds", domain=self.msh, subdomain_data=self.ft)
        u = ufl.split(self.fsi.fluid.w)[0]
        self._q_line_right = fem.form(u[0] * ds(RIGHT))
        self.columns = (COLUMNS_BASE + [f"tip{i}_{a}" for i in range(1, len(cil)) for a in "xy"]
                        + [f"Q_x{i}" for i in range(len(self.sections))]
                        + [f"Q_x{i}_line" for i in range(len(self.sections))]
                        + [f"Q_x{i}_free" for i in range(len(self.sections))]
                        + [f"t_{p}" for p in PHASES] + ["wall", "rss_mb"])
        # material-line tracking (only when the scene asks for it)
        trk = sc.get("tracking", {})
        self.tracking = None
        if trk.get("blob") is not None or trk.get("particles") is not None:
            self.tracking = SceneTracking(trk, self.fsi.fluid.W, comm, self.out, periodic,
                                          ((0.0, W), (0.0, H)))
            self.columns += self.tracking.columns
        if not self.fsi.model.linear:  # the local viscosity range over the fluid [Pa s]
            self.columns += ["eta_min", "eta_max"]
        st_from = trk.get("store_velocity_from")
        self._store_from = None if st_from is None else float(st_from)
        self._stored: list[float] = []
        # output fields
        self._fields_setup()
        imap = self.fsi.fluid.W.dofmap.index_map
        self.dofs = {"fluid": int(imap.size_global), "solid": int(self.fsi.ns),
                     "total": int(imap.size_global + self.fsi.ns)}
        if self.fsi.periodic is not None:
            self.dofs["fluid_reduced"] = int(self.fsi.periodic.size_global)

    def _refine_mesh(self, mesh: dict, periodic: bool) -> None:
        """Band refinement (``mesh.refine_levels`` > 0): refine the box mesh conformingly within
        ``mesh.refine_width`` of the cilia's boundary at t = 0 (all cilia are components of
        one solid mesh, so its boundary holds every cilium's curve), LEFT/RIGHT kept matching
        in a channel; facet tags carried over. Sets :attr:`mesh_info` (cell counts and
        h_min before/after) in any case; without refinement the mesh is left untouched."""
        cells0 = int(self.msh.topology.index_map(2).size_global)
        h0 = _h_range(self.msh)
        levels = int(mesh.get("refine_levels", 0) or 0)
        self.refinement = None
        info = {"refine_levels": levels, "cells_coarse": cells0, "h_min_coarse": h0[0],
                "h_max_coarse": h0[1]}
        if levels > 0:
            from fsi_cutfem.cut import SolidBoundary
            from fsi_cutfem.geometry.refinement import refine_band
            width = float(mesh["refine_width"])
            boundary = SolidBoundary.from_solid_mesh(self.solid_mesh)  # t = 0: no displacement
            rm = refine_band(self.msh, self.ft, boundary, width, levels, periodic=periodic)
            self.msh, self.ft = rm.mesh, rm.facet_tags
            self.refinement = rm
            info.update(refine_width=width, num_cells_per_pass=list(rm.num_cells),
                        num_marked_per_pass=list(rm.num_marked),
                        smoothing_passes=rm.num_smoothing_passes,
                        max_neighbour_ratio=rm.max_neighbour_ratio)
            h = (rm.h_min, rm.h_max)
        else:
            h = h0
        info.update(cells=int(self.msh.topology.index_map(2).size_global), h_min=h[0],
                    h_max=h[1])
        self.mesh_info = info
        if levels > 0:
            _log.info("band refinement: %d levels within %.3g m of the cilia: %d -> %d fluid "
                      "cells, h_min %.3g -> %.3g m", levels, info["refine_width"], cells0,
                      info["cells"], h0[0], h[0])

    def _fields_setup(self):
        msh = self.msh
        w = self.fsi.fluid.w
        wanted = self.scene["output"]["fields"]
        self._fluid_fields, self._exprs = [], []
        Vu, self._u_map = w.function_space.sub(0).collapse()
        Vp, self._p_map = w.function_space.sub(1).collapse()
        self._u = fem.Function(Vu, name="u")
        self._p = fem.Function(Vp, name="p")
        if "u" in wanted:
            self._fluid_fields.append(self._u)
        if "p" in wanted:
            self._fluid_fields.append(self._p)
        u = self._u
        DG1 = fem.functionspace(msh, ("DG", 1))
        if "vorticity" in wanted:
            f = fem.Function(DG1, name="vorticity")
            self._exprs.append((f, fem.Expression(u[1].dx(0) - u[0].dx(1),
                                                  DG1.element.interpolation_points)))
            self._fluid_fields.append(f)
        if "shear_rate" in wanted:
            f = fem.Function(DG1, name="shear_rate")
            D = ufl.sym(ufl.grad(u))
            self._exprs.append((f, fem.Expression(ufl.sqrt(2 * ufl.inner(D, D) + 1e-300),
                                                  DG1.element.interpolation_points)))
            self._fluid_fields.append(f)
        # the local viscosity of a non-Newtonian fluid (thesis figure 7.5): log10 eta [log10
        # Pa s] as a ParaView field, and its range over the fluid cells in the time series
        self._visc, self._visc_expr = None, None
        model = self.fsi.model
        if not model.linear or "log10_viscosity" in wanted:
            f = fem.Function(DG1, name="log10_viscosity")
            D = ufl.sym(ufl.grad(u))
            eta = model.viscosity(2 * ufl.inner(D, D), self.fsi.fluid.P)
            self._visc_expr = fem.Expression(ufl.ln(eta) / np.log(10.0),
                                             DG1.element.interpolation_points)
            self._visc = f
            self._fluid_fields.append(f)
        DG0 = fem.functionspace(msh, ("DG", 0))
        self._ff = fem.Function(DG0, name="fluid_fraction")
        self._fluid_fields.append(self._ff)
        Vd, self._d_map = self.sp.W.sub(0).collapse()
        Vps, self._ps_map = self.sp.W.sub(1).collapse()
        self._d = fem.Function(Vd, name="displacement")
        self._ps = fem.Function(Vps, name="solid_pressure_scaled")
        self._solid_fields = [self._d, self._ps]

    # ------------------------------------------------------------------------------ records
    def _flow(self):
        names = ["Q_left", "Q_right"] + [f"Q_x{i}" for i in range(len(self.sections))]
        vals = self._sflux(self.fsi.fluid.w)
        ok = self._sflux.valid(self.fsi.fluid.ci.cell_class)
        q = {}
        for k, v, good in zip(names, vals, ok):
            q[k] = float(v) if good else float("nan")
            if not good and k not in self._sflux_warned and self.comm.rank == 0:
                self._sflux_warned.add(k)
                _log.warning("t = %.6g: the solid crosses the cells of flux section %s; its "
                             "flow rate is recorded as nan while it does", self.fsi.t, k)
        # Q_x{i}_free = 1 when no solid lies between section i and the left or the right
        # boundary: then Q_x{i} must equal Q_left (Q_right) to the Newton tolerance; while
        # the solid crosses the cells on both sides the fluid flux legitimately differs
        cc = self.fsi.fluid.ci.cell_class
        for i in range(len(self.sections)):
            q[f"Q_x{i}_free"] = float(self._sflux.conserved(0, 2 + i, cc)
                                      or self._sflux.conserved(2 + i, 1, cc))
        q["Q_right_line"] = self.comm.allreduce(fem.assemble_scalar(self._q_line_right), MPI.SUM)
        u = self._u  # the velocity output function, refreshed from w (no collapse per step)
        u.x.array[:] = self.fsi.fluid.w.x.array[self._u_map]
        for i, s in enumerate(self._sec_eval):
            q[f"Q_x{i}_line"] = flow_rate_vertical(u, s)
        if not self.fsi.model.linear:
            q["eta_min"], q["eta_max"] = self._viscosity_range()
        return q

    def _viscosity_range(self) -> tuple[float, float]:
        """(min, max) of the local viscosity [Pa s] over the cells with fluid (the DG1 values
        of ``log10_viscosity`` at their vertices; u must be current)."""
        self._visc.interpolate(self._visc_expr)
        cc = np.asarray(self.fsi.fluid.ci.cell_class)
        nown = self.msh.topology.index_map(2).size_local
        cells = np.flatnonzero(cc[:nown] != SOLID_CLASS)
        dofs = self._visc.function_space.dofmap.list[cells].ravel()
        v = self._visc.x.array[dofs]
        lo = self.comm.allreduce(float(v.min()) if v.size else np.inf, MPI.MIN)
        hi = self.comm.allreduce(float(v.max()) if v.size else -np.inf, MPI.MAX)
        return float(10.0 ** lo), float(10.0 ** hi)

    def reynolds_scale(self) -> float:
        """rho L / eta [s m^-1]: the Reynolds number per unit tip speed (L the first cilium's
        length, eta the fluid's viscosity scale; 0 without inertia)."""
        rho = float(self.scene["fluid"]["density"])
        return rho * float(self.cilia[0]["length"]) / float(self.fsi.eta) if rho else 0.0

    def _reynolds_summary(self, ts) -> dict:
        """Re = rho U L / eta with U the largest tip speed of the run (cilium 0)."""
        speed = np.sqrt(np.asarray(ts["tip_u"]) ** 2 + np.asarray(ts["tip_v"]) ** 2)
        U = float(speed.max()) if speed.size else 0.0
        return {"fluid_density": float(self.scene["fluid"]["density"]),
                "max_tip_speed": U, "reynolds": self.reynolds_scale() * U}

    def _row(self, step, dt, rep, wall, tip_prev):
        tips = self.X_tips + self.sp.evaluate_displacement(self.X_tips)  # one search, all tips
        tip = tips[0]
        vel = (tip - tip_prev) / dt if (dt > 0 and tip_prev is not None) else np.zeros(2)
        f = self.sp.program.uniform(self.fsi.t)
        others = {}
        for i in range(1, len(self.cilia)):  # the other cilia's tips (cilium 0: tip_x, tip_y)
            others[f"tip{i}_x"], others[f"tip{i}_y"] = float(tips[i, 0]), float(tips[i, 1])
        row = {"step": step, "t": self.fsi.t, "dt": dt,
               "newton": rep.iterations if rep else 0, "tip_x": tip[0], "tip_y": tip[1],
               "tip_u": vel[0], "tip_v": vel[1], "fx": f[0], "fy": f[1],
               "max_move": rep.max_move if rep else 0.0,
               "split_cells": self.fsi.split_cells, **others, **self._flow()}
        if self.tracking is not None:
            row.update(self.tracking.values())
        for p in PHASES:
            row[f"t_{p}"] = rep.timings.get(p, 0.0) if rep else 0.0
        row["wall"] = wall
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # peak, MB (Linux)
        row["rss_mb"] = self.comm.allreduce(rss, MPI.MAX)
        return row, tip

    def _store_state(self, t: float, fluid: np.ndarray, solid: np.ndarray):
        """Append one time level to velocity/state_r<rank>_<k>.npz (for replay)."""
        d = self.out / "velocity"
        k = len(self._stored)
        if k == 0:
            if self.comm.rank == 0:
                d.mkdir(parents=True, exist_ok=True)
            self.comm.barrier()
        np.savez(d / f"state_r{self.comm.rank}_{k:06d}.npz", t=np.array(t), fluid=fluid,
                 solid=solid)
        self._stored.append(float(t))
        if self.comm.rank == 0:
            tmp = d / ".times.json.tmp"
            tmp.write_text(json.dumps({"times": self._stored, "ranks": self.comm.size,
                                       "period": self.period}))
            os.replace(tmp, d / "times.json")

    def _write_frame(self):
        w = self.fsi.fluid.w
        self._u.x.array[:] = w.x.array[self._u_map]
        self._p.x.array[:] = w.x.array[self._p_map]
        for f, e in self._exprs:
            f.interpolate(e)
        if self._visc is not None:
            self._visc.interpolate(self._visc_expr)
        cc = self.fsi.fluid.ci.cell_class
        nc = self._ff.x.array.size
        frac = np.ones(nc)
        frac[np.asarray(cc)[:nc] == 2] = 0.0
        cut = self.fsi.fluid.ci.cut
        cells = cut.volume.cells
        if cells.size:
            frac[cells] = np.asarray(cut.fluid_fraction)[: cells.size]
        self._ff.x.array[:] = frac
        self._ff.x.scatter_forward()
        self._fframes.write(self.fsi.t)
        if self.comm.rank == 0:
            ws = self.sp.w.x.array
            self._d.x.array[:] = ws[self._d_map]
            self._ps.x.array[:] = ws[self._ps_map]
            self._sframes.write(self.fsi.t)
        if self.tracking is not None:
            self.tracking.write(self.fsi.t)

    # ------------------------------------------------------------------------------ checkpoint
    def _checkpoint(self, step, tip_prev, next_out, next_ckpt):
        ck = self.out / "checkpoint"
        if self.comm.rank == 0:
            ck.mkdir(parents=True, exist_ok=True)
        self.comm.barrier()
        st = self.fsi.get_state()
        arrays = {k: v for k, v in st.items() if isinstance(v, np.ndarray)}
        tmp = ck / f".state_r{self.comm.rank}.npz"
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, ck / f"state_r{self.comm.rank}.npz")
        self.comm.barrier()
        meta = {"run_id": self.run_id, "t": st["t"], "dt": st["dt"], "run_ref": st["run_ref"],
                "step": step, "ranks": self.comm.size,
                "has_rate": st["rate_fluid"] is not None,
                "has_rate_prev": st["rate_prev_fluid"] is not None,
                "h": st["h"], "h_prev": st["h_prev"], "controller": self.ctrl.state(),
                "tip_prev": None if tip_prev is None else list(map(float, tip_prev)),
                "next_out": next_out, "next_ckpt": next_ckpt,
                "fluid_frames": self._fframes.entries,
                "solid_frames": self._sframes.entries if self.comm.rank == 0 else [],
                "tracking": self.tracking.state() if self.tracking is not None else None,
                "stored_velocity": self._stored,
                "wall_before": self._wall_before + (time.perf_counter() - self._t_start)}
        if self.comm.rank == 0:
            tmp = ck / ".meta.json.tmp"
            tmp.write_text(json.dumps(meta, indent=1))
            os.replace(tmp, ck / "meta.json")
        self.comm.barrier()
        self._last_ckpt_wall = time.perf_counter()
        self._have_ckpt = True

    def _load_checkpoint(self):
        """Load the checkpoint that :func:`resume_check` checked (every rank)."""
        ck = self.out / "checkpoint"
        meta = json.loads((ck / "meta.json").read_text())
        data = np.load(ck / f"state_r{self.comm.rank}.npz")
        st = {"t": meta["t"], "dt": meta["dt"], "run_ref": meta["run_ref"],
              "fluid": data["fluid"], "solid": data["solid"],
              "rate_fluid": data["rate_fluid"] if meta["has_rate"] else None,
              "rate_solid": data["rate_solid"] if meta["has_rate"] else None,
              "h": meta.get("h", meta["dt"]), "h_prev": meta.get("h_prev")}
        if meta.get("has_rate_prev"):
            st["rate_prev_fluid"] = data["rate_prev_fluid"]
            st["rate_prev_solid"] = data["rate_prev_solid"]
        # the solid's history and a fluid's with a time derivative (newer checkpoints)
        st.update({k: data[k] for k in data.files
                   if k.startswith(("solid_", "fluid_")) and not k.startswith("rate")})
        self.fsi.set_state(st)
        self.ctrl.load(meta["controller"])
        if self.tracking is not None:
            self.tracking.load(meta["tracking"])
        self._stored = list(meta.get("stored_velocity", []))
        return meta

    # ------------------------------------------------------------------------------ folder
    def _fresh_folder(self, overwrite: bool) -> str:
        """Rank 0: make ``self.out`` an empty run folder (emptied if ``overwrite`` and it holds
        a run) and write its ``run.json``; returns the new run id."""
        out = self.out
        problem = fresh_folder_problem(out, overwrite)
        if problem:
            raise RunFolderError(problem)
        entries = sorted(out.iterdir()) if out.exists() else []
        if entries:
            _log.warning("--overwrite: deleting the contents of %s", out)
            for e in entries:
                if e.is_dir() and not e.is_symlink():
                    shutil.rmtree(e)
                else:
                    e.unlink()
        out.mkdir(parents=True, exist_ok=True)
        run_id = _new_run_id()
        info = {"run_id": run_id, "scene": self.scene["scene"]["name"],
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "fsi_cutfem": __version__, "ranks": self.comm.size,
                "overwrote": bool(entries)}
        tmp = out / ".run.json.tmp"
        tmp.write_text(json.dumps(info, indent=1) + "\n")
        os.replace(tmp, out / "run.json")
        return run_id

    # ------------------------------------------------------------------------------ run
    def _setup_logfile(self):
        if self.comm.rank != 0:
            return
        h = logging.FileHandler(self.out / "run.log")
        h.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logging.getLogger("fsi_cutfem").addHandler(h)
        self._log_handler = h

    def run(self, resume: bool = False, extended: bool = False,
            overwrite: bool = False) -> dict:
        """Run (or resume) to the end time; returns the summary dict (also on failure).

        Args:
            resume: continue from the folder's checkpoint; refused (:class:`RunFolderError`,
                :func:`resume_check`) without one, with one of another rank count, or with
                one whose run id differs from the folder's (``run.json``,
                ``timeseries.csv``); a folder written before run ids existed resumes with a
                warning. A finished run (its summary reached
                the scene's end) is left unchanged: its summary is returned.
            extended: the scene is the folder's with a later end (:func:`extended_scene`);
                it replaces the folder's ``scene.json`` once the checkpoint is loaded.
            overwrite: a run from t = 0 into a folder that holds a run empties the folder
                first (without it: :class:`RunFolderError`).

        Raises:
            RunFolderError: see above; also a non-empty folder that holds no run.
            NumericalFailure: the time stepping failed (from the original error); the
                summary (status ``failed: ...``) and everything up to the failure are kept.
        """
        from fsi_cutfem.io.timeseries import TimeSeriesWriter
        comm = self.comm
        if resume:
            done = comm.bcast(finished_summary(self.out, self.t_end) if comm.rank == 0 else None,
                              root=0)
            if done is not None:
                _log.info("%s: the run is finished (t = %.6g s, %s steps); nothing to do",
                          self.out, done.get("t_end_reached", float("nan")), done.get("steps"))
                return done
        err = None
        if comm.rank == 0:
            try:
                self.run_id = (resume_check(self.out, self.comm.size) if resume
                               else self._fresh_folder(overwrite))
            except Exception as e:  # noqa: BLE001  (raised on every rank below)
                err = e
        err, self.run_id = comm.bcast((err, self.run_id), root=0)
        if err is not None:
            raise err
        comm.barrier()
        self._setup_logfile()
        if comm.rank == 0 and not resume:
            (self.out / "scene.json").write_text(json.dumps(self.scene, indent=2) + "\n")
        self._t_start = time.perf_counter()
        self._wall_before = 0.0
        out_cfg = self.scene["output"]
        dt_out, dt_ck = float(out_cfg["field_interval"]), float(out_cfg["checkpoint_interval"])
        wall_ck = float(out_cfg.get("checkpoint_wall_interval", 300.0))
        self._have_ckpt = resume
        if resume:
            meta = self._load_checkpoint()
            step, tip_prev = meta["step"], (None if meta["tip_prev"] is None
                                            else np.array(meta["tip_prev"]))
            next_out, next_ckpt = meta["next_out"], meta["next_ckpt"]
            self._wall_before = meta["wall_before"]
            ffr = comm.bcast(meta["fluid_frames"] if comm.rank == 0 else None, root=0)
            self._open_frames(ffr, meta["solid_frames"])
            try:
                self.ts = TimeSeriesWriter(self.out / "timeseries.csv", self.columns, comm=comm,
                                           resume_from=self.fsi.t)
            except (ValueError, FileNotFoundError) as e:  # (raised on every rank)
                raise RunFolderError(f"cannot resume {self.out}: {e}") from e
            if extended and comm.rank == 0:
                (self.out / "scene.json").write_text(json.dumps(self.scene, indent=2) + "\n")
            _log.info("resumed %s at t = %.6g s (step %d)%s", self.out, self.fsi.t, step,
                      f", end extended to {self.t_end:.6g} s" if extended else "")
        else:
            step, tip_prev = 0, None
            self._open_frames(None, None)
            self.ts = TimeSeriesWriter(self.out / "timeseries.csv", self.columns, comm=comm,
                                       meta={"run_id": self.run_id})
            row, tip_prev = self._row(0, 0.0, None, 0.0, None)
            self.ts.append(row)
            self._write_frame()
            next_out, next_ckpt = dt_out, dt_ck
        self._last_ckpt_wall = time.perf_counter()
        status = "finished"
        self._stop_requested = False
        old = {}
        if threading_main():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._request_stop)
        steps_here = 0
        self._bar = (RunProgress(self.fsi.t, self.t_end, model_step(self.scene["time"]))
                     if self.progress and comm.rank == 0 else None)
        # the step after a jump of the load starts a nonlinear fluid at rest (see
        # MonolithicFSI.step; a run resumed at a jump gets there through the "auto" starts)
        after_jump = False
        try:
            while self.fsi.t < self.t_end * (1 - 1e-12):
                t = self.fsi.t
                # land on output times, the end and the switches of the force (a jump of
                # the load must not be smeared over a step)
                switch = self.sp.program.next_switch(t)
                stop_at = min(next_out, self.t_end, switch)
                t_new = self.ctrl.next_time(t, stop_at)
                dt = t_new - t
                state = self.fsi.get_state()
                w0 = time.perf_counter()
                try:
                    rep = self.fsi.step(t_new, start="rest" if after_jump
                                        and not self.fsi.model.linear else "auto")
                except (FSINewtonError, ThinSolidError) as e:
                    # a thin-solid failure can come from an overshooting iterate of a large
                    # step (the default scene recovers from such steps by halving), or be
                    # geometric (a mesh too coarse: then the halving ends at dt_min)
                    self.fsi.set_state(state)
                    _log.warning("step t = %.6g -> %.6g rejected (%s)", t, t_new, e)
                    try:
                        self.ctrl.failed(dt)
                    except StepTooSmallError as e2:
                        raise StepTooSmallError(f"{e2}; last error: {e}{self._solid_hint()}") \
                            from e
                    continue
                if not self.ctrl.accept(rep.max_move, rep.iterations, dt):
                    self.fsi.set_state(state)
                    _log.debug("step t = %.6g rejected: moved %.3g > %.3g", t, rep.max_move,
                               self.ctrl.target)
                    continue
                # the load jumps now: start small again (t_new may end an ulp short of the
                # switch when an output time rounds below it; it counts as the switch)
                after_jump = self.sp.program.next_switch(t_new) != switch
                if after_jump:
                    self.ctrl.restart()
                step += 1
                steps_here += 1
                if self.tracking is not None:
                    self.tracking.advance(state["fluid"], self.fsi.fluid.w.x.array, t, t_new,
                                          self.fsi.fluid.ci.boundary)
                if self._store_from is not None and self.fsi.t >= self._store_from * (1 - 1e-12):
                    if not self._stored and t >= self._store_from * (1 - 1e-12):
                        self._store_state(t, state["fluid"], state["solid"])  # window start
                    self._store_state(self.fsi.t, self.fsi.fluid.w.x.array,
                                      self.sp.w.x.array)
                row, tip_prev = self._row(step, dt, rep, time.perf_counter() - w0, tip_prev)
                if not all(np.isfinite([row[k] for k in ("tip_x", "tip_y", "Q_right")])):
                    raise FloatingPointError(f"non-finite tip position or flow rate at t = "
                                             f"{self.fsi.t}: reduce time.dt / time.tolerance")
                self.ts.append(row)
                self._progress(step, row)
                at_end = self.fsi.t >= self.t_end * (1 - 1e-12)
                frame = self.fsi.t >= next_out * (1 - 1e-12) or at_end
                if frame:
                    self._write_frame()
                    next_out += dt_out
                due = self.fsi.t >= next_ckpt * (1 - 1e-12)
                if due:
                    next_ckpt += dt_ck
                # also by wall time, after the first frame and at the end: a run killed
                # (SIGKILL, out of time) loses at most checkpoint_wall_interval of work
                if (due or at_end or (frame and not self._have_ckpt)
                        or time.perf_counter() - self._last_ckpt_wall >= wall_ck):
                    self._checkpoint(step, tip_prev, next_out, next_ckpt)
                if self._stop_requested or (self.stop_after is not None
                                            and steps_here >= self.stop_after):
                    raise RunInterrupted()
        except (KeyboardInterrupt, RunInterrupted):
            self._checkpoint(step, tip_prev, next_out, next_ckpt)
            status = "interrupted"
            _log.warning("run interrupted at t = %.6g s; checkpoint written: continue with "
                         "'fsi-cutfem resume %s'", self.fsi.t, self.out)
        except Exception as e:  # keep what was computed; say what happened
            status = f"failed: {type(e).__name__}: {e}"
            _log.error("run failed at t = %.6g s: %s (results up to here are kept in %s; "
                       "the last checkpoint is in %s/checkpoint)", self.fsi.t, e, self.out,
                       self.out)
            summary = self.summarize(status)
            self._finish(old)
            if isinstance(e, _NOT_NUMERICAL) or getattr(e, "ierr", None) == 55:
                raise  # (55: PETSC_ERR_MEM, an allocation failed)
            raise NumericalFailure(f"{type(e).__name__}: {e}") from e
        finally:
            if self._bar is not None:
                self._bar.close()
        summary = self.summarize(status)
        self._finish(old)
        return summary

    def _open_frames(self, fluid_entries, solid_entries):
        """The fluid (all ranks) and solid (rank 0, serial mesh) series in ``output.format``."""
        fmt = self.scene["output"]["format"]
        self._fframes = FieldWriter(self.comm, self.out / "fluid", self._fluid_fields, fmt,
                                    frames_dir="frames", entries=fluid_entries)
        self._sframes = FieldWriter(MPI.COMM_SELF, self.out / "solid", self._solid_fields, fmt,
                                    frames_dir="frames", entries=solid_entries) \
            if self.comm.rank == 0 else None

    def _frame_files(self) -> dict:
        """The files to open in ParaView (a resumed VTX series adds files, see FieldWriter)."""
        out = {}
        for key, w in (("fluid", self._fframes), ("solid", self._sframes)):
            out[key] = w.files[0]
            if len(w.files) > 1:
                out[f"{key}_resumed"] = w.files[1:]
        return out

    def _finish(self, old):
        for w in (getattr(self, "_fframes", None), getattr(self, "_sframes", None)):
            if w is not None:
                w.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        h = getattr(self, "_log_handler", None)
        if h is not None:
            logging.getLogger("fsi_cutfem").removeHandler(h)
            h.close()

    def _solid_hint(self) -> str:
        """When the last accepted state has a nearly collapsed solid element, say where."""
        q, where = self.sp.element_quality()
        if q >= self.SOLID_QUALITY_HINT:
            return ""
        return (f". The solid mesh is collapsing at ({where[0]:.4g}, {where[1]:.4g}) m: "
                f"det F = {q:.2g} there (1 = undeformed); a tight fold of a thick cilium "
                "creases on its compressed side at the scale of the solid mesh: raise "
                "cilium.cells_across (or lower the force)")

    #: det F below which a stopped run names the collapsing solid element
    SOLID_QUALITY_HINT = 0.05

    def _request_stop(self, signum, frame):
        self._stop_requested = True
        if self.comm.rank == 0:
            sys.stderr.write("\nstop requested: finishing the current step and writing a "
                             "checkpoint...\n")

    def _progress(self, step, row):
        if self._bar is not None:  # rank 0 (see fsi_cutfem.io.progress)
            self._bar.update(self.fsi.t, step, row["dt"], row["newton"])

    # ------------------------------------------------------------------------------ summary
    def summarize(self, status: str) -> dict:
        from fsi_cutfem.io.timeseries import read_timeseries
        from fsi_cutfem.metrics.cycles import cycle_summary
        self.comm.barrier()
        summary = None
        if self.comm.rank == 0:
            ts = read_timeseries(self.out / "timeseries.csv")
            t = ts["t"]
            tip = np.stack([ts["tip_x"], ts["tip_y"]], axis=1)
            L = float(self.cilium["length"])
            tol = float(self.scene["metrics"]["periodicity_tolerance"])
            if self.period:
                cs = cycle_summary(t, ts["Q_right"], tip, self.period, L, tol)
            else:
                cs = {"cycles": 0, "q_per_cycle": [], "mean_flow_rate": None,
                      "periodic_after_cycle": None, "swept_area": None}
            Qr = ts["Q_right"]
            # flow scale: max |Q_right| in a channel; in a closed box every section that no
            # cilium crosses carries zero net flux (incompressible fluid and solids), so the
            # flow a cilium displaces there, its length times its largest tip speed
            if self.periodic:
                allq = np.abs(Qr[np.isfinite(Qr)])
                scale = max(float(np.max(allq)) if allq.size else 0.0, 1e-300)
            else:
                scale = 1e-300
                dtv = np.maximum(ts["dt"][1:], 1e-300)
                for i, ci in enumerate(self.cilia):
                    kx, ky = ("tip_x", "tip_y") if i == 0 else (f"tip{i}_x", f"tip{i}_y")
                    if t.size > 1:
                        v = np.hypot(np.diff(ts[kx]), np.diff(ts[ky])) / dtv
                        scale = max(scale, float(ci["length"]) * float(np.max(v)))
            def mismatch(a, b):  # largest |a - b| / flow scale over the steps where both exist
                d = np.abs(a - b)
                d = d[np.isfinite(d)]
                return float(np.max(d) / scale) if d.size else None
            # sections: over the steps with no solid between them and a boundary (the others
            # are counted in flux_steps_solid_between)
            flux = {f"Q_x{i}": mismatch(np.where(ts[f"Q_x{i}_free"] > 0.5, ts[f"Q_x{i}"], np.nan),
                                        Qr) for i in range(len(self.sections))}
            flux["Q_left"] = mismatch(ts["Q_left"], Qr)
            between = {f"Q_x{i}": int(np.sum(ts[f"Q_x{i}_free"] < 0.5))
                       for i in range(len(self.sections))}
            # over every step, solid between or not: the interface velocity's flux is the
            # swept area, zero for an incompressible solid
            flux_all = {f"Q_x{i}": mismatch(ts[f"Q_x{i}"], Qr) for i in range(len(self.sections))}
            flux_all["Q_left"] = flux["Q_left"]
            flux_line = {f"Q_x{i}_line": mismatch(ts[f"Q_x{i}_line"], ts["Q_right_line"])
                         for i in range(len(self.sections))}
            phases = {p: float(np.sum(ts[f"t_{p}"])) for p in PHASES}
            summary = {
                "scene": self.scene["scene"]["name"], "run_id": self.run_id, "status": status,
                "t_end_reached": float(t[-1]), "steps": int(ts["step"][-1]),
                "rejected_steps": self.ctrl.rejected,
                **cs,
                "period": self.period,
                "wall_time_s": self._wall_before + time.perf_counter() - self._t_start,
                "setup_time_s": self.setup_time,
                "phase_time_s": phases,
                "newton_iterations_mean": float(np.mean(ts["newton"][1:])) if t.size > 1 else None,
                "dofs": self.dofs["total"], "dofs_detail": self.dofs,
                "mesh": self.mesh_info,
                "ranks": self.comm.size,
                "flux_mismatch_rel": flux,
                "flux_mismatch_line_rel": flux_line,
                "flux_steps_solid_between": between,
                "flux_mismatch_all_rel": flux_all,
                "max_split_cells": int(np.max(ts["split_cells"])),
                **self._reynolds_summary(ts),
                **self._tracking_summary(ts),
                "tip_final": [float(ts["tip_x"][-1]), float(ts["tip_y"][-1])],
                "tips_final": [[float(ts["tip_x"][-1]), float(ts["tip_y"][-1])]]
                + [[float(ts[f"tip{i}_x"][-1]), float(ts[f"tip{i}_y"][-1])]
                   for i in range(1, len(self.cilia))],
                "sections": self.sections,
                "files": {"timeseries": "timeseries.csv", **self._frame_files(),
                          "scene": "scene.json", "log": "run.log", "run": "run.json"},
            }
            if self.scene["output"]["plots"]:
                summary["files"].update(self._plots(ts))
        summary = self.comm.bcast(summary, root=0)
        write_json(self.out / "summary.json", summary, self.comm)
        return summary

    def _tracking_summary(self, ts) -> dict:
        """Material line: final stretch, exponential fit over the run (or over the cycles
        after the first when there are more than two); particles: entropy S, kappa_S (eq.
        2.39), intensity of segregation I, violations and remedies."""
        tr = self.tracking
        if tr is None:
            return {}
        t = ts["t"]
        out: dict = {"time_s": float(np.sum(ts["t_tracking"])), "files": {}}
        if tr.line is not None:
            lam = ts["line_stretch"]
            window = (self.period, t[-1]) if self.period and t[-1] > 2 * self.period else None
            fit = fit_exponential_rate(t, lam, window=window) if t.size >= 3 else None
            out.update({
                "stretch_final": float(lam[-1]), "stretch_max": float(np.max(lam)),
                "l0": float(tr.line.l0), "points_final": int(ts["line_points"][-1]),
                "points_inserted": int(tr.line.total_inserted), "capped": bool(tr.line.capped),
                "max_points_in_solid": int(np.max(ts["line_in_solid"])),
                "exponential_fit": None if fit is None else {**fit._asdict(), "window": window},
                "blob": list(self.scene["tracking"]["blob"])})
            out["files"]["line"] = "line.pvd"
        if tr.particles is not None:
            ps = tr.particles
            n_cells = tr.bins[0] * tr.bins[1]
            S_max = max_mixing_entropy(len(ps), n_cells)
            S = ts["entropy_S"]
            out["particles"] = {
                "n": len(ps), "bins": list(tr.bins), "S0": float(tr.S0),
                "S_final": float(S[-1]), "S_max": S_max,
                "kappa_S_final": float((S[-1] - tr.S0) / (S_max - tr.S0))
                if S_max > tr.S0 else None,
                "I_final": float(ts["segregation_I"][-1]),
                "violations": dict(ps.violations), "remedies": dict(ps.remedies)}
        out["files"]["points"] = "frames/tracking_*.npz"
        return {"tracking": out}

    def _plots(self, ts) -> dict:
        from fsi_cutfem.io import plots
        files = {}
        try:
            tip = np.stack([ts["tip_x"], ts["tip_y"]], axis=1)
            plots.plot_tip_path(tip, ts["fx"], self.out / "tip_path.png",
                                base=(float(self.cilium["x"]), 0.0),
                                title=f"{self.scene['scene']['name']}: tip path")
            files["tip_path"] = "tip_path.png"
            Q = {"right boundary": ts["Q_right"]}
            for i, s in enumerate(self.sections):
                Q[f"x = {s:g}"] = ts[f"Q_x{i}"]
            plots.plot_flow_rate(ts["t"], Q, self.out / "flow_rate.png", period=self.period)
            files["flow_rate"] = "flow_rate.png"
            if self.tracking is not None and self.tracking.line is not None:
                outline = self.fsi.fluid.ci.boundary.nodes  # current solid outline (P2 nodes)
                dom = self.scene["domain"]
                plots.plot_stretch({self.scene["scene"]["name"]: (ts["t"], ts["line_stretch"])},
                                   self.out / "stretch.png", line=self.tracking.line.points,
                                   outline=outline, period=self.period,
                                   box=((0.0, float(dom["width"])), (0.0, float(dom["height"]))))
                files["stretch"] = "stretch.png"
        except Exception as e:  # plots are a convenience: never lose a run over them
            _log.warning("plotting failed: %s", e)
        return files


def threading_main() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()
