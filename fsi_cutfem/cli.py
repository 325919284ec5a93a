"""``fsi-cutfem``: run, sweep, resume and inspect cilia scenes.

    fsi-cutfem run SCENE.toml [--set key=value ...] [--out DIR] [--overwrite] [--allow-large]
    fsi-cutfem sweep SCENE.toml --param key=v1,v2,... [--set ...] [--out DIR] [--fresh]
    fsi-cutfem resume DIR [--cycles N | --end T] [--allow-large]
    fsi-cutfem replay DIR --cycles N [--cycle-start A] [--start-time T0] [--out OUT]
    fsi-cutfem info SCENE.toml [--set ...] [--allow-large]
    fsi-cutfem --version

Parallel: ``.venv/bin/mpiexec -n 2 .venv/bin/fsi-cutfem run SCENE.toml``. Scenes are
validated before anything is built (see ``scenes/README.md`` for the keys), including a size
guard: a scene whose estimated memory exceeds what the machine has available is refused
(``--allow-large`` runs it anyway). ``run`` refuses an ``--out`` folder that already holds a
run (``--overwrite`` empties it first); ``resume`` refuses a checkpoint of another run and
leaves a finished run unchanged.

A sweep started again with the same arguments reuses its finished cases and resumes the
interrupted ones from their checkpoints, so a sweep of many hours can be stopped and continued;
two sweeps over disjoint value lists into the same OUT use two cores, and one more run with the
full list then only collects the table.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

from mpi4py import MPI

__all__ = ["main", "exit_code", "EXIT_CODES"]

#: the exit codes, one per class of failure (also shown by ``fsi-cutfem --help``)
EXIT_CODES = (
    (0, "done (also: resume of a finished run, which changes nothing)"),
    (1, "internal error: a bug (the traceback is printed; please report it)"),
    (2, "bad scene or arguments: scene file missing, unreadable, not UTF-8 or invalid TOML; "
        "a key missing or out of range; a scene too large for this machine's memory "
        "(--allow-large); bad command-line values"),
    (3, "numerical failure of the time stepping (Newton, step size below time.dt_min, "
        "singular or non-finite system); the results up to it are kept"),
    (4, "run folder unusable: --out already holds a run (resume it, or --overwrite), is not "
        "empty, is not a run folder; no checkpoint, or one of another run or rank count"),
    (5, "out of memory (MemoryError): reduce the mesh or use a machine with more memory"),
    (6, "input/output error (disk full, permission denied, ...)"),
    (130, "interrupted (Ctrl-C / SIGTERM): a checkpoint is written; continue with "
          "'fsi-cutfem resume DIR'"),
)
#: a run estimated to take longer than this (s) is warned about
LONG_RUN_S = 24 * 3600.0


#: PETSc's error code for a failed allocation (PETSC_ERR_MEM)
_PETSC_ERR_MEM = 55


class UsageError(ValueError):
    """A bad command-line value (exit code 2)."""


def _exit_table() -> str:
    import textwrap
    lines = []
    for code, text in EXIT_CODES:
        lines += textwrap.wrap(text, 88, initial_indent=f"  {code:<5d}",
                               subsequent_indent=" " * 7, break_on_hyphens=False)
    return "exit codes:\n" + "\n".join(lines)


__doc__ += "\n" + _exit_table() + "\n"


def exit_code(exc: BaseException) -> int:
    """The exit code (:data:`EXIT_CODES`) of the class of failure ``exc`` belongs to."""
    from fsi_cutfem.scenes.runner import NumericalFailure, RunFolderError
    from fsi_cutfem.scenes.schema import SceneError
    if isinstance(exc, KeyboardInterrupt):
        return 130
    if isinstance(exc, (SceneError, UsageError, NotImplementedError)):
        return 2
    if isinstance(exc, (RunFolderError, FileNotFoundError, NotADirectoryError)):
        return 4
    if isinstance(exc, NumericalFailure):
        return 3
    if isinstance(exc, MemoryError) or getattr(exc, "ierr", None) == _PETSC_ERR_MEM:
        return 5
    if isinstance(exc, OSError):
        return 6
    return 1


def _print(*a, **k):
    if MPI.COMM_WORLD.rank == 0:
        print(*a, **k, flush=True)


def _load(path, sets, allow_large=False):
    """Load and validate a scene on every rank; a problem found on any rank is raised on all
    (the size guard reads the memory each rank sees)."""
    from fsi_cutfem.scenes.schema import SceneError, load_scene
    sets = list(sets or []) + (["scene.allow_large=true"] if allow_large else [])
    scene, err = None, None
    try:
        scene = load_scene(path, overrides=sets)
    except SceneError as e:
        err = e
    probs = MPI.COMM_WORLD.allgather(None if err is None else (err.problems, err.source))
    first = next((p for p in probs if p is not None), None)
    if first is not None:
        raise err if err is not None else SceneError(*first)
    return scene


def _estimate(scene) -> None:
    """Print the size estimate of the scene, and a warning for a very long run."""
    from fsi_cutfem.scenes.schema import (ITERATION_T0_S, NEWTON_PER_STEP, available_memory_mb,
                                          size_estimate)
    est = size_estimate(scene, MPI.COMM_WORLD.size)
    avail = available_memory_mb()
    _print(f"  estimate: {est['dofs']:.3g} dofs, {est['memory_mb'] / 1024:.2g} GB of memory"
           + (f" ({avail / 1024:.3g} GB available)" if avail is not None else "")
           + f", >= {est['steps_min']:.3g} steps")
    if est["wall_s_min"] > LONG_RUN_S:
        _print(f"  warning: this run will take at least ~{est['wall_s_min'] / 3600:.3g} h "
               f"(>= {est['steps_min']:.3g} steps x ~{NEWTON_PER_STEP:g} Newton iterations at "
               f"the cost fitted by benchmarks/memory_model.py, {ITERATION_T0_S:.2g} s per "
               "iteration at 1e5 dofs); check time.end, time.dt_max and mesh.n (fsi-cutfem info measures it)",
               file=sys.stderr)


def _build(scene, out, **kw):
    """The simulation of a validated scene; a scene the validator passed but the solvers
    cannot set up (e.g. a cilium that reaches a periodic side) is a bad scene (exit 2)."""
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import SceneError
    try:
        return Simulation(scene, out=out, **kw)
    except SceneError:
        raise
    except ValueError as e:  # (also ThinSolidError: a solid mesh too coarse to cut)
        raise SceneError([("<build>", f"the scene cannot be set up: {type(e).__name__}: "
                                      f"{e}")]) from e


def _cmd_run(a) -> int:
    scene = _load(a.scene, a.set, a.allow_large)
    out = Path(a.out) if a.out else Path(scene["output"]["dir"])
    _print(f"fsi-cutfem: scene '{scene['scene']['name']}' -> {out}")
    _estimate(scene)
    _check_fresh(out, a.overwrite)
    sim = _build(scene, out, stop_after=a.stop_after)
    _print(f"  dofs {sim.dofs['total']} (fluid {sim.dofs['fluid']}, solid {sim.dofs['solid']}),"
           f" setup {sim.setup_time:.1f} s, {MPI.COMM_WORLD.size} rank(s)")
    mi = sim.mesh_info
    if mi["refine_levels"] > 0:
        _print(f"  band refinement: {mi['refine_levels']} level(s) within "
               f"{mi['refine_width']:.3g} m of the cilia: {mi['cells_coarse']} -> "
               f"{mi['cells']} fluid cells, h_min {mi['h_min_coarse']:.3g} -> "
               f"{mi['h_min']:.3g} m")
    s = sim.run(overwrite=a.overwrite)
    return _report(s, out)


def _check_fresh(out: Path, overwrite: bool) -> None:
    """Refuse an --out folder the run cannot use before anything is built (the run checks
    again when it starts)."""
    from fsi_cutfem.scenes.runner import RunFolderError, fresh_folder_problem
    comm = MPI.COMM_WORLD
    problem = comm.bcast(fresh_folder_problem(out, overwrite) if comm.rank == 0 else None,
                         root=0)
    if problem:
        raise RunFolderError(problem)


def _report(s, out) -> int:
    _print(f"status: {s['status']}; t = {s['t_end_reached']:.6g} s in {s['steps']} steps, "
           f"wall {s['wall_time_s']:.1f} s")
    if s.get("q_per_cycle"):
        qs = ", ".join(f"{q:.6g}" for q in s["q_per_cycle"])
        _print(f"net flow per cycle q [m^2]: {qs}")
        _print(f"mean flow rate q*omega (last cycle) [m^2/s]: {s['mean_flow_rate']:.6g}; "
               f"periodic after cycle: {s['periodic_after_cycle']}")
    _print(f"results: {out}/summary.json, {out}/timeseries.csv; ParaView: "
           f"{out}/{s['files']['fluid']}, {out}/{s['files']['solid']}")
    if s["status"] == "interrupted":
        _print(f"continue with: fsi-cutfem resume {out}")
        return 130
    return 0


def _cmd_resume(a) -> int:
    from fsi_cutfem.scenes.runner import RunFolderError, extended_scene, finished_summary, \
        resume_check
    from fsi_cutfem.scenes.schema import SceneError
    comm = MPI.COMM_WORLD
    out = Path(a.dir)
    extend = a.cycles is not None or a.end is not None
    if extend:
        err = None
        try:
            scene = extended_scene(out, cycles=a.cycles, end=a.end, allow_large=a.allow_large)
        except SceneError:
            raise
        except ValueError as e:
            err = e
        if comm.allreduce(err is not None, MPI.LOR):
            _print(f"fsi-cutfem resume: {err}", file=sys.stderr)
            return 2
        _print(f"fsi-cutfem: continuing {out} to t = {scene['time']['end']:.6g} s")
    else:
        sj = out / "scene.json"
        if not sj.exists():
            raise RunFolderError(f"{sj} not found: '{out}' is not a run folder")
        done = comm.bcast(finished_summary(out) if comm.rank == 0 else None, root=0)
        if done is not None:  # nothing to do: say so, change nothing
            _print(f"fsi-cutfem: the run in {out} is finished (t = "
                   f"{done.get('t_end_reached', float('nan')):.6g} s, {done.get('steps')} "
                   f"steps); nothing was changed. Continue it past its end with 'fsi-cutfem "
                   f"resume {out} --cycles N' (actuation periods from t = 0) or '--end T' (s).")
            return 0
        try:
            stored = json.loads(sj.read_text())
        except (ValueError, UnicodeDecodeError) as e:
            raise RunFolderError(f"{sj} is not a readable scene ({e})") from e
        scene = _load(stored, [], a.allow_large)
    problem = None  # the folder's checkpoint, before anything is built (run() checks again)
    if comm.rank == 0:
        try:
            resume_check(out, comm.size, warn=False)
        except RunFolderError as e:
            problem = str(e)
    problem = comm.bcast(problem, root=0)
    if problem:
        raise RunFolderError(problem)
    sim = _build(scene, out, stop_after=a.stop_after)
    s = sim.run(resume=True, extended=extend)
    return _report(s, out)


def _cmd_replay(a) -> int:
    from fsi_cutfem.scenes.replay import replay
    try:
        s = replay(a.dir, a.cycles, cycle_start=a.cycle_start, start_time=a.start_time,
                   out=a.out, progress=True)
    except ValueError as e:  # bad arguments for this run folder (cycles, times, ranks)
        _print(f"fsi-cutfem replay: {e}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else Path(a.dir) / "replay"
    _print(f"replayed {s['intervals']} stored steps ({s['cycles']} cycles of [{s['cycle_start']:.6g}, "
           f"{s['cycle_start'] + s['period']:.6g}] s) from t = {s['start_time']:.6g} to "
           f"{s['end_time']:.6g} s in {s['wall_time_s']:.1f} s; final {s['final']}")
    _print(f"results: {out / 'replay.csv'}, {out / 'replay_summary.json'}")
    return 0


def _parse_values(text: str):
    import tomllib
    vals = []
    for v in text.split(","):
        v = v.strip()
        try:
            vals.append(tomllib.loads(f"v = {v}")["v"])
        except tomllib.TOMLDecodeError:
            vals.append(v)
    return vals


def _cmd_sweep(a) -> int:
    from fsi_cutfem.io import plot_sweep, write_json
    from fsi_cutfem.io.plots import scene_key_label, unit_label
    from fsi_cutfem.scenes.runner import stored_run
    key, _, vals = a.param.partition("=")
    if not vals:
        raise UsageError(f"--param must be key=v1,v2,..., got {a.param!r}")
    values = _parse_values(vals)
    base = _load(a.scene, a.set, a.allow_large)
    out = Path(a.out) if a.out else Path(base["output"]["dir"]) / f"sweep_{key.replace('.', '_')}"
    scenes = [_load(a.scene, list(a.set or []) + [f"{key}={v!r}" if isinstance(v, str) else
                                                 f"{key}={v}"], a.allow_large) for v in values]
    _print(f"fsi-cutfem sweep: {key} in {values} ({len(values)} cases) -> {out}")
    entries, codes = [], []
    for v, sc in zip(values, scenes):
        name = f"{key.replace('.', '_')}={v}"
        sc = copy.deepcopy(sc)
        sc["scene"]["name"] = f"{sc['scene']['name']}[{name}]"
        case_out = out / name
        t0 = time.perf_counter()
        # the whole scene decides a case (a sweep's cases come from one file)
        state, s, resumable = (("fresh", None, False) if a.fresh else
                               stored_run(case_out, sc, keys=tuple(sc)))
        if state != "finished":  # a failed case runs again: the code may have changed since
            state = "resume" if state == "stopped" and resumable else "fresh"
        _print(f"--- case {name}" + {"fresh": "", "finished": " (finished before: reused)",
                                      "resume": " (resumed from its checkpoint)"}[state])
        try:
            if state != "finished":  # a fresh case replaces what its folder holds
                s = _build(sc, case_out, stop_after=a.stop_after).run(
                    resume=state == "resume", overwrite=state == "fresh")
        except Exception as e:  # a failed case is reported, the sweep goes on
            codes.append(exit_code(e))
            cause = e.__cause__ if e.__cause__ is not None else e
            s = {"status": f"failed: {type(cause).__name__}: {cause}"}
            summ = case_out / "summary.json"
            if summ.exists():
                s = json.loads(summ.read_text())
        # the run's own wall time (over all its invocations), else this attempt's
        entries.append({"param": key, "value": v, "dir": str(case_out), "started_as": state,
                        "wall_time_s": s.get("wall_time_s", time.perf_counter() - t0),
                        "summary": s})
        write_json(out / "sweep.json", {"param": key, "values": values, "cases": entries})
        if s.get("status") == "interrupted":  # Ctrl-C / SIGTERM stops the sweep, not the case
            _print(f"sweep interrupted in case {name} (checkpoint written); the same command "
                   "continues it")
            return 130
    metrics = {}
    for m in ("q_per_cycle", "mean_flow_rate", "swept_area", "periodic_after_cycle"):
        col = []
        for e in entries:
            x = e["summary"].get(m)
            col.append(x[-1] if isinstance(x, list) and x else (x if not isinstance(x, list)
                                                               else None))
        metrics[m + (" (last)" if m == "q_per_cycle" else "")] = col
    if MPI.COMM_WORLD.rank == 0:
        try:
            num = all(isinstance(v, (int, float)) for v in values)
            units = {"q_per_cycle (last)": "m$^2$", "mean_flow_rate": "m$^2$/s",
                     "swept_area": "m$^2$", "periodic_after_cycle": "-"}
            plot_sweep(values, {unit_label(m, units[m]): c for m, c in metrics.items()},
                       out / "sweep.png", xlabel=scene_key_label(key),
                       logx=num and min(values) > 0)
        except Exception as e:
            _print(f"(sweep plot failed: {e})")
        with open(out / "sweep.csv", "w") as fh:
            fh.write(",".join(["value"] + list(metrics)) + "\n")
            for i, v in enumerate(values):
                fh.write(",".join([str(v)] + [repr(metrics[m][i]) for m in metrics]) + "\n")
    _print(f"sweep table: {out}/sweep.json, {out}/sweep.csv, plot {out}/sweep.png")
    if codes:  # the class of the first failed case
        return codes[0]
    return 0 if all(e["summary"].get("status") == "finished" for e in entries) else 3


def _cmd_info(a) -> int:
    from fsi_cutfem.scenes.schema import available_memory_mb, size_estimate
    scene = _load(a.scene, a.set, a.allow_large)
    sim = _build(scene, a.out or "/tmp/fsi-cutfem-info", progress=False)
    cut = sim.fsi.fluid.ci.cut
    comm = MPI.COMM_WORLD
    ncut = comm.allreduce(int(cut.volume.cells.size), MPI.SUM)
    cells = sim.msh.topology.index_map(2).size_global
    # one Newton iteration on the initial state measures the cost of an iteration
    t0 = time.perf_counter()
    J, r, store, extra = sim.fsi._system()
    t1 = time.perf_counter()
    from fsi_cutfem.linalg import solve_direct
    dx = J.createVecRight()
    tim = {}
    solve_direct(J, r, dx, "mumps", tim)
    for m in [J, r, dx, *extra]:
        m.destroy()
    it_cost = (t1 - t0) + tim["factor"] + tim["solve"] + sim.fsi.fluid.timings.get("cut", 0.0)
    from fsi_cutfem.io.progress import cost_estimate  # the model that seeds a run's ETA
    tm = scene["time"]
    est = cost_estimate(tm, it_cost)
    info = {"scene": scene["scene"]["name"], "fluid_cells": cells, "cut_cells": ncut,
            "fluid_cells_coarse": sim.mesh_info["cells_coarse"],
            "h_min": sim.mesh_info["h_min"], "h_min_coarse": sim.mesh_info["h_min_coarse"],
            "mesh": sim.mesh_info,
            "solid_cells": int(sim.sp.num_cells()), "dofs": sim.dofs, "ranks": comm.size,
            "setup_s": sim.setup_time, "newton_iteration_s": it_cost,
            "end_time_s": tm["end"], "period_s": sim.period,
            "fluid_density": float(scene["fluid"]["density"]),
            "reynolds_per_tip_speed_s_per_m": sim.reynolds_scale(),
            "steps_estimate_min": est["steps"],
            "cost_estimate_s": est["seconds"],
            "note": "cost estimate = steps x 4 Newton iterations x measured iteration cost; "
                    "adaptive runs take more steps in the fast start-up phase",
            "size_estimate": size_estimate(scene, comm.size),
            "memory_available_mb": available_memory_mb()}
    if info["cost_estimate_s"] > LONG_RUN_S:
        info["warning"] = (f"this run will take at least ~{info['cost_estimate_s'] / 3600:.3g} "
                           "h: check time.end, time.dt_max and mesh.n")
    _print(json.dumps(info, indent=2))
    if "warning" in info:
        _print(f"warning: {info['warning']}", file=sys.stderr)
    return 0


def _version() -> str:
    from importlib import metadata
    import fsi_cutfem
    try:
        dolfinx = f", dolfinx-solver-real {metadata.version('dolfinx-solver-real')}"
    except metadata.PackageNotFoundError:
        dolfinx = ""
    return (f"fsi-cutfem {fsi_cutfem.__version__}{dolfinx}, Python "
            f"{'.'.join(map(str, sys.version_info[:3]))}")


def main(argv: list[str] | None = None) -> int:
    import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
    ap = argparse.ArgumentParser(prog="fsi-cutfem", description=__doc__.splitlines()[0],
                                 epilog=_exit_table(),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=_version())
    sub = ap.add_subparsers(dest="cmd", required=True)
    large = dict(action="store_true", help="run even if the scene's estimated memory exceeds "
                 "what this machine has available (sets scene.allow_large)")
    p = sub.add_parser("run", help="run a scene")
    p.add_argument("scene")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scene key (dotted, e.g. actuation.R4=1e-3); repeatable")
    p.add_argument("--out", help="output folder (default: output.dir of the scene)")
    p.add_argument("--overwrite", action="store_true",
                   help="if the output folder holds a run, delete its contents and start "
                        "again (default: refuse; 'fsi-cutfem resume DIR' continues it)")
    p.add_argument("--allow-large", **large)
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_run)
    p = sub.add_parser("sweep", help="run a scene for several values of one key")
    p.add_argument("scene")
    p.add_argument("--param", required=True, metavar="KEY=V1,V2,...")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--out")
    p.add_argument("--fresh", action="store_true",
                   help="run every case from t = 0, replacing its folder (default: reuse "
                        "finished cases of the same scene in OUT and resume interrupted ones "
                        "from their checkpoint)")
    p.add_argument("--allow-large", **large)
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_sweep)
    p = sub.add_parser("resume", help="continue a run from its last checkpoint (also past "
                       "its end: --cycles / --end)")
    p.add_argument("dir")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cycles", type=float, default=None,
                   help="continue to this many actuation periods from t = 0 (a later end)")
    g.add_argument("--end", type=float, default=None, help="continue to this end time [s]")
    p.add_argument("--allow-large", **large)
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_resume)
    p = sub.add_parser("replay", help="track a run's line/particles for more cycles in a "
                       "stored cycle of its flow (needs tracking.store_velocity_from)")
    p.add_argument("dir")
    p.add_argument("--cycles", type=float, required=True)
    p.add_argument("--cycle-start", type=float, default=None,
                   help="start of the replayed stored cycle (default: the last one)")
    p.add_argument("--start-time", type=float, default=None,
                   help="tracking frame to start from (default: the last one)")
    p.add_argument("--out", default=None, help="output folder (default DIR/replay)")
    p.set_defaults(fn=_cmd_replay)
    p = sub.add_parser("info", help="dofs, cut cells, size and cost estimate of a scene")
    p.add_argument("scene")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--allow-large", **large)
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_info)
    a = ap.parse_args(argv)
    from fsi_cutfem.scenes.schema import SceneError
    try:
        return a.fn(a)
    except BaseException as e:  # noqa: BLE001  (classified: one exit code per class)
        if isinstance(e, SystemExit):
            raise
        code = exit_code(e)
        cause = e.__cause__ if code == 3 and e.__cause__ is not None else e
        what = {1: "internal error (a bug; please report it with the traceback above)",
                2: "invalid scene", 3: "numerical failure", 4: "run folder",
                5: "out of memory", 6: "input/output error",
                130: "interrupted"}[code]
        if code == 1:
            import traceback
            traceback.print_exc()
        if code == 2 and isinstance(e, SceneError):
            _print(f"fsi-cutfem: {what}:\n{e}", file=sys.stderr)
        elif code == 2:
            _print(f"fsi-cutfem: bad argument: {e}", file=sys.stderr)
        else:
            _print(f"fsi-cutfem: {what}: {type(cause).__name__}: {cause}", file=sys.stderr)
        if code == 3:
            _print("  (the results up to the failure are kept: summary.json, timeseries.csv, "
                   "frames; run.log)", file=sys.stderr)
        if code == 5:
            _print("  (the 'estimate' line of 'fsi-cutfem run' gives the memory the scene "
                   "needs; reduce mesh.n or cilium.cells_across)", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
