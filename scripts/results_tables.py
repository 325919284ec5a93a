"""Generate ``results/README.md``: the measured tables of every study, read from results/*.json.

A measured number lives in one place, the study's ``results/NAME.json`` (written by the demo or
benchmark script that documents its keys in its docstring). This script is the only way such a
number reaches the documentation: one short section per study (what it measures, the command
that writes the file, a compact table of its key numbers, links to its PNGs), and a generic
listing of the top-level scalar keys for every results file no section knows.

It never fails on one odd file: a missing file gives "not measured yet: run COMMAND", a missing
key is shown as ``n/a``, and a section whose table cannot be built falls back to the generic
listing with the error named.

Usage:
    .venv/bin/python scripts/results_tables.py            # (re)write results/README.md
    .venv/bin/python scripts/results_tables.py --check    # exit 1 if results/README.md is stale
    .venv/bin/python scripts/results_tables.py --stdout   # print instead of writing

Pure standard library (no fsi_cutfem import), so it runs in milliseconds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
NA = "n/a"


# --------------------------------------------------------------------------------- formatting

def fmt(x: Any, digits: int = 4) -> str:
    """One table cell: numbers to ``digits`` significant digits, lists joined by " / "."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        if x == 0:
            return "0"
        return f"{x:.{digits}g}"
    if isinstance(x, (list, tuple)):
        if not x:
            return "-"
        if len(x) > 8:
            return f"[{len(x)} values]"
        return " / ".join(fmt(v, digits) for v in x)
    if isinstance(x, dict):
        return f"{{{len(x)} keys}}"
    s = str(x).replace("|", "\\|").replace("\n", " ")
    return s if len(s) <= 80 else s[:77] + "..."


def pct(x: Any, digits: int = 3) -> str:
    """A relative quantity as a percentage."""
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return f"{100 * x:.{digits}g}%"
    return fmt(x)


def get(d: Any, *path: Any, default: Any = NA) -> Any:
    """``d[path[0]][path[1]]...``, or ``default`` where any step is missing."""
    for p in path:
        try:
            d = d[p]
        except (KeyError, IndexError, TypeError):
            return default
    return d


def table(header: list[str], rows: list[list[Any]]) -> str:
    """A markdown table; cells that are not strings go through :func:`fmt`."""
    if not rows:
        return "(no rows in the file)\n"
    cells = [[c if isinstance(c, str) else fmt(c) for c in r] for r in rows]
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(out) + "\n"


def kv_table(pairs: list[tuple[str, Any]]) -> str:
    """A two-column quantity / value table."""
    return table(["quantity", "value"], [[k, v] for k, v in pairs])


def scalars(d: Any) -> list[tuple[str, Any]]:
    """The top-level scalar (and short list) entries of a JSON object."""
    if not isinstance(d, dict):
        return [("(top level)", f"{type(d).__name__} of {len(d)}" if hasattr(d, "__len__") else d)]
    out = []
    for k, v in d.items():
        if isinstance(v, (str, int, float, bool)) or v is None:
            out.append((f"`{k}`", v))
        elif isinstance(v, list) and len(v) <= 8 and all(
                isinstance(x, (int, float, bool)) or x is None for x in v):
            out.append((f"`{k}`", v))
    return out


def generic(d: Any) -> str:
    """Listing of the top-level scalar keys (and the names of the structured ones)."""
    s = scalars(d)
    text = kv_table(s) if s else "(no top-level scalar keys)\n"
    if isinstance(d, dict):
        nested = [f"`{k}`" for k, v in d.items() if (f"`{k}`", v) not in s]
        if nested:
            text += "\nStructured keys: " + ", ".join(nested) + ".\n"
    return text


# ------------------------------------------------------------------------------------ studies

@dataclass
class Study:
    """One section: the results file(s) it reads and how it renders them."""

    name: str                      # results/NAME.json (the section's main file)
    title: str
    what: str
    command: str
    render: Callable[[dict], str] | None = None
    also: list[str] = field(default_factory=list)   # further files the section covers
    pngs: list[str] = field(default_factory=list)   # PNG name prefixes (default: name)


def r_cylinder_convergence(d):
    rows = []
    for m, v in d.items():
        if m == "meta" or not isinstance(v, dict):
            continue
        rows.append([f"`{m}`", get(v, "h", -1), get(v, "dofs", -1), get(v, "err_u", -1),
                     get(v, "err_p", -1), get(v, "rate_u"), get(v, "rate_p"),
                     get(v, "force", 0)])
    return ("Finest mesh; rates from the two finest meshes; exact drag 4 pi = 12.566.\n\n"
            + table(["method", "h", "dofs", "err_u", "err_p", "rate u", "rate p", "Fx"], rows))


def r_cylinder_cost(d):
    rows = [[get(r, "n"), get(r, "degree"), get(r, "dofs"), get(r, "err_u"), get(r, "t_cut"),
             get(r, "t_assemble"), get(r, "t_factor"), get(r, "t_solve")]
            for r in get(d, "rows", default=[])]
    return table(["n", "degree", "dofs", "err_u", "cut [s]", "assemble [s]", "factor [s]",
                  "solve [s]"], rows)


def r_cylinder_kappa(d):
    return kv_table([("h", get(d, "h")),
                     ("kappa / eta values", len(get(d, "kappa_over_eta", default=[]))),
                     ("accurate range (errors within 10x of the minimum)",
                      get(d, "accurate_range")),
                     ("range within 2x", get(d, "range_within_2x")),
                     ("smallest err_u", min((e for e in get(d, "err_u", default=[]) or []
                                             if isinstance(e, (int, float))), default=None))])


def r_cut_quadrature(d):
    rows = [[get(c, "shape"), get(c, "n"), get(c, "cut_cells"), get(c, "t_cut_s"),
             get(c, "t_rules_s"), get(c, "t_assemble_runtime_s"), get(c, "t_assemble_standard_s"),
             get(c, "overhead")] for c in get(d, "cases", default=[])]
    text = table(["shape", "n", "cut cells", "cut [s]", "rules [s]", "runtime asm [s]",
                  "standard asm [s]", "overhead"], rows)
    text += "\nExactness checks:\n\n" + kv_table(
        [(f"`{k}`", v) for k, v in get(d, "checks", default={}).items()])
    text += "\nGrowth exponent of the cut-cell cost in n: " + ", ".join(
        f"{k} {fmt(v, 3)}" for k, v in get(d, "growth_exponent", default={}).items()) + "\n"
    return text


def r_cut_degenerate(d):
    fams = get(d, "families", default={})
    names = sorted({n for f in fams.values() if isinstance(f, dict) for n in f})
    rows = [[f"`{n}`"] + [f"{fmt(get(fams, m, n, 'worst_rel_area_error'), 2)} "
                          f"({fmt(get(fams, m, n, 'failures'))} failed of "
                          f"{fmt(get(fams, m, n, 'count'))})" for m in fams]
            for n in names]
    text = table(["placement"] + [f"{m}: worst rel. area error" for m in fams], rows)
    text += "\n" + kv_table([("placements", get(d, "placements")), ("seeds", get(d, "seed")),
                             ("worst relative area error", get(d, "worst_rel_area_error")),
                             ("failures", get(d, "failures")),
                             ("partial (stopped before all placements)", get(d, "partial")),
                             ("checks / cut time, straight cilium",
                              get(d, "check_cost", "straight", "ratio")),
                             ("checks / cut time, bent cilium",
                              get(d, "check_cost", "bent", "ratio"))])
    for m in get(d, "failure_messages", default=[]) or []:
        text += f"\nFailure: {str(m)[:300]}\n"
    return text


