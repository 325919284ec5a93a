"""Is the slow drift of the rotating-force beat above R4 = 3e-4 physics or numerics? (issue 26)

At R4 = 1e-3 (thesis section 5.1.2) the cilium of ``scenes/rotating_sweep.toml`` leans over
slowly before its beat repeats. This study runs that case, one process after the other
(serial), in a periodic channel and in a closed box (``domain.kind = "box"``, no net flow), on
the sweep's fluid mesh (cell T_c / 1.5 where the cilium reaches) and on T_c / 2, with the step
tolerance and ``time.dt_max`` halved, and with the solid mesh refined (``cilium.0.cells_across``
3 -> 6), and reads per cycle:

* the drift: the tip path change per cycle in units of L, ``max_phase |x_k - x_(k-1)| / L``
  over the phase-resampled tip paths of consecutive cycles
  (:func:`fsi_cutfem.metrics.cycles.periodicity`, the run's ``periodicity_change`` and the
  reading of ``demos/r4_sweep.py``); entry i compares cycle i + 2 with cycle i + 1;
* q, the net flow per cycle through the right boundary (zero in the closed box, where that
  boundary is a wall);
* the cycle-mean tip position (the lean) and, in the channel, the mean flow velocity
  q omega / H;
* the cycle-mean flow beside the cilium: <u_x>(y) on vertical lines between the cilium and
  the side (from the fluid frames, 20 per cycle), its mean over the cilium's layer 0 <= y <= L
  and the mean shear <u_x>(L) / L across that layer.

The drift converges when every refinement changes it by less than ``DRIFT_TOL`` (10 %) in
every common cycle: an error of first order in the refined size would change it by at least
25 % (T_c / 1.5 -> T_c / 2) or 50 % (step, solid mesh halved).

Mechanism: two small-force runs (``scenes/drift_relaxation.toml``, channel and box) measure
the elasto-viscous relaxation time tau of the cilium's bending mode (fit of the tip's approach
to its static deflection), the only restoring mechanism of the mean shape under the zero-mean
rotating force. It is compared with the decay time of the drift, -T / ln r from a geometric fit
of the drift per cycle over the cycles after the second (:func:`decay_rate`).

Each case runs with the CLI (``fsi-cutfem run SCENE --set ... --out DIR``, PYTHONPATH set to
this checkout); a finished case folder is reused, one with fewer cycles is continued
(``fsi-cutfem resume DIR --cycles N``), an interrupted one resumed from its checkpoint, so an
interrupted study continues where it stopped. A case folder whose scene differs (other than in
its end time and output settings) is refused. While a case runs, ``DIR.lock`` holds the PID of
its process; a call that finds a live lock skips that case (reports what is there).

Usage:
    .venv/bin/python demos/periodicity_drift.py [--quick] [--json PATH] [--out DIR]
        [--cases channel,channel_T2,... | none]

``--cases none`` only collects the finished (and running) cases. ``--quick`` (< 2 min): a
thick cilium (T_c = 0.04 m) on a coarse mesh for 0.1 cycle, only checking the pipeline (no
complete cycle: empty per-cycle lists); it writes under ``output/periodicity_drift_quick``.

Timings (``wall_s``) are the runs' wall times on a 2-core machine shared with other jobs: not
clean cost figures.

JSON keys:

* ``cases``: one per case run (order of :data:`CASES`): ``name``, ``domain``, ``mesh`` (name,
  e.g. ``"T/1.5"``), ``n``, ``tolerance``, ``dt_max`` (s), ``cells_across``, ``solid_h`` (m),
  ``cycles`` (complete cycles), ``drift_per_cycle`` (cycles 2..N, units of L),
  ``q_per_cycle`` (m^2), ``mean_tip_per_cycle`` ([x, y] per cycle, m),
  ``mean_velocity_per_cycle`` (q omega / H, m/s), ``drift_decay`` (:func:`decay_rate` of the
  drift: ``ratio``, ``tau_s``, ``log_residual``, ``cycles_fitted``), ``mean_flow`` (per
  vertical line ``"x=X"`` of :data:`PROFILE_X`, from the cycle-mean velocity profiles of the
  fluid frames, :func:`flow_readings`: ``layer_velocity`` (m/s), ``layer_shear`` (1/s),
  ``flux`` (m^2/s) per cycle), ``steps``,
  ``newton_mean``, ``dofs``, ``wall_s``, ``status``, ``dir``;
* ``comparisons``: per refinement (``domain``, ``refinement``, ``reference``, ``refined``,
  ``cycles`` compared, ``drift_rel_change`` and ``q_rel_change`` per common cycle and their
  maxima ``drift_max_rel_change``, ``q_max_rel_change``);
* ``converged``: true when every planned comparison (mesh, step, solid mesh; channel and
  box) is complete with ``drift_max_rel_change`` < ``drift_tol``, false as soon as one is
  not, None otherwise; ``missing_refinements`` (the planned comparisons not complete);
  ``drift_tol``;
* ``relaxation``: per domain the small-force run's ``tau_s``, ``tip_x_inf`` (m),
  ``deflection`` (m), ``fit_residual`` (m), ``force`` (N m^-3), ``status``, ``wall_s``;
* ``mechanism``: ``period_s``, ``drift_tau_s`` and ``relaxation_tau_s`` per domain,
  ``lean_channel_minus_box`` (difference of the mean tip positions per cycle, m),
  ``mean_velocity_channel`` (m/s);
* ``conclusion`` (text), ``R4``, ``machine_note``, ``quick``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401
import numpy as np

from fsi_cutfem.io import plot_sweep, read_timeseries, write_json
from fsi_cutfem.metrics.cycles import cycle_boundaries, flow_per_cycle, integrate, periodicity
from fsi_cutfem.scenes.schema import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "rotating_sweep.toml"
RELAX_SCENE = ROOT / "scenes" / "drift_relaxation.toml"
R4 = 1e-3

#: fluid meshes (n, band_y): hx = 1/nx, hy in the band = (0.65 r + 0.35) / (r ny), as
#: demos/cilium_resolution.py
MESHES = {"T/1.5": ([76, 58], [0.0, 0.6, 3.0]),    # h = 0.0132 m = T_c / 1.5 (the sweep's)
          "T/2": ([100, 77], [0.0, 0.6, 3.0])}     # h = 0.0100 m = T_c / 2

#: the cases in the order they run (most informative pairs first). ``dt_max`` None: the
#: scene's derived period/100; ``cycles``: complete cycles wanted
CASES = [
    dict(name="channel", domain="channel", mesh="T/1.5", tolerance=0.75, dt_max=None,
         cells_across=3, cycles=8),
    dict(name="channel_T2", domain="channel", mesh="T/2", tolerance=0.75, dt_max=None,
         cells_across=3, cycles=6),
    dict(name="box", domain="box", mesh="T/1.5", tolerance=0.75, dt_max=None,
         cells_across=3, cycles=6),
    dict(name="box_T2", domain="box", mesh="T/2", tolerance=0.75, dt_max=None,
         cells_across=3, cycles=6),
    dict(name="channel_dt", domain="channel", mesh="T/1.5", tolerance=0.375, dt_max=5e-4,
         cells_across=3, cycles=6),
    dict(name="channel_solid", domain="channel", mesh="T/1.5", tolerance=0.75, dt_max=None,
         cells_across=6, cycles=6),
    dict(name="box_dt", domain="box", mesh="T/1.5", tolerance=0.375, dt_max=5e-4,
         cells_across=3, cycles=6),
    dict(name="box_solid", domain="box", mesh="T/1.5", tolerance=0.75, dt_max=None,
         cells_across=6, cycles=6),
]
#: small-force relaxation runs (mechanism), run after the channel pair
RELAX = [dict(name="relax_channel", domain="channel"), dict(name="relax_box", domain="box")]
ORDER = ["channel", "channel_T2", "relax_channel", "relax_box", "box", "box_T2",
         "channel_dt", "channel_solid", "box_dt", "box_solid"]
#: (refinement, reference case, refined case) per domain
PAIRS = [("mesh T/1.5 -> T/2", "{d}", "{d}_T2"),
         ("tolerance and dt_max halved", "{d}", "{d}_dt"),
         ("solid mesh T_c/3 -> T_c/6", "{d}", "{d}_solid")]
DRIFT_TOL = 0.10
#: vertical lines (x, m) of the cycle-mean velocity profiles: between the cilium (x = 0.5) and
#: the side (wall or periodic image); x = 0 in the channel is midway between two cilia
PROFILE_X = {"channel": [0.0, 0.25, 0.75], "box": [0.25, 0.75]}
QUICK = dict(name="quick", domain="channel", mesh="coarse", tolerance=0.75, dt_max=None,
             cells_across=3, cycles=0.1)
MACHINE_NOTE = ("wall_s: serial runs (one process) on a 2-core machine shared with other "
                "jobs (tests, other studies); not clean cost figures")
#: scene sections that decide a run's numbers; the end time may differ (continued runs)
_KEYS = ("domain", "mesh", "fluid", "cilium", "actuation", "time")


# ------------------------------------------------------------------------ analysis helpers
def cycle_means(t, y, period: float) -> np.ndarray:
    """Mean of the piecewise-linear signal ``y`` (len(t) rows, any trailing shape) over each
    complete cycle ``[kT, (k+1)T]``; shape (N,) + y.shape[1:]."""
    b = cycle_boundaries(float(np.asarray(t)[-1]), period)
    if b.size < 2:
        return np.zeros((0,) + np.asarray(y).shape[1:])
    return np.asarray(integrate(t, y, b[:-1], b[1:])) / period


def decay_rate(values, period: float, skip: int = 1) -> dict:
    """Geometric fit ``v_k = A r^k`` of a positive per-cycle sequence (e.g. the drift per
    cycle) after its first ``skip`` entries (the start-up from the straight cilium).

    Returns ``ratio`` r, ``tau_s`` = -period / ln r (the e-folding time of the approach to the
    periodic beat; None unless 0 < r < 1), ``log_residual`` (largest |ln v_k - fit|) and
    ``cycles_fitted``; all None with fewer than 3 entries fitted or a non-positive one.
    """
    v = np.asarray(values, dtype=float)[skip:]
    out = {"ratio": None, "tau_s": None, "log_residual": None, "cycles_fitted": int(v.size)}
    if v.size < 3 or np.any(~np.isfinite(v)) or np.any(v <= 0):
        return out
    k = np.arange(v.size, dtype=float)
    slope, icpt = np.polyfit(k, np.log(v), 1)
    r = float(np.exp(slope))
    out.update(ratio=r, log_residual=float(np.max(np.abs(np.log(v) - slope * k - icpt))),
               tau_s=float(-period / np.log(r)) if 0 < r < 1 else None)
    return out


def relative_changes(ref, fine) -> list[float]:
    """``|ref_k - fine_k| / |fine_k|`` over the entries both sequences have (None where the
    refined value is zero)."""
    n = min(len(ref), len(fine))
    return [None if fine[k] == 0 else float(abs(ref[k] - fine[k]) / abs(fine[k]))
            for k in range(n)]


def relaxation_fit(t, x, remaining: float = 0.6) -> dict:
    """Fit ``x(t) = x_inf - A exp(-t / tau)`` to the approach of a tip coordinate to its static
    value, over the samples where the remaining distance to the last value is below
    ``remaining`` times the initial one (past the fast start-up of the higher modes).

    Returns ``tau_s``, ``x_inf`` (same unit as x), ``amplitude`` A and ``fit_residual`` (largest
    |x - fit| over the fitted samples); ``tau_s`` None if the fit fails or the record is
    shorter than 3 tau (the approach is then not seen far enough to separate x_inf and tau).
    """
    from scipy.optimize import curve_fit
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    out = {"tau_s": None, "x_inf": None, "amplitude": None, "fit_residual": None}
    d = np.abs(x - x[-1])
    if t.size < 5 or d[0] == 0:
        return out
    m = np.arange(t.size) >= int(np.argmax(d < remaining * d[0]))
    if m.sum() < 5:
        return out

    def f(s, xi, a, tau):
        return xi - a * np.exp(-s / tau)
    p0 = (x[-1], x[-1] - x[0], 0.2 * t[-1])
    try:
        (xi, a, tau), _ = curve_fit(f, t[m], x[m], p0=p0, maxfev=20000)
    except RuntimeError:
        return out
    if not (tau > 0 and np.isfinite(tau)) or t[-1] < 3 * tau:
        return out
    out.update(tau_s=float(tau), x_inf=float(xi), amplitude=float(a),
               fit_residual=float(np.max(np.abs(x[m] - f(t[m], xi, a, tau)))))
    return out


def read_vtu(path, names=("u",)) -> tuple[np.ndarray, dict]:
    """Points (m, 3) and the named point arrays of an ASCII ``.vtu`` piece (as the runner's
    ``dolfinx.io.VTKFile`` frames are written)."""
    import xml.etree.ElementTree as ET
    piece = ET.parse(path).getroot().find("UnstructuredGrid/Piece")
    pts = np.array(piece.find("Points/DataArray").text.split(), dtype=float).reshape(-1, 3)
    out = {}
    for arr in piece.find("PointData"):
        if arr.get("Name") in names:
            v = np.array(arr.text.split(), dtype=float)
            out[arr.get("Name")] = v.reshape(pts.shape[0], -1)
    missing = set(names) - set(out)
    if missing:
        raise ValueError(f"{path}: no point arrays {sorted(missing)}")
    return pts, out


def line_profile(points, values, x0: float, y) -> np.ndarray:
    """``values`` (one per point) on the vertical line x = ``x0`` (nodes within 1e-9 m of it:
    a vertex line of the background mesh), linearly interpolated at ``y``."""
    m = np.abs(points[:, 0] - x0) < 1e-9
    if m.sum() < 2:
        raise ValueError(f"no mesh nodes on the line x = {x0}")
    yy, idx = np.unique(np.round(points[m, 1], 12), return_index=True)
    return np.interp(y, yy, np.asarray(values)[m][idx])


def frame_files(folder: Path) -> list[tuple[float, Path]]:
    """(time, piece) of the fluid frames of a serial run folder (``fluid.pvd``)."""
    import xml.etree.ElementTree as ET
    root = ET.parse(folder / "fluid.pvd").getroot()
    return [(float(d.get("timestep")), folder / d.get("file")) for d in root.iter("DataSet")]


def mean_flow_profiles(folder: Path, period: float, xs, y) -> np.ndarray:
    """Cycle-mean horizontal velocity <u_x>(x, y) on the vertical lines ``xs`` per complete
    cycle, shape (N, len(xs), len(y)), from the fluid frames (``output.field_interval``
    apart, piecewise linear in time between them: :func:`cycle_means`). Cached in
    ``folder/mean_profiles.npz`` (re-read when the run has more frames)."""
    xs, y = np.asarray(xs, dtype=float), np.asarray(y, dtype=float)
    frames = frame_files(folder)
    cache = folder / "mean_profiles.npz"
    t = np.array([f[0] for f in frames])
    prof = None
    if cache.exists():
        c = np.load(cache)
        if (c["t"].shape == t.shape and np.allclose(c["t"], t) and np.array_equal(c["y"], y)
                and np.array_equal(c["xs"], xs)):
            prof = c["profiles"]
    if prof is None:
        prof = []
        for _, f in frames:
            pts, v = read_vtu(f)
            prof.append([line_profile(pts, v["u"][:, 0], x0, y) for x0 in xs])
        prof = np.array(prof)
        np.savez(cache, t=t, y=y, xs=xs, profiles=prof)
    return cycle_means(t, prof, period)


def flow_readings(profiles: np.ndarray, xs, y, length: float) -> dict:
    """Per cycle and line x: the mean horizontal velocity over the cilium's layer,
    ``layer_velocity`` = (1/L) int_0^L <u_x> dy (m/s), the mean shear across it,
    ``layer_shear`` = <u_x>(L) / L (1/s; u = 0 on the floor), and the flux
    ``flux`` = int_0^H <u_x> dy (m^2/s). ``profiles``: :func:`mean_flow_profiles`."""
    y = np.asarray(y, dtype=float)
    m = y <= length * (1 + 1e-12)
    uL = np.array([[np.interp(length, y, p) for p in cyc] for cyc in profiles])
    out = {}
    for j, x0 in enumerate(xs):
        P = profiles[:, j, :]
        out[f"x={x0:g}"] = {
            "layer_velocity": (np.trapezoid(P[:, m], y[m], axis=1) / length).tolist(),
            "layer_shear": (uL[:, j] / length).tolist(),
            "flux": np.trapezoid(P, y, axis=1).tolist()}
    return out


def case_metrics(ts: dict, period: float, length: float, height: float, tol: float) -> dict:
    """Per-cycle readings of one run's time series (see the module docstring)."""
    t = ts["t"]
    xy = np.c_[ts["tip_x"], ts["tip_y"]]
    per = periodicity(t, xy, period, length, tol)
    q = flow_per_cycle(t, ts["Q_right"], period)
    return {"cycles": int(q.size), "drift_per_cycle": per["change"],
            "q_per_cycle": [float(v) for v in q],
            "mean_tip_per_cycle": cycle_means(t, xy, period).tolist(),
            "mean_velocity_per_cycle": [float(v / (period * height)) for v in q],
            "drift_decay": decay_rate(per["change"], period)}


