"""The pure-Python readings of demos/periodicity_drift.py (issue 26) on synthetic records."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def mod():
    path = Path(__file__).resolve().parents[1] / "demos" / "periodicity_drift.py"
    spec = importlib.util.spec_from_file_location("periodicity_drift", path)
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def _record(cycles=8, n=400, period=0.1, ratio=0.7):
    """A tip circling (radius 0.05 m) around a centre that moves by 0.1 ratio^k m in x during
    cycle k (1-based cycle k + 1), and a flow rate Q = 2 + cos(2 pi t / T) (q = 2 T)."""
    t = np.linspace(0.0, cycles * period, cycles * n + 1)
    ph = 2 * np.pi * t / period
    k = np.minimum(np.floor(t / period + 1e-9), cycles - 1)
    frac = t / period - k  # in [0, 1] within cycle k
    # centre: sum of the steps of the completed cycles plus the linear part of the current
    cx = 0.1 * (1 - ratio ** k) / (1 - ratio) + 0.1 * ratio ** k * frac
    return {"t": t, "tip_x": 0.5 + cx + 0.05 * np.cos(ph), "tip_y": 0.4 + 0.05 * np.sin(ph),
            "Q_right": 2 + np.cos(ph)}


def test_case_metrics_drift_mean_and_decay(mod):
    """Drift per cycle, q, cycle means and the decay fit on a record with known answers."""
    period, L, H, ratio = 0.1, 0.5, 1.0, 0.7
    m = mod.case_metrics(_record(period=period, ratio=ratio), period, L, H, 1e-2)
    assert m["cycles"] == 8
    # drift of cycle K from K-1 (K = 2..8): at phase s in [0, 1) the centres differ by
    # 0.1 ratio^(K-2) (1 - s (1 - ratio)), largest at s = 0 (a resampled phase)
    expect = [0.1 * ratio ** (K - 2) / L for K in range(2, 9)]
    np.testing.assert_allclose(m["drift_per_cycle"], expect, rtol=1e-9)
    # Q = 2 + cos: q = 2 T per cycle (the cosine integrates to zero; trapezoid error of the
    # cosine over 400 samples per cycle vanishes by symmetry, round-off only)
    np.testing.assert_allclose(m["q_per_cycle"], [2 * period] * 8, rtol=1e-9)
    np.testing.assert_allclose(m["mean_velocity_per_cycle"], [2.0] * 8, rtol=1e-9)
    # mean tip x of cycle k (0-based): 0.5 + the centre's mean, 0.1 (1 - r^k)/(1 - r) +
    # 0.05 r^k; the circle averages out (to the trapezoid rule's O(1e-5) on 400 samples)
    mx = [p[0] for p in m["mean_tip_per_cycle"]]
    ex = [0.5 + 0.1 * (1 - ratio ** k) / (1 - ratio) + 0.05 * ratio ** k for k in range(8)]
    np.testing.assert_allclose(mx, ex, atol=1e-6)
    np.testing.assert_allclose([p[1] for p in m["mean_tip_per_cycle"]], 0.4, atol=1e-6)
    d = m["drift_decay"]
    assert math.isclose(d["ratio"], ratio, rel_tol=1e-9)
    assert math.isclose(d["tau_s"], -period / math.log(ratio), rel_tol=1e-9)
    assert d["cycles_fitted"] == 6 and d["log_residual"] < 1e-9


def test_decay_rate_refuses(mod):
    """No fit with fewer than three entries after the first, or a non-positive one; no time
    constant for a growing sequence."""
    assert mod.decay_rate([0.3, 0.2, 0.1], 0.1)["ratio"] is None
    assert mod.decay_rate([0.3, 0.2, 0.0, 0.1], 0.1)["ratio"] is None
    g = mod.decay_rate([1.0, 1.0, 2.0, 4.0], 0.1)
    assert math.isclose(g["ratio"], 2.0, rel_tol=1e-12) and g["tau_s"] is None


def test_relative_changes_and_comparisons(mod):
    """Relative change per common cycle; a comparison per refinement with both cases done."""
    assert mod.relative_changes([1.0, 2.0, 3.0], [2.0, 2.0]) == [0.5, 0.0]
    assert mod.relative_changes([1.0], [0.0]) == [None]
    cases = {"channel": {"name": "channel", "drift_per_cycle": [0.3, 0.2, 0.1],
                         "q_per_cycle": [1.0, 1.0, 1.0, 1.0]},
             "channel_T2": {"name": "channel_T2", "drift_per_cycle": [0.25, 0.2],
                            "q_per_cycle": [1.1, 1.0, 1.0]},
             "box": {"name": "box", "drift_per_cycle": [0.1], "q_per_cycle": [0.0, 0.0]}}
    comps = mod.comparisons(cases)
    assert len(comps) == 1  # box has no refined case, channel_dt/_solid are missing
    c = comps[0]
    assert c["refined"] == "channel_T2" and c["cycles"] == "2-3"
    assert math.isclose(c["drift_max_rel_change"], 0.2, rel_tol=1e-12)  # |0.3-0.25|/0.25
    assert math.isclose(c["q_max_rel_change"], 0.1 / 1.1, rel_tol=1e-12)


def test_relaxation_fit(mod):
    """The exponential approach x_inf - A exp(-t / tau) is recovered; a record shorter than
    3 tau gives no time constant."""
    t = np.linspace(0.0, 3.0, 301)
    x = 0.56 - 0.06 * np.exp(-t / 0.4) - 0.01 * np.exp(-t / 0.01)  # + a fast start-up mode
    f = mod.relaxation_fit(t, x)
    # the fit starts where less than 60 % of the initial distance 0.07 remains, at t = 0.14
    # (0.06 exp(-t / 0.4) = 0.042): the fast mode is 0.01 exp(-14) = 8e-9 there, which
    # perturbs tau and x_inf by about that relative to A = 0.06
    assert math.isclose(f["tau_s"], 0.4, rel_tol=1e-5)
    assert math.isclose(f["x_inf"], 0.56, rel_tol=1e-7)
    assert f["fit_residual"] < 1e-7
    assert mod.relaxation_fit(t[:41], x[:41])["tau_s"] is None  # 0.4 s record < 3 tau


def test_folder_state(mod, tmp_path):
    """What a case folder holds: fresh, another scene (refused), finished, short (continue),
    stopped (resume), running (live lock)."""
    import os
    from fsi_cutfem.scenes.schema import load_scene
    case = mod.CASES[0]
    f, sets = mod.case_scene(case)
    scene = load_scene(f, sets)
    d = tmp_path / "run"
    assert mod.folder_state(d, scene) == "fresh"
    d.mkdir()
    short = load_scene(f, sets + ["time.cycles=4"])  # a run to 4 cycles of the same scene
    (d / "scene.json").write_text(json.dumps(short))
    assert mod.folder_state(d, scene) == "stopped"  # no summary: killed
    (d / "summary.json").write_text(json.dumps({"status": "finished", "t_end_reached": 0.4}))
    assert mod.folder_state(d, scene) == "short"
    long = load_scene(f, sets + ["time.cycles=10"])
    (d / "scene.json").write_text(json.dumps(long))
    (d / "summary.json").write_text(json.dumps({"status": "finished", "t_end_reached": 1.0}))
    assert mod.folder_state(d, scene) == "finished"  # 10 >= 8 cycles: reused
    (d.with_name("run.lock")).write_text(f"{os.getpid()}\n")
    assert mod.folder_state(d, scene) == "running"
    d.with_name("run.lock").unlink()
    other = load_scene(f, sets + ["time.tolerance=0.5"])
    (d / "scene.json").write_text(json.dumps(other))
    with pytest.raises(SystemExit, match=r"\[time\] differs"):
        mod.folder_state(d, scene)


def test_vtu_profile_and_flow_readings(mod, tmp_path):
    """An ASCII .vtu piece is read back; a profile is taken on a vertex line; the layer
    readings of a known mean profile u = 2 y (1 - y) (H = 1, L = 0.5) are its integrals."""
    pts = np.array([[0.25, 0.0, 0], [0.25, 1.0, 0], [0.5, 0.5, 0], [0.25, 0.5, 0]])
    u = np.c_[[0.0, 0.0, 9.0, 0.5], np.zeros(4), np.zeros(4)]
    txt = lambda a: " ".join(f"{v:.17g}" for v in np.ravel(a))  # noqa: E731
    (tmp_path / "f.vtu").write_text(
        '<?xml version="1.0"?><VTKFile type="UnstructuredGrid"><UnstructuredGrid>'
        '<Piece NumberOfPoints="4" NumberOfCells="0"><Points><DataArray type="Float64" '
        f'NumberOfComponents="3" format="ascii">{txt(pts)}</DataArray></Points><PointData>'
        f'<DataArray type="Float64" Name="u" NumberOfComponents="3" format="ascii">{txt(u)}'
        '</DataArray></PointData></Piece></UnstructuredGrid></VTKFile>')
    p, v = mod.read_vtu(tmp_path / "f.vtu")
    np.testing.assert_array_equal(p, pts)
    # on x = 0.25: nodes y = 0, 0.5, 1 with u = 0, 0.5, 0 (the node at x = 0.5 is left out)
    np.testing.assert_allclose(mod.line_profile(p, v["u"][:, 0], 0.25, [0.25, 0.5, 0.75]),
                               [0.25, 0.5, 0.25], rtol=1e-15)
    with pytest.raises(ValueError, match="no point arrays"):
        mod.read_vtu(tmp_path / "f.vtu", names=("p",))
    y = np.linspace(0.0, 1.0, 201)
    prof = (2 * y * (1 - y))[None, None, :] * np.array([1.0, -1.0])[:, None, None]
    r = mod.flow_readings(prof, [0.25], y, 0.5)["x=0.25"]
    # int_0^0.5 2 y (1 - y) dy = 1/6, over L: 1/3; int_0^1: 1/3; u(L)/L = 0.5 / 0.5 = 1.
    # The trapezoid rule on h = 0.005 overestimates the mean of a parabola by h^2 |u''| / 12
    # = 2.5e-5 * 4 / 12 = 8.3e-6, i.e. 2.5e-5 of 1/3 (both integrals)
    np.testing.assert_allclose(r["layer_velocity"], [1 / 3, -1 / 3], rtol=3e-5)
    np.testing.assert_allclose(r["flux"], [1 / 3, -1 / 3], rtol=3e-5)
    np.testing.assert_allclose(r["layer_shear"], [1.0, -1.0], rtol=1e-12)
