"""Cost of the chapter-7 two-stroke study (thesis section 7.1, figures 7.4 and 7.6) from runs
of ``scenes/ch7_newtonian.toml``.

Reads finished or stopped run folders (``timeseries.csv``, ``summary.json``) and reports, per
run: dofs, steps and Newton iterations per actuation cycle (complete cycles and the fraction
run), wall time per step and per Newton iteration (with the phase split cut / assemble /
factor / solve), rejected steps, the steps that ended on a stroke switch and the Newton
iterations of the step after each switch; then extrapolates the study: ``cycles`` x
``forces`` x ``fluids`` runs of the measured cost per cycle (the start-up cycle counted at
the cost of a later one when the run has a complete later cycle).

Usage:
    .venv/bin/python benchmarks/ch7_cost.py RUN_DIR [RUN_DIR ...] [--cycles 11] [--forces 4]
        [--fluids 2] [--note TEXT] [--json results/ch7_cost.json]
    .venv/bin/python benchmarks/ch7_cost.py --run-band-x LO,HI,NX --run-cycles C --out DIR
        [--scene scenes/ch7_saliva.toml] [--set KEY=VALUE ...]

The runs are made with the console script, e.g.
``.venv/bin/fsi-cutfem run scenes/ch7_newtonian.toml --set time.cycles=1 --out DIR``.
Wall times depend on the machine's load: ``--note`` records it (the JSON cannot know it).

``--run-band-x`` runs the scene for ``C`` cycles (a folder ``--out`` that holds a checkpoint of
such a run is continued to ``C`` cycles) on a cheaper fluid mesh that is fine
(3x finer than elsewhere, ``mesh.band_x = [LO, HI, 3]`` with NX cells) only over the x range
the cilium actually sweeps, a mesh today's validator refuses: its resolution rule assumes the
cilium can reach x_base +- L, while at the forces of figure 7.6 the tip moves about 0.1 L.
The scene is validated as shipped and only its ``[mesh]`` is then replaced; the run stays
guarded at runtime (a cilium entering cells coarser than its thickness stops it with a
ThinSolidError). Compare its time series with a run of the shipped mesh to judge it.

JSON keys: ``runs`` (list of {dir, scene, status, ranks, dofs, t_end, period, cycles_run,
steps, steps_per_cycle (per complete cycle), steps_last_fraction, newton_mean,
wall_per_step_s, wall_per_newton_s, phase_share, rejected_steps, switch_steps, newton_after_switch,
tip_x_range_m, q_per_cycle, efficiency}), ``study`` ({cycles, forces, fluids, runs,
steps_per_cycle_used, wall_per_step_s_used, hours_serial, hours_two_at_a_time}), ``note``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _switches(scene: dict) -> np.ndarray | None:
    """Stroke switch times up to the scene's end (two-stroke only)."""
    a = scene["actuation"]
    if a.get("type") != "two_stroke":
        return None
    P, dt1, t0 = a["dt1"] + a["dt2"], a["dt1"], a.get("t0", 0.0)
    k = np.arange(int(math.ceil((scene["time"]["end"] - t0) / P)) + 1)
    return np.sort(np.concatenate([t0 + k * P + dt1, t0 + (k + 1) * P]))


def run_cost(folder: Path) -> dict:
    from fsi_cutfem.io import read_timeseries
    scene = json.loads((folder / "scene.json").read_text())
    summ_p = folder / "summary.json"
    summ = json.loads(summ_p.read_text()) if summ_p.exists() else {}
    ts = read_timeseries(folder / "timeseries.csv")
    t, newton, wall = ts["t"], ts["newton"], ts["wall"]
    P = scene["actuation"].get("period")
    steps = t.size - 1
    out = {"dir": str(folder), "scene": scene["scene"]["name"], "status": summ.get("status"),
           "ranks": summ.get("ranks"), "dofs": summ.get("dofs"), "t_end": float(t[-1]),
           "period": P, "steps": int(steps),
           "newton_mean": float(np.mean(newton[1:])) if steps else None,
           "wall_per_step_s": float(np.sum(wall[1:]) / steps) if steps else None,
           "wall_per_newton_s": float(np.sum(wall[1:]) / max(np.sum(newton[1:]), 1)),
           "rejected_steps": summ.get("rejected_steps"),
           "tip_x_range_m": [float(np.min(ts["tip_x"])), float(np.max(ts["tip_x"]))],
           "q_per_cycle": summ.get("q_per_cycle"), "efficiency": summ.get("efficiency")}
    phases = {p: float(np.sum(ts[f"t_{p}"])) for p in ("cut", "assemble", "factor", "solve")}
    tot = sum(phases.values()) or 1.0
    out["phase_share"] = {p: v / tot for p, v in phases.items()}
    if P:
        ncyc = int(math.floor(t[-1] / P + 1e-9))
        k = np.floor(t[1:] / P - 1e-9).astype(int)  # the cycle each step ends in
        out["cycles_run"] = float(t[-1] / P)
        out["steps_per_cycle"] = [int(np.sum(k == c)) for c in range(ncyc)]
        out["steps_last_fraction"] = int(np.sum(k >= ncyc))
    sw = _switches(scene)
    if sw is not None:
        hit = [float(s) for s in sw if s <= t[-1] * (1 + 1e-12)
               and np.any(np.abs(t - s) <= 1e-12 * max(s, 1e-300))]
        out["switch_steps"] = hit
        idx = [int(np.argmin(np.abs(t - s))) for s in hit]
        out["newton_after_switch"] = [int(newton[i + 1]) for i in idx if i + 1 < t.size]
    return out


