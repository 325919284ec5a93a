"""Scene files: one TOML file describes one simulation; everything is checked before computing.

The schema is the data table :data:`SCHEMA` (tables of :class:`Field` rows). The validator,
the override parser and :data:`SCHEMA_DOC` (the human-readable key reference) are all driven
by it; the cross-checks between keys (geometry, mesh resolution, time steps) are listed in
:data:`CROSS_CHECKS` and implemented in ``_cross_*`` below.

:func:`load_scene` returns a new plain nested dict (JSON-serialisable) with every default
filled in and the derived values added (``actuation.omega``/``R4``/``period``, ``time.end``,
``time.dt_min``/``dt_max``, ``output.*`` intervals). The returned dict is itself a valid
input: derived keys are accepted on input when they agree with what they are derived from
(``actuation.period``, ``actuation.R4`` with ``omega``, ``time.end`` with ``cycles``; relative
tolerance 1e-12), so ``load_scene(load_scene(path)) == load_scene(path)``.

All problems are collected and raised together as one :class:`SceneError` (one per line).
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import sys
import textwrap
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fsi_cutfem.actuation import PROGRAM_TYPES, force_program
from fsi_cutfem.geometry.background import band_map, graded_map

__all__ = ["SceneError", "Field", "Table", "SCHEMA", "SCHEMA_DOC", "CROSS_CHECKS",
           "load_scene", "validate_scene", "apply_overrides", "program_spec",
           "RESOLUTION_FACTOR", "size_estimate", "refinement_band_estimate",
           "available_memory_mb"]

#: a fluid cell must be smaller than thickness / RESOLUTION_FACTOR along the cilium
RESOLUTION_FACTOR = 1.5
#: relative tolerance for derived keys given on input (round trip)
_REL = 1e-12
#: largest mesh.n entry and cilium.cells_across (keeps the validator's own arrays small; the
#: size guard refuses far smaller meshes on any real machine)
_N_MAX = 1_000_000


# ---------------------------------------------------------------------------------------------
# errors

class SceneError(ValueError):
    """Invalid scene. ``problems`` = [(key, message), ...] (all of them), ``key`` = the first key.

    Keys are dotted paths with list indices in brackets, e.g. ``"cilium[1].thickness"``; file
    errors (missing file, TOML syntax) have the key ``"<file>"``.
    """

    def __init__(self, problems: list[tuple[str, str]], source: str | None = None):
        self.problems = list(problems)
        self.key = self.problems[0][0] if self.problems else ""
        self.source = source
        where = f"scene {source}" if source else "scene"
        n = len(self.problems)
        head = f"invalid {where} ({n} problem{'s' if n != 1 else ''}):"
        super().__init__("\n".join([head] + [f"  {k}: {m}" for k, m in self.problems]))


class _Problems:
    def __init__(self):
        self.items: list[tuple[str, str]] = []

    def add(self, key: str, msg: str) -> None:
        self.items.append((key, msg))

    def keys(self) -> set[str]:
        return {k for k, _ in self.items}


# ---------------------------------------------------------------------------------------------
# the schema table

_REQUIRED = object()  # marker: no default, the key must be given
_OPTIONAL = object()  # marker: no default, absent when not given


@dataclass(frozen=True)
class Derived:
    """A default computed from other (already validated) values; ``doc`` is shown in SCHEMA_DOC.

    ``func(scene, item)`` gets the partially built output scene and, for array tables, the
    item's dict; it returns the value or ``None`` when a dependency is missing (an error was
    already reported for it). Derived defaults are evaluated in increasing ``stage``.
    """

    doc: str
    func: Callable[[dict, dict], Any]
    stage: int = 1


@dataclass(frozen=True)
class Field:
    """One key of a table.

    Attributes:
        name: key name.
        type: ``"float"``, ``"int"``, ``"bool"``, ``"str"``, ``"choice"``, ``"float_list"``,
            ``"int_list"``, ``"str_list"``.
        unit: SI unit shown in messages and docs ("" = dimensionless).
        doc: one-line meaning.
        default: a constant, a :class:`Derived`, ``_REQUIRED`` or ``_OPTIONAL``.
        range: interval text like ``"(0, inf)"``, ``"[2, 10]"``; for lists, one interval for
            every item or a tuple with one interval per position.
        choices: allowed strings (``choice`` and ``str_list``).
        unsupported: ``{value: reason}``: recognised values that are rejected with the reason.
        length: required list length (lists), ``None`` = any.
        note: extra range text for the docs (constraints checked by the cross-checks).
        items: names of the list positions (fixed-length lists), used in docs and messages.
    """

    name: str
    type: str
    unit: str = ""
    doc: str = ""
    default: Any = _REQUIRED
    range: str | tuple[str, ...] | None = None
    choices: tuple[str, ...] = ()
    unsupported: Mapping[Any, str] = field(default_factory=dict)
    length: int | None = None
    note: str = ""
    items: tuple[str, ...] = ()

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


@dataclass(frozen=True)
class Table:
    """A TOML table (``[name]``) or array of tables (``[[name]]`` when ``array``)."""

    name: str
    doc: str
    fields: tuple[Field, ...]
    required: bool = True
    array: bool = False
    min_items: int = 1
    max_items: int = 1
    free_form: bool = False  # keys beyond ``fields`` are checked by a custom validator

    def field(self, name: str) -> Field | None:
        for f in self.fields:
            if f.name == name:
                return f
        return None


_NOT_IMPL_FLUID = ("fluid.model {v!r}: the viscoelastic fluids are available for fixed walls "
                   "and obstacles through the Python API (fsi_cutfem.fluid.CutStokes), not yet "
                   "in cilium scenes (viscoelastic FSI); available here: newtonian, carreau")
#: the carreau keys of [fluid] and the model's parameter names
_CARREAU_KEYS = {"eta_0": "eta_0", "eta_inf": "eta_inf", "lambda": "lam", "n": "n"}


def _period(s: dict):
    return s.get("actuation", {}).get("period")


def _time_end(s: dict):
    return s.get("time", {}).get("end")


def _default_field_interval(s, _):
    p, e = _period(s), _time_end(s)
    return p / 20 if p else (e / 20 if e else None)


def _default_dt_max(s, _):
    p, e = _period(s), _time_end(s)
    base = p / 100 if p else (e / 50 if e else None)
    fi = s.get("output", {}).get("field_interval")
    if base is None or fi is None:
        return None
    return min(base, fi)


def _default_checkpoint(s, _):
    fi = s.get("output", {}).get("field_interval")
    return None if fi is None else fi * 5


def _default_sections(s, _):
    w = s.get("domain", {}).get("width")
    return None if w is None else [w / 4]


def _default_tip_radius(_, item):
    t = item.get("thickness")
    return None if t is None else t / 2


SCHEMA: tuple[Table, ...] = (
    Table("scene", "identification of the run", required=False, fields=(
        Field("name", "str", doc="run name (used in the default output folder)",
              default=Derived("the file stem, or \"scene\" for a dict", lambda s, _: None, 0)),
        Field("description", "str", doc="free text", default=""),
        Field("allow_large", "bool", doc="run even when the size estimate (memory of the "
              "monolithic factorisation, see fsi_cutfem.scenes.schema.size_estimate) exceeds "
              "the memory available on this machine; 'fsi-cutfem run --allow-large' sets it",
              default=False),
    )),
    Table("domain", "the fluid box [0, width] x [0, height]; the cilia stand on the floor y = 0",
          fields=(
        Field("kind", "choice", doc="\"channel\": left/right periodic, no-slip top and bottom "
              "(transport); \"box\": closed, no-slip on all walls (mixing)",
              choices=("channel", "box")),
        Field("width", "float", "m", "box width", range="(0, inf)"),
        Field("height", "float", "m", "box height", range="(0, inf)"),
    )),
    Table("mesh", "background (fluid) mesh: nx x ny squares, each split into two triangles",
          fields=(
        Field("n", "int_list", doc="[nx, ny] cells per direction before grading",
              range=f"[2, {_N_MAX}]", length=2, note="memory: see the size guard"),
        Field("grading_x", "float_list", "m, -", "[focus_x, ratio]: cells near focus_x are "
              "ratio times smaller (fsi_cutfem.geometry.background.graded_map)",
              default=_OPTIONAL, range=("(-inf, inf)", "[1, inf)"), length=2,
              note="focus_x in [0, width]", items=("focus_x", "ratio")),
        Field("grading_y", "float_list", "m, -", "[focus_y, ratio], as grading_x in y",
              default=_OPTIONAL, range=("(-inf, inf)", "[1, inf)"), length=2,
              note="focus_y in [0, height]", items=("focus_y", "ratio")),
        Field("band_x", "float_list", "m, m, -", "[lo, hi, ratio]: cells ratio times smaller "
              "on lo <= x <= hi, with linear ramps (fsi_cutfem.geometry.background.band_map); "
              "instead of grading_x", default=_OPTIONAL,
              range=("(-inf, inf)", "(-inf, inf)", "[1, inf)"), length=3,
              note="0 <= lo < hi <= width", items=("lo", "hi", "ratio")),
        Field("band_y", "float_list", "m, m, -", "[lo, hi, ratio], as band_x in y (e.g. the "
              "layer the cilium sweeps: [0, 1.2 L, ratio])", default=_OPTIONAL,
              range=("(-inf, inf)", "(-inf, inf)", "[1, inf)"), length=3,
              note="0 <= lo < hi <= height", items=("lo", "hi", "ratio")),
        Field("refine_levels", "int", doc="conforming band refinement of the background "
              "mesh around the cilia (fsi_cutfem.geometry.refinement.refine_band, Plaza "
              "splitting; periodic-compatible in a channel): this many passes, each halving "
              "the size of the cells within mesh.refine_width of the cilia's initial "
              "(straight) boundary; 0 = off. The resolution check still applies to the "
              "unrefined mesh (the cilium moves out of the band)", default=0, range="[0, 4]",
              note="memory: see the size guard"),
        Field("refine_width", "float", "m", "band half-width of the refinement: distance to "
              "the cilia's initial boundary within which cells are refined (ignored when "
              "refine_levels = 0)", default=_OPTIONAL, range="(0, inf)",
              note="required when refine_levels > 0"),
        Field("cells_per_thickness", "float", doc="required ratio cilium thickness / fluid "
              "cell size wherever the cilium can reach (the resolution check); below ~1 cells "
              "hold fluid on both sides of the cilium and the run is refused at runtime",
              default=RESOLUTION_FACTOR, range="[1, 20]"),
        Field("quadrature_degree", "int", doc="quadrature degree of the cut-cell rules",
              default=4, range="[2, 10]"),
    )),
    Table("fluid", "the fluid (inertialess Stokes, or Navier-Stokes with a density) and its "
          "constitutive model", fields=(
        Field("model", "choice", doc="rheology: \"newtonian\" (sigma = 2 eta D - p I, eq. 2.5) "
              "or \"carreau\" (generalised Newtonian, eta(gamma_dot) = eta_inf + (eta_0 - "
              "eta_inf) (1 + (lambda gamma_dot)^2)^((n - 1)/2), eqs. 2.6/6.2 in the usual "
              "form; fsi_cutfem.forms.rheology)", default="newtonian",
              choices=("newtonian", "carreau"),
              unsupported={m: _NOT_IMPL_FLUID for m in ("oldroyd_b", "giesekus")}),
        Field("preset", "choice", doc="named carreau parameter set, overridable key by key: "
              "\"saliva\" (thesis 6.1.2: n = 0.2, eta_0 = 70 Pa s, eta_inf = 1e-3 Pa s, "
              "lambda = 100 s)", default=_OPTIONAL, choices=("saliva",),
              note="carreau only"),
        Field("viscosity", "float", "Pa s", "dynamic viscosity eta (newtonian)",
              default=_OPTIONAL, range="(0, inf)", note="required for newtonian; not for "
              "carreau"),
        Field("eta_0", "float", "Pa s", "zero-shear viscosity (carreau)", default=_OPTIONAL,
              range="(0, inf)", note="carreau only; required unless a preset gives it"),
        Field("eta_inf", "float", "Pa s", "infinite-shear viscosity (carreau)",
              default=_OPTIONAL, range="(0, inf)", note="carreau only, <= eta_0"),
        Field("lambda", "float", "s", "time constant lambda (carreau)", default=_OPTIONAL,
              range="[0, inf)", note="carreau only"),
        Field("n", "float", "", "power-law index (carreau; < 1 shear thinning)",
              default=_OPTIONAL, range="(0, 1]", note="carreau only"),
        Field("kappa", "float", "Pa s", "Gerstenberger-Wall interface parameter",
              default=Derived("= viscosity (newtonian); from kappa_viscosity (carreau)",
                              lambda s, _: s.get("fluid", {}).get("viscosity")),
              range="(0, inf)"),
        Field("kappa_viscosity", "choice", doc="which viscosity kappa is when it is not given "
              "(carreau): \"local\" eta(gamma_dot) per cut cell, \"zero_shear\" eta_0, "
              "\"infinite_shear\" eta_inf (measured by demos/shear_thinning.py kappa)",
              default="zero_shear", choices=("local", "zero_shear", "infinite_shear")),
        Field("density", "float", "kg m^-3", "fluid density rho: 0 is inertialess Stokes "
              "(no inertia term is built); > 0 adds rho (du/dt + u . grad u) (eq. 3.2), the "
              "history extended into the solid by the ghost penalty "
              "(fsi_cutfem.forms.inertia)", default=0.0, range="[0, inf)"),
        Field("inertia_scheme", "choice", doc="time scheme of the fluid acceleration: "
              "\"bdf2\" (variable step, second order) or \"backward_euler\"",
              default="bdf2", choices=("bdf2", "backward_euler"), note="density > 0 only"),
        Field("inertia", "bool", doc="(replaced by density)", default=False,
              unsupported={True: "fluid.inertia is replaced by fluid.density: give the "
                                 "density [kg m^-3] (> 0 switches inertia on)"}),
        Field("interface_scheme", "choice", doc="\"conservative\": geometrically conservative "
              "interface velocity and the interface term in the continuity equation (the "
              "fluid volume is conserved across the moving cilia to the Newton tolerance); "
              "\"thesis\": the thesis' d_dot and eq. 4.36 (leaks O(h^3) + O(dt) through the "
              "interface)", default="conservative", choices=("conservative", "thesis")),
    )),
    Table("cilium", "the cilia ([[cilium]] array of tables, 1 to 8 entries), each standing "
          "on the floor y = 0", array=True, min_items=1, max_items=8, fields=(
        Field("x", "float", "m", "x of the base centre on the floor",
              note="base [x - thickness/2, x + thickness/2] strictly inside (0, width)"),
        Field("length", "float", "m", "length L (base to tip)", range="(0, inf)",
              note="< domain.height"),
        Field("thickness", "float", "m", "thickness T_c", range="(0, inf)"),
        Field("tip_radius", "float", "m", "radius of the rounded tip corners",
              default=Derived("thickness/2", _default_tip_radius), range="(0, inf)",
              note="<= thickness/2"),
        Field("model", "choice", doc="hyperelastic law: neo_hookean, mooney_rivlin (eq. "
              "2.10) or svk (St Venant-Kirchhoff, compressible)", default="neo_hookean",
              choices=("neo_hookean", "mooney_rivlin", "svk")),
        Field("poisson_ratio", "float", "", "Poisson's ratio nu: 0.5 is incompressible (eq. "
              "2.3); below, the compressible law (fsi_cutfem.solid.SolidProblem)",
              default=0.5, range="(-1, 0.5]", note="< 0.5 for svk; one cilium only"),
        Field("density", "float", "kg m^-3", "solid density rho_s (Newmark inertia); 0: "
              "quasi-static (the thesis' inertialess solid)", default=0.0, range="[0, inf)",
              note="the same for every cilium"),
        Field("modulus", "float", "Pa", "shear modulus G_sI", range="(0, inf)"),
        Field("modulus_II", "float", "Pa", "second Mooney-Rivlin modulus G_sII", default=0.0,
              range="[0, inf)", note="= 0 for neo_hookean, > 0 for mooney_rivlin"),
        Field("cells_across", "int", doc="solid mesh size h = thickness / cells_across",
              default=3, range=f"[2, {_N_MAX}]", note="memory: see the size guard"),
        Field("rigid", "bool", doc="rigid body instead of an elastic solid", default=False,
              unsupported={True: "rigid cilia are not implemented yet"}),
    )),
    Table("actuation", "force program passed to fsi_cutfem.actuation.force_program (keys of "
          "the chosen type as documented there); extra keys below", required=False,
          free_form=True, fields=(
        Field("type", "choice", doc="program type", default="none",
              choices=("none", "constant", "step", "rotating", "two_stroke", "electrostatic",
                       "sum")),
        Field("R4", "float", "-", "rotating only: R4 = omega t3 with t3 = viscosity / modulus "
              "of cilium[0]; give exactly one of omega, R4 (the other is derived)",
              default=Derived("derived from omega for type rotating", lambda s, _: None),
              range="(0, inf)"),
        Field("period", "float", "s", "derived: 1/omega (rotating, omega > 0), dt1 + dt2 "
              "(two_stroke); absent otherwise; accepted on input only if it matches",
              default=Derived("derived", lambda s, _: None), range="(0, inf)"),
        Field("R5", "float", "-", "derived, two_stroke with a Newtonian fluid: R5 = t3 / dt1 "
              "(thesis eq. 7.1), t3 = viscosity / modulus of cilium[0]; accepted on input "
              "only if it matches", default=Derived("derived", lambda s, _: None),
              range="(0, inf)"),
        Field("R6", "float", "-", "derived, as R5: R6 = t3 / dt2 (thesis eq. 7.2)",
              default=Derived("derived", lambda s, _: None), range="(0, inf)"),
    )),
    Table("time", "time stepping; exactly one of cycles, end", fields=(
        Field("cycles", "float", "-", "number of actuation periods (needs a period)",
              default=_OPTIONAL, range="(0, inf)"),
        Field("end", "float", "s", "end time",
              default=Derived("cycles * period", lambda s, _: None),
              range="(0, inf)", note=">= dt"),
        Field("dt", "float", "s", "fixed step, or the first step when adaptive",
              range="(0, inf)", note="<= output.field_interval, <= checkpoint_interval"),
        Field("adaptive", "bool", doc="adapt the step to the motion", default=True),
        Field("tolerance", "float", "-", "max tip/interface displacement per step as a "
              "fraction of the smallest cilium thickness (adaptive only)", default=0.05,
              range="(0, inf)"),
        Field("dt_min", "float", "s", "smallest step",
              default=Derived("dt * 1e-3", lambda s, _: s["time"]["dt"] * 1e-3
                              if "dt" in s.get("time", {}) else None, 3),
              range="(0, inf)", note="<= dt"),
        Field("dt_max", "float", "s", "largest step",
              default=Derived("min(period/100 if a period exists else end/50, "
                              "output.field_interval)", _default_dt_max, 3),
              range="(0, inf)", note=">= dt, <= output.field_interval"),
        Field("max_newton", "int", doc="Newton iterations per step", default=12,
              range="[1, 100]"),
        Field("newton_rtol", "float", "-", "Newton relative tolerance", default=1e-6,
              range="(0, 1)"),
    )),
    Table("output", "files written by the run", required=False, fields=(
        Field("dir", "str", doc="output folder",
              default=Derived("\"output/<scene.name>\"",
                              lambda s, _: f"output/{s['scene']['name']}"
                              if "name" in s.get("scene", {}) else None, 2)),
        Field("field_interval", "float", "s", "ParaView output interval",
              default=Derived("period/20 if a period exists else end/20",
                              _default_field_interval, 2), range="(0, inf)"),
        Field("fields", "str_list", doc="fields written (log10_viscosity: log10 of the local "
              "viscosity [log10 Pa s], always written for a non-Newtonian fluid)",
              default=["u", "p", "vorticity", "shear_rate"],
              choices=("u", "p", "vorticity", "shear_rate", "log10_viscosity")),
        Field("format", "choice", doc="ParaView file format", default="vtk",
              choices=("vtk", "xdmf", "vtx")),
        Field("checkpoint_interval", "float", "s", "checkpoint interval",
              default=Derived("field_interval * 5", _default_checkpoint, 3), range="(0, inf)"),
        Field("checkpoint_wall_interval", "float", "s", "wall-clock checkpoint interval: a "
              "checkpoint is also written after the first step that ends this much wall time "
              "after the last checkpoint (and after the first field output), so that a run "
              "killed by the machine loses minutes, not the run", default=300.0,
              range="(0, inf)"),
        Field("plots", "bool", doc="write matplotlib plots", default=True),
    )),
    Table("metrics", "measurements", required=False, fields=(
        Field("sections", "float_list", "m", "x positions where the flow rate is measured "
              "(the right boundary is always measured)",
              default=Derived("[width/4]", _default_sections), range="(-inf, inf)",
              note="each strictly inside (0, width)"),
        Field("periodicity_tolerance", "float", "-", "cycle-to-cycle change of the tip path "
              "relative to the cilium length below which the motion counts as periodic",
              default=1e-2, range="(0, inf)"),
    )),
    Table("tracking", "material-line (blob) tracking in the computed flow (thesis sections "
          "2.5, 5.2): the blob's circumference is advected with the velocity interpolated "
          "linearly in time between consecutive steps and refined as it stretches", required=False,
          fields=(
        Field("blob", "float_list", "m", "[x, y, radius] of the initial circle; absent = no "
              "tracking (thesis section 5.2: [0.75 H, 0.6 H, 0.2 L])", default=_OPTIONAL,
              length=3, range=("(-inf, inf)", "(-inf, inf)", "(0, inf)"),
              items=("x", "y", "radius"), note="inside the box and off the cilia"),
        Field("points", "int", doc="initial number of points on the circle", default=256,
              range="[8, 1000000]"),
        Field("max_segment", "float", "m", "a segment longer than this is split (default: "
              "twice the initial spacing)", default=_OPTIONAL, range="(0, inf)"),
        Field("max_angle", "float", "rad", "a vertex turning more than this has its segments "
              "split", default=0.3, range="(0, 3.14)"),
        Field("max_points", "int", doc="cap on the number of points (then the length is a "
              "lower bound, reported)", default=200000, range="[8, 100000000]"),
        Field("method", "choice", doc="time integrator of the points", default="rk4",
              choices=("rk4", "dopri5")),
        Field("substeps", "int", doc="RK4 substeps per time step (dopri5 chooses its own)",
              default=2, range="[1, 1000]"),
        Field("particles", "float_list", "m", "[x0, x1, y0, y1]: a block of tracer particles "
              "(thesis figure 3.5), left half species 0, right half species 1; absent = none",
              default=_OPTIONAL, length=4, range="(-inf, inf)",
              items=("x0", "x1", "y0", "y1"), note="inside the box and off the cilia"),
        Field("particles_n", "int_list", doc="[nx, ny] particles in the block (a uniform "
              "grid)", default=[50, 50], length=2, range="[1, 100000]", items=("nx", "ny")),
        Field("bins", "int_list", doc="[nx, ny] cells of the mixing entropy and the intensity "
              "of segregation (thesis section 3.4: 30 x 15)", default=[30, 15], length=2,
              range="[1, 10000]", items=("nx", "ny")),
        Field("store_velocity_from", "float", "s", "store the fluid and solid states of every "
              "step from this time on (velocity/ in the run folder), so that 'fsi-cutfem "
              "replay' can track for many more cycles by replaying a stored cycle; absent = "
              "nothing stored (about 0.5 MB per step and rank for 60k dofs)",
              default=_OPTIONAL, range="[0, inf)"),
    )),
)

_TABLES = {t.name: t for t in SCHEMA}

#: (name, description) of the checks between keys, shown in SCHEMA_DOC
CROSS_CHECKS: tuple[tuple[str, str], ...] = (
    ("cilium inside the box", "each base [x - thickness/2, x + thickness/2] strictly inside "
     "(0, width); length < height; 0 < tip_radius <= thickness/2"),
    ("cilia apart", "the gap between two bases (and, for a periodic channel, across the "
     "left/right boundary) >= the larger of their thicknesses"),
    ("solid law", "neo_hookean needs modulus_II = 0, mooney_rivlin needs modulus_II > 0"),
    ("mesh resolves the cilia", "largest fluid cell over x in [x - length, x + length] and "
     "y in [0, length] (where the cilium can reach) < thickness / mesh.cells_per_thickness "
     f"(default {RESOLUTION_FACTOR}); the message gives an n (or grading "
     "ratio) that would be enough"),
    ("grading focus", "grading_x focus in [0, width], grading_y focus in [0, height]"),
    ("band refinement", "mesh.refine_levels > 0 needs mesh.refine_width > 0"),
    ("fluid model", "newtonian needs viscosity and no carreau key; carreau needs eta_0, "
     "eta_inf, lambda, n (from the preset unless given), no viscosity, eta_inf <= eta_0"),
    ("actuation", "valid force program; R4 only for rotating, exactly one of omega/R4 "
     "(both only if consistent); period, R5 and R6 (two_stroke only) only if they match"),
    ("end time", "exactly one of cycles/end (both only if end = cycles * period); cycles "
     "needs a periodic actuation; end >= dt"),
    ("time steps", "dt <= output.field_interval, dt <= output.checkpoint_interval, "
     "dt_min <= dt <= dt_max, a given dt_max <= output.field_interval"),
    ("sections", "metrics.sections strictly inside (0, width)"),
    ("tracking", "tracking.blob circle strictly inside the box and at least its radius / 10 "
     "away from every (straight) cilium; tracking.particles block inside the box and off the "
     "cilia"),
    ("size guard", "the estimated memory of the run (fluid and solid dofs, MUMPS factor fill, "
     "tracking points; fsi_cutfem.scenes.schema.size_estimate; with mesh.refine_levels, an "
     "upper bound of the refined cells: 4^levels times the coarse cells of a padded "
     "rectangle around each cilium's band, fsi_cutfem.scenes.schema.refinement_band_estimate)"
     " must fit in the memory "
     "available on this machine, unless scene.allow_large = true"),
    ("finite values", "every derived value (omega, period, end, intervals, ...) is finite"),
)


# ---------------------------------------------------------------------------------------------
# intervals and single-value checks

def _parse_interval(text: str) -> tuple[float, bool, float, bool]:
    m = re.fullmatch(r"\s*([\[(])\s*([^,]+),\s*([^\])]+)\s*([\])])\s*", text)
    if not m:
        raise ValueError(f"bad interval {text!r}")
    return float(m[2]), m[1] == "(", float(m[3]), m[4] == ")"


def _interval_text(text: str) -> str:
    lo, lo_open, hi, hi_open = _parse_interval(text)
    fmt = (lambda v: repr(int(v)) if float(v).is_integer() else repr(v))
    if math.isinf(hi) and math.isinf(lo):
        return "any finite value"
    if math.isinf(hi):
        return f"{'>' if lo_open else '>='} {fmt(lo)}"
    if math.isinf(lo):
        return f"{'<' if hi_open else '<='} {fmt(hi)}"
    return f"in {'(' if lo_open else '['}{fmt(lo)}, {fmt(hi)}{')' if hi_open else ']'}"


def _in_interval(v: float, text: str) -> bool:
    lo, lo_open, hi, hi_open = _parse_interval(text)
    ok_lo = v > lo if lo_open else v >= lo
    ok_hi = v < hi if hi_open else v <= hi
    return ok_lo and ok_hi


def _is_number(v) -> bool:
    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, float, np.integer,
                                                                  np.floating))


def _is_int(v) -> bool:
    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, np.integer))


class _Bad(Exception):
    pass


def _check_number(v, key: str, f: Field, kind: str, rng: str | None, probs: _Problems):
    """Return the converted number or raise _Bad (after reporting)."""
    unit = f" ({f.unit})" if f.unit and f.unit != "-" else ""
    if kind == "int":
        if not _is_int(v):
            probs.add(key, f"must be an integer{unit}, got {v!r}"
                      + (f" ({type(v).__name__})" if not isinstance(v, str) else " (a string)"))
            raise _Bad
        v = int(v)
    else:
        if not _is_number(v):
            what = "a string" if isinstance(v, str) else type(v).__name__
            probs.add(key, f"must be a number{unit}, got {v!r} ({what})")
            raise _Bad
        try:
            v = float(v)
        except OverflowError:  # an integer beyond the float range (JSON allows them)
            probs.add(key, f"must be finite{unit}, got an integer of {len(str(abs(v)))} digits")
            raise _Bad from None
        if not math.isfinite(v):
            probs.add(key, f"must be finite{unit}, got {v}")
            raise _Bad
    if rng is not None and not _in_interval(v, rng):
        probs.add(key, f"must be {_interval_text(rng)}{unit}, got {v!r}")
        raise _Bad
    return v


def _check_value(v, key: str, f: Field, probs: _Problems):
    """Type/range check of one given value; returns the plain converted value or raises _Bad."""
    t = f.type
    if t in ("float", "int"):
        return _check_number(v, key, f, t, f.range, probs)
    if t == "bool":
        if not isinstance(v, (bool, np.bool_)):
            probs.add(key, f"must be true or false, got {v!r} ({type(v).__name__})")
            raise _Bad
        v = bool(v)
        if v in f.unsupported:
            probs.add(key, f"{f.unsupported[v]} (got {str(v).lower()}; allowed: "
                      f"{str(not v).lower()})")
            raise _Bad
        return v
    if t in ("str", "choice"):
        if not isinstance(v, str):
            probs.add(key, f"must be a string, got {v!r} ({type(v).__name__})")
            raise _Bad
        if t == "str":
            return v
        if v in f.unsupported:
            probs.add(key, f.unsupported[v].format(v=v))
            raise _Bad
        if v not in f.choices:
            probs.add(key, f"must be one of {', '.join(map(repr, f.choices))}, got {v!r}")
            raise _Bad
        return v
    # lists
    if not isinstance(v, (list, tuple)):
        probs.add(key, f"must be a list {_list_type_text(f)}, got {v!r} ({type(v).__name__})")
        raise _Bad
    if f.length is not None and len(v) != f.length:
        probs.add(key, f"must be a list {_list_type_text(f)} of length {f.length}, got {v!r} "
                  f"(length {len(v)})")
        raise _Bad
    out, bad = [], False
    for i, item in enumerate(v):
        ikey = f"{key}[{i}]"
        try:
            if t == "str_list":
                if not isinstance(item, str) or item not in f.choices:
                    probs.add(ikey, f"must be one of {', '.join(map(repr, f.choices))}, "
                              f"got {item!r}")
                    raise _Bad
                if item in out:
                    probs.add(ikey, f"duplicate entry {item!r}")
                    raise _Bad
                out.append(item)
            else:
                kind = "int" if t == "int_list" else "float"
                if isinstance(f.range, tuple):  # per-position range, name and unit
                    name = f.items[i] if i < len(f.items) else f"item {i}"
                    units = [u.strip() for u in f.unit.split(",")]
                    unit = units[i] if i < len(units) else ""
                    fi = Field(f"{f.name}[{i}]", kind, unit)
                    sub = _Problems()
                    try:
                        out.append(_check_number(item, ikey, fi, kind, f.range[i], sub))
                    finally:
                        for k, m in sub.items:
                            probs.add(k, f"{name} {m}")
                else:
                    out.append(_check_number(item, ikey, f, kind, f.range, probs))
        except _Bad:
            bad = True
    if bad:
        raise _Bad
    return out


def _tuple_range_text(f: Field) -> str:
    """'ratio >= 1' for per-position ranges (unbounded positions are left out)."""
    names = f.items or tuple(f"item {i}" for i in range(len(f.range)))
    return ", ".join(f"{n} {_interval_text(r)}" for n, r in zip(names, f.range)
                     if not all(math.isinf(x) for x in _parse_interval(r)[::2]))


def _list_type_text(f: Field) -> str:
    if f.type == "str_list":
        return f"of strings from {{{', '.join(map(repr, f.choices))}}}"
    item = "integers" if f.type == "int_list" else "numbers"
    if isinstance(f.range, tuple):
        return f"of {item} [{', '.join(f.items)}] with {_tuple_range_text(f)}"
    return f"of {item}" + (f" {_interval_text(f.range)}" if f.range else "")


# ---------------------------------------------------------------------------------------------
# generic table validation

def _plain(v):
    """A JSON-serialisable deep copy (numpy scalars/arrays to Python, tuples to lists)."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _validate_table_entries(table: Table, given: dict, key0: str, probs: _Problems) -> dict:
    """Check unknown/missing keys and the values of one table (one item for arrays)."""
    out = {}
    allowed = [f.name for f in table.fields]
    if not table.free_form:
        for k in given:
            if k not in allowed:
                probs.add(f"{key0}.{k}", f"unknown key {k!r} in [{table.name}]; allowed keys: "
                          f"{', '.join(allowed)}")
    for f in table.fields:
        key = f"{key0}.{f.name}"
        if f.name in given:
            try:
                out[f.name] = _check_value(given[f.name], key, f, probs)
            except _Bad:
                pass
        elif f.required:
            probs.add(key, f"missing required key {f.name!r} ({_field_type_text(f)}"
                      f"{', ' + f.unit if f.unit and f.unit != '-' else ''})")
        elif f.default is _OPTIONAL or isinstance(f.default, Derived):
            pass
        else:
            out[f.name] = copy.deepcopy(f.default)
    return out