def comparisons(cases: dict) -> list[dict]:
    """Drift and q of each refined case against its reference, per common cycle."""
    out = []
    for dom in ("channel", "box"):
        for what, ref, fine in PAIRS:
            a, b = cases.get(ref.format(d=dom)), cases.get(fine.format(d=dom))
            if not a or not b or not a["drift_per_cycle"] or not b["drift_per_cycle"]:
                continue
            dr = relative_changes(a["drift_per_cycle"], b["drift_per_cycle"])
            dq = (relative_changes(a["q_per_cycle"], b["q_per_cycle"]) if dom == "channel"
                  else [])
            out.append({"domain": dom, "refinement": what, "reference": a["name"],
                        "refined": b["name"], "cycles": f"2-{len(dr) + 1}",
                        "drift_rel_change": dr,
                        "drift_max_rel_change": max((v for v in dr if v is not None),
                                                    default=None),
                        "q_rel_change": dq,
                        "q_max_rel_change": max((v for v in dq if v is not None),
                                                default=None)})
    return out


# ---------------------------------------------------------------------------- running
def case_scene(case: dict, quick: bool = False) -> tuple[Path, list[str]]:
    """Scene file and ``--set`` overrides of a case."""
    if case["name"].startswith("relax"):
        return RELAX_SCENE, [f"domain.kind={case['domain']}"]
    if quick:
        n, band = [40, 30], [0.0, 0.6, 3.0]  # h = 0.025 m < T_c / 1.5 with T_c = 0.04 m
    else:
        n, band = MESHES[case["mesh"]]
    sets = [f"actuation.R4={R4}", f"time.cycles={case['cycles']}", f"domain.kind={case['domain']}",
            f"mesh.n={n}", f"mesh.band_y={band}", f"time.tolerance={case['tolerance']}",
            f"cilium.0.cells_across={case['cells_across']}", "output.fields=['u', 'p']"]
    if case["dt_max"] is not None:
        sets.append(f"time.dt_max={case['dt_max']}")
    if quick:
        sets += ["cilium.0.thickness=0.04", "output.plots=false"]
    return SCENE, sets


