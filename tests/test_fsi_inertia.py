"""Fluid inertia in the monolithic FSI and the scenes (issue 22): the coupled Jacobian with
the inertia terms, rho -> 0, step rejection restores the history, the scene keys, the
Reynolds number in the summary, 2 ranks = serial."""

import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.scenes.runner import Simulation
from fsi_cutfem.scenes.schema import SceneError, load_scene

from scenes_small import small_scene
from test_fsi import fd_jacobian_error, make


def test_coupled_jacobian_with_inertia():
    """Beam channel of tests/test_fsi.py with rho = 10 after two BDF2 steps: the monolithic
    Jacobian (UFL's inertia and CIP blocks, the hand-written coupling) equals central
    differences of the residual to 1e-6 (measured 1.1e-9; the bound of test_fsi)."""
    fsi = make(fluid_density=10.0, comm=MPI.COMM_SELF)
    assert fsi.fluid.inertia and fsi.fluid.ci.extension_layers == 2
    for _ in range(2):
        fsi.step(fsi.t + fsi.dt)
    assert fsi.fluid.steps == 2 and fsi.fluid.t == pytest.approx(fsi.t)
    assert fd_jacobian_error(fsi) < 1e-6


def test_coupled_inertia_input_checks():
    with pytest.raises(ValueError, match="fluid_density"):
        make(fluid_density=-1.0, comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="inertia_scheme"):
        make(fluid_density=1.0, inertia_scheme="steady", comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match="extension_layers"):
        make(fluid_density=1.0, extension_layers=-1, comm=MPI.COMM_SELF)


def test_vanishing_density_approaches_the_inertialess_run():
    """rho = 1e-6 against rho = 0 on the same discretisation (extension band of two layers in
    both): three steps agree in the tip to 1e-6 relative (the inertia term is rho / dt ~ 1e-4
    against eta / h^2 ~ 600). Without a density no inertia is built."""
    a = make(fluid_density=0.0, extension_layers=2, comm=MPI.COMM_SELF)
    b = make(fluid_density=1e-6, comm=MPI.COMM_SELF)
    assert not a.fluid.inertia and not hasattr(a.fluid, "rho")
    for f in (a, b):
        for _ in range(3):
            f.step(f.t + f.dt)
    ta, tb = a.tip_displacement([0.5, 0.5]), b.tip_displacement([0.5, 0.5])
    assert np.abs(ta - tb).max() <= 1e-6 * np.abs(ta).max(), (ta, tb)


def test_rejected_step_restores_the_history():
    """get_state / set_state carry the fluid history: a step repeated after restoring the
    state before it gives the same state to round-off."""
    fsi = make(fluid_density=10.0, comm=MPI.COMM_SELF)
    fsi.step(fsi.t + fsi.dt)
    st = fsi.get_state()
    fsi.step(fsi.t + fsi.dt)
    once = (fsi.fluid.w.x.array.copy(), fsi.solid.w.x.array.copy())
    fsi.set_state(st)
    assert fsi.fluid.steps == 1
    fsi.step(fsi.t + fsi.dt)
    assert np.allclose(fsi.fluid.w.x.array, once[0], rtol=0, atol=1e-12 * np.abs(once[0]).max())
    assert np.allclose(fsi.solid.w.x.array, once[1], rtol=0, atol=1e-12 * np.abs(once[1]).max())


def test_scene_density_keys():
    def sc(**kw):
        return small_scene(time={"end": 0.01, "dt": 1e-3}, **kw)
    scene = load_scene(sc())
    assert scene["fluid"]["density"] == 0.0 and scene["fluid"]["inertia_scheme"] == "bdf2"
    with pytest.raises(SceneError, match="density"):
        load_scene(sc(fluid={"viscosity": 1.0, "inertia": True}))
    with pytest.raises(SceneError, match="density"):
        load_scene(sc(fluid={"viscosity": 1.0, "density": -1.0}))
    with pytest.raises(SceneError, match="inertia_scheme"):
        load_scene(sc(fluid={"viscosity": 1.0, "density": 1.0,
                             "inertia_scheme": "crank_nicolson"}))


@pytest.mark.mpi
def test_scene_with_inertia_runs_and_reports_reynolds(tmp_path_shared, comm):
    """The small cilium scene with rho = 1e3 (water-like, Re ~ 1 at its tip speeds): a few
    adaptive steps finish; the summary reports the density, the largest tip speed and
    Re = rho U L / eta; on 2 ranks the tip equals serial's to 1e-9."""
    scene = small_scene(fluid={"viscosity": 1.0, "density": 1e3},
                        time={"end": 0.006, "dt": 1e-3, "adaptive": True, "tolerance": 0.5,
                              "dt_max": 2e-3},
                        output={"plots": False, "field_interval": 1.0})
    out = Path(tmp_path_shared) / "inertia"
    s = Simulation(load_scene(scene), out=out, progress=False).run()
    assert s["status"] == "finished"
    assert s["fluid_density"] == 1e3 and s["max_tip_speed"] > 0
    assert s["reynolds"] == pytest.approx(1e3 * 0.3 / 1.0 * s["max_tip_speed"], rel=1e-12)
    ref = json.loads((out / "summary.json").read_text())
    assert ref["reynolds"] == pytest.approx(s["reynolds"], rel=1e-14)
    if comm.size > 1:
        out1 = Path(tmp_path_shared) / "inertia_serial"
        s1 = None
        if comm.rank == 0:
            s1 = Simulation(load_scene(scene), out=out1, progress=False,
                            comm=MPI.COMM_SELF).run()
        s1 = comm.bcast(s1, root=0)
        assert np.allclose(s["tip_final"], s1["tip_final"], rtol=0,
                           atol=1e-9 * np.abs(s1["tip_final"]).max())


