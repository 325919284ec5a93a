# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial 4: a cilium scene from Python
#
# The cilia simulations of this package are described by *scene files* (TOML, one file per
# simulation, `scenes/*.toml`, keys in `scenes/README.md`) and run by the `fsi-cutfem`
# command. Everything the command does is available from Python. This tutorial shows how to
#
# * load and validate a scene (`fsi_cutfem.scenes.load_scene`, `validate_scene`): defaults
#   are filled in, derived values computed, and every problem reported at once
#   (`SceneError`),
# * change keys in Python: on the parsed dict, or as `"dotted.key=value"` overrides
#   (`apply_overrides`, the command line's `--set`),
# * run it (`fsi_cutfem.scenes.runner.Simulation`, what `fsi-cutfem run` builds),
# * read what the run writes: `timeseries.csv` (`fsi_cutfem.io.read_timeseries`) and
#   `summary.json`, and open the fields in ParaView.
#
# ## Problem: the default scene
#
# `scenes/default.toml` (thesis section 5.1): a neo-Hookean cilium of length $L = 0.5$ m and
# thickness $T_c = 0.02$ m, shear modulus $G_s = 10$ kPa, on the floor of a unit channel that
# is periodic in $x$, no slip on the top and bottom walls, filled with a Newtonian fluid of
# $\eta = 1$ Pa s (inertialess Stokes). A uniform body force of magnitude $f_0 = 8$ kN m$^{-3}$
# rotates clockwise, $f = f_0(\cos 2\pi\omega t, -\sin 2\pi\omega t)$ (eq. 5.2), at the
# frequency given by the dimensionless $R_4 = \omega\, \eta / G_s = 3\cdot 10^{-4}$, i.e.
# $\omega = 3$ Hz. The asymmetric beat pumps fluid along the channel; the net flow per cycle
# $q$ is the result of interest. The coupled problem is the monolithic cut-cell FSI of
# tutorial 3 (`MonolithicFSI`), with adaptive time steps.
#
# The full scene (two cycles, 43k fluid dofs, 280 steps) takes about 11 minutes on one core
# (`results/default_scene_serial_vs_2rank.json`; it pumps $q = 0.134$ m$^2$ in its second
# cycle). For this tutorial the scene is changed in Python into a small one: a thicker,
# shorter cilium ($T_c = 0.05$ m, $L = 0.3$ m) that a $32 \times 32$ mesh resolves, run for
# 40 ms (12 ms with `--quick`), an eighth of a period.
#
# Units: SI throughout (m, s, Pa, Pa s, N m$^{-3}$); flow rates per unit depth (m$^2$/s).
#
# Run: `.venv/bin/python demos/tutorial_cilium_scene.py [--quick] [--out DIR]`
# (`--quick`: end at 12 ms, what the fast test suite runs; the default runs to 40 ms).

# %%
from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

import fsi_cutfem  # noqa: F401  (imports MPI and PETSc in the right order: first)
from mpi4py import MPI

from fsi_cutfem.io import read_timeseries
from fsi_cutfem.scenes import SceneError, apply_overrides, load_scene, validate_scene
from fsi_cutfem.scenes.runner import Simulation

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "scenes" / "default.toml"

# %% [markdown]
# ## Load and validate
#
# `load_scene(path)` reads the TOML file, validates it and returns a new nested dict with
# every default filled in and the derived values added (here the frequency `omega` and the
# `period` from `R4`, and the end time from `time.cycles`).

# %%
def show_default() -> dict:
    scene = load_scene(DEFAULT)
    act, tm = scene["actuation"], scene["time"]
    print(f"default scene: omega = {act['omega']:g} Hz, period {act['period']:.4g} s, "
          f"end {tm['end']:.4g} s, mesh {scene['mesh']['n']}, band_y {scene['mesh']['band_y']}")
    return scene


# %% [markdown]
# A scene with problems is refused before anything is built, with all its problems listed
# by key: here a negative modulus and a cilium thicker than the mesh can resolve.