def run_band_x(lo: float, hi: float, nx: int, cycles: float, out: Path,
               scene: Path = ROOT / "scenes" / "ch7_newtonian.toml",
               overrides: tuple[str, ...] = ()) -> None:
    """Run a chapter-7 scene (default ``ch7_newtonian.toml``; ``ch7_saliva.toml`` for the
    shear-thinning fluid) with ``--set``-style overrides on the band_x mesh (see the module
    docstring)."""
    import fsi_cutfem  # noqa: F401  (dolfinx_solver first)
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import _max_cell, _nodes, load_scene
    out = Path(out)
    if (out / "checkpoint" / "meta.json").exists():
        # continue that run to ``cycles`` (the band mesh is refused by the validator, so
        # the stored, validated scene is used as it is with only its end moved; the
        # console script's 'resume --cycles' would validate it again)
        stored = json.loads((out / "scene.json").read_text())
        stored["time"]["cycles"] = float(cycles)
        stored["time"]["end"] = float(cycles) * stored["actuation"]["period"]
        Simulation(stored, out=out).run(resume=True, extended=True)
        return
    sc = load_scene(Path(scene), [f"time.cycles={cycles!r}", *overrides])
    W, T = sc["domain"]["width"], sc["cilium"][0]["thickness"]
    h = _max_cell(_nodes(W, nx, [lo, hi, 3.0]), lo, hi)
    if not h < T / sc["mesh"]["cells_per_thickness"]:
        raise SystemExit(f"band [{lo}, {hi}] with nx = {nx}: hx = {h:.4g} m is not below "
                         f"T_c / {sc['mesh']['cells_per_thickness']}: raise NX")
    sc["mesh"] = {**sc["mesh"], "n": [nx, sc["mesh"]["n"][1]], "band_x": [lo, hi, 3.0]}
    sc["scene"]["description"] += f" [benchmark mesh: band_x = [{lo}, {hi}, 3], nx = {nx}]"
    Simulation(sc, out=out).run()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*")
    ap.add_argument("--run-band-x", default=None, metavar="LO,HI,NX")
    ap.add_argument("--run-cycles", type=float, default=0.1)
    ap.add_argument("--out", default="output/ch7_band_x")
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "ch7_newtonian.toml"),
                    help="the scene --run-band-x runs (default ch7_newtonian.toml)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override for --run-band-x (repeatable), e.g. actuation.f1=2e5")
    ap.add_argument("--cycles", type=float, default=11.0)
    ap.add_argument("--forces", type=int, default=4)
    ap.add_argument("--fluids", type=int, default=2)
    ap.add_argument("--note", default="")
    ap.add_argument("--json", default=str(ROOT / "results" / "ch7_cost.json"))
    a = ap.parse_args(argv)
    if a.run_band_x:
        lo, hi, nx = a.run_band_x.split(",")
        run_band_x(float(lo), float(hi), int(nx), a.run_cycles, Path(a.out), Path(a.scene),
                   tuple(a.set))
        return
    if not a.runs:
        ap.error("give run folders to read (or --run-band-x to make one)")
    runs = [run_cost(Path(r)) for r in a.runs]
    # the cost per cycle: a complete cycle after the first if any (the first holds the
    # start-up from rest), else the first complete one, else the fraction run, scaled
    best = max(runs, key=lambda r: r.get("cycles_run") or 0.0)
    spc = best.get("steps_per_cycle") or []
    if len(spc) >= 2:
        used = float(np.mean(spc[1:]))
    elif spc:
        used = float(spc[0])
    else:
        used = best["steps"] / best["cycles_run"] if best.get("cycles_run") else None
    n_runs = a.forces * a.fluids
    hours = (None if used is None else
             a.cycles * n_runs * used * best["wall_per_step_s"] / 3600.0)
    study = {"cycles": a.cycles, "forces": a.forces, "fluids": a.fluids, "runs": n_runs,
             "from_run": best["dir"], "steps_per_cycle_used": used,
             "wall_per_step_s_used": best["wall_per_step_s"], "hours_serial": hours,
             "hours_two_at_a_time": None if hours is None else hours / 2.0,
             "assumes": "every run costs what the measured Newtonian run costs per cycle "
                        "(a shear-thinning fluid may need more steps after each switch)"}
    res = {"runs": runs, "study": study, "note": a.note}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(study, indent=1))
    for r in runs:
        print(f"{r['dir']}: {r['steps']} steps to t = {r['t_end']:.4g} s, steps per cycle "
              f"{r.get('steps_per_cycle')}, {r['wall_per_step_s']:.1f} s/step, "
              f"{r['newton_mean']:.2f} Newton/step, tip x in {r['tip_x_range_m']}")


if __name__ == "__main__":
    main()
