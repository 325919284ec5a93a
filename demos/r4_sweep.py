"""Report of the rotating-force R4 sweep (thesis section 5.1.2, figures 5.4, 5.7, 5.8).

Reads the case folders that ``fsi-cutfem sweep scenes/rotating_sweep.toml --param
actuation.R4=...`` wrote (one per R4, finished or not) and evaluates the checks of the
transport scenes:

* the flow per cycle q (last complete cycle) decreases with R4 (figure 5.7);
* the mean flow rate q omega has its maximum inside [1e-4, 1e-3], at an R4 with a lower
  value on both sides (the thesis finds 3e-4, figure 5.8);
* the cycles needed to become periodic (tip path change per cycle below
  ``metrics.periodicity_tolerance``) versus R4.

Only finished cases enter the checks; the others are listed with how far they got.

Cases whose beat is not periodic within the sweep's cycles can be continued to more cycles
(``--continue-to N``): each is copied to ``--long`` (default ``<dir>_long``) and continued there
with ``fsi-cutfem resume COPY --cycles N`` (serial), so the sweep's own folders (and its
``sweep.json``) stay as they are. A finished continuation replaces the sweep's case of the same
R4 in the report; one already finished with N cycles, or periodic, is reused, a stopped one
resumed.
``--values`` restricts the continuation to some R4 (two invocations over disjoint values use
two cores).

Usage:
    .venv/bin/python demos/r4_sweep.py [--dir output/sweep_R4] [--json results/r4_sweep.json]
    .venv/bin/python demos/r4_sweep.py --continue-to 10 [--values 5e-4,1e-3] [--long DIR]

JSON: ``cases`` (per R4, ascending: ``R4``, ``omega``, ``status``, ``t_reached``, ``cycles``,
``q_per_cycle``, ``q_last``, ``mean_flow_rate``, ``periodicity_change``,
``periodic_after_cycle``, ``swept_area``, ``steps``, ``newton_mean``, ``wall_time_s``,
``ranks``, ``dofs``; and the stricter periodicity readings of :func:`relative_periodicity`:
``path_size``, ``periodicity_change_rel``, ``periodic_after_cycle_rel``, ``q_change_rel``,
``q_periodic_after_cycle``; a continued case also has ``sweep_cycles`` and
``sweep_q_per_cycle``), ``finished`` (R4 of the finished cases), ``checks``
(``q_decreasing``, ``R4_max_flow_rate``, ``max_flow_rate_inside`` with ``thesis_R4_max`` =
3e-4; None while fewer than three cases are finished), ``checks_at_common_cycle`` (the same
with the cases that still move taken at one cycle, :func:`at_common_cycle`; ``cycle``, ``q``,
``mean_flow_rate``), ``missing``. PNGs beside the JSON:
``<stem>_tip_paths.png`` (one panel per R4, red while f_x > 0) and ``<stem>.png`` (q, q omega
and the cycles to periodicity versus R4).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np

from fsi_cutfem.io import plot_sweep, plot_tip_paths, read_timeseries, write_json
from fsi_cutfem.metrics.cycles import flow_per_cycle, periodicity, resample_cycle

THESIS_R4_MAX = 3e-4
INTERVAL = (1e-4, 1e-3)


def _case(folder: Path) -> dict | None:
    try:
        scene = json.loads((folder / "scene.json").read_text())
    except (OSError, ValueError):
        return None
    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        s = {"status": "running or killed (no summary yet)"}
    if s.get("status") == "finished" and (s.get("t_end_reached") or 0.0) \
            < float(scene["time"]["end"]) * (1 - 1e-9):  # continued past its end, not done
        s = {"status": "running or stopped (continued past its first end)"}
    q = s.get("q_per_cycle") or []
    return {"R4": float(scene["actuation"]["R4"]),
            "omega": float(scene["actuation"]["R4"]) * scene["cilium"][0]["modulus"]
            / scene["fluid"]["viscosity"],
            "dir": str(folder), "status": s.get("status"), "t_reached": s.get("t_end_reached"),
            "t_end": scene["time"]["end"], "cycles": s.get("cycles"), "q_per_cycle": q,
            "q_last": q[-1] if q else None, "mean_flow_rate": s.get("mean_flow_rate"),
            "periodicity_change": s.get("periodicity_change"),
            "periodic_after_cycle": s.get("periodic_after_cycle"),
            "swept_area": s.get("swept_area"), "steps": s.get("steps"),
            "newton_mean": s.get("newton_iterations_mean"), "wall_time_s": s.get("wall_time_s"),
            "ranks": s.get("ranks"), "dofs": s.get("dofs"),
            "base": [scene["cilium"][0]["x"], 0.0],
            "periodicity_tolerance": float(scene["metrics"]["periodicity_tolerance"])}


def relative_periodicity(ts: dict, period: float, tol: float) -> dict:
    """Two stricter readings of "periodic" than the run's (tip path change / L < tol), for a
    cilium that hardly moves (high R4: a 1% of L change is then most of the path):

    * ``path_size``: the diagonal of the box around the last complete cycle's tip path;
      ``periodicity_change_rel``, ``periodic_after_cycle_rel``: the tip path change per
      cycle relative to it (:func:`periodicity` with that scale);
    * ``q_change_rel``: |q_k - q_(k-1)| / |q_k|, ``q_periodic_after_cycle``: the first cycle
      k where it is below ``tol`` (the thesis notes the flow may repeat before the motion).
    """
    out = {"path_size": None, "periodicity_change_rel": [], "periodic_after_cycle_rel": None,
           "q_change_rel": [], "q_periodic_after_cycle": None}
    out.update(q_decay([], period, tol))
    t = ts.get("t")
    if t is None or len(t) == 0 or t[-1] < 2 * period * (1 - 1e-9):
        return out  # no record, or fewer than two complete cycles
    xy = np.c_[ts["tip_x"], ts["tip_y"]]
    last = resample_cycle(t, xy, period, -1, 256)
    size = float(np.linalg.norm(last.max(axis=0) - last.min(axis=0)))
    out["path_size"] = size
    per = periodicity(t, xy, period, size, tol)
    out["periodicity_change_rel"] = per["change"]
    out["periodic_after_cycle_rel"] = per["periodic_after_cycle"]
    q = flow_per_cycle(t, ts["Q_right"], period)
    dq = [float(abs(q[k] - q[k - 1]) / abs(q[k])) for k in range(1, q.size)]
    out["q_change_rel"] = dq
    below = [k for k, d in enumerate(dq) if d < tol]
    out["q_periodic_after_cycle"] = below[0] + 2 if below else None
    if not below:
        out.update(q_decay(q, period, tol))
    return out


def q_decay(q, period: float, tol: float, fit: int = 4) -> dict:
    """Geometric fit of the last ``fit`` changes of q per cycle (cycle 1, the start from the
    straight cilium, left out), for a case still converging when its run ends.

    With dq_k = q_k - q_(k-1) = A r^k: ``q_decay_per_cycle`` r, ``slow_time_s`` -T / ln r (the
    time constant of the approach to the periodic beat), ``q_extrapolated`` q_last + dq_last
    r / (1 - r) (the geometric tail), and ``q_periodic_after_cycle_est``: the first cycle
    where |dq| / |q_extrapolated| falls below ``tol``. All None unless the changes have one
    sign, decrease (0 < r < 1) and lie on the fitted line (log residual < 0.3).
    """
    q = np.asarray(q, dtype=float)
    out = {"q_decay_per_cycle": None, "slow_time_s": None, "q_extrapolated": None,
           "q_periodic_after_cycle_est": None}
    dq = np.diff(q[1:])  # q_3 - q_2, q_4 - q_3, ... (1-based cycles)
    if dq.size < 3:
        return out
    dq = dq[-fit:]
    if not (np.all(dq > 0) or np.all(dq < 0)):
        return out
    k = np.arange(dq.size, dtype=float)
    slope, icpt = np.polyfit(k, np.log(np.abs(dq)), 1)
    resid = np.max(np.abs(np.log(np.abs(dq)) - (slope * k + icpt)))
    r = float(np.exp(slope))
    if not (0 < r < 1) or resid > 0.3:
        return out
    q_inf = float(q[-1] + dq[-1] * r / (1 - r))
    if q_inf == 0.0:
        return out
    n_more = max(0, int(np.ceil(np.log(tol * abs(q_inf) / abs(dq[-1])) / np.log(r))))
    out.update(q_decay_per_cycle=r, slow_time_s=float(-period / np.log(r)),
               q_extrapolated=q_inf, q_periodic_after_cycle_est=int(q.size + n_more))
    return out


def _relative(c: dict, ts: dict | None = None) -> dict:
    """:func:`relative_periodicity` of case ``c`` (reads its time series unless given)."""
    if ts is None:
        try:
            ts = read_timeseries(Path(c["dir"]) / "timeseries.csv")
        except (OSError, ValueError):
            ts = {}
    return relative_periodicity(ts, 1.0 / c["omega"], c["periodicity_tolerance"])


def at_common_cycle(cases: list[dict]) -> tuple[int | None, list[dict]]:
    """The cases with q and q omega of one cycle N for all: N is the fewest cycles run by a
    finished case that is not periodic (q change per cycle, :func:`relative_periodicity`),
    and a periodic case contributes its last cycle (it repeats). So runs of different lengths
    are compared at the same time from the start where they still move."""
    fin = [c for c in cases if c["status"] == "finished" and c["q_per_cycle"]]
    moving = [len(c["q_per_cycle"]) for c in fin if c.get("q_periodic_after_cycle") is None]
    if not moving:
        return None, cases
    n = int(min(moving))
    out = []
    for c in cases:
        c2 = dict(c)
        if c in fin and c.get("q_periodic_after_cycle") is None:
            c2["q_last"] = c["q_per_cycle"][n - 1]
            c2["mean_flow_rate"] = c2["q_last"] * c["omega"]
        out.append(c2)
    return n, out


def checks(cases: list[dict]) -> dict:
    """The sweep's checks on the finished cases (ascending R4)."""
    fin = [c for c in cases if c["status"] == "finished" and c["q_last"] is not None]
    out = {"q_decreasing": None, "R4_max_flow_rate": None, "max_flow_rate_inside": None,
           "interval": list(INTERVAL), "thesis_R4_max": THESIS_R4_MAX}
    if len(fin) < 3:
        return out
    r4 = np.array([c["R4"] for c in fin])
    q = np.array([c["q_last"] for c in fin])
    rate = np.array([c["mean_flow_rate"] for c in fin])
    out["q_decreasing"] = bool(np.all(np.diff(q) < 0))
    k = int(np.argmax(rate))
    out["R4_max_flow_rate"] = float(r4[k])
    # a maximum needs a lower flow rate on both sides
    interior = 0 < k < len(fin) - 1
    out["max_flow_rate_inside"] = bool(interior and INTERVAL[0] <= r4[k] <= INTERVAL[1])
    return out