def test_dense_solid_history_in_the_coupled_solver():
    """A solid with density in the monolithic FSI: after each step its Newmark history is
    updated (d_n is the new displacement, v_n the Newmark velocity), it survives get_state /
    set_state, and a heavy beam (rho_s = 1e4, start-up time sqrt(rho_s L^2 / G) ~ 1.6 s
    against the 0.03 s run) lags the quasi-static one."""
    from fsi_cutfem.geometry import rounded_cilium
    from fsi_cutfem.solid import SolidProblem

    from fsi_cutfem.geometry import BOTTOM, LEFT, RIGHT, TOP, box_mesh
    from fsi_cutfem.solvers.monolithic import MonolithicFSI

    def run(rho_s):  # the beam channel of tests/test_fsi.py, solid density rho_s
        sm = rounded_cilium(0.5, 0.15, base=(0.5, 0.0), h=0.075, comm=MPI.COMM_SELF)
        sp = SolidProblem(sm, G_I=1e3, density=rho_s, dt=1e-2)
        msh, ft = box_mesh((0, 0), (1, 1), (24, 24), comm=MPI.COMM_SELF)

        def zero(x):
            return np.zeros((2, x.shape[1]))
        fsi = MonolithicFSI(msh, sp, 1.0, dt=1e-2, dirichlet=(ft, {BOTTOM: zero, TOP: zero}),
                            pressure_bcs=(ft, {LEFT: 20.0, RIGHT: 0.0}))
        for _ in range(3):
            fsi.step(fsi.t + fsi.dt)
        return fsi
    heavy, light = run(1e4), run(0.0)
    sp = heavy.solid
    d = sp.w.x.array[sp._V_to_W].ravel()
    assert np.array_equal(sp.d_n.x.array, d)
    assert np.abs(sp.v_n.x.array).max() > 0
    st = heavy.get_state()
    v = sp.v_n.x.array.copy()
    sp.v_n.x.array[:] = 0.0
    heavy.set_state(st)
    assert np.array_equal(sp.v_n.x.array, v)
    th, tl = heavy.tip_displacement([0.5, 0.5]), light.tip_displacement([0.5, 0.5])
    assert 0 < th[0] < 0.5 * tl[0], (th, tl)


def test_inertia_off_leaves_the_default_scene_unchanged(tmp_path):
    """The default scene's first 30 steps without a density equal those computed before fluid
    inertia existed (commit 8057f24, tests/data/default_scene_30_steps_8057f24.json) to 1e-12
    relative (measured: bitwise equal), and its fluid builds no inertia term."""
    from fsi_cutfem.io import read_timeseries
    ROOT = Path(__file__).resolve().parents[1]
    ref = json.loads((ROOT / "tests/data/default_scene_30_steps_8057f24.json").read_text())
    scene = load_scene(ROOT / "scenes" / "default.toml",
                       ["output.plots=false", "output.field_interval=1e3"])
    sim = Simulation(scene, out=tmp_path / "run", progress=False, comm=MPI.COMM_SELF,
                     stop_after=30)
    assert not sim.fsi.fluid.inertia and not hasattr(sim.fsi.fluid, "rho")
    assert sim.fsi.fluid.ci.extension_layers == 0
    sim.run()
    ts = read_timeseries(tmp_path / "run" / "timeseries.csv")
    for k in ("t", "tip_x", "tip_y", "Q_right", "newton"):
        a, b = np.asarray(ts[k], float), np.asarray(ref[k], float)
        assert a.shape == b.shape, k
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), k


def test_scene_solid_law_keys(tmp_path):
    """cilium.model = "svk" with poisson_ratio and cilium.density reach the solid; the
    refusals name the key; a few steps of the small scene with a dense compressible SVK
    cilium in a fluid with inertia finish."""
    def sc(cil=None, **kw):
        return small_scene(time={"end": 0.003, "dt": 1e-3}, output={"plots": False,
                                                                    "field_interval": 1.0},
                           cilium0=cil or {}, **kw)
    with pytest.raises(SceneError, match="poisson_ratio"):
        load_scene(sc({"model": "svk"}))
    with pytest.raises(SceneError, match="poisson_ratio"):
        load_scene(sc({"poisson_ratio": 0.7}))
    two = sc()
    two["cilium"].append(dict(two["cilium"][0], x=0.8, density=5.0))
    with pytest.raises(SceneError, match="same density"):
        load_scene(two)
    scene = load_scene(sc({"model": "svk", "poisson_ratio": 0.3, "density": 1e3},
                          fluid={"viscosity": 1.0, "density": 1e3}))
    sim = Simulation(scene, out=tmp_path / "svk", progress=False, comm=MPI.COMM_SELF)
    assert sim.sp.law == "svk" and sim.sp.compressible and sim.sp.density == 1e3
    s = sim.run()
    assert s["status"] == "finished" and np.all(np.isfinite(s["tip_final"]))
