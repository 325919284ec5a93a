"""Global mixing measures (thesis section 2.5, eqs. 2.37-2.39; used in section 3.4).

Intensity of segregation, eq. (2.37) (the second moment of the concentration distribution)::

    I = int_{Omega_f} (c - c_bar)^2 dx / int_{Omega_f} c_bar (1 - c_bar) dx,
    c_bar = int_{Omega_f} c dx / int_{Omega_f} dx,

so I = 1 for a completely segregated mixture (c in {0, 1} everywhere, thesis fig. 2.6a) and
I = 0 for a homogeneous one (c = c_bar, fig. 2.6b). Here the integrals are sums over cells
with weights (cell areas, fluid fractions); from two particle species binned on a grid, c_i is
the fraction of the marked species in cell i and cell i is weighted by its number of particles
n_i (the particles carry the fluid volume, so n_i is the volume estimate; empty cells carry no
fluid information and drop out). With this weighting N I equals Pearson's chi-square statistic of
the 2 x k contingency table (species x occupied cells), so for randomly mixed species
E[I] = (k - 1) / N with standard deviation sqrt(2 (k - 1)) / N: I -> 0 as N -> infinity,
but a finite particle set never reaches 0.

Shannon mixing entropy, eq. (2.38), of the particles' cell occupation n_i (n_c cells)::

    S = -(1 / n_part) sum_i n_i log(n_i / n_part)    (natural log; 0 log 0 = 0),

i.e. the Shannon entropy of p_i = n_i / n_part with no further normalisation: S = 0 when all
particles sit in one cell (the "low" limit of fig. 2.7a) and S = S_max = log n_c for an equal
count in every cell (the "high" limit, fig. 2.7b; :func:`max_mixing_entropy` gives the exact
integer maximum). Uniformly random particles give S = log n_c - (n_c - 1) / (2 n_part) on
average (second-order expansion, the Miller-Madow bias) with standard deviation
sqrt(2 (n_c - 1)) / (2 n_part).

Entropy "increase rate", eq. (2.39), is a *normalised entropy increase*, not a time
derivative::

    kappa_S = (S - S_0) / (S_max - S_0),

S_0 the initial entropy: kappa_S = 0 at t = 0, 1 when the particles are uniformly spread, and
negative for demixing (structure formation, as the thesis finds for Re = 0, 0.1 in fig. 3.6).
(Section 3.4 refers to "kappa_S as defined in (2.38)"; the definition is eq. 2.39.) Section 3.4
uses 30 x 15 cells for the 2500 tracked particles of a block (fig. 3.5), hence the default
``bins=(30, 15)``.
"""

from __future__ import annotations

import math

import numpy as np

from fsi_cutfem.logging import get_logger

__all__ = ["bin_counts", "intensity_of_segregation", "mixing_entropy", "max_mixing_entropy",
           "entropy_rate", "random_mixing_statistics"]

log = get_logger(__name__)


def _box(box):
    if box is None:
        raise ValueError("box = None: pass the domain box ((x0, x1), (y0, y1)) so the cells do "
                         "not depend on where the particles are")
    b = np.asarray(box, dtype=float).reshape(-1)
    if b.size != 4 or not (b[0] < b[1] and b[2] < b[3]):
        raise ValueError(f"box {box!r}: need ((x0, x1), (y0, y1)) with x0 < x1, y0 < y1")
    return (float(b[0]), float(b[1])), (float(b[2]), float(b[3]))


def _bins(bins):
    if np.isscalar(bins):
        bins = (int(bins), int(bins))
    nx, ny = (int(b) for b in bins)
    if nx < 1 or ny < 1:
        raise ValueError(f"bins = {bins}; need positive cell counts (nx, ny)")
    return nx, ny