def _fill_derived(scene: dict, stage: int) -> None:
    for table in SCHEMA:
        if table.name not in scene or table.free_form:
            continue
        items = scene[table.name] if table.array else [scene[table.name]]
        for item in items:
            if not isinstance(item, dict):
                continue
            for f in table.fields:
                if isinstance(f.default, Derived) and f.default.stage == stage \
                        and f.name not in item:
                    v = f.default.func(scene, item)
                    if isinstance(v, float):
                        v = _tidy(v)
                    elif isinstance(v, list):
                        v = [_tidy(x) if isinstance(x, float) else x for x in v]
                    if v is not None:
                        item[f.name] = v


# ---------------------------------------------------------------------------------------------
# validation entry point

def validate_scene(d: Mapping, *, source: str | Path | None = None) -> dict:
    """Validate a parsed scene dict and return a new dict with defaults and derived values.

    Args:
        d: the scene as parsed from TOML (or a previous result of this function).
        source: file the dict came from (default for ``scene.name`` and error messages).

    Raises:
        SceneError: listing every problem found.
    """
    probs = _Problems()
    scene = _validate(d, source, probs)
    if probs.items:
        raise SceneError(probs.items, None if source is None else str(source))
    return scene


def _validate(d, source, probs: _Problems) -> dict:
    if not isinstance(d, Mapping):
        probs.add("<file>", f"a scene must be a table (dict), got {type(d).__name__}")
        return {}
    d = _plain(d)
    names = [t.name for t in SCHEMA]
    for k in d:
        if k not in _TABLES:
            what = f"table [{k}]" if isinstance(d[k], dict) else f"top-level key {k!r}"
            probs.add(k, f"unknown {what}; allowed tables: {', '.join(names)}")
    scene: dict = {}
    bad_tables = set()
    for table in SCHEMA:
        if table.name not in d:
            if table.required:
                what = f"[[{table.name}]]" if table.array else f"[{table.name}]"
                probs.add(table.name, f"missing required table {what}")
                bad_tables.add(table.name)
                continue
            given = [] if table.array else {}
        else:
            given = d[table.name]
        if table.array:
            if not isinstance(given, list) or not all(isinstance(x, dict) for x in given):
                probs.add(table.name, f"must be an array of tables ([[{table.name}]] in TOML), "
                          f"got {given!r}")
                bad_tables.add(table.name)
                continue
            if not table.min_items <= len(given) <= table.max_items:
                probs.add(table.name, f"must have {table.min_items} to {table.max_items} "
                          f"[[{table.name}]] entries, got {len(given)}")
                bad_tables.add(table.name)
                if not given:
                    continue
            scene[table.name] = [_validate_table_entries(table, g, f"{table.name}[{i}]", probs)
                                 for i, g in enumerate(given)]
        else:
            if not isinstance(given, dict):
                probs.add(table.name, f"must be a table [{table.name}], got {given!r}")
                bad_tables.add(table.name)
                continue
            if table.free_form:
                scene[table.name] = dict(given)  # checked by _cross_actuation
            else:
                scene[table.name] = _validate_table_entries(table, given, table.name, probs)

    # derived defaults and cross-checks, in dependency order
    sc = scene.setdefault("scene", {})
    if "name" not in sc and not any(k == "scene.name" for k in probs.keys()):
        sc["name"] = Path(source).stem if source is not None else "scene"
    _cross_fluid(scene, probs)
    _fill_derived(scene, 1)
    _cross_cilia(scene, probs)
    _cross_mesh(scene, probs)
    _cross_actuation(scene, probs, "actuation" in bad_tables)
    _cross_end(scene, probs)
    _fill_derived(scene, 2)
    _fill_derived(scene, 3)
    _cross_time(scene, probs, d.get("time", {}) if isinstance(d.get("time"), dict) else {})
    _cross_sections(scene, probs)
    _cross_blob(scene, probs)
    _cross_finite(scene, probs)
    _cross_size(scene, probs)
    return {t.name: _ordered(t, scene[t.name]) for t in SCHEMA if t.name in scene}