def case_dir(case: dict, root: Path, scene: dict, quick: bool = False) -> Path:
    """The case's run folder, named by its settings (``scene``: the case's loaded scene)."""
    if case["name"].startswith("relax") or quick:
        return root / case["name"]
    n = scene["mesh"]["n"]
    return root / (f"{case['domain']}_n{n[0]}x{n[1]}_tol{case['tolerance']:g}"
                   f"_dtmax{scene['time']['dt_max']:g}_ca{case['cells_across']}")


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def folder_state(folder: Path, scene: dict) -> str:
    """``fresh`` (nothing there), ``finished`` (to the scene's end or later), ``short``
    (finished before the scene's end: continue), ``stopped`` (interrupted or killed: resume),
    ``failed``, or ``running`` (a live lock). Raises SystemExit when the folder holds a run of
    another scene (other than its end time and outputs)."""
    old = _read(folder / "scene.json")
    if old is None:
        return "fresh"
    ref = json.loads(json.dumps(scene))
    for k in _KEYS:
        a, b = old.get(k), ref.get(k)
        if k == "time":
            a, b = ({x: v for x, v in (d or {}).items() if x not in ("end", "cycles")}
                    for d in (a, b))
        if isinstance(a, dict) and isinstance(b, dict):
            # a key the stored scene lacks came into the schema after that run, which ran
            # with the behaviour its default now names (e.g. fluid.kappa_viscosity)
            b = {x: v for x, v in b.items() if x in a}
        if a != b:
            raise SystemExit(f"{folder} holds a run of another scene (section [{k}] differs): "
                             "move it away or choose another --out")
    lock = folder.with_name(folder.name + ".lock")
    if lock.exists():
        try:
            os.kill(int(lock.read_text().split()[0]), 0)
            return "running"
        except (OSError, ValueError, IndexError):
            pass  # a stale lock
    s = _read(folder / "summary.json") or {}
    st = str(s.get("status"))
    if st == "finished":
        reached = float(s.get("t_end_reached") or 0.0)
        if reached >= float(old["time"]["end"]) * (1 - 1e-9):
            return ("finished" if reached >= float(scene["time"]["end"]) * (1 - 1e-9)
                    else "short")
        return "stopped"  # continued past its first end, then stopped
    if st.startswith("failed"):
        return "failed"
    return "stopped"