def _cases(root: Path) -> list[dict]:
    return sorted((c for c in map(_case, sorted(root.glob("actuation_R4=*"))) if c),
                  key=lambda c: c["R4"])


def continue_cases(cases: list[dict], long: Path, cycles: float, values=None) -> None:
    """Continue the finished cases that are not periodic (tip path change relative to the
    path's size, :func:`relative_periodicity`) to ``cycles`` cycles in copies under ``long``
    (``fsi-cutfem resume COPY --cycles N``, one serial process after the other)."""
    exe = Path(sys.executable).parent / "fsi-cutfem"
    for c in cases:
        if values is not None and not any(abs(c["R4"] - v) <= 1e-9 * v for v in values):
            continue
        if c["status"] != "finished" or _relative(c)["periodic_after_cycle_rel"] is not None:
            continue  # (the stricter reading: a tiny path passes the 1%-of-L test at once)
        src = Path(c["dir"])
        dst = long / src.name
        old = _case(dst) if dst.exists() else None
        if old is None:
            print(f"--- R4 = {c['R4']:g}: copying {src} -> {dst}", flush=True)
            shutil.copytree(src, dst, dirs_exist_ok=False)
        elif old["status"] == "finished" and old["cycles"] is not None and (
                old["cycles"] >= cycles
                or _relative(old)["periodic_after_cycle_rel"] is not None):
            print(f"--- R4 = {c['R4']:g}: {dst} has {old['cycles']} cycles (reused)", flush=True)
            continue
        # a finished copy is extended; a stopped one (Ctrl-C, killed) continues its extension
        ext = old is None or old["status"] == "finished"
        cmd = [str(exe), "resume", str(dst)] + (["--cycles", f"{cycles:g}"] if ext else [])
        print(f"--- R4 = {c['R4']:g}: {' '.join(cmd)}", flush=True)
        r = subprocess.run(cmd)
        if r.returncode not in (0, 130):
            print(f"    exit code {r.returncode}; see {dst}/run.log", flush=True)
        if r.returncode == 130:
            raise SystemExit(130)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="output/sweep_R4", help="the sweep's --out folder")
    ap.add_argument("--json", default="results/r4_sweep.json")
    ap.add_argument("--long", default=None,
                    help="folder of the continued cases (default <dir>_long)")
    ap.add_argument("--continue-to", type=float, default=None, metavar="N",
                    help="continue the finished cases that are not periodic to N cycles")
    ap.add_argument("--values", default=None,
                    help="with --continue-to: only these R4 (comma separated)")
    a = ap.parse_args(argv)
    root = Path(a.dir)
    long = Path(a.long) if a.long else root.with_name(root.name + "_long")
    cases = _cases(root)
    if not cases:
        raise SystemExit(f"no sweep cases in {root}: run 'fsi-cutfem sweep "
                         f"scenes/rotating_sweep.toml --param actuation.R4=... --out {root}'")
    if a.values is not None and a.continue_to is None:
        ap.error("--values only selects the cases of --continue-to")
    if a.continue_to is not None:
        if a.continue_to <= 0:
            ap.error(f"--continue-to must be positive, got {a.continue_to}")
        try:
            vals = None if a.values is None else [float(v) for v in a.values.split(",")]
        except ValueError:
            ap.error(f"--values: expected R4 values separated by commas (e.g. 2e-3,5e-3), "
                     f"got {a.values!r}")
        long.mkdir(parents=True, exist_ok=True)
        continue_cases(cases, long, a.continue_to, vals)
    # a finished continuation replaces the sweep's case of the same R4
    if long.is_dir():
        cont = {c["R4"]: c for c in _cases(long) if c["status"] == "finished"}
        for i, c in enumerate(cases):
            if c["R4"] in cont:
                cases[i] = dict(cont[c["R4"]], sweep_cycles=c["cycles"],
                                sweep_q_per_cycle=c["q_per_cycle"])
    path = Path(a.json)
    panels = []
    for c in cases:
        try:
            ts = read_timeseries(Path(c["dir"]) / "timeseries.csv")
        except (OSError, ValueError):
            continue
        if c["t_reached"] is None:  # still running (or killed): how far its record goes
            c["t_reached"] = float(ts["t"][-1])
        c.update(_relative(c, ts))
        panels.append({"tip_xy": np.c_[ts["tip_x"], ts["tip_y"]], "fx": ts["fx"],
                       "base": c["base"],
                       "title": f"R4 = {c['R4']:g}" + ("" if c["status"] == "finished" else
                                                       f" (t = {ts['t'][-1]:.3g} s)")})
    if panels:
        plot_tip_paths(panels, path.with_name(path.stem + "_tip_paths.png"))
    data = {"cases": cases, "finished": [c["R4"] for c in cases if c["status"] == "finished"],
            "missing": [{"R4": c["R4"], "status": c["status"], "t_reached": c["t_reached"],
                         "t_end": c["t_end"]} for c in cases if c["status"] != "finished"],
            "checks": checks(cases)}
    # the same checks with every case that still moves taken at the same cycle N
    n_common, common = at_common_cycle(cases)
    data["checks_at_common_cycle"] = dict(checks(common), cycle=n_common,
                                          q=[c["q_last"] for c in common],
                                          mean_flow_rate=[c["mean_flow_rate"] for c in common])
    fin = [c for c in cases if c["status"] == "finished"]
    if fin:
        plot_sweep([c["R4"] for c in fin],
                   {"q (last cycle) [m$^2$]": [c["q_last"] for c in fin],
                    r"q $\omega$ [m$^2$/s]": [c["mean_flow_rate"] for c in fin],
                    "periodic after cycle [-]": {
                        "tip path change / L": [c["periodic_after_cycle"] for c in fin],
                        "tip path change / path size":
                            [c["periodic_after_cycle_rel"] for c in fin],
                        "q change / q": [c["q_periodic_after_cycle"] for c in fin],
                        "> none within the cycles run": [
                            c["cycles"] if None in (c["periodic_after_cycle"],
                                                    c["periodic_after_cycle_rel"],
                                                    c["q_periodic_after_cycle"]) else None
                            for c in fin]}},
                   path.with_name(path.stem + ".png"), xlabel="$R_4 = \\omega t_3$ [-]")
    write_json(path, data)
    ck = data["checks"]
    cc = data["checks_at_common_cycle"]
    print(f"{len(fin)} of {len(cases)} cases finished; last cycles: q decreasing: "
          f"{ck['q_decreasing']}; max of q omega at R4 = {ck['R4_max_flow_rate']} (inside "
          f"{list(INTERVAL)}: {ck['max_flow_rate_inside']}; thesis {THESIS_R4_MAX}); at cycle "
          f"{cc['cycle']}: q decreasing {cc['q_decreasing']}, max at {cc['R4_max_flow_rate']} "
          f"(inside: {cc['max_flow_rate_inside']}); wrote {path}")
    return data


if __name__ == "__main__":
    main()