# %%
def show_validation_error() -> SceneError:
    raw = tomllib.loads(DEFAULT.read_text())
    raw["cilium"][0]["modulus"] = -1.0
    raw["mesh"]["n"] = [8, 8]
    try:
        validate_scene(raw, source="default.toml, modified")
    except SceneError as e:
        print(e)
        return e
    raise AssertionError("the modified scene should have been refused")


# %% [markdown]
# ## Change keys in Python
#
# Two ways, which give the same scene:
#
# * edit the parsed TOML dict (`tomllib`) and validate it with `validate_scene`;
# * give `"dotted.key=value"` overrides to `load_scene(path, overrides=[...])` (what the
#   command line's `--set` does; `apply_overrides` applies them to a dict). Overrides know
#   the dependent keys: setting `time.end` removes `time.cycles`.
#
# Edit the *parsed file*, not a validated scene: a validated scene also holds derived values
# (`omega`, `period`, `end`) that would contradict an edited key.
#
# The changes: a $32 \times 32$ uniform mesh (no band), the short thick cilium with 2 cells
# across its thickness, half the force (the same actuation frequency), a short end time with
# steps of at most 4 ms, fields every 4 ms, no plots, and one extra flux section at
# $x = 0.25$ m.

# %%
def small_scene(end: float) -> dict:
    raw = tomllib.loads(DEFAULT.read_text())
    raw["scene"]["name"] = "tutorial"
    raw["mesh"] = {"n": [32, 32]}  # drops band_y
    raw["cilium"][0].update(length=0.3, thickness=0.05, cells_across=2)
    raw["actuation"]["f0"] = 4e3
    raw["time"] = {"end": end, "dt": 1e-3, "adaptive": True, "tolerance": 0.5, "dt_max": 4e-3}
    raw["output"] = {"plots": False, "field_interval": 4e-3}
    raw["metrics"] = {"sections": [0.25]}
    scene = validate_scene(raw, source="tutorial")
    # the same scene through overrides (mesh.n as a TOML list, the band removed in the dict)
    base = tomllib.loads(DEFAULT.read_text())
    del base["mesh"]["band_y"]
    over = load_scene(apply_overrides(base, [
        "scene.name=tutorial", "mesh.n=[32, 32]", "cilium.0.length=0.3",
        "cilium.0.thickness=0.05", "cilium.0.cells_across=2", "actuation.f0=4e3",
        f"time.end={end!r}", "time.dt=1e-3", "time.tolerance=0.5", "time.dt_max=4e-3",
        "output.plots=false", "output.field_interval=4e-3", "metrics.sections=[0.25]"]))
    assert over == scene, "the two ways should give the same scene"
    return scene


# %% [markdown]
# ## Run
#
# `Simulation(scene, out=DIR)` builds the meshes and the solver (only what the scene asks
# for); `run()` steps to the end time, writing everything into `DIR`, and returns the summary
# dict. A folder that already holds a run is refused unless `overwrite=True`. The same from
# the command line:
#
# ```
# .venv/bin/fsi-cutfem run scenes/default.toml --set mesh.n=[32,32] ... --out DIR
# ```
#
# (`fsi_cutfem.cli.main(["run", ...])` is that command as a function; in parallel:
# `.venv/bin/mpiexec -n 2 .venv/bin/fsi-cutfem run ...`).

# %%
def run(scene: dict, out: Path, comm=MPI.COMM_WORLD) -> dict:
    sim = Simulation(scene, out=out, comm=comm, progress=False)
    if comm.rank == 0:
        print(f"built: {sim.dofs['total']} dofs (fluid {sim.dofs['fluid']}, solid "
              f"{sim.dofs['solid']}), setup {sim.setup_time:.1f} s")
    return sim.run(overwrite=True)