def _ordered(table: Table, v):
    """Keys in schema order (derived ones included), other keys (force programs) after."""
    if table.array:
        return [_ordered(Table(table.name, "", table.fields), x) for x in v]
    if table.free_form:
        return v
    names = [f.name for f in table.fields if f.name in v]
    return {k: v[k] for k in names + [k for k in v if k not in names]}


def _get(scene: dict, table: str, key: str):
    t = scene.get(table)
    return t.get(key) if isinstance(t, dict) else None


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= _REL * max(abs(a), abs(b))


def _tidy(v: float) -> float:
    """The shortest decimal (<= 12 digits) within 2 ulp of v, else v: 3e-4 * 1e4 -> 3.0."""
    for digits in range(1, 13):
        w = float(f"{v:.{digits}g}")
        if abs(w - v) <= 2 * math.ulp(v):
            return w
    return v


# ---------------------------------------------------------------------------------------------
# cross-checks

def fluid_viscosity_scale(scene: dict) -> float | None:
    """The viscosity of the fluid's time scales t3 = eta / G_s (R4, R5, ...): eta of a
    newtonian fluid, eta_0 of a carreau fluid [Pa s] (None if not known)."""
    fl = scene.get("fluid") if isinstance(scene.get("fluid"), dict) else {}
    return fl.get("viscosity") if fl.get("model", "newtonian") == "newtonian" else fl.get("eta_0")