def r_default_summary(d):
    return kv_table([("ranks", get(d, "ranks")), ("dofs", get(d, "dofs")),
                     ("steps (rejected)",
                      f"{fmt(get(d, 'steps'))} ({fmt(get(d, 'rejected_steps'))})"),
                     ("Newton iterations per step", get(d, "newton_iterations_mean")),
                     ("q per cycle [m^2]", fmt(get(d, "q_per_cycle"), 6)),
                     ("efficiency per cycle", get(d, "efficiency")),
                     ("swept area [m^2]", get(d, "swept_area")),
                     ("wall time [s]", get(d, "wall_time_s")),
                     ("phase times [s]: cut / assemble / factor / solve",
                      [get(d, "phase_time_s", k) for k in ("cut", "assemble", "factor", "solve")]),
                     ("flux mismatch (no solid between)",
                      max(get(d, "flux_mismatch_rel", default={}).values(), default=None))])


def r_serial_vs_2rank(d):
    rows = [[get(d, k, "dir"), get(d, k, "ranks"), get(d, k, "steps"), get(d, k, "q_per_cycle"),
             get(d, k, "wall_time_s")] for k in ("a", "b")]
    text = table(["run", "ranks", "steps", "q per cycle", "wall [s]"], rows)
    text += "\n" + kv_table([("q relative difference per cycle", get(d, "q_rel_diff")),
                             ("same steps", get(d, "same_steps")),
                             ("steps whose Newton counts differ",
                              len(get(d, "newton_differs_at", default=[]) or [])),
                             ("max rel. difference tip x / tip y / Q_right",
                              [get(d, "max_rel_diff", k) for k in ("tip_x", "tip_y", "Q_right")])])
    return text


def r_cilium_resolution(d):
    rows = [[get(r, "mesh"), get(r, "tolerance"), get(r, "dofs"), get(r, "steps"),
             get(r, "newton_mean"), get(r, "ranks"), get(r, "wall_time_s"),
             fmt(get(r, "q_last"), 6)] for r in get(d, "runs", default=[])]
    text = (f"R4 = {fmt(get(d, 'R4'))}, {fmt(get(d, 'cycles'))} cycles; q of the last cycle.\n\n"
            + table(["mesh", "step tolerance [T_c]", "dofs", "steps", "Newton/step", "ranks",
                     "wall [s]", "q [m^2]"], rows))
    text += "\nChange of q between the two finest settings: " + ", ".join(
        f"{k} {pct(v)}" for k, v in get(d, "q_change_finest", default={}).items()) + "\n"
    return text


def r_r4_sweep(d):
    rows = [[get(c, "R4"), get(c, "cycles"), fmt(get(c, "q_last"), 3),
             fmt(get(c, "mean_flow_rate"), 3), get(c, "periodic_after_cycle"), get(c, "steps"),
             get(c, "newton_mean"), get(c, "wall_time_s")] for c in get(d, "cases", default=[])]
    text = table(["R4", "cycles run", "q last cycle [m^2]", "q omega [m^2/s]", "periodic after",
                  "steps", "Newton/step", "wall [s]"], rows)
    ch = get(d, "checks", default={})
    text += "\n" + kv_table([(f"`{k}`", v) for k, v in ch.items()] if isinstance(ch, dict) else [])
    common = get(d, "checks_at_common_cycle", default={})
    if isinstance(common, dict) and common:
        text += (f"\nAt the common cycle {fmt(common.get('cycle'))}: q decreasing "
                 f"{fmt(common.get('q_decreasing'))}, maximum of q omega at R4 = "
                 f"{fmt(common.get('R4_max_flow_rate'))}.\n")
    return text


def r_step_force(d):
    rows = [[get(c, "name"), get(c, "G"), get(c, "eta"), get(c, "f0"), get(c, "L"),
             get(c, "steps"), get(c, "u0_scaled"), get(c, "wall_time_s")]
            for c in get(d, "cases", default=[])]
    text = table(["case", "G_s", "eta", "f0", "L", "steps", "u0 eta / (f0 L^2)", "wall [s]"], rows)
    text += "\n" + kv_table(
        [("u0_scaled spread over G_s (bound 10%)", pct(get(d, "u0_scaled_spread")))]
        + [(f"collapse `{k}` (bound 10%)", pct(v))
           for k, v in get(d, "collapse_eta_f0_L", default={}).items()]
        + [("stiff decay collapse (bound 15%)", pct(get(d, "decay_collapse_stiff"))),
           ("L halved alone (reported, not checked)",
            pct(get(d, "aspect_ratio_change", "L_half_fixed_T_H")))]
        + [(f"`{k}`", v) for k, v in get(d, "checks", default={}).items()])
    return text


def r_cilia_mixing(d):
    rows = [[c, get(v, "table"), get(v, "right_modulus_f0L"), get(v, "right_thickness_L"),
             get(v, "R4"), get(v, "status"), get(v, "stretch_final"), get(v, "steps"),
             get(v, "ranks"), get(v, "wall_time_s")]
            for c, v in get(d, "cases", default={}).items()]
    text = table(["case", "table", "right modulus [f0 L]", "right thickness [L]", "R4", "status",
                  "stretch", "steps", "ranks", "wall [s]"], rows)
    for c, v in (get(d, "not_finished", default={}) or {}).items():
        text += (f"\nNot finished: {c} stopped at t = {fmt(get(v, 't_reached'))} "
                 f"(stretch {fmt(get(v, 'stretch_at_stop'))}): {fmt(get(v, 'status'))}\n")
    text += "\nTrends (thesis 5.2.2; `-` = a case is missing): " + ", ".join(
        f"`{k}` {fmt(v)}" for k, v in get(d, "trends", default={}).items()) + "\n"
    return text


def r_beam(d):
    mesh = get(d, "cantilever", "meshes", default=[])
    text = "Cantilever against Euler-Bernoulli:\n\n" + table(
        ["h", "cells", "tip / EB", "det F error (L2)", "Newton", "seconds"],
        [[get(m, "h"), get(m, "cells"), get(m, "tip_ratio"), get(m, "detF_L2"),
          get(m, "newton_iterations"), get(m, "seconds")] for m in mesh])
    text += "\n" + kv_table(
        [("P1 penalty tip / EB (locking)", get(d, "cantilever", "p1_penalty_tip_ratio")),
         ("rotating force: limit point at t", get(d, "rotating", "limit_point_t")),
         ("rotating force: max tip rotation [deg]", get(d, "rotating", "max_tip_rotation_deg")),
         ("frequency / EB at 20/40/80 steps per period",
          [get(r, "ratio") for r in get(d, "frequency", "runs", default=[])]),
         ("seconds per solid Newton iteration", get(d, "timing", "mean_seconds_per_iteration"))])
    mod = get(d, "moduli", default=[])
    if mod:
        text += "\nStep force, Newton per modulus:\n\n" + table(
            ["G_s", "iterations", "load increments", "seconds"],
            [[get(m, "G"), get(m, "iterations"), len(get(m, "increments", default=[]) or []),
              get(m, "seconds")] for m in mod])
    return text


