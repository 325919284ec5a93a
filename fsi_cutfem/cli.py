"""``fsi-cutfem``: run, sweep, resume and inspect cilia scenes.

    fsi-cutfem run SCENE.toml [--set key=value ...] [--out DIR]
    fsi-cutfem sweep SCENE.toml --param key=v1,v2,... [--set ...] [--out DIR] [--fresh]
    fsi-cutfem resume DIR [--cycles N | --end T]
    fsi-cutfem replay DIR --cycles N [--cycle-start A] [--start-time T0] [--out OUT]
    fsi-cutfem info SCENE.toml [--set ...]

Parallel: ``.venv/bin/mpiexec -n 2 .venv/bin/fsi-cutfem run SCENE.toml``. Scenes are
validated before anything is built (see ``scenes/README.md`` for the keys). Exit codes: 0 done,
2 bad scene / arguments, 3 numerical failure (results up to the failure are kept),
130 interrupted (a checkpoint is written; continue with ``fsi-cutfem resume DIR``).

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

__all__ = ["main"]


def _print(*a, **k):
    if MPI.COMM_WORLD.rank == 0:
        print(*a, **k, flush=True)


def _load(path, sets):
    from fsi_cutfem.scenes.schema import load_scene
    return load_scene(path, overrides=list(sets or []))


def _cmd_run(a) -> int:
    from fsi_cutfem.scenes.runner import Simulation
    scene = _load(a.scene, a.set)
    out = Path(a.out) if a.out else Path(scene["output"]["dir"])
    _print(f"fsi-cutfem: scene '{scene['scene']['name']}' -> {out}")
    sim = Simulation(scene, out=out, stop_after=a.stop_after)
    _print(f"  dofs {sim.dofs['total']} (fluid {sim.dofs['fluid']}, solid {sim.dofs['solid']}),"
           f" setup {sim.setup_time:.1f} s, {MPI.COMM_WORLD.size} rank(s)")
    s = sim.run()
    return _report(s, out)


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
    from fsi_cutfem.scenes.runner import Simulation, extended_scene
    from fsi_cutfem.scenes.schema import load_scene
    out = Path(a.dir)
    extend = a.cycles is not None or a.end is not None
    if extend:
        try:
            scene = extended_scene(out, cycles=a.cycles, end=a.end)
        except ValueError as e:
            _print(f"fsi-cutfem resume: {e}", file=sys.stderr)
            return 2
        _print(f"fsi-cutfem: continuing {out} to t = {scene['time']['end']:.6g} s")
    else:
        sj = out / "scene.json"
        if not sj.exists():
            raise FileNotFoundError(f"{sj} not found: '{out}' is not a run folder")
        scene = load_scene(json.loads(sj.read_text()))
    sim = Simulation(scene, out=out, stop_after=a.stop_after)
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
    from fsi_cutfem.scenes.runner import Simulation, stored_run
    key, _, vals = a.param.partition("=")
    if not vals:
        raise ValueError(f"--param must be key=v1,v2,..., got {a.param!r}")
    values = _parse_values(vals)
    base = _load(a.scene, a.set)
    out = Path(a.out) if a.out else Path(base["output"]["dir"]) / f"sweep_{key.replace('.', '_')}"
    scenes = [_load(a.scene, list(a.set or []) + [f"{key}={v!r}" if isinstance(v, str) else
                                                 f"{key}={v}"]) for v in values]
    _print(f"fsi-cutfem sweep: {key} in {values} ({len(values)} cases) -> {out}")
    entries = []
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
            if state != "finished":
                s = Simulation(sc, out=case_out, stop_after=a.stop_after).run(
                    resume=state == "resume")
        except Exception as e:  # a failed case is reported, the sweep goes on
            s = {"status": f"failed: {type(e).__name__}: {e}"}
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
    return 0 if all(e["summary"].get("status") == "finished" for e in entries) else 3


def _cmd_info(a) -> int:
    from fsi_cutfem.scenes.runner import Simulation
    scene = _load(a.scene, a.set)
    sim = Simulation(scene, out=a.out or "/tmp/fsi-cutfem-info", progress=False)
    cut = sim.fsi.fluid.ci.cut
    comm = MPI.COMM_WORLD
    ncut = comm.allreduce(int(cut.volume.cells.size), MPI.SUM)
    cells = sim.msh.topology.index_map(2).size_global
    # one Newton iteration on the initial state measures the cost of an iteration
    t0 = time.perf_counter()
    J, r, store, extra = sim.fsi._system()
    t1 = time.perf_counter()
    from fsi_cutfem.solvers.linear import solve_direct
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
            "solid_cells": int(sim.sp.num_cells()), "dofs": sim.dofs, "ranks": comm.size,
            "setup_s": sim.setup_time, "newton_iteration_s": it_cost,
            "end_time_s": tm["end"], "period_s": sim.period,
            "steps_estimate_min": est["steps"],
            "cost_estimate_s": est["seconds"],
            "note": "cost estimate = steps x 4 Newton iterations x measured iteration cost; "
                    "adaptive runs take more steps in the fast start-up phase"}
    _print(json.dumps(info, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
    from fsi_cutfem.scenes.schema import SceneError
    ap = argparse.ArgumentParser(prog="fsi-cutfem", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run", help="run a scene")
    p.add_argument("scene")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scene key (dotted, e.g. actuation.R4=1e-3); repeatable")
    p.add_argument("--out", help="output folder (default: output.dir of the scene)")
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_run)
    p = sub.add_parser("sweep", help="run a scene for several values of one key")
    p.add_argument("scene")
    p.add_argument("--param", required=True, metavar="KEY=V1,V2,...")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--out")
    p.add_argument("--fresh", action="store_true",
                   help="run every case from t = 0 (default: reuse finished cases of the same "
                        "scene in OUT and resume interrupted ones from their checkpoint)")
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_sweep)
    p = sub.add_parser("resume", help="continue a run from its last checkpoint (also past "
                       "its end: --cycles / --end)")
    p.add_argument("dir")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cycles", type=float, default=None,
                   help="continue to this many actuation periods from t = 0 (a later end)")
    g.add_argument("--end", type=float, default=None, help="continue to this end time [s]")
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
    p = sub.add_parser("info", help="dofs, cut cells, cost estimate of a scene")
    p.add_argument("scene")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.set_defaults(fn=_cmd_info)
    a = ap.parse_args(argv)
    try:
        return a.fn(a)
    except SceneError as e:
        _print(f"fsi-cutfem: invalid scene:\n{e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, NotImplementedError) as e:  # also a bad replay folder
        _print(f"fsi-cutfem: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # numerical or internal failure: full traceback for the report
        import traceback
        traceback.print_exc()
        _print(f"fsi-cutfem: failed: {type(e).__name__}: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