def fluid_model(scene: dict):
    """The :class:`~fsi_cutfem.forms.rheology.FluidModel` of a validated scene."""
    from fsi_cutfem.forms.rheology import make_model
    fl = scene["fluid"]
    if fl["model"] == "newtonian":
        return make_model("newtonian", eta=fl["viscosity"], kappa=fl.get("kappa", "local"))
    kappa = fl["kappa"] if "kappa" in fl else fl["kappa_viscosity"]
    return make_model("carreau", kappa=kappa,
                      **{p: fl[k] for k, p in _CARREAU_KEYS.items()})


def _cross_fluid(scene: dict, probs: _Problems) -> None:
    """The keys of the chosen fluid model (a preset fills the carreau keys not given)."""
    fl = scene.get("fluid")
    if not isinstance(fl, dict) or "model" not in fl:
        return
    carreau_given = [k for k in ("preset", *_CARREAU_KEYS) if k in fl]
    if fl["model"] == "newtonian":
        if "viscosity" not in fl and "fluid.viscosity" not in probs.keys():
            probs.add("fluid.viscosity", "missing required key 'viscosity' (float, Pa s) for "
                      "model 'newtonian'")
        for k in carreau_given:
            probs.add(f"fluid.{k}", f"{k!r} is a carreau key; it is not allowed for model "
                      "'newtonian'")
        return
    if "viscosity" in fl:
        probs.add("fluid.viscosity", "model 'carreau' has eta_0 / eta_inf instead of "
                  "'viscosity'; remove it")
    from fsi_cutfem.forms.rheology import PRESETS, make_model
    if "preset" in fl:
        for k, p in _CARREAU_KEYS.items():
            if k not in fl:
                fl[k] = PRESETS[fl["preset"]][1][p]
    missing = [k for k in _CARREAU_KEYS if k not in fl]
    for k in missing:
        if f"fluid.{k}" in probs.keys():  # given, but invalid (reported already)
            continue
        probs.add(f"fluid.{k}", f"missing key {k!r} for model 'carreau' (give it, or a preset)")
    if missing:
        return
    try:
        make_model("carreau", **{p: fl[k] for k, p in _CARREAU_KEYS.items()})
    except ValueError as exc:
        key = "eta_inf" if "eta_inf" in str(exc) else "eta_0"
        probs.add(f"fluid.{key}", str(exc))


def _cross_cilia(scene: dict, probs: _Problems) -> None:
    cilia = scene.get("cilium", [])
    width, height = _get(scene, "domain", "width"), _get(scene, "domain", "height")
    kind = _get(scene, "domain", "kind")
    for i, c in enumerate(cilia):
        k = f"cilium[{i}]"
        x, L, T = c.get("x"), c.get("length"), c.get("thickness")
        if T is not None and "tip_radius" in c and c["tip_radius"] > T / 2:
            probs.add(f"{k}.tip_radius", f"must be in (0, thickness/2] = (0, {T / 2!r}] m, "
                      f"got {c['tip_radius']!r}")
            del c["tip_radius"]
        if x is not None and T is not None and width is not None:
            a, b = x - T / 2, x + T / 2
            if not (0 < a and b < width):
                probs.add(f"{k}.x", f"cilium outside the box: base [x - thickness/2, "
                          f"x + thickness/2] = [{a!r}, {b!r}] m must lie strictly inside "
                          f"(0, domain.width) = (0, {width!r}) m; got x = {x!r}")
        if L is not None and height is not None and not L < height:
            probs.add(f"{k}.length", f"cilium taller than the {kind or 'domain'}: length must "
                      f"be < domain.height = {height!r} m (the tip must stay inside), "
                      f"got {L!r}")
        model, g2 = c.get("model"), c.get("modulus_II")
        if model == "neo_hookean" and g2 is not None and g2 != 0:
            probs.add(f"{k}.modulus_II", f"model 'neo_hookean' requires modulus_II = 0 (use "
                      f"model = 'mooney_rivlin' for G_sII > 0), got {g2!r}")
        if model == "mooney_rivlin" and g2 is not None and not g2 > 0:
            probs.add(f"{k}.modulus_II", f"model 'mooney_rivlin' requires modulus_II > 0 Pa "
                      f"(G_sII; use 'neo_hookean' for 0), got {g2!r}")
        nu = c.get("poisson_ratio", 0.5)
        if model == "svk" and isinstance(nu, (int, float)) and nu >= 0.5:
            probs.add(f"{k}.poisson_ratio", "model 'svk' is compressible: give poisson_ratio "
                      f"< 0.5, got {nu!r}")
        if isinstance(nu, (int, float)) and nu < 0.5 and len(cilia) > 1:
            probs.add(f"{k}.poisson_ratio", "a compressible cilium (poisson_ratio < 0.5) is "
                      "available for a single cilium only")
    dens = {c.get("density", 0.0) for c in cilia}
    if len(dens) > 1:
        probs.add("cilium.density", f"every cilium must have the same density (one solid "
                  f"problem), got {sorted(dens, key=str)}")
    # separation of the bases (sorted by x); periodic channel: also across the boundary
    ok = [(c["x"] - c["thickness"] / 2, c["x"] + c["thickness"] / 2, c["thickness"], i)
          for i, c in enumerate(cilia) if "x" in c and "thickness" in c]
    ok.sort()
    pairs = [(ok[j], ok[j + 1], ok[j + 1][0] - ok[j][1], "") for j in range(len(ok) - 1)]
    if kind == "channel" and width is not None and ok and len(ok) == len(cilia):
        gap = ok[0][0] + (width - ok[-1][1])
        if len(ok) > 1 or gap < ok[0][2]:
            pairs.append((ok[-1], ok[0], gap, " across the periodic left/right boundary"))
    for (a0, a1, ta, ia), (b0, b1, tb, ib), gap, how in pairs:
        need = max(ta, tb)
        if not gap >= need:
            what = "overlap" if gap <= 0 else "are too close"
            first, second = sorted((ia, ib)) if not how else (ia, ib)
            probs.add(f"cilium[{max(ia, ib)}].x",
                      f"overlapping cilia: cilium[{first}] and cilium[{second}] {what}{how}: "
                      f"gap between the bases = {gap:.6g} m must be >= the larger thickness "
                      f"{need!r} m")


