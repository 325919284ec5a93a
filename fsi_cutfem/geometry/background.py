"""The fixed background (Eulerian) fluid mesh: an affine triangulated rectangle.

Facets on the box sides carry tags ``LEFT``, ``RIGHT``, ``BOTTOM``, ``TOP``. An optional
grading concentrates cells around given coordinates (e.g. where a cilium moves) while the
mesh stays a conforming affine triangulation with the same topology as the uniform one.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from mpi4py import MPI

import dolfinx.mesh

__all__ = ["LEFT", "RIGHT", "BOTTOM", "TOP", "box_mesh", "graded_map", "band_map"]

LEFT, RIGHT, BOTTOM, TOP = 1, 2, 3, 4


def graded_map(a: float, b: float, focus: float, ratio: float) -> Callable[[np.ndarray], np.ndarray]:
    """Monotone map of [a, b] onto itself whose cell size near ``focus`` is ``1/ratio`` of the rest.

    Built from a piecewise-smooth density 1 + (ratio - 1) exp(-((s - focus)/w)^2) with w = (b-a)/8,
    integrated numerically; ``ratio = 1`` is the identity.
    """
    if ratio < 1:
        raise ValueError(f"grading ratio must be >= 1, got {ratio}")
    if not a <= focus <= b:
        raise ValueError(f"grading focus {focus} must lie in [{a}, {b}]")
    s = np.linspace(a, b, 4001)
    w = (b - a) / 8
    dens = 1.0 + (ratio - 1.0) * np.exp(-(((s - focus) / w) ** 2))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(s))])
    cum = a + (b - a) * cum / cum[-1]  # uniform parameter -> cumulative density

    def f(t: np.ndarray) -> np.ndarray:
        return np.interp(t, cum, s)

    return f


def band_map(a: float, b: float, lo: float, hi: float, ratio: float,
             transition: float | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """Monotone map of [a, b] onto itself with cells ``ratio`` times smaller inside [lo, hi].

    The density is ``ratio`` on the band and 1 outside, with linear ramps of width
    ``transition`` (default (b - a)/10) outside the band so neighbouring cells differ by a few
    per cent only; ``ratio = 1`` is the identity.

    The band edges are exact: a parameter within ``1e-9 (b - a)`` of the one that maps to
    ``lo`` (``hi``) maps to ``lo`` (``hi``) itself, not to a tabulated neighbour of it, so a
    uniform grid whose vertex falls on a band edge (the band holds a whole number of cells)
    puts that vertex exactly on it. (Before, such vertices landed ~1e-14 off the requested
    line, where a solid placed against the band edge touches it.) Other parameters map as
    before; a band edge that falls inside a cell (e.g. y = 0.6 on the default scene's
    58-cell axis: 45.39 cells in the band) stays inside it.
    """
    if ratio < 1:
        raise ValueError(f"band ratio must be >= 1, got {ratio}")
    if not a <= lo < hi <= b:
        raise ValueError(f"band [{lo}, {hi}] must be a non-empty sub-interval of [{a}, {b}]")
    w = (b - a) / 10 if transition is None else float(transition)
    s = np.linspace(a, b, 8001)
    dist = np.maximum(lo - s, 0.0) + np.maximum(s - hi, 0.0)
    dens = 1.0 + (ratio - 1.0) * np.clip(1.0 - dist / max(w, 1e-300), 0.0, 1.0)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(s))])
    cum = a + (b - a) * cum / cum[-1]
    edges = np.array([lo, hi], float)
    t_edges = np.interp(edges, s, cum)  # the parameters that map to lo and hi
    snap = 1e-9 * (b - a)

    def f(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        x = np.interp(t, cum, s)
        for te, e in zip(t_edges, edges):
            x = np.where(np.abs(t - te) <= snap, e, x)
        return x

    return f


def _band_density_integral(a: float, b: float, lo: float, hi: float, ratio: float,
                           transition: float | None = None) -> float:
    """int_a^b of :func:`band_map`'s density (1 outside, ``ratio`` on the band, linear
    ramps of width ``transition``), by the same tabulation."""
    w = (b - a) / 10 if transition is None else float(transition)
    s = np.linspace(a, b, 8001)
    dist = np.maximum(lo - s, 0.0) + np.maximum(s - hi, 0.0)
    dens = 1.0 + (ratio - 1.0) * np.clip(1.0 - dist / max(w, 1e-300), 0.0, 1.0)
    return float(np.sum(0.5 * (dens[1:] + dens[:-1]) * np.diff(s)))


def sized_box_mesh(
    p0: tuple[float, float],
    p1: tuple[float, float],
    h: float,
    band_x: tuple[float, float, float] | None = None,
    band_y: tuple[float, float, float] | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    diagonal: str = "right",
) -> tuple[dolfinx.mesh.Mesh, dolfinx.mesh.MeshTags]:
    """:func:`box_mesh` from target cell sizes instead of cell counts.

    Args:
        p0, p1: lower-left and upper-right corners [m].
        h: largest cell leg (square side before the split into two triangles) outside the
            bands [m]; the mesh takes the fewest squares per axis whose side is at most ``h``.
        band_x, band_y: optional ``(lo, hi, h_band)``: the squares' side is at most
            ``h_band`` (< ``h``) for ``lo <= x <= hi`` (resp. y), graded to ``h`` over
            ramps of a tenth of the box side outside the band (:func:`band_map`).
        comm, diagonal: as :func:`box_mesh`.

    The sizes are upper bounds; the cells in a band are between ``(1 - 1/n_band) h_band``
    and ``h_band`` (n_band: the cells across it). Returns the mesh and its side tags
    (LEFT, RIGHT, BOTTOM, TOP).
    """
    if not h > 0:
        raise ValueError(f"cell size h must be > 0, got {h}")
    (x0, y0), (x1, y1) = p0, p1
    n, grading = [], {}
    for key, a, b, band in (("x", x0, x1, band_x), ("y", y0, y1, band_y)):
        if band is None:
            n.append(max(1, int(np.ceil((b - a) / h - 1e-9))))
            continue
        if len(band) != 3:
            raise ValueError(f"band_{key} must be (lo, hi, h_band), got {band}")
        lo, hi, hb = (float(v) for v in band)
        if not 0 < hb <= h:
            raise ValueError(f"band_{key}: h_band must be in (0, h = {h}], got {hb}")
        if not a <= lo < hi <= b:
            raise ValueError(f"band_{key} [{lo}, {hi}] must be a non-empty sub-interval of "
                             f"[{a}, {b}]")
        ratio = h / hb
        # a uniform parameter step (b - a) / n maps to C / (n D) with C the density
        # integral and D = ratio on the band, 1 far from it
        C = _band_density_integral(a, b, lo, hi, ratio)
        n.append(max(1, int(np.ceil(C / hb / ratio - 1e-9))))
        grading[key] = ("band", lo, hi, ratio)
    return box_mesh(p0, p1, tuple(n), comm=comm, grading=grading or None, diagonal=diagonal)


def box_mesh(
    p0: tuple[float, float],
    p1: tuple[float, float],
    n: tuple[int, int],
    comm: MPI.Comm = MPI.COMM_WORLD,
    grading: dict | None = None,
    diagonal: str = "right",
) -> tuple[dolfinx.mesh.Mesh, dolfinx.mesh.MeshTags]:
    """Triangulated rectangle [p0, p1] with n = (nx, ny) squares split into two triangles.

    Args:
        p0: lower-left corner.
        p1: upper-right corner.
        n: number of squares in x and y.
        comm: communicator.
        grading: optional ``{"x": (focus, ratio), "y": (focus, ratio)}`` (see :func:`graded_map`)
            or, per axis, ``("band", lo, hi, ratio)`` (see :func:`band_map`).
        diagonal: ``"right"``, ``"left"``, ``"crossed"``... as in dolfinx.

    Returns:
        The mesh and its boundary facet tags.
    """
    nx, ny = (int(v) for v in n)
    if nx < 1 or ny < 1:
        raise ValueError(f"n must be two positive integers, got {n}")
    (x0, y0), (x1, y1) = p0, p1
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"box corners must satisfy p1 > p0 componentwise, got {p0}, {p1}")
    diag = getattr(dolfinx.mesh.DiagonalType, diagonal)
    msh = dolfinx.mesh.create_rectangle(comm, [np.array(p0, float), np.array(p1, float)], [nx, ny],
                                        dolfinx.mesh.CellType.triangle, diagonal=diag)
    if grading:
        unknown = set(grading) - {"x", "y"}
        if unknown:
            raise ValueError(f"grading keys must be 'x' and/or 'y', got {sorted(unknown)}")
        x = msh.geometry.x
        for ax, (lo, hi) in ((0, (x0, x1)), (1, (y0, y1))):
            key = "xy"[ax]
            if key in grading:
                g = grading[key]
                if isinstance(g[0], str):
                    if g[0] != "band" or len(g) != 4:
                        raise ValueError(f"grading[{key!r}] must be (focus, ratio) or "
                                         f"('band', lo, hi, ratio), got {g}")
                    x[:, ax] = band_map(lo, hi, g[1], g[2], g[3])(x[:, ax])
                else:
                    focus, ratio = g
                    x[:, ax] = graded_map(lo, hi, focus, ratio)(x[:, ax])
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    tol = 1e-10 * max(x1 - x0, y1 - y0)
    marks = []
    for tag, f in ((LEFT, lambda x: np.isclose(x[0], x0, atol=tol)),
                   (RIGHT, lambda x: np.isclose(x[0], x1, atol=tol)),
                   (BOTTOM, lambda x: np.isclose(x[1], y0, atol=tol)),
                   (TOP, lambda x: np.isclose(x[1], y1, atol=tol))):
        facets = dolfinx.mesh.locate_entities_boundary(msh, fdim, f)
        marks.append((facets, np.full(facets.size, tag, np.int32)))
    facets = np.concatenate([m[0] for m in marks])
    values = np.concatenate([m[1] for m in marks])
    # corner facets belong to exactly one side: keep the first tag seen
    facets, first = np.unique(facets, return_index=True)
    ft = dolfinx.mesh.meshtags(msh, fdim, facets.astype(np.int32), values[first])
    return msh, ft