def run_case(case: dict, root: Path, quick: bool = False) -> str:
    """Bring one case to its cycles with the CLI (serial); returns the folder's state after."""
    scene_file, sets = case_scene(case, quick)
    scene = load_scene(scene_file, sets)
    folder = case_dir(case, root, scene, quick)
    state = folder_state(folder, scene)
    exe = str(Path(sys.executable).parent / "fsi-cutfem")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    lock = folder.with_name(folder.name + ".lock")
    log = folder.with_name(folder.name + ".log")
    for _ in range(3):  # fresh/stopped -> (short ->) finished
        if state in ("finished", "failed", "running"):
            return state
        if state == "fresh":
            cmd = [exe, "run", str(scene_file)] + [f"--set={s}" for s in sets] + [
                "--out", str(folder)]
        elif state == "stopped":
            cmd = [exe, "resume", str(folder)]
        else:  # short
            cmd = [exe, "resume", str(folder)] + (
                ["--cycles", f"{case['cycles']:g}"] if "cycles" in case
                else ["--end", f"{scene['time']['end']:g}"])
        print(f"--- {case['name']}: {' '.join(cmd)}", flush=True)
        root.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as fh:
            p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
            lock.write_text(f"{p.pid}\n")
            try:
                rc = p.wait()
            finally:
                lock.unlink(missing_ok=True)
        if rc == 130:
            raise SystemExit(f"{case['name']} interrupted; call again to resume it")
        if rc not in (0, 3):
            print(f"    exit code {rc}; see {log}", flush=True)
            return "failed"
        state = folder_state(folder, scene)
    return state