def _nodes(length: float, n: int, grading) -> np.ndarray:
    t = np.linspace(0.0, length, n + 1)
    if grading is None or grading[-1] == 1.0:
        return t
    if len(grading) == 3:
        return band_map(0.0, length, grading[0], grading[1], grading[2])(t)
    return graded_map(0.0, length, grading[0], grading[1])(t)


def _max_cell(nodes: np.ndarray, lo: float, hi: float) -> float:
    """Largest cell [nodes[i], nodes[i+1]] that overlaps [lo, hi]."""
    a, b = nodes[:-1], nodes[1:]
    sel = (b > lo) & (a < hi)
    return float(np.max((b - a)[sel])) if np.any(sel) else float(np.max(b - a))


def _resolution_ok(length, n, grading, intervals) -> bool:
    """intervals = [(lo, hi, target)]: the largest cell over each interval < target."""
    nodes = _nodes(length, n, grading)
    return all(_max_cell(nodes, lo, hi) < tgt for lo, hi, tgt in intervals)


def _needed_n(length, n, grading, intervals) -> int | None:
    if _resolution_ok(length, n, grading, intervals):
        return n
    nodes = _nodes(length, n, grading)
    worst = max(_max_cell(nodes, lo, hi) / tgt for lo, hi, tgt in intervals)
    if not n * worst < _N_MAX:
        return None  # no n within the schema's range is enough
    m = max(n + 1, int(math.floor(n * worst)))
    while not _resolution_ok(length, m, grading, intervals):
        m += 1
        if m > min(100 * n + 10000, _N_MAX):
            return None
    while m - 1 > n and _resolution_ok(length, m - 1, grading, intervals):
        m -= 1
    return m


def _needed_ratio(length, n, focus, intervals) -> float | None:
    for r in np.round(np.geomspace(1.0, 100.0, 121), 2):
        if _resolution_ok(length, n, (focus, float(r)), intervals):
            return float(r)
    return None


def _cross_mesh(scene: dict, probs: _Problems) -> None:
    width, height = _get(scene, "domain", "width"), _get(scene, "domain", "height")
    mesh = scene.get("mesh", {})
    gx, gy = mesh.get("grading_x"), mesh.get("grading_y")
    grading_bad = False
    for ax, size, axis in (("x", width, "width"), ("y", height, "height")):
        b = mesh.get(f"band_{ax}")
        if b is None:
            continue
        if mesh.get(f"grading_{ax}") is not None:
            probs.add(f"mesh.band_{ax}", f"give either mesh.grading_{ax} or mesh.band_{ax}, "
                      "not both")
            grading_bad = True
        elif size is not None and not 0 <= b[0] < b[1] <= size:
            probs.add(f"mesh.band_{ax}", f"need 0 <= lo < hi <= domain.{axis} = {size!r} m, "
                      f"got {b!r}")
            grading_bad = True
        elif ax == "x":
            gx = b
        else:
            gy = b
    for key, g, size, axis in (("grading_x", gx, width, "width"),
                               ("grading_y", gy, height, "height")):
        if g is not None and size is not None and not 0 <= g[0] <= size:
            probs.add(f"mesh.{key}", f"focus must lie in [0, domain.{axis}] = [0, {size!r}] m, "
                      f"got {g[0]!r}")
            grading_bad = True
    levels = mesh.get("refine_levels")
    if isinstance(levels, int) and not isinstance(levels, bool) and levels > 0 \
            and "refine_width" not in mesh and "mesh.refine_width" not in probs.keys():
        probs.add("mesh.refine_width", f"missing key 'refine_width' (float, m, > 0): the band "
                  f"half-width is required when mesh.refine_levels = {levels} > 0")
    n = mesh.get("n")
    cilia = [(i, c) for i, c in enumerate(scene.get("cilium", []))
             if all(k in c for k in ("x", "length", "thickness"))]
    if n is None or width is None or height is None or not cilia or grading_bad \
            or any(k.startswith(("mesh.grading_x", "mesh.grading_y", "mesh.band_"))
                   for k in probs.keys()):
        return  # (a grading with errors is absent: do not judge the uniform mesh instead)
    nx, ny = n
    # the cilium bends: check the cells of the whole region its axis can reach
    rf = mesh.get("cells_per_thickness", RESOLUTION_FACTOR)
    if not isinstance(rf, (int, float)) or isinstance(rf, bool) or not 1 <= rf <= 20:
        return  # reported by the field check
    ix = [(max(c["x"] - c["length"], 0.0), min(c["x"] + c["length"], width),
           c["thickness"] / rf) for _, c in cilia]
    iy = [(0.0, min(c["length"], height), c["thickness"] / rf) for _, c in cilia]
    nodes_x, nodes_y = _nodes(width, nx, gx), _nodes(height, ny, gy)
    bad = []
    for (i, c), (ax, bx, tgt), (ay, by, _) in zip(cilia, ix, iy):
        hx, hy = _max_cell(nodes_x, ax, bx), _max_cell(nodes_y, ay, by)
        if not max(hx, hy) < tgt:
            bad.append(f"cilium[{i}] (thickness {c['thickness']!r} m): max(hx, hy) = "
                       f"{max(hx, hy):.4g} m (hx = {hx:.4g} m over x in [{ax:.4g}, {bx:.4g}] (base "
                       f"+- length), hy = {hy:.4g} m "
                       f"over y in [0, {by!r}]) must be < thickness/{rf} = "
                       f"{tgt:.4g} m")
    if not bad:
        return
    mx = _needed_n(width, nx, gx, ix)
    my = _needed_n(height, ny, gy, iy)
    hint = []
    if mx is not None and my is not None:
        hint.append(f"n = [{mx}, {my}] would be enough with the current grading")
    for name, size, nn, m, g, ints, default_focus in (
            ("grading_x", width, nx, mx, gx, ix, cilia[0][1]["x"]),
            ("grading_y", height, ny, my, gy, iy, 0.0)):
        if m is not None and m == nn:
            continue  # this direction is fine
        if g is not None and len(g) == 3:
            continue  # band gradings: the n hint above applies
        focus = g[0] if g is not None else default_focus
        r = _needed_ratio(size, nn, focus, ints)
        if r is not None:
            hint.append(f"or {name} = [{focus!r}, {r!r}] with n{name[-1]} = {nn}")
        else:
            hint.append(f"no {name} ratio <= 100 at focus {focus!r} is enough with "
                        f"n{name[-1]} = {nn}")
    probs.add("mesh.n", "the fluid mesh does not resolve the cilium (a fluid cell must be "
              f"thinner than the cilium): {'; '.join(bad)}; got n = [{nx}, {ny}]"
              f"{(', band_x = ' if len(gx) == 3 else ', grading_x = ') + repr(gx) if gx else ''}"
              f"{(', band_y = ' if len(gy) == 3 else ', grading_y = ') + repr(gy) if gy else ''}"
              f"; {'; '.join(hint)}")


_KEY_RE = re.compile(r"key '([^']+)'")


def _program_error(exc: ValueError, prefix: str, kind, probs: _Problems) -> None:
    msg = str(exc)
    m = _KEY_RE.search(msg)
    if kind == "rotating" and "unknown key" in msg:
        msg += " (and 'R4' instead of 'omega')"
    probs.add(f"{prefix}.{m[1]}" if m else prefix, msg)