# %% [markdown]
# ## Read the results
#
# * `timeseries.csv`: one row per accepted step; `read_timeseries` returns `{column: array}`.
#   Columns used here: `t` (s), `dt`, `newton`, `tip_x`, `tip_y` (the tip position, m), `fx`,
#   `fy` (the force program, N m$^{-3}$), `Q_right`, `Q_left` (flow rates through the
#   periodic sides, m$^2$/s) and `Q_x0` (through the section $x = 0.25$ m; `Q_x0_free` is 1
#   while no solid lies between it and the boundary). The flow rates are the discretely
#   conservative section fluxes (`fsi_cutfem.metrics.SectionFlux`).
# * `summary.json`: status, the time reached, steps, cycles and the net flow per cycle
#   (none here: the run is shorter than a period), the largest flux mismatches between
#   sections relative to the flow scale (`flux_mismatch_rel`), the final tip, wall time.

# %%
def read(out: Path) -> dict:
    ts = read_timeseries(out / "timeseries.csv")
    summary = json.loads((out / "summary.json").read_text())
    return dict(ts=ts, summary=summary)


# %% [markdown]
# ## ParaView
#
# The run folder holds `fluid.pvd` and `solid.pvd` (time series; frames in `frames/`):
#
# 1. *File > Open* `DIR/fluid.pvd`, *Apply*. The background mesh carries `u`, `p`,
#    `vorticity`, `shear_rate` and the cell's `fluid_fraction`: a *Threshold* on
#    `fluid_fraction` above 0 hides the cells inside the cilium.
# 2. *File > Open* `DIR/solid.pvd`, *Apply*, then *Filters > Warp By Vector* with vectors
#    `displacement`: the cilium in its current shape over the fluid.
# 3. The time slider steps through the frames (every `output.field_interval`).

# %%
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="a cilium scene from Python")
    ap.add_argument("--quick", action="store_true", help="end at 12 ms")
    ap.add_argument("--out", default="output/tutorial_cilium_scene", help="run folder")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    end = 0.012 if a.quick else 0.04
    verbose = comm.rank == 0
    if verbose:
        show_default()
        show_validation_error()
    scene = small_scene(end)
    summary = run(scene, Path(a.out), comm)
    res = read(Path(a.out)) if comm.rank == 0 else {}
    if verbose:
        ts = res["ts"]
        print(f"status {summary['status']}: t = {summary['t_end_reached']:.4g} s in "
              f"{summary['steps']} steps, wall {summary['wall_time_s']:.1f} s")
        print("     t (s)    dt (s)  Newton   tip_x (m)   tip_y (m)   Q_right (m^2/s)  Q_x0")
        for i in range(ts["t"].size):
            print(f"  {ts['t'][i]:8.4f}  {ts['dt'][i]:8.1e}  {int(ts['newton'][i]):6d}  "
                  f"{ts['tip_x'][i]:10.6f}  {ts['tip_y'][i]:10.6f}  {ts['Q_right'][i]:14.6e}"
                  f"  {ts['Q_x0'][i]:14.6e}")
        print(f"flux mismatch (relative to the flow scale): {summary['flux_mismatch_rel']}")
        print(f"ParaView: {Path(a.out) / summary['files']['fluid']}, "
              f"{Path(a.out) / summary['files']['solid']}")
    return dict(summary=summary, quick=a.quick, end=end,
                wall_time_s=time.perf_counter() - t0,
                ts={k: v.tolist() for k, v in res.get("ts", {}).items()})


# %% [markdown]
# ## What the output means
#
# * The force starts along $+x$ and rotates clockwise: the cilium bends downstream, its tip
#   moving in $+x$ and slightly down (`tip_x` grows from 0.5 m).
# * The moving cilium pushes fluid along the channel: `Q_right` > 0. In a periodic channel
#   the left and right boundary fluxes are the same dofs (equal to round-off), and the
#   section $x = 0.25$ m carries the same flux to the Newton tolerance: the fluid is
#   incompressible and the flux functional is discretely conservative.
# * Over whole cycles (the full scene: `time.cycles = 2`) the summary adds the net flow per
#   cycle `q_per_cycle` and the `mean_flow_rate`, the pumping the thesis studies; extend a
#   finished run with `fsi-cutfem resume DIR --cycles N`.

# %%
if __name__ == "__main__":
    main()