def r_mbfm_beam(d):
    rows = [[get(r, "resolution"), get(r, "dofs"), get(r, "tip", 0), get(r, "tip", 1),
             get(r, "min_J_fluid"), get(r, "seconds_per_step")] for r in get(d, "runs", default=[])]
    text = table(["resolution", "dofs", "tip dx [m]", "tip dy [m]", "min J fluid", "s/step"], rows)
    text += "\n" + kv_table([("observed order of tip dx", get(d, "convergence", "observed_order")),
                             ("Richardson tip dx [m]", get(d, "convergence", "richardson_dx")),
                             ("ranks", get(d, "ranks"))])
    return text


def r_mbfm_validation(d):
    rows = []
    for o, v in get(d, "exact", default={}).items():
        rows.append([o, get(v, "dofs", -1), get(v, "err_u", -1), get(v, "err_p", -1),
                     get(v, "err_drag", -1), get(v, "rate_u", -1), get(v, "rate_p", -1),
                     get(v, "rate_drag", -1), get(v, "rate_drag_traction", -1)])
    text = "Exact Stokes cylinder (eq. 4.57), finest mesh and last rates:\n\n" + table(
        ["cells", "dofs", "err_u", "err_p", "err drag", "rate u", "rate p", "rate drag (reaction)",
         "rate drag (boundary integral)"], rows)
    ch = get(d, "channel", default={})
    text += "\nDrag on a cylinder in a channel, body-fitted vs cut-cell `CutStokes`:\n\n" + table(
        ["solver", "dofs", "drag"],
        [["MBFM", get(ch, "mbfm", "dofs"), get(ch, "mbfm", "drag")],
         ["cut", get(ch, "cut", "dofs"), get(ch, "cut", "drag")]])
    text += "\n" + kv_table([("MBFM Richardson drag", get(ch, "mbfm_richardson")),
                             ("cut vs MBFM (relative)", get(ch, "cut_vs_mbfm")),
                             ("Carreau: " + fmt(get(d, "carreau", "model")) + ", MBFM drag",
                              get(d, "carreau", "mbfm", "drag")),
                             ("Carreau: cut drag", get(d, "carreau", "cut", "drag")),
                             ("Carreau: cut vs MBFM", get(d, "carreau", "cut_vs_mbfm"))])
    return text


def r_mbfm_obstacles(d):
    rows = [[get(r, "resolution"), get(r, "dofs"), get(r, "forces", "cylinder", 0),
             get(r, "forces_traction", "cylinder", 0), get(r, "cylinder_alone", 0),
             get(r, "forces", "flap", 0), get(r, "tip", 0), get(r, "seconds")]
            for r in get(d, "runs", default=[])]
    text = table(["resolution", "dofs", "cylinder drag (reaction) [N/m]",
                  "(boundary integral)", "cylinder alone", "flap drag [N/m]", "tip dx [m]",
                  "seconds"], rows)
    text += "\nChange between the two meshes: " + ", ".join(
        f"{k} {pct(v)}" for k, v in get(d, "change", default={}).items()) + "\n"
    return text


def r_viscoelastic_bodyfitted(d):
    runs = get(d, "runs", default=[])
    if not isinstance(runs, list):
        runs = []
    wis = sorted({float(get(r, "Wi")) for run in runs for r in get(run, "rows", default=[])
                  if isinstance(get(r, "Wi"), (int, float))})
    header = ["Wi"] + [f"{get(run, 'formulation')} h={get(run, 'h')}" for run in runs]
    pub = {}
    for src in get(d, "published", default={}).values():
        for w, k in get(src, "K", default={}).items():
            pub.setdefault(float(w), []).append(fmt(k, 6))
    header.append("published")
    rows = []
    for w in wis:
        row = [w]
        for run in runs:
            r = next((r for r in get(run, "rows", default=[]) if get(r, "Wi") == w), None)
            if r is None:
                row.append("")
            elif get(r, "converged") is False:
                row.append("fails")
            else:
                row.append(fmt(get(r, "K"), 6))
        row.append(", ".join(pub.get(w, [])))
        rows.append(row)
    text = ("Drag coefficient K = F_x / (eta_0 U) (reaction); 'fails': Newton failed or c lost "
            "positive definiteness there (the sweep stops).\n\n" + table(header, rows))
    cost = [[get(run, "formulation"), get(run, "h"), get(run, "cells"), get(run, "dofs"),
             get(run, "wi_max"), get(run, "failed_at"), get(run, "wall_time_s")]
            for run in runs]
    text += "\n" + table(["formulation", "h", "cells", "dofs", "largest Wi", "fails at",
                          "wall time [s]"], cost)
    for name, src in get(d, "published", default={}).items():
        text += f"\nPublished ({name}): {get(src, 'source')}\n"
    return text


def r_output_cost(d):
    rows = []
    for part in ("fluid", "solid"):
        for n, v in get(d, part, "variants", default={}).items():
            rows.append([part, f"`{n}`", get(v, "bytes_per_frame"), get(v, "write_time_s_median"),
                         get(v, "bytes_vs_ascii"), get(v, "time_vs_ascii")])
    return (f"{fmt(get(d, 'scene'))}, {fmt(get(d, 'state'))}, {fmt(get(d, 'ranks'))} rank(s), "
            f"medians of {fmt(get(d, 'repeats'))} repeats.\n\n"
            + table(["mesh", "variant", "bytes / frame", "write [s]", "bytes vs ASCII",
                     "time vs ASCII"], rows))


def r_eta_accuracy(d):
    rows = [[get(a, "step"), get(a, "t_s"), get(a, "elapsed_s"), get(a, "true_remaining_s"),
             get(a, "before_over_true"), get(a, "now_over_true")]
            for a in get(d, "at_steps", default=[])]
    return (f"Run: {fmt(get(d, 'run'))} ({fmt(get(d, 'steps'))} steps).\n\n"
            + table(["step", "t [s]", "elapsed [s]", "true remaining [s]", "former ETA / true",
                     "ETA now / true"], rows))


def r_memory_model(d):
    rows = [[", ".join(c.get("sets") or []) or "(default scene)", get(c, "ranks"), get(c, "dofs"),
             get(c, "rss_peak_mb"), get(c, "estimate", "memory_mb"), get(c, "s_per_iteration")]
            for c in get(d, "cases", default=[])]
    text = table(["overrides", "ranks", "dofs", "peak RSS [MB]", "model [MB]", "s / Newton it."],
                 rows)
    fit = get(d, "fit", default={})
    text += "\n" + kv_table([(f"fit `{k}`", v) for k, v in fit.items()] if isinstance(fit, dict)
                            else [])
    return text


def r_ch7_cost(d):
    rows = [[get(r, "dir"), get(r, "dofs"), get(r, "cycles_run"), get(r, "steps"),
             get(r, "newton_mean"), get(r, "wall_per_step_s"),
             get(r, "phase_share", "factor"), get(r, "q_per_cycle")]
            for r in get(d, "runs", default=[])]
    text = table(["run", "dofs", "cycles", "steps", "Newton/step", "wall/step [s]",
                  "factor share", "q per cycle [m^2]"], rows)
    st = get(d, "study", default={})
    text += "\n" + kv_table([("study: cycles x forces x fluids",
                              [get(st, "cycles"), get(st, "forces"), get(st, "fluids")]),
                             ("extrapolated hours, serial", get(st, "hours_serial")),
                             ("extrapolated hours, two runs at a time",
                              get(st, "hours_two_at_a_time")),
                             ("assumes", get(st, "assumes"))])
    return text