def _cross_actuation(scene: dict, probs: _Problems, table_bad: bool) -> None:
    """Validate the force program; on success replace scene["actuation"] by its filled spec
    (plus R4/period), on failure remove it (so nothing is derived from unchecked input)."""
    spec = _finite_ints(dict(scene.pop("actuation", None) or {"type": "none"}))
    if table_bad:
        return
    spec.setdefault("type", "none")
    kind = spec.get("type")
    if not isinstance(kind, str) or kind not in PROGRAM_TYPES:
        try:
            force_program({"type": kind})
        except ValueError as exc:  # the type is wrong: nothing else can be judged
            _program_error(exc, "actuation", None, probs)
        return
    ok = True
    tab = _TABLES["actuation"]
    vals = {}
    for name in ("R4", "period", "R5", "R6"):
        if name in spec:
            raw = spec.pop(name)
            try:
                vals[name] = _check_value(raw, f"actuation.{name}", tab.field(name), probs)
            except _Bad:
                ok = False
    R4, period_in = vals.get("R4"), vals.get("period")
    c0 = (scene.get("cilium") or [{}])[0]
    G, eta = c0.get("modulus"), fluid_viscosity_scale(scene)
    known = G is not None and eta is not None
    for name in ("R5", "R6"):
        if name in vals and kind != "two_stroke":
            probs.add(f"actuation.{name}", f"{name} is derived for type 'two_stroke' only, "
                      f"got type {kind!r}; remove it")
            ok = False
    if "R4" in vals and kind != "rotating":
        probs.add("actuation.R4", f"R4 is only allowed for type 'rotating', got type {kind!r}")
        ok = False
    elif kind == "rotating":
        has_w = "omega" in spec
        if not has_w and R4 is None:
            if ok:  # (an invalid R4 was reported already)
                probs.add("actuation.omega", "type 'rotating' needs exactly one of 'omega' (Hz, "
                          ">= 0) or 'R4' (> 0; omega = R4 * cilium[0].modulus / viscosity)")
            ok = False
            spec["omega"] = 1.0  # placeholder: still check the other keys
        elif not has_w:
            spec["omega"] = _tidy(R4 * G / eta) if known else 1.0
            ok = ok and known
        elif R4 is not None and known and _is_number(spec["omega"]) \
                and not _close(float(spec["omega"]), R4 * G / eta):
            probs.add("actuation.R4", f"give exactly one of omega and R4: R4 = {R4!r} means "
                      f"omega = R4 * cilium[0].modulus / viscosity = {R4 * G / eta!r} Hz, but "
                      f"omega = {spec['omega']!r} is given")
            ok = False
    # build the program (a sum term by term, so that the key names the term)
    terms = spec.get("terms") if kind == "sum" else None
    if isinstance(terms, list) and terms:
        bad_term = False
        for j, term in enumerate(terms):
            try:
                force_program(term)
            except ValueError as exc:
                _program_error(exc, f"actuation.terms[{j}]", None, probs)
                bad_term = True
        if bad_term:
            return
    try:
        prog = force_program(spec)
    except ValueError as exc:
        _program_error(exc, "actuation", kind, probs)
        return
    if not ok:
        return
    out = _strip_none(_plain(prog.spec))
    period = None
    if kind == "rotating":
        if R4 is not None:
            out["R4"] = R4
        elif known and out["omega"] > 0:
            out["R4"] = _tidy(out["omega"] * eta / G)
        if out["omega"] > 0:
            period = _tidy(1.0 / out["omega"])
    elif kind == "two_stroke":
        period = _tidy(out["dt1"] + out["dt2"])
        # thesis eqs. 7.1, 7.2 with t3 = eta / G_s (section 2.4); a fluid without one
        # viscosity (non-Newtonian) has no single t3, so R5 and R6 are not derived then
        newtonian = _get(scene, "fluid", "model") in (None, "newtonian")
        for name, dt_k in (("R5", out["dt1"]), ("R6", out["dt2"])):
            r = _tidy(eta / G / dt_k) if known and newtonian else None
            given = vals.get(name)
            # (without a valid viscosity or modulus the scene has an error already)
            if given is not None and known and (r is None or not _close(given, r)):
                why = (f"t3 / {'dt1' if name == 'R5' else 'dt2'} = {r!r}" if r is not None
                       else "only for a Newtonian fluid (t3 = viscosity / cilium[0].modulus)")
                probs.add(f"actuation.{name}", f"{name} is derived ({why}) and must match "
                          f"when given; remove it (got {given!r})")
                return
            if r is not None:
                out[name] = r
    if period_in is not None:
        if period is None:
            probs.add("actuation.period", f"period is derived and type {kind!r} "
                      f"{'with omega = 0 ' if kind == 'rotating' else ''}has none; remove it "
                      f"(got {period_in!r})")
            return
        if not _close(period_in, period):
            probs.add("actuation.period", f"period is derived ({period!r} s) and must match "
                      f"when given, got {period_in!r}")
            return
        period = period_in
    if period is not None:
        out["period"] = period
    scene["actuation"] = out


def program_spec(scene: Mapping) -> dict:
    """The force-program dict of a validated scene: its ``[actuation]`` table without the
    keys the scene adds (the ``Field`` rows of the table other than ``type``: R4, period,
    R5, R6), for :func:`fsi_cutfem.actuation.force_program`."""
    extra = {f.name for f in _TABLES["actuation"].fields} - {"type"}
    return {k: v for k, v in scene.get("actuation", {"type": "none"}).items()
            if k not in extra}


def _strip_none(v):
    if isinstance(v, dict):
        return {k: _strip_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_strip_none(x) for x in v]
    return v


def _cross_end(scene: dict, probs: _Problems) -> None:
    tm = scene.get("time")
    if not isinstance(tm, dict):
        return
    period = _period(scene) if isinstance(scene.get("actuation"), dict) else None
    act_ok = "type" in scene.get("actuation", {})  # a validated program
    cyc, end = tm.get("cycles"), tm.get("end")
    if cyc is not None:
        if period is None:
            if act_ok:
                kind = scene["actuation"]["type"]
                probs.add("time.cycles", f"cycles needs a periodic actuation (rotating with "
                          f"omega > 0 or two_stroke), got actuation type {kind!r}; give "
                          f"time.end (s) instead")
            tm.pop("end", None)
            return
        e = cyc * period
        if end is not None and not _close(end, e):
            probs.add("time.end", f"give exactly one of time.cycles and time.end: cycles = "
                      f"{cyc!r} means end = cycles * period = {e!r} s, but end = {end!r} "
                      f"is given")
            return
        tm["end"] = end if end is not None else _tidy(e)
    elif end is None and not any(k in probs.keys() for k in ("time.end", "time.cycles",
                                                            "time")):
        probs.add("time.end", "missing end time: give exactly one of time.cycles (periods, "
                  "> 0) or time.end (s, > 0)")


def _cross_time(scene: dict, probs: _Problems, given: dict) -> None:
    tm, out = scene.get("time"), scene.get("output", {})
    if not isinstance(tm, dict):
        return
    dt, end = tm.get("dt"), tm.get("end")
    fi, ci = out.get("field_interval"), out.get("checkpoint_interval")
    dmin, dmax = tm.get("dt_min"), tm.get("dt_max")
    if dt is None:
        return
    if end is not None and end < dt:
        key = "time.cycles" if "cycles" in tm and "end" not in given else "time.end"
        probs.add(key, f"end time {end!r} s is smaller than the step time.dt = {dt!r} s; "
                  f"allowed: end >= dt")
    big = False
    if fi is not None and dt > fi:
        probs.add("time.dt", f"time step larger than the output interval: dt = {dt!r} s must "
                  f"be <= output.field_interval = {fi!r} s")
        big = True
    if ci is not None and dt > ci:
        probs.add("time.dt", f"time step larger than the checkpoint interval: dt = {dt!r} s "
                  f"must be <= output.checkpoint_interval = {ci!r} s")
        big = True
    if "dt_max" in given and dmax is not None and fi is not None and dmax > fi:
        probs.add("time.dt_max", f"must be <= output.field_interval = {fi!r} s, got {dmax!r}")
        big = True
    if dmin is not None and dt < dmin:
        probs.add("time.dt_min", f"must be <= time.dt = {dt!r} s, got {dmin!r}")
    if not big and dmax is not None and dt > dmax:
        if "dt_max" in given:
            probs.add("time.dt_max", f"must be >= time.dt = {dt!r} s, got {dmax!r}")
        else:
            probs.add("time.dt", f"must be <= time.dt_max = {dmax!r} s (default: "
                      f"{_TABLES['time'].field('dt_max').default.doc}); reduce dt or set "
                      f"time.dt_max, got {dt!r}")


def _cross_sections(scene: dict, probs: _Problems) -> None:
    width = _get(scene, "domain", "width")
    secs = _get(scene, "metrics", "sections")
    if width is None or secs is None:
        return
    kind = _get(scene, "domain", "kind")
    for i, s in enumerate(secs):
        if not 0 < s < width:
            probs.add(f"metrics.sections[{i}]", f"flow-rate section must lie strictly inside "
                      f"(0, domain.width) = (0, {width!r}) m"
                      f"{' (the periodic boundary is always measured)' * (kind == 'channel')}"
                      f", got {s!r}")


def _cross_blob(scene: dict, probs: _Problems) -> None:
    W, H = _get(scene, "domain", "width"), _get(scene, "domain", "height")
    if W is None or H is None:
        return
    blk = _get(scene, "tracking", "particles")
    if blk is not None:
        x0, x1, y0, y1 = blk
        if not (0 < x0 < x1 < W and 0 < y0 < y1 < H):
            probs.add("tracking.particles", f"the block [x0, x1, y0, y1] = {blk!r} must satisfy "
                      f"0 < x0 < x1 < width = {W!r} and 0 < y0 < y1 < height = {H!r} m")
        else:
            for i, c in enumerate(scene.get("cilium", [])):
                try:
                    cx, T, L = float(c["x"]), float(c["thickness"]), float(c["length"])
                except (KeyError, TypeError, ValueError):
                    continue
                if x0 < cx + T / 2 and cx - T / 2 < x1 and y0 < L:
                    probs.add("tracking.particles", f"the block [x0, x1, y0, y1] = {blk!r} "
                              f"overlaps cilium[{i}] (x = {cx!r} m, thickness {T!r} m, length "
                              f"{L!r} m)")
    blob = _get(scene, "tracking", "blob")
    if blob is None:
        return
    x, y, r = blob
    if not (r < x < W - r and r < y < H - r):
        probs.add("tracking.blob", f"the circle [x, y, radius] = {blob!r} must lie strictly "
                  f"inside the box (0, {W!r}) x (0, {H!r}) m")
        return
    for i, c in enumerate(scene.get("cilium", [])):
        try:
            cx, T, L = float(c["x"]), float(c["thickness"]), float(c["length"])
        except (KeyError, TypeError, ValueError):
            continue
        dx = max(abs(x - cx) - T / 2, 0.0)
        dy = max(y - L, 0.0)
        if math.hypot(dx, dy) < 1.1 * r:
            probs.add("tracking.blob", f"the circle [x, y, radius] = {blob!r} touches "
                      f"cilium[{i}] (straight, x = {cx!r} m, length {L!r} m): keep it at least "
                      f"radius / 10 away")


# ---------------------------------------------------------------------------------------------
# size guard

#: memory model of a run, an upper fit of the measurements of ``benchmarks/memory_model.py``
#: (``results/memory_model.json``, key ``fit``; the constants are its values rounded up):
#: resident memory per rank after set-up (MB) ...
MEMORY_BASE_MB = 210.0
#: ... plus this many MB per N log2(N) for the monolithic MUMPS factorisation of N dofs
#: (nested-dissection-like fill of a 2D P2/P1 system grows like N log N) ...
MEMORY_FILL_MB = 4.7e-4
#: ... times (1 + this x (ranks - 1)): distributed factors hold more in total
MEMORY_RANK_FACTOR = 0.5
#: MB per tracked point (material-line point or tracer particle, with its work arrays)
MEMORY_POINT_MB = 4.0e-4
#: cost of one Newton iteration (cut, assembly, factorisation, solve; serial) in s for
#: N dofs: ITERATION_T0_S * (N / 1e5) ** ITERATION_ALPHA (the same command, measured on a
#: loaded 2-core machine: an order of magnitude, on the slow side, for the long-run warning)
ITERATION_T0_S = 14.0
ITERATION_ALPHA = 1.27
#: Newton iterations per step assumed by the run-time estimate (the default scene: ~2.5)
NEWTON_PER_STEP = 2.5
#: solid triangles per cilium: (length / thickness) * (a c^2 + b c) for c = cells_across
#: (gmsh, h = thickness / c; above the meshes of c = 2..12, 1.1-1.4x) ...
_SOLID_CELLS = (2.5, 6.0)
#: ... and P2/P1 dofs per solid triangle (4.7-5.2 for c = 2..12; tests/test_scenes.py checks
#: the estimate against the solid dofs of benchmarks/memory_model.py's runs)
_SOLID_DOFS_PER_CELL = 5.3


