"""Per-cell runtime quadrature rules (:class:`RuntimeRule`) and their validation.

A rule lists, for some owned cells of a mesh, quadrature points in the reference coordinates of
each (parent) cell and *reference-measure* weights: the generated kernel multiplies each weight
by ``|det J|`` of the cell exactly as FFCx does for a standard rule, so a rule that integrates
the constant 1 to the reference area of the part of the reference cell gives the physical area
after the kernel's scaling. Interface (``ds``-type) rules use ``ds`` weights divided by
``|det J|``.
"""

from __future__ import annotations

from dataclasses import dataclass

import basix
import numpy as np
import numpy.typing as npt

__all__ = ["RuntimeRule", "RuleError", "standard_rule", "capacity_for"]

#: points may lie outside the reference cell by at most this distance (reference coordinates).
#: Pull-back round-off grows like eps |x| / h: 1.06e-12 was observed for a cut rule on a graded
#: mesh with h = 0.0167 (default-scene channel, T/1.2 mesh), so 1e-12 was too tight; a point
#: 1e-10 outside changes polynomial basis values by ~1e-10, harmless, while real errors are O(1)
POINT_TOLERANCE = 1e-10


class RuleError(ValueError):
    """A runtime rule, point-data array or cell list is inconsistent."""


@dataclass(frozen=True)
class RuntimeRule:
    """Quadrature points and weights per cell, zero-padded to a common count ``N``.

    Args:
        cells: ``int32[nc]`` local indices of *owned* cells (no duplicates).
        points: ``float64[nc, N, tdim]`` reference coordinates in each parent cell.
        weights: ``float64[nc, N]`` reference-measure weights (the kernel multiplies by
            ``|det J|``). A cell with fewer than ``N`` points pads with weight 0 (its padded
            points may be anything inside the reference cell, e.g. repeated points).

    The arrays are converted to contiguous ``int32``/``float64`` copies; shapes and values are
    checked here (finite values, matching shapes, unique cells) and against the mesh by
    :meth:`validate` (owned cells, points inside the reference cell up to 1e-12).
    """

    cells: npt.NDArray[np.int32]
    points: npt.NDArray[np.float64]
    weights: npt.NDArray[np.float64]

    def __post_init__(self):
        cells = np.asarray(self.cells)
        points = np.asarray(self.points, dtype=np.float64)
        weights = np.asarray(self.weights, dtype=np.float64)
        if cells.ndim != 1:
            raise RuleError(f"RuntimeRule.cells must be 1-D, got shape {cells.shape}")
        if cells.size and not np.issubdtype(cells.dtype, np.integer):
            raise RuleError(f"RuntimeRule.cells must be integers, got dtype {cells.dtype}")
        nc = cells.shape[0]
        if points.ndim == 2 and nc == 0 and points.size == 0:
            points = points.reshape(0, 0, points.shape[1] if points.shape[1] else 0)
        if points.ndim != 3 or points.shape[0] != nc:
            raise RuleError(
                f"RuntimeRule.points must have shape (nc={nc}, N, tdim), got {points.shape}")
        if weights.shape != points.shape[:2]:
            raise RuleError(
                f"RuntimeRule.weights must have shape {points.shape[:2]} (nc, N) to match "
                f"points {points.shape}, got {weights.shape}")
        if not np.all(np.isfinite(points)):
            bad = np.unique(np.nonzero(~np.isfinite(points))[0])
            raise RuleError(f"RuntimeRule.points has non-finite values in rows {bad[:10]}")
        if not np.all(np.isfinite(weights)):
            bad = np.unique(np.nonzero(~np.isfinite(weights))[0])
            raise RuleError(f"RuntimeRule.weights has NaN/inf in rows {bad[:10]}")
        cells = cells.astype(np.int32)
        if np.unique(cells).size != nc:
            raise RuleError("RuntimeRule.cells has duplicate cells; merge their points into one row")
        object.__setattr__(self, "cells", np.ascontiguousarray(cells))
        object.__setattr__(self, "points", np.ascontiguousarray(points))
        object.__setattr__(self, "weights", np.ascontiguousarray(weights))

    @classmethod
    def empty(cls, tdim: int, num_points: int = 0) -> "RuntimeRule":
        """A rule with no cells (for ranks without cut cells)."""
        return cls(np.zeros(0, np.int32), np.zeros((0, num_points, tdim)),
                   np.zeros((0, num_points)))

    @property
    def num_cells(self) -> int:
        return int(self.cells.shape[0])

    @property
    def num_points(self) -> int:
        """``N``, the padded number of points per cell on this rank."""
        return int(self.points.shape[1])

    def validate(self, cell_type: basix.CellType, tdim: int, num_owned_cells: int) -> None:
        """Check the rule against a mesh; raise :class:`RuleError` with the offending rows."""
        if self.num_cells and self.points.shape[2] != tdim:
            raise RuleError(f"RuntimeRule.points last axis must be tdim={tdim}, "
                            f"got {self.points.shape[2]}")
        if self.num_cells:
            lo, hi = int(self.cells.min()), int(self.cells.max())
            if lo < 0 or hi >= num_owned_cells:
                bad = self.cells[(self.cells < 0) | (self.cells >= num_owned_cells)]
                raise RuleError(
                    f"RuntimeRule.cells must be owned local cells in [0, {num_owned_cells}); "
                    f"got {bad[:10]} (ghost or out of range)")
            d = distance_outside(cell_type, self.points.reshape(-1, tdim))
            if d.max(initial=0.0) > POINT_TOLERANCE:
                rows = np.unique(np.nonzero(d.reshape(self.points.shape[:2]) > POINT_TOLERANCE)[0])
                raise RuleError(
                    f"RuntimeRule.points lie outside the reference cell by up to {d.max():.3e} "
                    f"(> {POINT_TOLERANCE}) in rule rows {rows[:10]} (cells {self.cells[rows[:10]]})")


def distance_outside(cell_type: basix.CellType, X: np.ndarray) -> np.ndarray:
    """Max violation of the reference cell's inequalities at points ``X`` (0 inside)."""
    if cell_type in (basix.CellType.interval, basix.CellType.triangle,
                     basix.CellType.tetrahedron):
        viol = np.maximum(-X, 0.0).max(axis=1)
        return np.maximum(viol, X.sum(axis=1) - 1.0).clip(min=0.0)
    if cell_type in (basix.CellType.quadrilateral, basix.CellType.hexahedron):
        return np.maximum(np.maximum(-X, X - 1.0).max(axis=1), 0.0)
    raise RuleError(f"unsupported cell type {cell_type} for runtime rules")


def capacity_for(n: int) -> int:
    """Compiled point capacity for ``n`` points: at least 4, rounded up to a multiple of 8
    (n <= 64) or 32 (n > 64), so small growth between Newton iterations does not recompile."""
    n = max(int(n), 4)
    step = 8 if n <= 64 else 32
    return int(-(-n // step) * step)


def standard_rule(cell_type: basix.CellType, cells: npt.ArrayLike, degree: int) -> RuntimeRule:
    """The basix default rule of ``degree`` on every cell of ``cells`` (testing/reference)."""
    pts, wts = basix.make_quadrature(cell_type, degree)
    cells = np.asarray(cells, dtype=np.int32)
    nc = cells.shape[0]
    return RuntimeRule(cells, np.broadcast_to(pts, (nc, *pts.shape)).copy(),
                       np.broadcast_to(wts, (nc, wts.shape[0])).copy())