def r_shear_thinning(d):
    text = ""
    ch = get(d, "channel", default=None)
    if isinstance(ch, dict):
        rows = [["fitted", get(ch, "h", -1), get(ch, "err_u", -1), get(ch, "rate"), "-"],
                ["tilted (cut walls)", get(ch, "tilted", "h", -1), get(ch, "tilted", "err_u", -1),
                 get(ch, "tilted", "rate"), get(ch, "tilted", "angle_deg")]]
        text += "Channel against the semi-analytic profile (finest mesh):\n\n" + table(
            ["mesh", "h", "err_u", "rate", "angle [deg]"], rows)
    nw = get(d, "newton", default=None)
    if isinstance(nw, dict):
        chn = nw.get("channel") if isinstance(nw.get("channel"), dict) else nw
        cil = nw.get("cilium") if isinstance(nw.get("cilium"), dict) else {}
        rows = []
        for k, v in chn.items():
            if not (isinstance(v, list) and all(isinstance(x, (int, float)) for x in v)):
                continue
            q = get(nw, "quadratic", k, default=None) or []
            c = cil.get(k) if isinstance(cil.get(k), dict) else {}
            rows.append([k, len(v), v[-1] if v else None, q[-1] if q else None,
                         " ".join(str(i) for i in c.get("iterations", [])) or None,
                         " ".join(str(i) for i in c.get("retried_iterations", [])) or None])
        text += ("\nNewton per eta_0 / eta_inf: the fitted channel from rest (iterations, "
                 "last residual, last r_k+1 / r_k^2) and the first steps of the chapter-7 "
                 "cilium (iterations per step; those of failed starts):\n\n" + table(
                     ["eta_0 / eta_inf", "channel its", "last residual", "r_k+1 / r_k^2",
                      "cilium its", "cilium retried"], rows))
    acc = get(d, "kappa", "accurate_factor_range", default=None)
    if isinstance(acc, dict):
        choices = sorted({c for v in acc.values() if isinstance(v, dict) for c in v})
        rows = [[r] + [get(v, c) for c in choices] for r, v in acc.items()]
        text += ("\nkappa factors whose error is within 2x of the best choice, per "
                 "eta_0 / eta_inf:\n\n" + table(["ratio"] + choices, rows))
    cost = get(d, "cost", default=None)
    if isinstance(cost, dict):
        rows = [[m, get(v, "steps"), get(v, "newton_per_step"), get(v, "seconds_per_step")]
                for m, v in cost.items()]
        text += "\nCost on the default scene's first steps:\n\n" + table(
            ["model", "steps", "Newton/step", "s/step"], rows)
    pairs = [(k, get(d, k)) for k in ("cost_ratio", "newton_ratio") if k in d]
    if isinstance(get(d, "scaling", default=None), dict):
        pairs += [("step-force collapse spread (eta at f0 L)",
                   get(d, "scaling", "collapse_spread")),
                  ("step-force collapse spread (viscosity seen at the cilium)",
                   get(d, "scaling", "collapse_spread_eta_cilium")),
                  ("u0_scaled spread", get(d, "scaling", "u0_scaled_spread"))]
    if pairs:
        text += "\n" + kv_table(pairs)
    runs = get(d, "runs", default=None)
    if isinstance(runs, dict) and runs:
        rows = [[n, get(r, "status"), get(r, "cycles"),
                 " ".join(fmt(x) for x in (get(r, "q_per_cycle", default=[]) or [])),
                 " ".join(fmt(x) for x in (get(r, "efficiency_per_cycle", default=[]) or [])),
                 get(r, "periodic_after_cycle")] for n, r in runs.items()]
        text += ("\nChapter 7 (two-stroke cilium, figures 7.4 and 7.6), per run:\n\n"
                 + table(["run", "status", "cycles", "q per cycle [m^2]", "efficiency per cycle",
                          "periodic after cycle"], rows))
    miss = get(d, "missing", default=None)
    if isinstance(miss, list) and miss:
        text += f"\nChapter-7 runs not made yet: {len(miss)} (commands in the file's `missing`).\n"
    return text or generic(d)


def r_ve_couette(d):
    rows = []
    for key, runs in (get(d, "runs", default={}) or {}).items():
        if not isinstance(runs, list):
            continue
        rates = get(d, "rates", key, default=[]) or []
        rows.append([key, get(d, "dt_named", key), get(d, "max_rel_err", key),
                     " ".join(fmt(r, 3) for r in rates) or None,
                     runs[-1].get("newton_per_step") if runs else None])
    big = get(d, "large_step", default={}) or {}
    text = table(["scheme", "first dt meeting 1e-3 [lambda]", "error there",
                  "rates (halvings)", "Newton/step"], rows)
    if isinstance(big, dict) and big:
        text += "\ndt = 2.5 lambda, c stays positive definite: " + ", ".join(
            f"{k} {'yes' if v.get('positive_definite') else 'no'}" for k, v in big.items()
            if isinstance(v, dict)) + "\n"
    return text


def r_ve_giesekus(d):
    return kv_table([("max relative error (eta, N1), conformation", get(d, "max_rel_err")),
                     ("max relative error, log-conformation", get(d, "log", "max_rel_err")),
                     ("cases", len(get(d, "cases", default=[]) or [])),
                     ("smallest eigenvalue of c", get(d, "min_eigenvalue"))])


def r_ve_stability(d):
    rows = []
    for kind, r in (get(d, "runs", default={}) or {}).items():
        if isinstance(r, dict):
            rows.append([kind, r.get("cells"), r.get("decay_rate"), r.get("eigen_rate"),
                         r.get("decay_rate_rel_err"), r.get("decays"),
                         r.get("growing_steps_after_fit_start"), r.get("seconds_per_step")])
    text = table(["mesh", "cells", "decay rate [1/lambda]", "slowest eigenvalue",
                  "rel. difference", "decays", "growing steps in the fit window",
                  "s / step"], rows)
    c = get(d, "cost", default=None)
    if isinstance(c, dict):
        text += "\n" + kv_table([(k, v) for k, v in c.items()])
    return text