def bin_counts(points: np.ndarray, bins=(30, 15), box=None) -> np.ndarray:
    """Number of points per cell of a uniform nx x ny grid on ``box``: (nx, ny) int array.

    Points on the box boundary belong to the adjacent cell; points outside are not counted
    (logged as a warning).
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {x.shape}")
    (x0, x1), (y0, y1) = _box(box)
    nx, ny = _bins(bins)
    H, _, _ = np.histogram2d(x[:, 0], x[:, 1], bins=(nx, ny), range=((x0, x1), (y0, y1)))
    H = H.astype(np.int64)
    lost = x.shape[0] - int(H.sum())
    if lost:
        log.warning("bin_counts: %d of %d points lie outside the box and are not counted",
                    lost, x.shape[0])
    return H


def intensity_of_segregation(c: np.ndarray | None = None, *, weights: np.ndarray | None = None,
                             mask: np.ndarray | None = None, points: np.ndarray | None = None,
                             species: np.ndarray | None = None, marked: int = 1, bins=(30, 15),
                             box=None) -> float:
    """Intensity of segregation I, thesis eq. (2.37).

    Either from a concentration field ``c`` (values in [0, 1] per cell or node, with optional
    ``weights`` = cell areas / fluid volumes and ``mask`` = True on cells of Omega_f), or from
    particles ``points`` with labels ``species`` binned on ``bins`` cells of ``box``: then c_i is
    the fraction of particles with ``species == marked`` in cell i, and the cell weight is its
    particle count (see the module docstring).

    Returns:
        I in [0, 1]: 1 completely segregated, 0 homogeneous.
    """
    if (c is None) == (points is None):
        raise ValueError("pass exactly one of c (concentration field) or points (+ species)")
    if c is None:
        if species is None:
            raise ValueError("points given without species")
        sp = np.asarray(species).reshape(-1)
        pts = np.asarray(points, dtype=float)
        if sp.shape[0] != pts.shape[0]:
            raise ValueError(f"species has {sp.shape[0]} entries for {pts.shape[0]} points")
        n_all = bin_counts(pts, bins, box).astype(float)
        n_mark = bin_counts(pts[sp == marked], bins, box).astype(float)
        occ = n_all > 0
        cc = n_mark[occ] / n_all[occ]
        w = n_all[occ]
    else:
        cc = np.asarray(c, dtype=float)
        w = np.ones_like(cc) if weights is None else np.broadcast_to(
            np.asarray(weights, dtype=float), cc.shape)
        if mask is not None:
            m = np.broadcast_to(np.asarray(mask, dtype=bool), cc.shape)
            cc, w = cc[m], w[m]
        cc, w = cc.reshape(-1), w.reshape(-1)
        if np.any(~np.isfinite(cc)) or np.any(cc < -1e-12) or np.any(cc > 1 + 1e-12):
            raise ValueError("concentration c must be finite and in [0, 1] (eq. 2.37 assumes a "
                             "normalised concentration)")
        if np.any(w < 0) or not np.any(w > 0):
            raise ValueError("weights must be >= 0 with a positive sum")
    W = float(np.sum(w))
    cbar = float(np.sum(w * cc)) / W
    denom = cbar * (1.0 - cbar)
    if denom <= 0.0:
        raise ValueError(f"c_bar = {cbar}: only one species present, I is undefined (0/0)")
    return float(np.sum(w * (cc - cbar) ** 2) / (W * denom))


def mixing_entropy(points: np.ndarray, species: np.ndarray | None = None, bins=(30, 15),
                   box=None, *, which: int | None = None) -> float:
    """Shannon mixing entropy S, thesis eq. (2.38), of the particles' cell occupation.

    Args:
        points: (N, 2) particle positions.
        species: optional labels; with ``which`` only particles ``species == which`` enter
            (e.g. the tracked block of fig. 3.5 among other particles).
        bins: (nx, ny) cells (the thesis uses 30 x 15 in section 3.4).
        box: the domain ((x0, x1), (y0, y1)).
        which: label selected from ``species`` (required when ``species`` is given).

    Returns:
        S = -(1/n_part) sum_i n_i log(n_i / n_part), natural log; 0 <= S <= log n_c.
    """
    pts = np.asarray(points, dtype=float)
    if species is not None:
        if which is None:
            raise ValueError("species given: pass which=LABEL to select the tracked particles "
                             "(eq. 2.38 is the entropy of one particle set)")
        sp = np.asarray(species).reshape(-1)
        if sp.shape[0] != pts.shape[0]:
            raise ValueError(f"species has {sp.shape[0]} entries for {pts.shape[0]} points")
        pts = pts[sp == which]
    n = bin_counts(pts, bins, box).reshape(-1).astype(float)
    n_part = float(n.sum())
    if n_part == 0:
        raise ValueError("no particle in the box: S is undefined")
    p = n[n > 0] / n_part
    return float(-np.sum(p * np.log(p)))


def max_mixing_entropy(n_part: int, n_cells: int) -> float:
    """S_max of eq. (2.39): the largest eq. (2.38) value for n_part particles in n_cells cells.

    The particles spread as evenly as integers allow (counts floor/ceil of n_part / n_cells);
    equals log(n_cells) when n_cells divides n_part and log(n_part) when n_part <= n_cells.
    """
    n_part, n_cells = int(n_part), int(n_cells)
    if n_part < 1 or n_cells < 1:
        raise ValueError(f"n_part = {n_part}, n_cells = {n_cells}; both must be >= 1")
    q, r = divmod(n_part, n_cells)
    s = 0.0
    for cnt, mult in ((q + 1, r), (q, n_cells - r)):
        if cnt > 0 and mult > 0:
            p = cnt / n_part
            s -= mult * p * math.log(p)
    return s


def entropy_rate(t, S, *, S_max: float, S0: float | None = None) -> np.ndarray:
    """Entropy increase "rate" kappa_S = (S - S_0) / (S_max - S_0), thesis eq. (2.39).

    Args:
        t: sample times (used to find the initial sample: S_0 = S at the smallest t).
        S: mixing entropies eq. (2.38) at those times.
        S_max: maximal mixing entropy (e.g. ``log(n_c)`` or :func:`max_mixing_entropy`).
        S0: initial entropy; default S at the earliest time.

    Returns:
        kappa_S per sample (0 at t = 0, 1 at S = S_max, < 0 for demixing).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    S = np.asarray(S, dtype=float).reshape(-1)
    if t.shape != S.shape:
        raise ValueError(f"t has {t.size} samples, S {S.size}")
    if S.size == 0:
        raise ValueError("empty series")
    s0 = float(S[int(np.argmin(t))]) if S0 is None else float(S0)
    if not (S_max > s0):
        raise ValueError(f"S_max = {S_max} must exceed S_0 = {s0} (kappa_S is undefined)")
    return (S - s0) / (S_max - s0)


def random_mixing_statistics(n_part: int, n_cells: int) -> dict:
    """Expected I and S of randomly mixed particles (leading order in 1 / n_part).

    Returns ``{"I_mean", "I_std"}`` for two randomly labelled species over ``n_cells``
    occupied cells (chi-square with n_cells - 1 degrees of freedom divided by n_part), and
    ``{"S_mean", "S_std"}`` for particles uniformly distributed over ``n_cells`` equal cells
    (S = log n_c - chi^2 / (2 n_part)).
    """
    k, N = int(n_cells), int(n_part)
    return {"I_mean": (k - 1) / N, "I_std": math.sqrt(2 * (k - 1)) / N,
            "S_mean": math.log(k) - (k - 1) / (2 * N), "S_std": math.sqrt(2 * (k - 1)) / (2 * N)}
