"""CSV time series (bit-exact, crash-safe, resumable) and the PNG figures."""

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from fsi_cutfem.io.plots import (plot_field, plot_flow_rate, plot_sweep, plot_tip_path,
                                 plot_tip_paths)
from fsi_cutfem.io.timeseries import TimeSeriesWriter, read_timeseries

COLS = ["t", "dt", "Q", "tip_x", "step"]


def _rows(n, rng):
    t = np.cumsum(rng.uniform(1e-7, 3e-3, n))  # adaptive, non-uniform
    vals = rng.normal(size=(n, 3)) * np.array([1e-300, 1.0, 1e300]) ** rng.integers(0, 2, 3)
    return [{"t": t[k], "dt": float(vals[k, 0]), "Q": np.float64(vals[k, 1]),
             "tip_x": vals[k, 2] / 3, "step": k} for k in range(n)]


def _bits(x):
    return np.asarray(x, dtype=np.float64).view(np.uint64)


def test_csv_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(3)
    rows = _rows(40, rng)
    rows[5]["Q"] = float("nan")
    rows[6]["Q"] = float("-inf")
    rows[7]["dt"] = -0.0
    rows[8]["tip_x"] = 5e-324  # subnormal
    path = tmp_path / "sub" / "series.csv"
    with TimeSeriesWriter(path, COLS) as w:
        for r in rows:
            w.append(r)
        # every line is on disk as soon as append returns (flush + fsync)
        assert path.read_text().count("\n") == 1 + len(rows)
    d = read_timeseries(path)
    assert list(d) == COLS
    for c in ["t", "dt", "Q", "tip_x"]:
        assert np.array_equal(_bits(d[c]), _bits([r[c] for r in rows]))  # bit for bit
    assert d["step"].dtype == np.int64 and np.array_equal(d["step"], np.arange(40))
    with TimeSeriesWriter(path, COLS) as w:  # a new run overwrites
        pass
    assert read_timeseries(path)["t"].size == 0
    w = TimeSeriesWriter(tmp_path / "x.csv", COLS)
    with pytest.raises(ValueError, match="missing"):
        w.append({"t": 0.0})
    with pytest.raises(TypeError):
        w.append({"t": "a", "dt": 0, "Q": 0, "tip_x": 0, "step": 0})


def test_resume_truncates_after_checkpoint(tmp_path):
    path = tmp_path / "s.csv"
    t = 0.0
    with TimeSeriesWriter(path, ["t", "Q"]) as w:
        for k in range(10):
            w.append({"t": t, "Q": k * 1.1})
            t += 0.1  # accumulates round-off: t_3 = 0.30000000000000004, t_8 = 0.7999999999999999
    with open(path, "a") as f:
        f.write("0.99,3.")  # torn line of a crash in the middle of a write
    before = read_timeseries(path)  # the torn line is ignored
    assert before["t"].size == 10
    # checkpoint at the step t_8, its time recomputed as 0.8 (1 ulp above t_8)
    with TimeSeriesWriter(path, ["t", "Q"], resume_from=0.8) as w:
        assert w.rows_kept == 9  # t_0 .. t_8; t_9 and the torn line are cut
        w.append({"t": 0.85, "Q": -1.0})
    after = read_timeseries(path)
    assert np.array_equal(_bits(after["t"][:9]), _bits(before["t"][:9]))
    assert np.array_equal(_bits(after["Q"][:9]), _bits(before["Q"][:9]))
    assert after["t"].size == 10 and after["t"][-1] == 0.85 and after["Q"][-1] == -1.0
    # a row 1 ulp (1.9e-16 relative) after the checkpoint is within the 1e-14 tolerance
    with TimeSeriesWriter(path, ["t", "Q"], resume_from=0.3) as w:
        assert w.rows_kept == 4  # t_3 = 0.30000000000000004 kept
    # a checkpoint 2e-14 (relative) before a row does not keep it
    t3 = 0.30000000000000004
    with TimeSeriesWriter(path, ["t", "Q"], resume_from=t3 * (1 - 2e-14)) as w:
        assert w.rows_kept == 3
    assert np.array_equal(read_timeseries(path)["t"], before["t"][:3])
    with pytest.raises(ValueError, match="header"):
        TimeSeriesWriter(path, ["t", "Q", "extra"], resume_from=0.1)
    with pytest.raises(FileNotFoundError):
        TimeSeriesWriter(tmp_path / "missing.csv", ["t"], resume_from=0.1)


@pytest.mark.mpi
def test_only_rank0_writes(comm, tmp_path_shared):
    path = tmp_path_shared / "par.csv"
    with TimeSeriesWriter(path, ["t", "rank"], comm=comm) as w:
        for k in range(3):
            w.append({"t": 0.25 * k, "rank": comm.rank})
    comm.barrier()
    d = read_timeseries(path)
    assert np.array_equal(d["rank"], [0, 0, 0]) and np.array_equal(d["t"], [0, 0.25, 0.5])
    with pytest.raises(ValueError, match="header"):  # raised on every rank, no deadlock
        TimeSeriesWriter(path, ["t"], comm=comm, resume_from=0.25)
    comm.barrier()


def _png(p):
    assert p.exists() and p.stat().st_size > 1024
    img = imread(p)  # float RGBA in [0, 1]
    assert img.ndim == 3 and img.shape[0] > 100
    return img