def r_ve_obstacle(d):
    rows = []
    for form, by_h in (get(d, "ladders", default={}) or {}).items():
        if not isinstance(by_h, dict):
            continue
        for h, lad in by_h.items():
            if isinstance(lad, dict):
                K = lad.get("K") or []
                rows.append([form, h, lad.get("dofs"), lad.get("wi_max"),
                             " ".join(f"{w:g}:{fmt(k, 6)}" for w, k in
                                      zip(lad.get("wi", []), K)) or None,
                             lad.get("failed_at")])
    text = table(["formulation", "h", "dofs", "largest Wi", "K(Wi)", "failed at"], rows)
    lim = get(d, "limits", default={}) or {}
    if isinstance(lim, dict) and lim:
        text += "\nWi -> 0 limits (relative difference to the Newtonian drag):\n\n" + table(
            ["h", "G -> 0", "lambda -> 0 (conformation)", "lambda -> 0 (log)"],
            [[h, get(v, "rel_diff_G_to_0"), get(v, "rel_diff_lambda_to_0_conformation"),
              get(v, "rel_diff_lambda_to_0_log")] for h, v in lim.items()
             if isinstance(v, dict)])
    conv = get(d, "convergence", default={}) or {}
    rows = []
    for form, by_wi in conv.items():
        if not isinstance(by_wi, dict):
            continue
        for wi, c in by_wi.items():
            if wi != "wi_max" and isinstance(c, dict):
                rows.append([form, wi, " ".join(fmt(k, 6) for k in c.get("K", [])),
                             c.get("rate")])
    if rows:
        text += ("\nConvergence of K on the meshes h = " + ", ".join(
            str(h) for h in get(d, "h", default=[]) or []) + " R (observed order):\n\n"
                 + table(["formulation", "Wi", "K per h", "order"], rows))
    vb = get(d, "vs_bodyfitted", default={}) or {}
    rows = [[form, v.get("h"), " ".join(f"{w}:{fmt(r, 3)}" for w, r in
                                         (v.get("rel_diff") or {}).items()),
             v.get("max_rel_diff")] for form, v in vb.items() if isinstance(v, dict)]
    if rows:
        text += ("\nAgainst the finest body-fitted mesh (relative drag difference):\n\n"
                 + table(["formulation", "cut h", "per Wi", "largest"], rows))
    ev = get(d, "errors_vs_bodyfitted", default={}) or {}
    rows = []
    for form, v in ev.items():
        for wi, e in ((v or {}).get("by_wi") or {}).items():
            rows.append([form, wi, " ".join(fmt(x, 3) for x in e.get("rel_err", [])),
                         " ".join(fmt(x, 3) for x in e.get("rates", []))])
    if rows:
        text += ("\nError of every mesh against the body-fitted reference and its rate:\n\n"
                 + table(["formulation", "Wi", "error per h", "rates"], rows))
    return text


def r_ve_refinement(d):
    rows = [[c.get("kind"), c.get("h"), c.get("levels"), c.get("cells"), c.get("dofs"),
             c.get("seconds"), (c.get("wi") or [None])[-1], (c.get("rel_err") or [None])[-1]]
            for c in (get(d, "cases", default=[]) or []) if isinstance(c, dict)]
    text = table(["mesh", "h at the cylinder [R]", "levels", "cells", "dofs", "time [s]",
                  "largest Wi reached", "drag error there"], rows)
    pairs = get(d, "equal_error", "pairs", default=[]) or []
    if pairs:
        text += "\nTime ratio band / uniform at equal error:\n\n" + table(
            ["uniform h", "uniform error", "band levels", "band error", "ratio"],
            [[q.get("uniform_h"), q.get("uniform_err"), q.get("band_levels"),
              q.get("band_err"), q.get("time_ratio_band_over_uniform")] for q in pairs
             if isinstance(q, dict)])
    return text


def r_beam_pressure_drop(d):
    rows = [[n, get(d, "dofs", i), get(d, "diff_tau", i), get(d, "diff_p", i),
             get(d, "diff_ux_over_U0", i), get(d, "flux_mismatch", i), get(d, "step_time_s", i)]
            for i, n in enumerate(get(d, "N", default=[]))]
    text = (f"Scheme `{fmt(get(d, 'scheme'))}`, mesh {fmt(get(d, 'mesh', 'kind'))}; differences "
            "from the body-fitted reference along Gamma_fs (relative).\n\n"
            + table(["N", "dofs", "tau_xy", "p", "u_x / U0", "flux mismatch", "s/step"], rows))
    text += "\n" + kv_table([("MBFM reference dofs", get(d, "mbfm", "dofs")),
                             ("MBFM reference resolution", get(d, "mbfm", "resolution"))])
    return text


def r_replay_error(d):
    rows = []
    for n, v in get(d, "replays", default={}).items():
        errs = get(v, "errors", default=[]) or []
        last = errs[-1] if errs else {}
        rows.append([f"`{n}`", get(v, "cycle_start"), get(v, "start_time"), get(v, "cycles"),
                     get(v, "wall_time_per_cycle_s"), get(last, "t"),
                     get(last, "stretch_rel_error"), get(last, "particles_max_error_m")])
    text = kv_table([("solved: wall time per cycle [s]", get(d, "solved", "wall_time_per_cycle_s")),
                     ("ranks", get(d, "ranks"))]
                    + [(f"non-periodicity {k}", v)
                       for k, v in get(d, "nonperiodicity", default={}).items()])
    text += "\nAt the end of each replay:\n\n" + table(
        ["replay", "stored cycle from [s]", "start [s]", "cycles", "wall per cycle [s]", "t [s]",
         "stretch rel. error", "particles max error [m]"], rows)
    return text


def r_predictor_order(d):
    rows = [[get(c, "order"), get(c, "iterations_per_step"), get(c, "wall_time_s")]
            for c in get(d, "cases", default=[])]
    return (f"{fmt(get(d, 'steps'))} steps, {fmt(get(d, 'ranks'))} rank(s).\n\n"
            + table(["predictor order", "Newton/step", "wall [s]"], rows)
            + "\n" + kv_table([("same times", get(d, "same_t")),
                               ("tip relative difference", get(d, "tip_rel_diff"))]))


def r_fsi_system_cost(d):
    return kv_table([("ranks", get(d, "ranks")), ("after steps", get(d, "steps")),
                     ("cut cells", get(d, "cut_cells")),
                     ("interface operators [s] (min)", get(d, "coupling_s", "min")),
                     ("Jacobian + residual [s] (min)", get(d, "system_s", "min"))])


def r_inertia_manufactured(d):
    rows = []
    for c in get(d, "cases", default=[]) or []:
        if not isinstance(c, dict):
            continue
        for i, n in enumerate(c.get("n", [])):
            rows.append([c.get("Re"), c.get("cip_gamma"), n, get(c, "cell_re", i),
                         get(c, "err_u", i), get(c, "err_p", i), get(c, "newton", i)])
    text = table(["Re", "CIP gamma", "n", "cell Re", "err_u", "err_p", "Newton"], rows)
    text += "\n" + table(["Re", "CIP gamma", "rates u", "rates p"],
                         [[c.get("Re"), c.get("cip_gamma"),
                           " ".join(fmt(r, 3) for r in c.get("rates_u", [])),
                           " ".join(fmt(r, 3) for r in c.get("rates_p", []))]
                          for c in get(d, "cases", default=[]) or [] if isinstance(c, dict)])
    return text + "\n" + kv_table([("largest error increase by the CIP", get(d, "cip_cost"))])


def r_inertia_stokes_layer(d):
    rows = []
    for scheme, s in (get(d, "spatial", default={}) or {}).items():
        if isinstance(s, dict):
            rows.append([scheme, " ".join(str(n) for n in s.get("n", [])),
                         " ".join(fmt(e, 3) for e in s.get("err_u", [])),
                         " ".join(fmt(r, 3) for r in s.get("rates", []))])
    text = ("Spatial error at t = T against the time-discrete Stokes layer:\n\n"
            + table(["scheme", "n", "err_u", "rates"], rows))
    rows = []
    for scheme, s in (get(d, "temporal", default={}) or {}).items():
        if isinstance(s, dict):
            rows.append([scheme, s.get("n"),
                         " ".join(str(m) for m in s.get("steps_per_period", [])),
                         " ".join(fmt(e, 3) for e in s.get("err_u", [])),
                         " ".join(fmt(r, 3) for r in s.get("rates", []))])
    return text + ("\nError against the continuous Stokes layer (fixed wall):\n\n"
                   + table(["scheme", "n", "steps per period", "err_u", "rates"], rows))