def collect_case(case: dict, root: Path, quick: bool = False) -> dict | None:
    """Readings of one case folder (finished, running or stopped), None if it has no record."""
    scene_file, sets = case_scene(case, quick)
    scene = load_scene(scene_file, sets)
    folder = case_dir(case, root, scene, quick)
    sc = _read(folder / "scene.json")
    try:
        ts = read_timeseries(folder / "timeseries.csv")
    except (OSError, ValueError):
        return None
    if sc is None or ts["t"].size < 2:
        return None
    s = _read(folder / "summary.json") or {}
    state = folder_state(folder, scene)
    cil = sc["cilium"][0]
    row = {"name": case["name"], "domain": sc["domain"]["kind"], "dir": str(folder),
           "status": state, "t_reached": float(ts["t"][-1]), "t_end": sc["time"]["end"],
           "steps": int(ts["step"][-1]), "newton_mean": float(np.mean(ts["newton"][1:])),
           "dofs": s.get("dofs"),
           "wall_s": float(np.sum(ts["wall"])) if state == "running"
           else s.get("wall_time_s")}
    if case["name"].startswith("relax"):
        fit = relaxation_fit(ts["t"], ts["tip_x"])
        row.update(force=sc["actuation"]["f"], tau_s=fit["tau_s"], tip_x_inf=fit["x_inf"],
                   deflection=None if fit["x_inf"] is None else fit["x_inf"] - cil["x"],
                   fit_residual=fit["fit_residual"])
        return row
    row.update({"mesh": case["mesh"], "n": sc["mesh"]["n"], "tolerance": sc["time"]["tolerance"],
                "dt_max": sc["time"]["dt_max"], "cells_across": cil["cells_across"],
                "solid_h": cil["thickness"] / cil["cells_across"]})
    period, H = sc["actuation"]["period"], sc["domain"]["height"]
    row.update(case_metrics(ts, period, cil["length"], H, sc["metrics"]["periodicity_tolerance"]))
    row["mean_flow"] = None
    if row["cycles"] and (folder / "fluid.pvd").exists():
        xs = PROFILE_X[row["domain"]]
        y = np.linspace(0.0, H, 201)
        try:
            prof = mean_flow_profiles(folder, period, xs, y)
        except (OSError, ValueError) as e:  # frames missing or unreadable: say so, go on
            print(f"    {case['name']}: no mean flow profiles ({e})", flush=True)
        else:
            row["mean_flow"] = flow_readings(prof[:row["cycles"]], xs, y, cil["length"])
    return row