def _has(img, rgb):
    # a pure colour (the line interiors); antialiased edges are blends
    return bool(np.any(np.all(np.abs(img[..., :3] - rgb) < 0.1, axis=-1)))


def test_plots(tmp_path):
    T = 1.0
    t = np.sort(np.random.default_rng(1).uniform(0, 3 * T, 600))
    w = 2 * np.pi / T
    fx = np.cos(w * t)  # forcing of eq. (5.2)
    tip = np.c_[0.3 * np.cos(w * t - 0.4), 1.0 + 0.1 * np.sin(w * t - 0.4)]
    img = _png(plot_tip_path(tip, fx, tmp_path / "tip.png", base=(0.0, 0.5), title="tip"))
    assert _has(img, (1, 0, 0)) and _has(img, (0, 0, 1))
    # all forcing to the right: no blue line
    assert not _has(_png(plot_tip_path(tip, np.abs(fx) + 1, tmp_path / "red.png")),
                    (0, 0, 1))
    # one panel per case (figure 5.4): all forcing to the right in every panel: no blue
    grid = [{"tip_xy": tip * a, "fx": np.abs(fx) + 1, "title": f"a = {a}"} for a in (1, 2, 3)]
    img = _png(plot_tip_paths(grid, tmp_path / "paths.png", columns=2))
    assert _has(img, (1, 0, 0)) and not _has(img, (0, 0, 1))
    with pytest.raises(ValueError, match="at least one"):
        plot_tip_paths([], tmp_path / "none.png")
    _png(plot_flow_rate(t, {"x=1": np.sin(w * t), "x=2": (t[::2], np.cos(w * t[::2]))},
                        tmp_path / "Q.png", period=T))
    xs, ys = np.meshgrid(np.linspace(0, 2, 9), np.linspace(0, 1, 5))
    pts = np.c_[xs.ravel(), ys.ravel()]
    from matplotlib.tri import Triangulation

    tri = Triangulation(pts[:, 0], pts[:, 1]).triangles
    img = _png(plot_field(pts, tri, np.hypot(*pts.T), tmp_path / "sub" / "u.png",
                          solid_polygons=[np.array([[0.9, 0], [1.1, 0], [1.1, 0.6],
                                                    [0.9, 0.6]])]))
    assert _has(img, (0.6, 0.6, 0.6))  # the grey solid
    _png(plot_sweep([1e-4, 3e-4, 1e-3], {"q [m$^2$]": [1.0, 0.8, 0.2],
                                         "Q [m$^2$/s]": [1e-4, None, 2e-4]},
                    tmp_path / "sweep.png", xlabel="$R_4$ [-]"))


UNIT = re.compile(r"\[[^\[\]]+\]")  # "t [s]", "l / l0 [-]": the unit in brackets


def test_every_axis_has_a_unit(tmp_path, monkeypatch):
    """Every axis of every figure (colour bars included) names its unit in brackets."""
    from fsi_cutfem.io import plots
    figs = []
    save = plots._save

    def keep(fig, path):
        figs.append((Path(path).name, fig))
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    t = np.linspace(0, 2, 50)
    tip = np.c_[0.1 * np.cos(6 * t), 0.5 + 0.05 * np.sin(6 * t)]
    plots.plot_tip_path(tip, np.cos(6 * t), tmp_path / "tip.png", base=(0.0, 0.0))
    plots.plot_tip_paths([{"tip_xy": tip, "fx": np.cos(6 * t)}] * 2, tmp_path / "tips.png")
    plots.plot_flow_rate(t, {"right": np.sin(t)}, tmp_path / "Q.png", period=1.0)
    xs, ys = np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 4))
    pts = np.c_[xs.ravel(), ys.ravel()]
    from matplotlib.tri import Triangulation
    plots.plot_field(pts, Triangulation(*pts.T).triangles, pts[:, 0], tmp_path / "f.png")
    plots.plot_sweep([1.0, 2.0], {"q [m$^2$]": [1.0, 2.0],
                                  "change [-]": {"a": [0.1, 0.2], "> b": [None, 3]}},
                     tmp_path / "s.png", xlabel="actuation.f0 [N m^-3]")
    plots.plot_stretch({"a": (t, 1 + t)}, tmp_path / "l.png", line=tip, box=((0, 1), (0, 1)),
                       period=1.0)
    assert len(figs) == 6
    for name, fig in figs:
        for ax in fig.axes:
            assert UNIT.search(ax.get_ylabel()), (name, ax.get_ylabel())
            shown = [x for x in ax.get_xticklabels() if x.get_visible() and x.get_text()]
            if shown:  # an x axis with numbers (shared axes label only the bottom one)
                assert UNIT.search(ax.get_xlabel()), (name, ax.get_xlabel())
    # caller-given labels: a scene key gets the schema's unit; a label without a unit fails
    assert plots.scene_key_label("actuation.f0") == "actuation.f0 [N m^-3]"
    assert plots.scene_key_label("cilium.0.modulus") == "cilium.0.modulus [Pa]"
    assert plots.scene_key_label("actuation.R4") == "actuation.R4 [-]"
    with pytest.raises(ValueError, match="unit"):
        plots.plot_sweep([1.0], {"q": [1.0]}, tmp_path / "bad.png", xlabel="R4 [-]")