def _fluid_counts(nx: int, ny: int) -> tuple[int, int]:
    """Triangles and P2/P1 Taylor-Hood dofs of the nx x ny background mesh (2 triangles per
    square): vertices (nx+1)(ny+1), edges 3 nx ny + nx + ny; velocity on vertices and edges
    (2 components), pressure on vertices (periodic sides, which share dofs, not subtracted)."""
    v = (nx + 1) * (ny + 1)
    e = 3 * nx * ny + nx + ny
    return 2 * nx * ny, 2 * (v + e) + v


def _axis_nodes(scene: Mapping, ax: str) -> np.ndarray:
    """Vertex coordinates of the background mesh along one axis (grading or band included)."""
    mesh = scene["mesh"]
    size = float(scene["domain"]["width" if ax == "x" else "height"])
    g = mesh.get(f"band_{ax}") or mesh.get(f"grading_{ax}")
    return _nodes(size, int(mesh["n"][0 if ax == "x" else 1]), g)


def _span(nodes: np.ndarray, lo: float, hi: float) -> tuple[int, float]:
    """Number of mesh intervals [nodes[i], nodes[i+1]] overlapping [lo, hi] (closed), and the
    largest of them."""
    a, b = nodes[:-1], nodes[1:]
    sel = (b >= lo) & (a <= hi)
    return int(np.count_nonzero(sel)), float(np.max((b - a)[sel])) if np.any(sel) else 0.0


def refinement_band_estimate(scene: Mapping) -> dict:
    """Upper bound of what ``mesh.refine_levels`` / ``refine_width`` add to the background mesh.

    Computed, not a perimeter formula: every cilium's band (cells within ``w`` of its initial,
    straight boundary) lies in the rectangle [x - T/2 - p, x + T/2 + p] x [0, L + p] with the
    padding ``p = 1.125 w + 2 d`` (the curve sampling tolerance of ``refine_band`` is at most
    w/8; ``d`` is the largest coarse-cell diagonal there; twice it covers the cells crossing
    the band edge and the ring the longest-edge closure bisects). In a channel the part beyond
    x = 0 or x = width is wrapped to the other side (the periodic images mark too). A cell
    marked in pass k lies in a cell marked in pass k - 1 (the parent is no farther from the
    curve), so every split happens inside the coarse cells of these rectangles, and each of
    them becomes at most 4^levels cells; rectangles of several cilia are counted separately
    (overlaps twice). The new boundary edges (floor, top, periodic sides inside the
    rectangles) are bounded by (2^levels - 1) times the coarse edges there.

    Returns ``band_cells`` (coarse cells counted), ``added_cells`` (at most
    ``(4^levels - 1) band_cells``, at most ``(4^levels - 1)`` times all cells),
    ``added_boundary_edges`` and ``added_dofs`` (P2/P1: 4.5 per added cell + 2.5 per added
    boundary edge, from Euler's formula for a triangulation).
    """
    mesh = scene["mesh"]
    levels = int(mesh.get("refine_levels", 0) or 0)
    nx, ny = (int(v) for v in mesh["n"])
    zero = {"band_cells": 0, "added_cells": 0, "added_boundary_edges": 0, "added_dofs": 0}
    if levels <= 0:
        return zero
    w = float(mesh["refine_width"])
    W, H = float(scene["domain"]["width"]), float(scene["domain"]["height"])
    channel = scene["domain"]["kind"] == "channel"
    X, Y = _axis_nodes(scene, "x"), _axis_nodes(scene, "y")
    cells, bedges = 0, 0
    for c in scene["cilium"]:
        x, T, L = float(c["x"]), float(c["thickness"]), float(c["length"])
        # largest coarse diagonal within w of the cilium (span clipped to the box), then pad
        _, hx = _span(X, max(x - T / 2 - w, 0.0), min(x + T / 2 + w, W))
        _, hy = _span(Y, 0.0, min(L + w, H))
        p = 1.125 * w + 2.0 * math.hypot(hx, hy)
        lo, hi = x - T / 2 - p, x + T / 2 + p
        xs = [(max(lo, 0.0), min(hi, W))]
        if channel and lo < 0.0:
            xs.append((max(lo + W, 0.0), W))
        if channel and hi > W:
            xs.append((0.0, min(hi - W, W)))
        kx = sum(_span(X, a, b)[0] for a, b in xs)
        kx = min(kx, nx)
        ky, _ = _span(Y, 0.0, min(L + p, H))
        cells += 2 * kx * ky
        bedges += kx * (1 + (L + p >= H))  # floor (and top) edges in the rectangle
        touches_side = lo <= 0.0 or hi >= W
        if touches_side:
            bedges += 2 * ky  # left and right
    cells = min(cells, 2 * nx * ny)
    f = 4 ** levels - 1
    added = f * cells
    added_b = (2 ** levels - 1) * bedges
    return {"band_cells": cells, "added_cells": added, "added_boundary_edges": added_b,
            "added_dofs": int(math.ceil(4.5 * added + 2.5 * added_b))}


def size_estimate(scene: Mapping, ranks: int = 1) -> dict:
    """Sizes, memory and minimum run time of a validated scene, before anything is built.

    Args:
        scene: a validated scene (:func:`load_scene`).
        ranks: MPI ranks of the run (each holds the set-up memory ``MEMORY_BASE_MB``).

    Returns:
        ``fluid_cells`` (2 nx ny, plus the upper bound of the cells the band refinement
        adds, :func:`refinement_band_estimate`), ``fluid_cells_coarse`` (2 nx ny),
        ``refine_band_cells`` / ``refine_added_cells`` (coarse cells of the band bound and
        the cells added), ``solid_cells`` (estimate, all cilia), ``fluid_dofs`` (exact
        without refinement, an upper bound with it),
        ``solid_dofs``, ``dofs``, ``tracking_points``, ``memory_mb`` (peak resident memory
        of all ranks together, an upper fit: ``ranks * MEMORY_BASE_MB + MEMORY_FILL_MB * (1
        + MEMORY_RANK_FACTOR (ranks - 1)) * N log2 N + MEMORY_POINT_MB * points``), ``steps_min`` (end / dt_max, adaptive; end /
        dt, fixed), ``wall_s_min`` (steps_min x NEWTON_PER_STEP x the fitted serial cost
        of one Newton iteration: an order of magnitude on this kind of machine, for the
        long-run warning) and ``largest`` (the key that dominates the memory).
    """
    nx, ny = (int(v) for v in scene["mesh"]["n"])
    fluid_cells, fluid_dofs = _fluid_counts(nx, ny)
    coarse_cells = fluid_cells
    band = refinement_band_estimate(scene)
    fluid_cells += band["added_cells"]
    fluid_dofs += band["added_dofs"]
    solid_cells, big = 0, (0, None)
    a, b = _SOLID_CELLS
    for i, c in enumerate(scene["cilium"]):
        ca = int(c["cells_across"])
        k = int(math.ceil(float(c["length"]) / float(c["thickness"]) * (a * ca * ca + b * ca)))
        solid_cells += k
        big = max(big, (k, i))
    solid_dofs = int(math.ceil(_SOLID_DOFS_PER_CELL * solid_cells))
    n = fluid_dofs + solid_dofs
    trk = scene.get("tracking") or {}
    points = 0
    if trk.get("blob") is not None:
        points += int(trk.get("max_points", 0))
    if trk.get("particles") is not None:
        px, py = trk.get("particles_n", [0, 0])
        points += int(px) * int(py)
    fill = (MEMORY_FILL_MB * (1 + MEMORY_RANK_FACTOR * (ranks - 1))
            * n * math.log2(max(n, 2)))
    mem = ranks * MEMORY_BASE_MB + fill + MEMORY_POINT_MB * points
    if MEMORY_POINT_MB * points > fill:
        largest = "tracking.particles_n" if trk.get("particles") is not None else \
            "tracking.max_points"
    else:
        largest = "mesh.n" if fluid_dofs >= solid_dofs else f"cilium[{big[1]}].cells_across"
        if largest == "mesh.n" and band["added_cells"] > coarse_cells:
            largest = "mesh.refine_levels"
    tm = scene["time"]
    end = float(tm["end"])
    step = float(tm["dt_max"] if tm["adaptive"] else tm["dt"])
    steps = end / step
    wall = steps * NEWTON_PER_STEP * ITERATION_T0_S * (n / 1e5) ** ITERATION_ALPHA
    return {"fluid_cells": fluid_cells, "fluid_cells_coarse": coarse_cells,
            "refine_band_cells": band["band_cells"], "refine_added_cells": band["added_cells"],
            "solid_cells": solid_cells, "fluid_dofs": fluid_dofs,
            "solid_dofs": solid_dofs, "dofs": n, "tracking_points": points, "memory_mb": mem,
            "ranks": ranks, "steps_min": steps, "wall_s_min": wall, "largest": largest}