# ------------------------------------------------------------------------------ report
def _fmt(v, f="{:.3g}"):
    return "n/a" if v is None else f.format(v)


def conclusion(cases: dict, comps: list[dict], converged, relax: dict,
               missing: list[str] = ()) -> str:
    parts = []
    for c in comps:
        parts.append(f"{c['domain']}, {c['refinement']}: drift changes by at most "
                     f"{_fmt(c['drift_max_rel_change'], '{:.1%}')} over cycles {c['cycles']}"
                     + (f", q by at most {_fmt(c['q_max_rel_change'], '{:.1%}')}"
                        if c["q_rel_change"] else ""))
    if converged is None and comps:
        head = (f"Not decided yet: the refinements finished so far change the drift by less "
                f"than {DRIFT_TOL:.0%} per cycle; still to run: {'; '.join(missing)}.")
    elif converged is None:
        head = "Not decided yet: no refined case has finished a complete comparison."
    elif converged:
        head = (f"The drift converges (every refinement changes it by less than "
                f"{DRIFT_TOL:.0%} per cycle): it is physics, not discretisation.")
    else:
        head = (f"The drift does not converge to {DRIFT_TOL:.0%} under every refinement; see "
                "the comparisons.")
    mech = []
    for dom in ("channel", "box"):
        c, r = cases.get(dom), relax.get(dom)
        if c and c["drift_decay"]["tau_s"] is not None:
            mech.append(f"{dom}: drift decays by {c['drift_decay']['ratio']:.2f} per cycle "
                        f"(tau = {c['drift_decay']['tau_s']:.2f} s)"
                        + (f", small-force relaxation time {r['tau_s']:.2f} s"
                           if r and r.get("tau_s") else ""))
    return " ".join([head] + [p + "." for p in parts] + [m + "." for m in mech])