def r_inertia_temporal_order(d):
    rows = []
    for scheme, s in (get(d, "schemes", default={}) or {}).items():
        if isinstance(s, dict):
            rows.append([scheme, " ".join(fmt(e, 3) for e in s.get("err_u", [])),
                         " ".join(fmt(r, 3) for r in s.get("rates", [])),
                         " ".join(fmt(v, 3) for v in s.get("newton_per_step", []))])
    return (f"Steps {fmt(get(d, 'steps'))} against {fmt(get(d, 'reference_steps'))}; "
            f"Re = {fmt(get(d, 'Re'))}.\n\n"
            + table(["scheme", "err_u", "rates", "Newton per step"], rows))


def r_inertia_galilean(d):
    return kv_table([("lab frame against body frame + U", get(d, "lab_vs_body")),
                     ("spatial error scale (n against 2n)", get(d, "spatial_error_scale")),
                     ("ratio", get(d, "ratio")), ("steps", get(d, "steps")),
                     ("Newton per step", get(d, "newton_per_step")),
                     ("reference", get(d, "reference"))])


def r_inertia_reynolds(d):
    def rows_of(cases, with_q):
        out = []
        for c in cases or []:
            if not isinstance(c, dict):
                continue
            q = c.get("q_per_cycle") or []
            row = [c.get("Re_target"), c.get("Re"), c.get("density"), c.get("status")]
            if with_q:
                row += [" ".join(fmt(v, 4) for v in q) or None, c.get("q_rel_to_stokes")]
            row += [c.get("steps"), c.get("rejected_steps"), c.get("newton_mean"),
                    c.get("newton_max"), c.get("dt_min"), c.get("dt_median"),
                    c.get("wall_time_s")]
            out.append(row)
        return out
    head = ["Re target", "Re measured", "rho [kg/m^3]", "status"]
    tail = ["steps", "rejected", "Newton mean", "Newton max", "dt min [s]", "dt median [s]",
            "wall [s]"]
    text = (f"Default scene, U0 = {fmt(get(d, 'U0'))} m/s (largest tip speed at Re = 0).\n\n"
            + table(head + ["q per cycle [m^2]", "q / q(Re = 0)"] + tail,
                    rows_of(get(d, "cases"), True)))
    ex = rows_of(get(d, "extremes"), False)
    if ex:
        text += "\nExtremes (half a cycle):\n\n" + table(head + tail, ex)
    text += "\n" + kv_table([("active fluid dofs, Stokes", get(d, "active_fluid_dofs", "stokes")),
                             ("active fluid dofs, inertia (extension band)",
                              get(d, "active_fluid_dofs", "inertia"))])
    return text


def r_supg_resolve_drag(d):
    rows = [[get(r, "wi"), len(get(r, "resolves", default=[]) or []), get(r, "contraction"),
             get(r, "K_err_at_change", "1e-4"), get(r, "K_err_at_change", "1e-5"),
             get(r, "K_err_at_change", "1e-6")]
            for r in get(d, "runs", default=[]) or [] if isinstance(r, dict)]
    return (f"Mesh h = {fmt(get(d, 'h'))} R, {fmt(get(d, 'formulation'))} formulation.\n\n"
            + table(["Wi", "solves", "contraction", "K error at change 1e-4", "at 1e-5",
                     "at 1e-6"], rows))


PY = ".venv/bin/python"
NP2 = ".venv/bin/mpiexec -n 2 .venv/bin/python"

