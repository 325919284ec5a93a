"""Cut classification under near-degenerate placements: circles and cilia touching mesh lines.

Every placement puts a solid against the background mesh in a near-degenerate way and offsets it
by 10^-k h (k = 0 ... 16, or exactly), h the local cell size, in a random direction:

* ``circle_tangent``: a circle tangent to a mesh line (at a random point or at a vertex);
* ``circle_vertex``: a circle through a mesh vertex;
* ``circle_diagonal``: a circle tangent to a cell's diagonal;
* ``circle_wall``: a circle tangent to a box wall or through a wall vertex (part of it outside
  the box, which the cut and the exact area must both leave out);
* ``cilium_straight``: a straight rounded cilium (P2 gmsh boundary, base on the floor) with a
  base corner at a mesh vertex and its tip tangent to a mesh line;
* ``cilium_bent``: the cilium bent (curvature up to 3/L, base kept on the floor), its leftmost
  or rightmost point on a vertical mesh line and its top on a horizontal one;
* ``cilium_vertex``: the bent cilium passing through a mesh vertex;
* ``curled``: the curled cilium (``curled_cilium``: tangent to the floor by construction),
  stretched so its top touches a mesh line, its base corner at a vertex.

on a uniform mesh and on a band-graded ``box_mesh`` whose band edges are mesh lines. For each, the
fluid area of the cut (``fsi_cutfem.cut.checks.fluid_integral``: standard rule on fluid cells,
cut rules on cut cells) is compared with the exact one (pi R^2 and circular segments for circles,
Green's theorem on the curves for cilia). Every cut also runs the cutter's own consistency
checks (fluid area, interface length and normal integral); a failure there counts as a failed
placement.

The cost of those checks relative to the cut is measured on the default scene's mesh (76 x 58,
band_y = [0, 0.6, 3]) with the default cilium, straight and bent.

Usage:
    .venv/bin/python benchmarks/cut_degenerate.py [--n 100000] [--quick] [--seed 0] [--json PATH]
    # the same in two processes (two seeds), then merged, with the cost measurement:
    .venv/bin/python benchmarks/cut_degenerate.py --n 50000 --seed 1 --no-cost --json A.json &
    .venv/bin/python benchmarks/cut_degenerate.py --n 50000 --seed 2 --no-cost --json B.json
    .venv/bin/python benchmarks/cut_degenerate.py --merge A.json B.json

``--quick`` runs 1000 placements (what tests/test_cut_degenerate.py runs in the fast suite).
JSON keys (default results/cut_degenerate.json): ``placements``, ``seed``, ``families``
({family: {"count", "worst_rel_area_error", "failures"}} per mesh), ``worst_rel_area_error``,
``failures`` (count), ``failure_messages`` (the first 20), ``offsets`` (count per k),
``check_cost`` ({"cut_s", "checks_s", "ratio"} median over repeats, the same of the fastest
repeats ``cut_min_s``, ``checks_min_s``, ``ratio_of_min``, and the machine's load average, per
state), ``wall_s``,
``partial`` (True while a study is still running or was stopped: the statistics so far, written
every minute).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import fsi_cutfem  # noqa: F401  (orders MPI before dolfinx)
import numpy as np
from mpi4py import MPI

from fsi_cutfem.cut import Cutter, DegenerateCutError, SolidBoundary
from fsi_cutfem.cut.checks import fluid_integral, solid_moments
from fsi_cutfem.geometry import box_mesh, curled_cilium, rounded_cilium

ROOT = Path(__file__).resolve().parents[1]

#: background meshes of the study: uniform h = 0.05, and graded with bands whose edges fall on
#: vertices (x: 4 + 12 + 4 cells, y: 15 cells in [0, 0.5]), h = 0.0167 ... 0.05
MESHES = {
    "uniform": dict(n=(20, 20), grading=None),
    "band": dict(n=(20, 21), grading={"x": ("band", 0.3, 0.7, 3.0), "y": ("band", 0.0, 0.5, 3.0)}),
}
#: cilium: L = 0.5, T = 0.08 (h < T / 1.5 on both meshes), semicircular tip
CILIUM = dict(length=0.5, thickness=0.08)
CURLED = dict(length=0.6, thickness=0.08, radius=0.2)
FAMILIES = ("circle_tangent", "circle_vertex", "circle_diagonal", "circle_wall", "cilium_straight",
            "cilium_bent", "cilium_vertex", "curled")
#: offsets 10^-k h, k = 0 ... 16, and exact placements (k = -1)
KS = np.arange(-1, 17)


@dataclasses.dataclass
class Placement:
    family: str
    boundary: SolidBoundary
    solid_area: float  # exact area of the solid inside the unit box
    k: int  # offset 10^-k h (-1: none)


def shapes(comm=MPI.COMM_SELF) -> dict:
    """P2 boundaries of the straight cilium (base centre (0.5, 0)) and of the curled one."""
    st = rounded_cilium(CILIUM["length"], CILIUM["thickness"], base=(0.5, 0.0), comm=comm)
    cu = curled_cilium(CURLED["length"], CURLED["thickness"], CURLED["radius"], base=(0.3, 0.0),
                       comm=comm)
    return {"straight": SolidBoundary.from_solid_mesh(st),
            "curled": SolidBoundary.from_solid_mesh(cu)}


def mesh_lines(msh) -> tuple[np.ndarray, np.ndarray]:
    """The x and y coordinates of the vertex lines of a tensor box mesh (all ranks)."""
    x = msh.geometry.x
    xs = np.unique(np.concatenate(msh.comm.allgather(x[:, 0])))
    ys = np.unique(np.concatenate(msh.comm.allgather(x[:, 1])))
    return xs, ys


def _with_nodes(b: SolidBoundary, nodes: np.ndarray) -> SolidBoundary:
    return dataclasses.replace(b, nodes=nodes)


def _bend(b: SolidBoundary, xb: float, kappa: float) -> SolidBoundary:
    """Bend a vertical cilium with base centre (xb, 0): its axis becomes an arc of curvature kappa.

    (xi, eta) = (x - xb, y) -> C(eta) + xi N(eta), C the arc from (xb, 0) leaving upwards, N its
    unit normal (N(0) = e_x): the base stays on the floor.
    """
    xi, eta = b.nodes[..., 0] - xb, b.nodes[..., 1]
    if abs(kappa) < 1e-12:
        return _with_nodes(b, b.nodes.copy())
    ke = kappa * eta
    cx, cy = xb + (1.0 - np.cos(ke)) / kappa, np.sin(ke) / kappa
    return _with_nodes(b, np.stack([cx + xi * np.cos(ke), cy - xi * np.sin(ke)], axis=-1))


def _extreme(b: SolidBoundary, axis: int, largest: bool) -> np.ndarray:
    """The point of the P2 curve with the largest (smallest) coordinate ``axis`` (exact)."""
    n = b.nodes[..., axis]
    A = 2 * n[:, 0] - 4 * n[:, 1] + 2 * n[:, 2]
    B = -3 * n[:, 0] + 4 * n[:, 1] - n[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(np.abs(A) > 0, -B / (2 * A), 0.0)
    ts = np.clip(np.nan_to_num(ts), 0.0, 1.0)
    seg = np.repeat(np.arange(b.num_segments), 3)
    t = np.stack([np.zeros_like(ts), np.ones_like(ts), ts], axis=1).ravel()
    p = b.eval(seg, t)
    i = np.argmax(p[:, axis]) if largest else np.argmin(p[:, axis])
    return p[i]


def _spacing(lines: np.ndarray, i: int) -> float:
    d = np.diff(lines)
    return float(min(d[max(i - 1, 0)], d[min(i, d.size - 1)]))


def _segment_area(R: float, d: float) -> float:
    """Area of the part of a disk of radius R beyond a line at signed distance d from its centre."""
    if d < 0.0:
        return math.pi * R * R - _segment_area(R, -d)
    if d >= R:
        return 0.0
    # half angle alpha = acos(d / R) from tan(alpha / 2) = sqrt((R - d) / (R + d)): no loss of
    # precision near tangency, where acos(d / R) loses half the digits
    alpha = 2.0 * math.atan2(math.sqrt(R - d), math.sqrt(R + d))
    return R * R * (alpha - math.sin(alpha) * math.cos(alpha))


def _inside_box(b: SolidBoundary, margin: float = 1e-3) -> bool:
    lo, hi = b.bbox()
    return bool(lo[:, 0].min() >= margin and hi[:, 0].max() <= 1 - margin
                and lo[:, 1].min() >= -1e-15 and hi[:, 1].max() <= 1 - margin)


def placement(rng: np.random.Generator, family: str, xs: np.ndarray, ys: np.ndarray,
              shp: dict) -> Placement | None:
    """One random near-degenerate placement of ``family`` on the mesh lines xs, ys (or None)."""
    k = int(rng.choice(KS))

    def offset(h):
        return 0.0 if k < 0 else 10.0 ** (-k) * h

    if family.startswith("circle"):
        ang = rng.uniform(0, 2 * np.pi)
        u = np.array([math.cos(ang), math.sin(ang)])  # offset direction
        if family == "circle_tangent":
            ax = rng.integers(2)
            lines, other = (xs, ys) if ax == 0 else (ys, xs)
            i = int(rng.integers(1, lines.size - 1))
            h = _spacing(lines, i)
            R = rng.uniform(0.3 * h, 0.35)
            c = np.empty(2)
            c[ax] = lines[i] + R * rng.choice([-1.0, 1.0])
            j = int(rng.integers(1, other.size - 1))
            c[1 - ax] = other[j] if rng.random() < 0.5 else rng.uniform(0.0, 1.0)
        elif family == "circle_vertex":
            i, j = int(rng.integers(1, xs.size - 1)), int(rng.integers(1, ys.size - 1))
            h = min(_spacing(xs, i), _spacing(ys, j))
            R = rng.uniform(0.3 * h, 0.35)
            phi = rng.integers(8) * np.pi / 4 if rng.random() < 0.5 else rng.uniform(0, 2 * np.pi)
            c = np.array([xs[i], ys[j]]) + R * np.array([math.cos(phi), math.sin(phi)])
        elif family == "circle_diagonal":
            # the diagonal of the square [x_i, x_i+1] x [y_j, y_j+1] (either direction: the mesh
            # diagonal and the line across it)
            i, j = int(rng.integers(0, xs.size - 1)), int(rng.integers(0, ys.size - 1))
            p0, p1 = np.array([xs[i], ys[j]]), np.array([xs[i + 1], ys[j + 1]])
            if rng.random() < 0.5:
                p0, p1 = np.array([xs[i], ys[j + 1]]), np.array([xs[i + 1], ys[j]])
            d = p1 - p0
            h = float(np.linalg.norm(d))
            nrm = np.array([-d[1], d[0]]) / h
            R = rng.uniform(0.3 * h, 0.35)
            s = rng.choice([0.0, 0.5, 1.0, rng.uniform(0, 1)])
            c = p0 + s * d + R * rng.choice([-1.0, 1.0]) * nrm
        else:  # circle_wall: tangent to a wall, or through a vertex on it
            wall = int(rng.integers(4))
            ax = wall // 2
            lines = xs if ax == 1 else ys  # positions along the wall
            j = int(rng.integers(1, lines.size - 1))
            h = _spacing(lines, j)
            R = rng.uniform(0.3 * h, 0.3)
            pos = 0.0 if wall % 2 == 0 else 1.0
            inward = 1.0 if wall % 2 == 0 else -1.0
            c = np.empty(2)
            c[1 - ax] = lines[j] if rng.random() < 0.5 else rng.uniform(0.35, 0.65)
            if rng.random() < 0.5:
                c[ax] = pos + inward * R * rng.choice([-1.0, 1.0])  # tangent from in/outside
            else:
                c[ax] = pos + inward * R * rng.uniform(-1, 1)  # through (pos, c[1-ax]) +- R
                c[1 - ax] = lines[j] + math.sqrt(max(R * R - (c[ax] - pos) ** 2, 0.0)) * \
                    rng.choice([-1.0, 1.0])
        c = c + offset(h) * u
        if family == "circle_wall":
            d = (c[ax] - pos) * inward  # signed distance of the centre inside the wall
            # the circle must not reach the other walls
            others = [c[1 - ax], 1 - c[1 - ax], (1 - c[ax]) if wall % 2 == 0 else c[ax]]
            if min(others) < R + 1e-3:
                return None
            return Placement(family, SolidBoundary.circle(c, R),
                             math.pi * R * R - _segment_area(R, d), k)
        b = SolidBoundary.circle(c, R)
        if not _inside_box(b):
            return None
        return Placement(family, b, math.pi * R * R, k)

    # cilia: base on the floor; x shifts and y scalings keep it there
    if family == "curled":
        b = shp["curled"]
        top = _extreme(b, 1, True)[1]
        j = int(np.searchsorted(ys, top))
        j = int(np.clip(j + rng.integers(-1, 2), 1, ys.size - 2))
        sy = (ys[j] + offset(_spacing(ys, j)) * rng.choice([-1.0, 1.0])) / top
        b = _with_nodes(b, b.nodes * np.array([1.0, sy]))
        i = int(rng.integers(1, xs.size - 1))
        x_base = b.nodes[~b.wet][:, 0, 0].min()  # the clamped facet x = base_x
        dx = xs[i] + offset(_spacing(xs, i)) * rng.choice([-1.0, 1.0]) - x_base
    else:
        b = shp["straight"]
        kappa = 0.0 if family == "cilium_straight" else rng.uniform(-3, 3) / CILIUM["length"]
        b = _bend(b, 0.5, kappa)
        top = _extreme(b, 1, True)[1]
        j = int(np.clip(np.searchsorted(ys, top) + rng.integers(-1, 1), 1, ys.size - 2))
        sy = (ys[j] + offset(_spacing(ys, j)) * rng.choice([-1.0, 1.0])) / top
        b = _with_nodes(b, b.nodes * np.array([1.0, sy]))
        i = int(rng.integers(1, xs.size - 1))
        hx = offset(_spacing(xs, i)) * rng.choice([-1.0, 1.0])
        if family == "cilium_straight":
            corner = 0.5 + CILIUM["thickness"] / 2 * rng.choice([-1.0, 1.0])
            dx = xs[i] + hx - corner
        elif family == "cilium_bent":
            p = _extreme(b, 0, bool(rng.random() < 0.5))
            dx = xs[i] + hx - p[0]
        else:  # cilium_vertex: a point of the curve at the height of a horizontal line
            jj = int(rng.integers(1, j + 1))
            seg = np.arange(b.num_segments)
            r = b.line_roots(seg, np.broadcast_to((0.0, ys[jj]), (seg.size, 2)),
                             np.broadcast_to((0.0, 1.0), (seg.size, 2)))
            ok = np.argwhere(np.isfinite(r))
            if ok.size == 0:
                return None
            s_, c_ = ok[rng.integers(len(ok))]
            p = b.eval(np.array([s_]), np.array([r[s_, c_]]))[0]
            dx = xs[i] + hx - p[0]
    b = _with_nodes(b, b.nodes + np.array([dx, 0.0]))
    if not _inside_box(b):
        return None
    return Placement(family, b, float(solid_moments(b, [(0, 0)])[0]), k)


def run(count: int, seed: int = 0, comm=MPI.COMM_SELF, meshes=None, families=FAMILIES,
        shp=None, log=None, flush=None) -> dict:
    """Cut ``count`` random placements, round-robin over meshes and families; statistics.

    Args:
        count: number of placements (rounded up to a multiple of meshes x families).
        seed: random seed.
        comm: communicator of the background meshes.
        meshes, families: subsets of MESHES and FAMILIES.
        shp: the cilium boundaries (:func:`shapes`).
        log: callable for progress lines.
        flush: (seconds, callable(result)) to hand over the statistics so far every so often
            (a long study stopped early keeps balanced partial results).

    Returns:
        dict with per mesh and family: count, worst relative fluid-area error, failures; overall
        worst error, failure messages, counts per offset exponent k.
    """
    rng = np.random.default_rng(seed)
    meshes = meshes or list(MESHES)
    shp = shp or shapes()
    stats = {m: {f: dict(count=0, worst_rel_area_error=0.0, failures=0) for f in families}
             for m in meshes}
    messages, offsets = [], {int(k): 0 for k in KS}
    setup = {}
    for mname in meshes:
        spec = MESHES[mname]
        msh, _ = box_mesh((0.0, 0.0), (1.0, 1.0), spec["n"], comm=comm, grading=spec["grading"])
        setup[mname] = (msh, *mesh_lines(msh), Cutter(msh))
    combos = [(m, f) for m in meshes for f in families]
    rounds = int(math.ceil(count / len(combos)))
    t_last = time.perf_counter()

    def result():
        flat = [s for m in stats.values() for s in m.values()]
        return dict(placements=sum(s["count"] for s in flat), seed=seed, families=stats,
                    worst_rel_area_error=max(s["worst_rel_area_error"] for s in flat),
                    failures=sum(s["failures"] for s in flat), failure_messages=messages,
                    offsets=offsets)

    for r in range(rounds):
        for mname, fam in combos:
            msh, xs, ys, cutter = setup[mname]
            p = None
            while p is None:
                p = placement(rng, fam, xs, ys, shp)
            st = stats[mname][fam]
            st["count"] += 1
            offsets[p.k] += 1
            try:
                cm = cutter.cut(p.boundary)
            except DegenerateCutError as e:  # includes CutConsistencyError
                st["failures"] += 1
                if len(messages) < 20:
                    messages.append(f"{mname}/{fam}/k={p.k}: {e}")
                continue
            area = fluid_integral(msh, cm, lambda x: np.ones(x.shape[:-1]), degree=1)
            exact = 1.0 - p.solid_area
            st["worst_rel_area_error"] = max(st["worst_rel_area_error"],
                                             float(abs(area - exact) / exact))
        if flush and time.perf_counter() - t_last > flush[0]:
            flush[1](result())
            t_last = time.perf_counter()
        if log and (r + 1) % max(1, rounds // 10) == 0:
            res = result()
            log(f"{res['placements']} placements, worst {res['worst_rel_area_error']:.3e}, "
                f"failures {res['failures']}")
    return result()


def check_cost(repeats: int = 30, comm=MPI.COMM_SELF) -> dict:
    """Time of the consistency checks per cut relative to the cut, default scene mesh and cilium."""
    msh, _ = box_mesh((0.0, 0.0), (1.0, 1.0), (76, 58), comm=comm,
                      grading={"y": ("band", 0.0, 0.6, 3.0)})
    sm = rounded_cilium(0.5, 0.02, base=(0.5, 0.0), comm=MPI.COMM_SELF)
    b0 = SolidBoundary.from_solid_mesh(sm)
    cutter = Cutter(msh)
    out = {}
    for name, b in (("straight", b0), ("bent", _bend(b0, 0.5, 4.0))):
        tc, tk = [], []
        for _ in range(repeats + 2):
            cm = cutter.cut(b)
            total = sum(cm.timings.values())
            tk.append(cm.timings["checks"])
            tc.append(total - cm.timings["checks"])
        tc, tk = np.array(tc[2:]), np.array(tk[2:])
        out[name] = dict(cut_s=float(np.median(tc)), checks_s=float(np.median(tk)),
                         ratio=float(np.median(tk / tc)), cut_min_s=float(tc.min()),
                         checks_min_s=float(tk.min()), ratio_of_min=float(tk.min() / tc.min()),
                         cut_cells=int(cm.volume.cells.size), segments=b.num_segments,
                         load_average=os.getloadavg()[0])
    return out


def merge(parts: list[dict]) -> dict:
    """Statistics of several runs (other seeds) as one."""
    out = json.loads(json.dumps(parts[0]))
    out["seed"] = [p["seed"] for p in parts]
    for p in parts[1:]:
        for m, fams in p["families"].items():
            for f, st in fams.items():
                o = out["families"][m][f]
                o["count"] += st["count"]
                o["failures"] += st["failures"]
                o["worst_rel_area_error"] = max(o["worst_rel_area_error"],
                                                st["worst_rel_area_error"])
        for k, v in p["offsets"].items():
            out["offsets"][k] += v
        for key in ("placements", "failures", "wall_s"):
            out[key] += p[key]
        out["partial"] = bool(out.get("partial")) or bool(p.get("partial"))
        out["worst_rel_area_error"] = max(out["worst_rel_area_error"], p["worst_rel_area_error"])
        out["failure_messages"] = (out["failure_messages"] + p["failure_messages"])[:20]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="number of placements")
    ap.add_argument("--quick", action="store_true", help="1000 placements")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-cost", action="store_true", help="skip the check cost measurement")
    ap.add_argument("--merge", nargs="+", default=None, help="merge these result files")
    ap.add_argument("--json", default=str(ROOT / "results" / "cut_degenerate.json"))
    a = ap.parse_args(argv)
    n = 1000 if a.quick else a.n
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.merge:
        res = merge([json.loads(Path(f).read_text()) for f in a.merge])
    else:
        t0 = time.perf_counter()

        def save(r):  # partial statistics, so a study stopped early leaves its numbers
            out.write_text(json.dumps(dict(r, wall_s=time.perf_counter() - t0, partial=True),
                                      indent=1) + "\n")

        res = run(n, a.seed, log=lambda m: print(m, flush=True), flush=(60.0, save))
        res["wall_s"] = time.perf_counter() - t0
    if not a.no_cost:
        res["check_cost"] = check_cost()
    if not a.merge:
        res["partial"] = False
    print(json.dumps({k: v for k, v in res.items() if k != "families"}, indent=1))
    out.write_text(json.dumps(res, indent=1) + "\n")
    return 0 if res["failures"] == 0 and res["worst_rel_area_error"] < 1e-10 else 1


if __name__ == "__main__":
    sys.exit(main())