def plot(cases: list[dict], path: Path) -> Path | None:
    rows = [c for c in cases if c.get("q_per_cycle")]
    if not rows:
        return None
    nmax = max(c["cycles"] for c in rows)
    cyc = np.arange(1, nmax + 1)

    def pad(vals, first):
        v = [None] * (first - 1) + list(vals)
        return (v + [None] * nmax)[:nmax]
    return plot_sweep(cyc, {
        "drift per cycle [L]": {c["name"]: pad(c["drift_per_cycle"], 2) for c in rows},
        "q per cycle [m$^2$]": {c["name"]: pad(c["q_per_cycle"], 1) for c in rows
                                if c["domain"] == "channel"} or {"none": [None] * nmax},
        "mean tip x [m]": {c["name"]: pad([m[0] for m in c["mean_tip_per_cycle"]], 1)
                           for c in rows},
        "mean tip y [m]": {c["name"]: pad([m[1] for m in c["mean_tip_per_cycle"]], 1)
                           for c in rows}}, path, xlabel="cycle [-]", logx=False)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None, help="folder of the case runs")
    ap.add_argument("--cases", default=None,
                    help=f"cases to run, comma separated ({','.join(ORDER)}; default all; "
                         "'none': collect only)")
    a = ap.parse_args(argv)
    if a.quick:
        root = Path(a.out or "output/periodicity_drift_quick")
        path = Path(a.json or root / "periodicity_drift.json")
        todo, table = [QUICK], [QUICK]
    else:
        root = Path(a.out or "output/periodicity_drift")
        path = Path(a.json or ROOT / "results" / "periodicity_drift.json")
        byname = {c["name"]: c for c in CASES + RELAX}
        table = [byname[n] for n in ORDER]
        names = ORDER if a.cases is None else [s.strip() for s in a.cases.split(",")
                                               if s.strip() and s.strip() != "none"]
        bad = [n for n in names if n not in byname]
        if bad:
            ap.error(f"unknown cases {bad}; choose from {ORDER}")
        todo = [byname[n] for n in ORDER if n in names]
    t0 = time.perf_counter()
    for case in todo:
        st = run_case(case, root, a.quick)
        print(f"--- {case['name']}: {st}", flush=True)
    rows = [r for r in (collect_case(c, root, a.quick) for c in table) if r]
    runs = [r for r in rows if not r["name"].startswith("relax")]
    relax = {r["domain"]: r for r in rows if r["name"].startswith("relax")}
    done = {r["name"]: r for r in runs if r["status"] == "finished"}
    comps = comparisons(done)
    ch = [v["drift_max_rel_change"] for v in comps if v["drift_max_rel_change"] is not None]
    planned = [f"{d}, {what}" for d in ("channel", "box") for what, _, _ in PAIRS]
    missing = [p for p in planned
               if p not in {f"{c['domain']}, {c['refinement']}" for c in comps}]
    # decided only on every planned refinement: a failing one decides "not converged" early
    converged = (False if ch and max(ch) >= DRIFT_TOL
                 else None if missing or not ch else True)
    mech = {"period_s": 1.0 / (R4 * 1e4),
            "drift_tau_s": {d: done[d]["drift_decay"]["tau_s"] for d in ("channel", "box")
                            if d in done},
            "relaxation_tau_s": {d: r["tau_s"] for d, r in relax.items()}}
    if "channel" in done and "box" in done:
        a_, b_ = done["channel"]["mean_tip_per_cycle"], done["box"]["mean_tip_per_cycle"]
        mech["lean_channel_minus_box"] = [[u[0] - v[0], u[1] - v[1]] for u, v in zip(a_, b_)]
    if "channel" in done:
        mech["mean_velocity_channel"] = done["channel"]["mean_velocity_per_cycle"]
    data = {"R4": R4, "quick": bool(a.quick), "cases": runs, "comparisons": comps,
            "converged": converged, "drift_tol": DRIFT_TOL, "missing_refinements": missing,
            "relaxation": relax, "mechanism": mech,
            "conclusion": conclusion(done, comps, converged, relax, missing),
            "machine_note": MACHINE_NOTE}
    png = plot(runs, path.with_suffix(".png"))
    write_json(path, data)
    for r in runs:
        print(f"{r['name']:14s} {r['status']:9s} cycles {r['cycles']}  drift "
              + " ".join(f"{v:.3f}" for v in r["drift_per_cycle"]) + "  q "
              + " ".join(f"{v:.4g}" for v in r["q_per_cycle"]) + f"  wall {_fmt(r['wall_s'])} s")
    for d, r in relax.items():
        print(f"relaxation {d}: tau {_fmt(r['tau_s'])} s, deflection {_fmt(r['deflection'])} m")
    print(data["conclusion"])
    print(f"wrote {path}" + (f", {png}" if png else "") +
          f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    return data


if __name__ == "__main__":
    main()