STUDIES = [
    Study("default_scene_summary", "Default scene",
          "The main job (`scenes/default.toml`: one neo-Hookean cilium, R4 = 3e-4, two cycles, "
          "periodic channel): the run's `summary.json`.",
          "bash scripts/main.sh && cp output/default/summary.json "
          "results/default_scene_summary.json", r_default_summary, pngs=["default_scene"]),
    Study("default_scene_serial_vs_2rank", "Default scene: serial against 2 ranks",
          "The same scene run serially and on 2 ranks: steps, Newton iterations, q.",
          f"{PY} benchmarks/compare_runs.py DIR_SERIAL DIR_NP2 "
          "--json results/default_scene_serial_vs_2rank.json", r_serial_vs_2rank),
    Study("cilium_resolution", "Default scene: accuracy against cost",
          "Net flow per cycle q on meshes T_c/1.5 and T_c/2 and step tolerances 0.75 and "
          "0.5 T_c.", f"{NP2} demos/cilium_resolution.py", r_cilium_resolution),
    Study("cylinder_convergence", "Cylinder: weak no-slip methods, convergence",
          "Stokes flow around a cylinder on cut cells (thesis 4.5.1): relative L2 errors of u "
          "and p against the exact solution (4.57) per no-slip method.",
          f"{PY} demos/cylinder.py convergence", r_cylinder_convergence),
    Study("cylinder_small_cuts", "Cylinder: small cuts",
          "Errors and condition estimates as the cylinder moves through positions with tiny "
          "cut fractions, with and without ghost penalty, per method.",
          f"{PY} demos/cylinder.py small-cuts"),
    Study("cylinder_interface_fields", "Cylinder: fields along the interface",
          "Pressure, vorticity, shear and velocity along the cylinder against the exact "
          "solution.", f"{PY} demos/cylinder.py interface-fields"),
    Study("cylinder_options", "Cylinder: the measurements behind the defaults",
          "E-space degree, pressure constraint, ghost penalty and Nitsche penalty choices.",
          f"{PY} demos/cylinder.py options"),
    Study("cylinder_cost", "Cylinder: cost per phase",
          "Time of cutting, assembly, factorisation and solve against the mesh size.",
          f"{PY} demos/cylinder.py cost", r_cylinder_cost),
    Study("cylinder_kappa", "Cylinder: the GW parameter kappa",
          "Errors against kappa / eta (thesis figure 4.9).",
          f"{PY} demos/cylinder.py kappa", r_cylinder_kappa),
    Study("cut_quadrature", "Cutting and runtime quadrature",
          "Cost of cutting, rule construction and runtime assembly against standard dolfinx "
          "assembly (64^2..512^2), with exactness checks.",
          f"{PY} benchmarks/cut_quadrature.py", r_cut_quadrature),
    Study("cut_degenerate", "Cut classification under near-degenerate placements",
          "Circles and cilia touching mesh lines, offset by 10^-k h: worst relative fluid-area "
          "error and failed placements.", f"{PY} benchmarks/cut_degenerate.py",
          r_cut_degenerate, also=["cut_degenerate_seed1", "cut_degenerate_seed2"]),
    Study("step_force", "Step-force scaling (thesis 5.1.1)",
          "Initial scaled tip velocity against G_s, collapse under 2x changes of eta, f0, L, "
          "stiff decay.", f"{PY} demos/step_force.py", r_step_force),
    Study("r4_sweep", "The R4 sweep (thesis 5.1.2)",
          "Net flow per cycle q and q omega against R4 = omega eta / G_s; periodicity.",
          ".venv/bin/fsi-cutfem sweep scenes/rotating_sweep.toml --param "
          "actuation.R4=1e-4,2e-4,3e-4,5e-4,1e-3,2e-3,5e-3,1e-2 --out output/sweep_R4, then "
          f"{PY} demos/r4_sweep.py --continue-to N --values ...", r_r4_sweep,
          also=["r4_sweep_4cycles_sweep"]),
    Study("cilia_mixing", "Mixing by two cilia (thesis tables 5.1-5.3)",
          "Stretch of a tracked blob between two cilia differing in modulus or thickness.",
          f"{NP2} demos/cilia_mixing.py", r_cilia_mixing),
    Study("beam", "Standalone solid",
          "The cilium as an incompressible hyperelastic beam without fluid: cantilever, "
          "rotating force, moduli, frequency, Mooney-Rivlin, timing.",
          f"{PY} demos/beam.py", r_beam),
    Study("mbfm_beam", "Body-fitted ALE reference: the thesis beam (4.5.2)",
          "Mesh convergence of the tip displacement of the MBFM reference.",
          f"{PY} demos/mbfm_beam.py", r_mbfm_beam),
    Study("beam_pressure_drop", "Cut-cell FSI against the body-fitted reference (4.5.2)",
          "Monolithic cut-cell FSI of the pressure-driven beam against MBFM: fields along "
          "Gamma_fs, tip, flux, cost (graded meshes; `_uniform`: the thesis' uniform meshes; "
          "`_flux`: the thesis' interface scheme).",
          f"{NP2} demos/beam_pressure_drop.py --mbfm-json results/beam_pressure_drop_uniform.json",
          r_beam_pressure_drop, also=["beam_pressure_drop_uniform", "beam_pressure_drop_flux"]),
    Study("mbfm_validation", "Body-fitted solver on rigid obstacles",
          "Exact Stokes cylinder convergence (curved vs affine cells, reaction vs boundary "
          "integral drag), channel drag against the cut-cell `CutStokes`, Carreau drag.",
          f"{PY} benchmarks/mbfm_validation.py", r_mbfm_validation),
    Study("mbfm_obstacles", "A cylinder and a flexible flap (literate demo)",
          "Drag on each body, tip displacement, the cylinder alone, two meshes.",
          f"{PY} demos/mbfm_obstacles.py", r_mbfm_obstacles),
    Study("viscoelastic_bodyfitted", "Oldroyd-B past a confined cylinder (body-fitted)",
          "Drag coefficient K(Wi) by steady MBFM solves with continuation in Wi, conformation "
          "and log-conformation, three meshes; the largest Wi each reaches.",
          f"{PY} demos/viscoelastic_bodyfitted.py", r_viscoelastic_bodyfitted),
    Study("shear_thinning", "Shear-thinning (Carreau) fluids",
          "Channel accuracy (fitted and cut walls), Newton for large viscosity ratios, the "
          "choice of kappa, cost against Newtonian, step-force scaling.",
          f"{PY} demos/shear_thinning.py", r_shear_thinning),
    Study("viscoelastic_couette", "Viscoelastic: start-up of Couette flow",
          "Oldroyd-B start-up of plane Couette flow against the analytic tau_xy(t), N1(t): "
          "the step each time scheme needs for 1e-3 and its order.",
          f"{PY} demos/viscoelastic.py couette", r_ve_couette),
    Study("viscoelastic_giesekus_shear", "Viscoelastic: steady Giesekus shear",
          "Viscosity and N1 of steady simple shear against the analytic Giesekus solution.",
          f"{PY} demos/viscoelastic.py giesekus-shear", r_ve_giesekus),
    Study("viscoelastic_stability", "Viscoelastic: Couette stability at Wi = 10 (6.3.1)",
          "Decay of a disturbance along the slowest eigenmode against the 1D eigenvalue, on a "
          "graded, a band-refined and a uniform mesh; cost against Newtonian.",
          f"{PY} demos/viscoelastic.py stability", r_ve_stability,
          pngs=["viscoelastic_stability"]),
    Study("couette_spectrum", "Viscoelastic: spectrum of the disturbed Couette flow",
          "Slowest decay rates of the linearised inertialess Oldroyd-B Couette flow (1D "
          "Chebyshev on a complex path).", f"{PY} benchmarks/couette_spectrum.py"),
    Study("viscoelastic_obstacle", "Viscoelastic: the confined cylinder on cut cells",
          "Drag K(Wi) of the Oldroyd-B cylinder per mesh and formulation, the Wi -> 0 limits, "
          "the largest Wi reached.", f"{PY} demos/viscoelastic.py obstacle", r_ve_obstacle),
    Study("supg_resolve_drag", "Viscoelastic: drag against the SUPG re-solve tolerance",
          "The cylinder drag after every SUPG re-solve of a steady solve: the drag error left "
          "at a given direction change.", f"{PY} benchmarks/supg_resolve_drag.py",
          r_supg_resolve_drag),
    Study("inertia_manufactured", "Inertia: steady Navier-Stokes around the cut cylinder",
          "Errors and rates of the exact Navier-Stokes flow (4.57 with f = rho (grad u) u) "
          "with and without the convection CIP.", f"{PY} demos/inertia.py manufactured",
          r_inertia_manufactured),
    Study("inertia_stokes_layer", "Inertia: Stokes' second problem on a tilted cut wall",
          "Spatial rates against the time-discrete Stokes layer; time errors against the "
          "continuous one.", f"{PY} demos/inertia.py stokes-layer", r_inertia_stokes_layer),
    Study("inertia_temporal_order", "Inertia: order in time with a moving disk",
          "A rigid disk crossing a channel (cells covered and uncovered every step) against a "
          "dt / 8 reference.", f"{PY} demos/inertia.py temporal-order",
          r_inertia_temporal_order),
    Study("inertia_galilean", "Inertia: Galilean check through uncovered cells",
          "A disk translating with the walls of a periodic channel against the body frame's "
          "steady flow.", f"{PY} demos/inertia.py galilean", r_inertia_galilean),
    Study("inertia_reynolds", "Inertia: the default cilium scene against Re",
          "Flow per cycle, Newton iterations and the adaptive steps at target Re = 0 ... 10, "
          "and the extremes (targets 0.01 ... 1e4; the measured Re is lower where inertia "
          "slows the tip). Folders run side by side with --re, gathered by --collect.",
          f"{PY} demos/inertia.py reynolds", r_inertia_reynolds),
    Study("viscoelastic_refinement", "Viscoelastic: band refinement against uniform meshes",
          "Drag error and wall time of uniform and band-refined meshes; time ratio at equal "
          "error.", f"{PY} demos/viscoelastic.py refinement", r_ve_refinement),
    Study("refinement_cost", "Band refinement of the background mesh",
          "Cells and build time of band-refined meshes against the uniform finest mesh.",
          f"{PY} benchmarks/refinement_cost.py"),
    Study("ch7_cost", "Cost of the chapter-7 study",
          "One cycle of `ch7_newtonian`, extrapolated to cycles x forces x fluids.",
          ".venv/bin/fsi-cutfem run scenes/ch7_newtonian.toml --set time.cycles=1 --out "
          f"output/ch7_1cycle, then {PY} benchmarks/ch7_cost.py output/ch7_1cycle",
          r_ch7_cost),
    Study("output_cost", "Cost of one ParaView frame",
          "Bytes and write time per frame: ASCII VTK of before, binary VTU, XDMF, VTX.",
          f"{PY} benchmarks/output_cost.py --steps 4 --repeats 5", r_output_cost),
    Study("eta_accuracy", "Progress ETA accuracy",
          "The former linear ETA against the cost-model ETA, replayed over a finished run.",
          f"{PY} benchmarks/eta_accuracy.py RUN_DIR", r_eta_accuracy),
    Study("memory_model", "Memory and cost model (scene size guard)",
          "Peak memory and Newton-iteration cost against the system size; the fit behind "
          "`fsi_cutfem.scenes.schema.size_estimate`.",
          f"{PY} benchmarks/memory_model.py", r_memory_model),
    Study("predictor_order_np1", "Newton predictor order",
          "Linear against quadratic Newton predictor on the default scene's first steps.",
          f"{PY} benchmarks/predictor_order.py", r_predictor_order),
    Study("fsi_system_cost_np1", "Cost of one monolithic Newton system (serial)",
          "Interface operators and whole Jacobian + residual after 12 steps of the default "
          "scene; no factorisation.", f"{PY} benchmarks/fsi_system_cost.py", r_fsi_system_cost),
    Study("fsi_system_cost_np2", "Cost of one monolithic Newton system (2 ranks)",
          "As above on 2 ranks.", f"{NP2} benchmarks/fsi_system_cost.py", r_fsi_system_cost),
    Study("replay_error", "Replay of a stored cycle",
          "Error and cost of tracking through a stored cycle instead of re-solving (measured "
          "with the thesis' interface scheme, before the volume-conservative one became the "
          "default).", f"{NP2} benchmarks/replay_error.py", r_replay_error),
    Study("tracking_cost", "Cost of particle and line tracking",
          "Time per step of tracked particles and material-line points against the FSI step "
          "(measured with the thesis' interface scheme).", f"{PY} benchmarks/tracking_cost.py"),
    Study("fsi_newton_options", "Monolithic Newton options",
          "Predictor and chord (reused factorisation) variants of the monolithic Newton "
          "(measured with the thesis' interface scheme).",
          f"{PY} benchmarks/fsi_newton_options.py"),
    Study("mumps_ordering_np2", "MUMPS orderings",
          "Factorisation and solve time of the monolithic system per MUMPS ordering, 2 ranks.",
          f"{NP2} benchmarks/mumps_ordering.py"),
    Study("logistic_cilium", "The one-degree-of-freedom cilium (thesis 5.3)",
          "The nonlinear-spring cilium: bifurcation diagram and thresholds.",
          f"{PY} demos/logistic_cilium.py"),
]