def available_memory_mb() -> float | None:
    """Memory available to a new run on this machine, MB: ``MemAvailable`` of
    ``/proc/meminfo``, or less under a cgroup (v2) limit; the free physical pages where there
    is no ``/proc``; None if unknown."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = float(line.split()[1]) / 1024.0
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2.0 ** 20
        except (OSError, ValueError, AttributeError):
            return None
    try:  # a container's own limit (cgroup v2)
        cg = Path("/sys/fs/cgroup")
        lim = (cg / "memory.max").read_text().strip()
        if lim != "max":
            used = float((cg / "memory.current").read_text().strip())
            avail = min(avail, (float(lim) - used) / 2.0 ** 20)
    except (OSError, ValueError):
        pass
    return avail


def _world_size() -> int:
    """Ranks of the run: the size of MPI.COMM_WORLD when mpi4py is in use, else 1."""
    mpi = sys.modules.get("mpi4py.MPI")
    try:
        return int(mpi.COMM_WORLD.size) if mpi is not None and mpi.Is_initialized() else 1
    except Exception:  # noqa: BLE001  (no MPI: a serial run)
        return 1


def _cross_size(scene: dict, probs: _Problems) -> None:
    """Refuse a scene whose estimated memory exceeds what this machine has available."""
    if probs.items or _get(scene, "scene", "allow_large"):
        return  # (the estimate needs valid values)
    avail = available_memory_mb()
    if avail is None:
        return
    est = size_estimate(scene, _world_size())
    if est["memory_mb"] <= avail:
        return
    band = (f" + at most {est['refine_added_cells']:.3g} of the band refinement"
            if est["refine_added_cells"] else "")
    probs.add(est["largest"], (
        f"the scene is too large for this machine: estimated {est['fluid_cells']:.3g} fluid "
        f"cells (2 nx ny{band}), {est['solid_cells']:.3g} solid cells, {est['dofs']:.3g} dofs and "
        f"{est['memory_mb'] / 1024:.3g} GB of memory on {est['ranks']} rank(s) (MUMPS factor "
        f"fill ~ N log2 N, fitted by benchmarks/memory_model.py), but {avail / 1024:.3g} GB "
        f"are available; reduce {est['largest']}, or set scene.allow_large = true "
        "('fsi-cutfem run --allow-large') to run it anyway"))


def _cross_finite(scene: dict, probs: _Problems) -> None:
    """Derived values overflow for extreme (but finite) inputs: report them by key."""
    def walk(v, key):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{key}.{k}" if key else k)
        elif isinstance(v, list):
            for i, x in enumerate(v):
                walk(x, f"{key}[{i}]")
        elif isinstance(v, float) and not math.isfinite(v):
            probs.add(key, f"derived value is not finite ({v}): the values it is derived from "
                      "are out of any usable range")
    walk(scene, "")


def _finite_ints(v):
    """A copy of a free-form table (force programs) with integers too large for a float
    replaced by +-inf, which the program's own check reports as not finite."""
    if isinstance(v, dict):
        return {k: _finite_ints(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite_ints(x) for x in v]
    if _is_int(v):
        try:
            float(v)
        except OverflowError:
            return math.inf if v > 0 else -math.inf
    return v


# ---------------------------------------------------------------------------------------------
# overrides and loading

def _key_text(parts: list[str]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if p.isdigit() else (f".{p}" if out else p)
    return out


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


# setting one key of a group removes the others (they would contradict it)
_EXCLUSIVE = {("time", "cycles"): [("time", "end")], ("time", "end"): [("time", "cycles")],
              ("actuation", "R4"): [("actuation", "omega"), ("actuation", "period")],
              ("actuation", "omega"): [("actuation", "R4"), ("actuation", "period")],
              ("actuation", "type"): [("actuation", "period")],
              # two_stroke: f2 = f1 dt1 / dt2, period, R5 and R6 are derived
              ("actuation", "f1"): [("actuation", "f2")],
              ("actuation", "dt1"): [("actuation", "period"), ("actuation", "R5"),
                                     ("actuation", "R6"), ("actuation", "f2")],
              ("actuation", "dt2"): [("actuation", "period"), ("actuation", "R5"),
                                     ("actuation", "R6"), ("actuation", "f2")]}


def apply_overrides(d: dict, overrides: Iterable[str], probs: _Problems | None = None) -> dict:
    """Apply ``"dotted.key=value"`` overrides (CLI ``--set``) to a copy of the parsed dict.

    Values are TOML values (a bare string if they do not parse); list entries are addressed by
    index (``cilium.0.modulus=1e5``). Setting ``time.cycles`` removes ``time.end`` and vice
    versa; setting ``actuation.R4`` removes ``omega`` (and vice versa) and a stale ``period``;
    setting a two-stroke's ``f1``, ``dt1`` or ``dt2`` removes the stale derived ``f2``,
    ``period``, ``R5`` and ``R6``.

    Raises:
        SceneError: for keys not in the schema (when ``probs`` is None).
    """
    own = probs is None
    probs = _Problems() if own else probs
    d = copy.deepcopy(dict(d))
    for ov in overrides:
        if "=" not in ov:
            probs.add(ov, f"--set override must look like 'dotted.key=value', got {ov!r}")
            continue
        path, text = ov.split("=", 1)
        parts = [p.strip() for p in path.strip().split(".")]
        key = _key_text(parts)
        err = _override_key_error(d, parts)
        if err:
            probs.add(key, f"--set {ov!r}: {err}")
            continue
        node = d
        for p in parts[:-1]:
            if isinstance(node, list):
                node = node[int(p)]
            else:
                node = node.setdefault(p, {})
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = _parse_value(text.strip())
        else:
            node[last] = _parse_value(text.strip())
            if len(parts) == 2:
                for tab, k in _EXCLUSIVE.get((parts[0], last), []):
                    if tab == parts[0]:
                        node.pop(k, None)
    if own and probs.items:
        raise SceneError(probs.items)
    return d


def _override_key_error(d: dict, parts: list[str]) -> str | None:
    if not parts or any(p == "" for p in parts):
        return "empty key"
    table = _TABLES.get(parts[0])
    if table is None:
        return f"unknown table {parts[0]!r}; allowed tables: {', '.join(_TABLES)}"
    rest = parts[1:]
    node = d.get(parts[0])
    if table.array:
        if not rest or not rest[0].isdigit():
            return (f"entries of [[{table.name}]] are addressed by index, e.g. "
                    f"{table.name}.0.{table.fields[0].name}=...")
        i = int(rest[0])
        n = len(node) if isinstance(node, list) else 0
        if i >= n:
            return f"index {i} out of range: the scene has {n} [[{table.name}]] entries"
        node, rest = node[i], rest[1:]
    if not rest:
        return "a whole table cannot be overridden; name a key inside it"
    if table.free_form:
        # any key of a force program; force_program reports unknown ones
        node = node if isinstance(node, dict) else {}
        return _walk_existing(node, rest)
    f = table.field(rest[0])
    if f is None:
        return (f"unknown key {rest[0]!r} in [{table.name}]; allowed keys: "
                f"{', '.join(x.name for x in table.fields)}")
    if len(rest) > 1:
        if not isinstance(node, dict):
            return f"{rest[0]!r} is not set, so it has no entries"
        return _walk_existing({rest[0]: node.get(rest[0])}, rest)
    return None


def _walk_existing(node, rest: list[str]) -> str | None:
    """Indices into lists (and keys below the first level) must exist."""
    for j, p in enumerate(rest[:-1]):
        nxt = rest[j + 1]
        node = node[int(p)] if isinstance(node, list) else node.get(p)
        if isinstance(node, list):
            if not nxt.isdigit() or int(nxt) >= len(node):
                return f"{nxt!r} is not an index of {p!r} (length {len(node)})"
        elif not isinstance(node, dict):
            return f"{p!r} is not a table or list"
    return None


def load_scene(source: str | Path | Mapping, overrides: Iterable[str] = ()) -> dict:
    """Read, override and validate a scene.

    Args:
        source: path to a TOML file (``.json`` is read as JSON, e.g. a run's ``scene.json``)
            or an already parsed dict.
        overrides: ``"dotted.key=value"`` strings (CLI ``--set``), see :func:`apply_overrides`.

    Returns:
        A new nested dict with every default filled in and derived values added.

    Raises:
        SceneError: missing file, TOML syntax error, or any validation problem (all listed).
    """
    name = None
    if isinstance(source, Mapping):
        d = dict(source)
    else:
        path = Path(source)
        name = path
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SceneError([("<file>", f"scene file {str(path)!r} not found")], str(path)) \
                from None
        except UnicodeDecodeError as exc:
            raise SceneError([("<file>", f"scene file {str(path)!r} is not UTF-8 text (byte "
                               f"0x{exc.object[exc.start]:02x} at offset {exc.start}): TOML "
                               "files are UTF-8; save it in that encoding")], str(path)) \
                from None
        except OSError as exc:
            raise SceneError([("<file>", f"cannot read scene file {str(path)!r}: {exc}")],
                             str(path)) from None
        try:
            d = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SceneError([("<file>", f"TOML syntax error in {path.name!r}: {exc}")],
                             str(path)) from None
        except json.JSONDecodeError as exc:
            raise SceneError([("<file>", f"JSON syntax error in {path.name!r}: {exc}")],
                             str(path)) from None
    probs = _Problems()
    overrides = list(overrides)
    if overrides and isinstance(d, Mapping):
        d = apply_overrides(d, overrides, probs)
    scene = _validate(d, name, probs)
    if probs.items:
        raise SceneError(probs.items, None if name is None else str(name))
    return scene


# ---------------------------------------------------------------------------------------------
# documentation

def _field_type_text(f: Field) -> str:
    if f.type == "choice":
        return " | ".join(f'"{c}"' for c in f.choices)
    if f.type in ("float_list", "int_list", "str_list"):
        base = {"float_list": "float", "int_list": "int", "str_list": "string"}[f.type]
        if f.length:
            return "[" + ", ".join([base] * f.length) + "]"
        return f"list of {base}"
    return {"str": "string"}.get(f.type, f.type)


def _schema_doc() -> str:
    lines = ["Scene file keys (SI units; numbers must be finite; booleans are not numbers;",
             "integers are accepted where floats are expected). Unknown keys are errors.", ""]
    for t in SCHEMA:
        head = f"[[{t.name}]]" if t.array else f"[{t.name}]"
        req = "required" if t.required else "optional"
        lines += textwrap.wrap(f"{head}  ({req}) {t.doc}", 96, subsequent_indent="    ")
        for f in t.fields:
            typ = _field_type_text(f)
            unit = f", {f.unit}" if f.unit and f.unit != "-" else ""
            rng = []
            if f.range is not None and f.range != "(-inf, inf)":
                if isinstance(f.range, tuple):
                    rng.append(_tuple_range_text(f))
                else:
                    rng.append(("each " if f.type.endswith("_list") else "")
                               + _interval_text(f.range))
            if f.note:
                rng.append(f.note)
            if f.type == "str_list":
                rng.append("subset of " + ", ".join(f'"{c}"' for c in f.choices))
            if f.unsupported:
                vals = ", ".join(json.dumps(v) for v in f.unsupported)
                rng.append(f"{vals}: recognised, not implemented")
            if f.default is _REQUIRED:
                dflt = "required"
            elif f.default is _OPTIONAL:
                dflt = "optional, no default"
            elif isinstance(f.default, Derived):
                dflt = f"default: {f.default.doc}"
            else:
                dflt = f"default: {json.dumps(f.default)}"
            rtxt = f"; {'; '.join(rng)}" if rng else ""
            lines += textwrap.wrap(f"{f.name} ({typ}{unit}){rtxt}; {dflt}", 96,
                                   initial_indent="  ", subsequent_indent="      ")
            lines += textwrap.wrap(f.doc, 96, initial_indent="      ",
                                   subsequent_indent="      ")
        lines.append("")
    lines.append("Cross-checks:")
    for name, desc in CROSS_CHECKS:
        lines += textwrap.wrap(f"- {name}: {desc}", 96, initial_indent="  ",
                               subsequent_indent="    ")
    return "\n".join(lines) + "\n"


#: human-readable reference of every key, generated from :data:`SCHEMA`
SCHEMA_DOC: str = _schema_doc()
