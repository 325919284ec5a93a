"""PNG figures of a run: tip path, flow rate, a P1 field with the solids, parameter sweeps.

Figures are drawn on matplotlib's Agg canvas directly (``matplotlib.figure.Figure`` +
``FigureCanvasAgg``), without pyplot: no global backend switch, no window, nothing left open,
safe in batch jobs and under MPI (call from one rank). Every function saves a PNG, creating
the parent folder, and returns its path.

Every axis label carries its SI unit in brackets, ``"t [s]"``, ``"Q [m$^2$/s]"``, and ``[-]``
for a dimensionless quantity; labels given by the caller (:func:`plot_sweep`) must follow it
(:func:`unit_label`, :func:`scene_key_label` build them).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from matplotlib.ticker import MaxNLocator
from matplotlib.tri import Triangulation
from mpl_toolkits.axes_grid1 import make_axes_locatable

from fsi_cutfem.metrics.cycles import cycle_boundaries

__all__ = ["plot_tip_path", "plot_tip_paths", "plot_flow_rate", "plot_field", "plot_sweep",
           "plot_stretch", "unit_label", "scene_key_label", "has_unit"]

RED, BLUE, GREY = "#ff0000", "#0000ff", "#808080"


_UNIT = re.compile(r"\[[^\[\]]+\]")


def has_unit(label: str) -> bool:
    """Whether an axis label names its unit in brackets (``"t [s]"``, ``"l / l0 [-]"``)."""
    return bool(_UNIT.search(str(label)))


def unit_label(name: str, unit: str) -> str:
    """``"name [unit]"``; an empty unit is dimensionless: ``"name [-]"``."""
    return f"{name} [{unit or '-'}]"


#: units of the force-program keys, which the schema's free-form ``[actuation]`` table passes
#: to :func:`fsi_cutfem.actuation.force_program` (units as documented there)
_ACTUATION_UNITS = {"f": "N m^-3", "f0": "N m^-3", "f1": "N m^-3", "f2": "N m^-3",
                    "omega": "Hz", "phase": "rad", "t0": "s", "dt1": "s", "dt2": "s",
                    "direction": "-", "epsilon": "F m^-1", "voltage": "V", "thickness": "m",
                    "floor_y": "m", "dielectric": "m", "h_min": "m"}


def scene_key_label(key: str) -> str:
    """Axis label of a scene key (``"actuation.R4"``, ``"cilium.0.modulus"``) with the unit
    the scene schema gives it (the force-program keys: the units of
    :mod:`fsi_cutfem.actuation`). Raises ValueError for a key without a known unit."""
    from fsi_cutfem.scenes.schema import SCHEMA
    parts = [q for q in re.split(r"[.\[\]]", key) if q and not q.isdigit()]
    if len(parts) >= 2:
        table = next((t for t in SCHEMA if t.name == parts[0]), None)
        f = table.field(parts[-1]) if table is not None else None
        if f is not None:
            return unit_label(key, f.unit)
        if parts[0] == "actuation" and parts[-1] in _ACTUATION_UNITS:
            return unit_label(key, _ACTUATION_UNITS[parts[-1]])
    raise ValueError(f"{key!r} is not a scene key with a known unit (for the axis label)")


def _need_units(*labels) -> None:
    bad = [str(x) for x in labels if not has_unit(x)]
    if bad:
        raise ValueError(f"axis labels need a unit in brackets ('q [m^2]', 'R4 [-]'), got {bad}")


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png", dpi=fig.dpi)
    return path


def _draw_tip_path(ax, tip_xy, fx, base=None, title=None, legend=True) -> None:
    P = np.asarray(tip_xy, dtype=float)
    f = np.asarray(fx, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2 or f.shape != (P.shape[0],):
        raise ValueError(f"need tip_xy (m, 2) and fx (m,), got {P.shape} and {f.shape}")
    s = np.sign(f[:-1] + f[1:])
    if P.shape[0] >= 2:
        colors = np.where(s > 0, RED, np.where(s < 0, BLUE, GREY))
        ax.add_collection(LineCollection(np.stack([P[:-1], P[1:]], axis=1), colors=colors,
                                         linewidths=2.0))
    ax.plot(P[:1, 0], P[:1, 1], "o", color="k", ms=4, mfc="none")  # start of the record
    pts = P
    if base is not None:
        b = np.asarray(base, dtype=float).reshape(2)
        ax.plot([b[0]], [b[1]], "s", color="k", ms=7)
        pts = np.vstack([P, b])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 1e-12)
    # a cilium that hardly bends: widen the view to half its height (equal axes) so that
    # the panel and its x labels stay readable
    grow = max(0.0, 0.5 * float(hi[1] - lo[1]) - float(hi[0] - lo[0])) / 2
    ax.set_xlim(lo[0] - pad - grow, hi[0] + pad + grow)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    handles = []  # legend entries only for the colours drawn
    if np.any(s > 0):
        handles.append(Line2D([], [], color=RED, lw=2, label="$f_x > 0$"))
    if np.any(s < 0):
        handles.append(Line2D([], [], color=BLUE, lw=2, label="$f_x < 0$"))
    if base is not None:
        handles.append(Line2D([], [], color="k", marker="s", ls="none", label="base"))
    if handles and legend:
        ax.legend(handles=handles, loc="best", fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)


def plot_tip_path(tip_xy, fx, path, base=None, title=None) -> Path:
    """Tip path, red where the horizontal forcing component ``fx > 0`` and blue where
    ``fx < 0`` (thesis figure 5.5: red while the rotating force points to the right).

    Args:
        tip_xy: tip positions ``(m, 2)`` in time order.
        fx: horizontal force component at the same samples ``(m,)``; segment i is coloured
            by the sign of ``fx[i] + fx[i+1]`` (grey where it is 0).
        path: PNG file.
        base: optional anchor point ``(x, y)`` of the cilium, drawn as a black square.
        title: optional title.
    """
    fig = Figure(figsize=(5.0, 5.0), dpi=100)
    _draw_tip_path(fig.add_subplot(), tip_xy, fx, base, title)
    fig.tight_layout()
    return _save(fig, path)


def plot_tip_paths(paths: list[dict], path, columns: int = 4) -> Path:
    """Several tip paths side by side (thesis figure 5.4: one panel per R4), each as
    :func:`plot_tip_path`; ``paths`` holds dicts with ``tip_xy``, ``fx`` and optional
    ``base`` and ``title``."""
    if not paths:
        raise ValueError("plot_tip_paths needs at least one path")
    cols = min(columns, len(paths))
    rows = -(-len(paths) // cols)
    fig = Figure(figsize=(3.2 * cols, 3.2 * rows), dpi=100)
    for k, e in enumerate(paths):
        _draw_tip_path(fig.add_subplot(rows, cols, k + 1), e["tip_xy"], e["fx"], e.get("base"),
                       e.get("title"), legend=k == 0)
    fig.tight_layout()
    return _save(fig, path)


def plot_flow_rate(t, Q_by_name: dict, path, period=None, t0: float = 0.0) -> Path:
    """Flow rate ``Q(t)`` curves, one per entry of ``Q_by_name``.

    A value is either an array on the common times ``t`` or a pair ``(t_i, Q_i)`` with its
    own times. With ``period`` the complete-cycle boundaries ``t0 + kT`` are drawn as
    vertical dotted lines (the cycles over which ``q = int Q dt`` is taken, section 5.1.2).
    """
    t = np.asarray(t, dtype=float)
    fig = Figure(figsize=(7.0, 3.8), dpi=100)
    ax = fig.add_subplot()
    tmax = t[-1] if t.size else None
    for name, val in Q_by_name.items():
        if isinstance(val, tuple) and len(val) == 2:
            ti, qi = (np.asarray(v, dtype=float) for v in val)
        else:
            ti, qi = t, np.asarray(val, dtype=float)
        if ti.shape != qi.shape:
            raise ValueError(f"{name}: times {ti.shape} and values {qi.shape} differ")
        ax.plot(ti, qi, lw=1.2, label=str(name))
        if ti.size:
            tmax = ti[-1] if tmax is None else max(tmax, ti[-1])
    ax.axhline(0.0, color="k", lw=0.5)
    if period is not None and tmax is not None:
        for tb in cycle_boundaries(tmax, period, t0):
            ax.axvline(tb, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Q [m$^2$/s]")  # flow rate per unit depth of the 2D channel
    if Q_by_name:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_field(points, triangles, values, path, solid_polygons=(), label="|u| [m/s]") -> Path:
    """A P1 field on a triangulation, with the solid regions filled grey on top.

    Args:
        points: vertex coordinates ``(n, 2)`` (a third column is ignored).
        triangles: vertex indices ``(c, 3)``.
        values: one value per vertex (P1, Gouraud shading) or per triangle (flat).
        solid_polygons: iterable of ``(m, 2)`` polygons (e.g. the cilia outlines) drawn
            filled grey above the field.
        label: colour-bar label, with its unit (``"|u| [m/s]"``).
    """
    _need_units(label)
    X = np.asarray(points, dtype=float)[:, :2]
    tri = Triangulation(X[:, 0], X[:, 1], np.asarray(triangles, dtype=np.int64))
    v = np.asarray(values, dtype=float).ravel()
    fig = Figure(figsize=(7.0, 5.0), dpi=100)
    ax = fig.add_subplot()
    if v.size == X.shape[0]:
        im = ax.tripcolor(tri, v, shading="gouraud", cmap="viridis")
    elif v.size == tri.triangles.shape[0]:
        im = ax.tripcolor(tri, facecolors=v, shading="flat", cmap="viridis")
    else:
        raise ValueError(f"values: {v.size} entries for {X.shape[0]} vertices and "
                         f"{tri.triangles.shape[0]} triangles")
    for poly in solid_polygons:
        ax.add_patch(Polygon(np.asarray(poly, dtype=float)[:, :2], closed=True,
                             facecolor="0.6", edgecolor="0.3", lw=0.5, zorder=3))
    ax.set_xlim(X[:, 0].min(), X[:, 0].max())
    ax.set_ylim(X[:, 1].min(), X[:, 1].max())
    ax.set_aspect("equal")
    cax = make_axes_locatable(ax).append_axes("right", size="3%", pad=0.1)
    fig.colorbar(im, cax=cax, label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    return _save(fig, path)


def plot_sweep(values, metrics: dict, path, xlabel: str, logx: bool = True) -> Path:
    """Metrics of a parameter sweep (e.g. flow per cycle and flow rate versus
    ``R4 = omega t3``, figures 5.7 and 5.8): one subplot per metric, sharing the x axis.

    ``metrics`` maps a name to one value per entry of ``values``; None marks a missing
    value (a run without a complete cycle) and is left out. A name may instead map to a dict
    ``{label: values}``: several series in one subplot, with a legend (a label starting with
    ``">"`` is drawn as markers only, ``^``: lower bounds such as "not periodic within the
    cycles run").

    The metric names and ``xlabel`` are the axis labels and need their unit in brackets
    (``"q [m$^2$]"``, ``"periodic after cycle [-]"``; :func:`scene_key_label` for a scene
    key); a label without one raises ValueError.
    """
    x = np.asarray(values, dtype=float)
    names = list(metrics)
    if not names:
        raise ValueError("plot_sweep needs at least one metric")
    _need_units(xlabel, *names)
    fig = Figure(figsize=(6.0, 2.4 * len(names) + 0.6), dpi=100)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        series = metrics[name] if isinstance(metrics[name], dict) else {None: metrics[name]}
        for label, vals in series.items():
            y = np.array([np.nan if v is None else float(v) for v in vals])
            if y.shape != x.shape:
                raise ValueError(f"metric {name!r}: {y.size} values for {x.size} sweep points")
            if label is not None and str(label).startswith(">"):
                ax.plot(x, y, "^", ms=6, mfc="none", label=str(label))
            else:
                ax.plot(x, y, "o-", ms=4, lw=1.2, label=label)
        if len(series) > 1:
            ax.legend(loc="best", fontsize=7)
        ax.set_ylabel(str(name))
        ax.grid(True, which="both", lw=0.3)
        if logx:
            ax.set_xscale("log")
    axes[-1].set_xlabel(xlabel)
    fig.tight_layout()
    return _save(fig, path)


def plot_stretch(curves: dict, path, line=None, outline=None, box=None, period=None) -> Path:
    """Stretch l/l0 of material lines versus time (thesis figures 5.11-5.13).

    Args:
        curves: {label: (t, stretch)}, one curve per run or line.
        path: PNG file.
        line: optional (n, 2) points of a closed line, drawn in a second panel with the
            solid ``outline`` (segments (k, 3, 2): start, mid-side, end node) inside
            ``box`` = ((x0, x1), (y0, y1)).
        period: optional actuation period; cycle boundaries are dotted.
    """
    fig = Figure(figsize=(10.0 if line is not None else 6.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 2 if line is not None else 1, 1)
    tmax, lo, hi = 0.0, np.inf, 0.0
    for name, (t, lam) in curves.items():
        t, lam = np.asarray(t, float), np.asarray(lam, float)
        ax.plot(t, lam, lw=1.3, label=str(name))
        tmax = max(tmax, float(t[-1]) if t.size else 0.0)
        if lam.size:
            lo, hi = min(lo, float(np.min(lam))), max(hi, float(np.max(lam)))
    if period:
        for tb in cycle_boundaries(tmax, period, 0.0):
            ax.axvline(tb, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("l / l0 [-]")
    if lo > 0 and hi / lo > 3:  # exponential growth reads best on a log axis
        ax.set_yscale("log")
    if curves:
        ax.legend(loc="best", fontsize=8)
    if line is not None:
        ax2 = fig.add_subplot(1, 2, 2)
        P = np.asarray(line, float)
        ax2.plot(np.r_[P[:, 0], P[:1, 0]], np.r_[P[:, 1], P[:1, 1]], "-", color=BLUE, lw=0.8)
        if outline is not None and len(outline):
            seg = np.asarray(outline, float)
            ax2.add_collection(LineCollection(np.concatenate([seg[:, :2], seg[:, 1:]]),
                                              colors="k", linewidths=1.0))
        if box is not None:
            (x0, x1), (y0, y1) = box
            ax2.set_xlim(x0, x1)
            ax2.set_ylim(y0, y1)
        ax2.set_aspect("equal")
        ax2.set_xlabel("x [m]")
        ax2.set_ylabel("y [m]")
        ax2.set_title("material line at the end")
    fig.tight_layout()
    return _save(fig, path)