def load(path: Path) -> tuple[Any, str | None]:
    try:
        return json.loads(path.read_text()), None
    except (OSError, ValueError) as e:
        return None, f"{type(e).__name__}: {e}"


def pngs(prefixes: list[str]) -> list[str]:
    """The PNGs named ``PREFIX.png`` or ``PREFIX_*.png``, unless a longer study or results
    file name claims them (``beam_pressure_drop_fields.png`` is not ``beam``'s)."""
    names = {s.name for s in STUDIES} | {p.stem for p in RESULTS.glob("*.json")}
    found = []
    for p in prefixes:
        longer = [n for n in names if n.startswith(p + "_")]
        for f in sorted(RESULTS.glob("*.png")):
            if (f.stem == p or f.stem.startswith(p + "_")) and f.name not in found and not any(
                    f.stem == n or f.stem.startswith(n + "_") for n in longer):
                found.append(f.name)
    return found


def section(title: str, name: str, body: str, what: str | None = None,
            command: str | None = None, images: list[str] | None = None) -> str:
    out = [f"## {title}", ""]
    if what:
        out += [what, ""]
    out += [f"File: [`{name}.json`]({name}.json)" if (RESULTS / f"{name}.json").exists()
            else f"File: `{name}.json`"]
    if command:
        out[-1] += f"; written by `{command}`"
    out[-1] += "."
    out += ["", body.rstrip(), ""]
    if images:
        out += ["Plots: " + ", ".join(f"[{p}]({p})" for p in images) + ".", ""]
    return "\n".join(out)


def render_study(s: Study) -> str:
    images = pngs(s.pngs or [s.name] + s.also)
    path = RESULTS / f"{s.name}.json"
    if not path.exists():
        return section(s.title, s.name, f"Not measured yet: run `{s.command}`.", s.what,
                       s.command, images)
    d, err = load(path)
    if err:
        body = f"Could not read the file ({fmt(err)})."
    else:
        try:
            body = s.render(d) if s.render else generic(d)
        except Exception as e:  # noqa: BLE001 - one odd file must not stop the page
            body = (f"(the table could not be built: {type(e).__name__}: {fmt(str(e))}; "
                    "the file's top-level keys follow)\n\n" + generic(d))
    for extra in s.also:
        p = RESULTS / f"{extra}.json"
        if p.exists():
            e, err = load(p)
            body += f"\n\n### {extra}\n\nFile: [`{extra}.json`]({extra}.json).\n\n"
            if err:
                body += f"Could not read the file ({fmt(err)}).\n"
            else:
                try:
                    body += s.render(e) if s.render and not extra.startswith(
                        ("cut_degenerate_seed", "r4_sweep_")) else generic(e)
                except Exception as ex:  # noqa: BLE001
                    body += (f"(the table could not be built: {type(ex).__name__})\n\n"
                             + generic(e))
    return section(s.title, s.name, body, s.what, s.command, images)


def generate(results: Path | None = None) -> str:
    """The text of ``README.md`` for the results folder ``results`` (default: results/)."""
    global RESULTS
    RESULTS = Path(results) if results is not None else ROOT / "results"
    known = {s.name for s in STUDIES} | {a for s in STUDIES for a in s.also}
    parts = [
        "# Measured results",
        "",
        "<!-- generated by scripts/results_tables.py from results/*.json: do not edit; "
        "run `.venv/bin/python scripts/results_tables.py` after a study writes its file -->",
        "",
        "Every number below is read from the study's JSON file in this folder, committed with "
        "the code that produced it. Each study script takes `--quick` (a smoke run) and "
        "`--json PATH`, and documents its JSON keys in its docstring. Wall times were measured "
        "on a 2-core machine often shared with other runs: compare ratios, not seconds.",
        "",
    ]
    body = [render_study(s) for s in STUDIES]
    others = sorted(p for p in RESULTS.glob("*.json") if p.stem not in known)
    for p in others:
        d, err = load(p)
        txt = f"Could not read the file ({fmt(err)})." if err else generic(d)
        body.append(section(f"Other: {p.stem}", p.stem, txt, images=pngs([p.stem])))
    parts += ["Contents: " + ", ".join(
        f"[{s.title}](#{anchor(s.title)})" for s in STUDIES) + (
        ", and the other files at the end." if others else "."), ""]
    return "\n".join(parts + body).rstrip() + "\n"


def anchor(title: str) -> str:
    """GitHub's heading anchor (lower case, punctuation dropped, spaces to dashes)."""
    keep = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return keep.replace(" ", "-")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="exit 1 if results/README.md differs from what would be written")
    ap.add_argument("--stdout", action="store_true", help="print instead of writing")
    ap.add_argument("--results", default=str(RESULTS),
                    help="the folder of results files (default: results/)")
    ap.add_argument("--out", help="default: README.md in the results folder")
    args = ap.parse_args(argv)
    text = generate(Path(args.results))
    out = Path(args.out) if args.out else Path(args.results) / "README.md"
    if args.stdout:
        sys.stdout.write(text)
        return 0
    if args.check:
        current = out.read_text() if out.exists() else ""
        if current != text:
            print(f"{out} is stale: run .venv/bin/python scripts/results_tables.py",
                  file=sys.stderr)
            return 1
        print(f"{out} is current")
        return 0
    out.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
