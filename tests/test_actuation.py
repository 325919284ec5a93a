"""Actuation force programs (issue 5): step (5.1), rotating (5.2), two-stroke (7.1),
electrostatic (3.6), sums; validation messages name the key and the allowed range; switch
times, and a run that lands its steps on them (issue 19)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fsi_cutfem.actuation import PROGRAM_TYPES, SWITCH_RTOL, ForceProgram, force_program
from fsi_cutfem.timestepping import StepController

from scenes_small import small_scene

ROOT = Path(__file__).resolve().parents[1]


def test_none_and_passthrough():
    p = force_program(None)
    assert np.array_equal(p.uniform(1.0), [0, 0]) and p.electrostatic(1.0) == 0.0
    assert p.geometry is None
    assert force_program(p) is p
    assert isinstance(force_program({"type": "none"}), ForceProgram)


def test_step_eq_5_1():
    p = force_program({"type": "step", "f0": 4e3})
    assert np.array_equal(p.uniform(0.0), [0, 0])            # f = 0 for t <= 0
    assert np.array_equal(p.uniform(-1.0), [0, 0])
    assert np.array_equal(p.uniform(1e-12), [4e3, 0])        # f0 e_x for t > 0
    q = force_program({"type": "step", "f0": 2.0, "direction": [3, 4], "t0": 1.0})
    assert np.allclose(q.uniform(1.5), [1.2, 1.6], rtol=1e-15)   # direction normalised
    assert np.array_equal(q.uniform(1.0), [0, 0])


def test_rotating_eq_5_2():
    f0, w = 8e3, 2.5
    p = force_program({"type": "rotating", "f0": f0, "omega": w})
    ts = np.linspace(0, 1, 37)
    vals = np.array([p.uniform(t) for t in ts])
    # f = f0 (cos 2 pi w t, -sin 2 pi w t): exact to round-off
    assert np.allclose(vals[:, 0], f0 * np.cos(2 * np.pi * w * ts), rtol=0, atol=1e-11 * f0)
    assert np.allclose(vals[:, 1], -f0 * np.sin(2 * np.pi * w * ts), rtol=0, atol=1e-11 * f0)
    assert np.allclose(np.linalg.norm(vals, axis=1), f0, rtol=1e-14)
    # a quarter period after t = 0 the force points along -e_y (clockwise rotation)
    assert np.allclose(p.uniform(1 / (4 * w)), [0, -f0], atol=1e-9)


def test_two_stroke_section_7_1():
    # thesis values: dt1 = 0.02 s, dt2 = 0.04 s, f1 = 4e5 N m^-3 -> f2 = 2e5
    p = force_program({"type": "two_stroke", "f1": 4e5, "dt1": 0.02, "dt2": 0.04})
    assert p.f2 == pytest.approx(2e5, rel=1e-15)
    assert np.array_equal(p.uniform(0.0), [0, 0])            # nothing before t0
    assert np.array_equal(p.uniform(0.01), [4e5, 0])         # forward stroke
    assert np.array_equal(p.uniform(0.03), [-2e5, 0])        # return stroke
    assert np.array_equal(p.uniform(0.07), [4e5, 0])         # periodic, period 0.06 s
    # zero net impulse per period (f1 dt1 = f2 dt2): midpoint rule on a fine grid that
    # resolves the switch times exactly -> round-off only
    n = 6000
    t = (np.arange(n) + 0.5) * 0.06 / n
    impulse = sum(p.uniform(x)[0] for x in t) * 0.06 / n
    assert abs(impulse) < 1e-9 * 4e5 * 0.02
    # a consistent explicit f2 is accepted, an inconsistent one rejected
    force_program({"type": "two_stroke", "f1": 4e5, "f2": 2e5, "dt1": 0.02, "dt2": 0.04})
    with pytest.raises(ValueError, match="'f2'.*f1\\*dt1/dt2"):
        force_program({"type": "two_stroke", "f1": 4e5, "f2": 3e5, "dt1": 0.02, "dt2": 0.04})


def test_electrostatic_eq_3_6_and_schedule():
    eps, V, Tc = 8.854e-12, 100.0, 2e-6                      # thesis section 3.1.2
    p = force_program({"type": "electrostatic", "epsilon": eps, "voltage": V, "thickness": Tc,
                       "dielectric": 1e-6, "schedule": [[0.0, 1.0], [2.0, 3.0]]})
    k = eps * V**2 / (2 * Tc)
    assert p.electrostatic(0.5) == pytest.approx(k, rel=1e-15)
    assert p.electrostatic(1.5) == 0.0 and p.electrostatic(2.5) == pytest.approx(k)
    assert p.electrostatic(0.0) == 0.0                        # on for t_on < t <= t_off
    assert np.array_equal(p.uniform(0.5), [0, 0])
    assert p.geometry.dielectric == 1e-6 and p.geometry.floor_y == 0.0
    # eq. 3.6 at h = 1 um: k / h^2 = 2.21e10 N m^-3. The thesis quotes f0 = 1.75e9 for these
    # parameters (section 3.1.2), a factor 12.6 (~4 pi) lower; we implement eq. 3.6 as printed.
    assert k / 1e-12 == pytest.approx(2.2135e10, rel=1e-4)
    always = force_program({"type": "electrostatic", "epsilon": eps, "voltage": V,
                            "thickness": Tc})
    assert always.electrostatic(-5.0) == pytest.approx(k)
    assert always.geometry.h_min == pytest.approx(1e-3 * Tc)


def test_sum():
    p = force_program({"type": "sum", "terms": [
        {"type": "constant", "f": [1.0, 2.0]},
        {"type": "rotating", "f0": 1.0, "omega": 0.0},
        {"type": "electrostatic", "epsilon": 1.0, "voltage": 2.0, "thickness": 1.0}]})
    assert np.allclose(p.uniform(3.0), [2.0, 2.0])
    assert p.electrostatic(3.0) == pytest.approx(2.0)
    assert p.geometry is not None
    assert p.spec["type"] == "sum" and len(p.spec["terms"]) == 3


@pytest.mark.parametrize("spec,match", [
    ({"type": "warp"}, "'type' must be one of"),
    ({"f0": 1.0}, "'type' must be one of"),
    ([1, 2], "must be a dict"),
    ({"type": "step"}, "missing required key 'f0'"),
    ({"type": "step", "f0": 1.0, "omega": 2.0}, "unknown key 'omega'"),
    ({"type": "step", "f0": "big"}, "'f0' must be a real number"),
    ({"type": "step", "f0": math.inf}, "'f0' must be finite"),
    ({"type": "step", "f0": 1.0, "direction": [0, 0]}, "'direction' must be a non-zero"),
    ({"type": "step", "f0": 1.0, "direction": [1, 0, 0]}, "'direction' must be a list of two"),
    ({"type": "rotating", "f0": 1.0, "omega": -1.0}, "'omega' must be >= 0"),
    ({"type": "two_stroke", "f1": 1.0, "dt1": 0.0, "dt2": 1.0}, "'dt1' must be > 0"),
    ({"type": "two_stroke", "f1": -1.0, "dt1": 1.0, "dt2": 1.0}, "'f1' must be > 0"),
    ({"type": "two_stroke", "f1": 1.0, "dt1": 1.0, "dt2": 1.0, "direction": [0, 0]},
     "'direction' must be a non-zero"),
    ({"type": "two_stroke", "f1": 1.0, "dt1": 1.0, "dt2": 1.0, "omega": 1.0},
     "unknown key 'omega'"),
    ({"type": "electrostatic", "epsilon": 0.0, "voltage": 1.0, "thickness": 1.0},
     "'epsilon' must be > 0"),
    ({"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": 1.0,
      "dielectric": -1.0}, "'dielectric' must be >= 0"),
    ({"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": 1.0,
      "schedule": [[1.0, 0.5]]}, "'schedule' must be a non-empty list"),
    ({"type": "sum", "terms": []}, "'terms' must be a non-empty list"),
    ({"type": "sum", "terms": [
        {"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": 1.0},
        {"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": 1.0}]},
     "at most one electrostatic"),
])
def test_validation_messages(spec, match):
    with pytest.raises(ValueError, match=match):
        force_program(spec)


def test_program_types_listed():
    assert set(PROGRAM_TYPES) == {"none", "constant", "step", "rotating", "two_stroke",
                                  "electrostatic", "sum"}


# ---------------------------------------------------------------------------------------------
# two-stroke force (thesis section 7.1): values at and around the switch times


def test_two_stroke_values_at_the_switch_times():
    # the chapter-7 actuation: f1 = 4e5 N m^-3 for dt1 = 0.02 s, f2 = 2e5 for dt2 = 0.04 s
    p = force_program({"type": "two_stroke", "f1": 4e5, "dt1": 0.02, "dt2": 0.04})
    assert p.period == pytest.approx(0.06, rel=1e-15)
    assert p.spec["direction"] == [1.0, 0.0] and p.spec["f2"] == pytest.approx(2e5)
    fwd, ret = np.array([4e5, 0.0]), np.array([-2e5, 0.0])
    # switch times as a stepper computes them (t0 + k P + dt1, t0 + (k+1) P, in floats, for
    # 2000 periods): at a switch the force of the stroke that ends there (the load of a
    # backward-Euler step ending at the switch), 1e-6 s later the next stroke's
    for k in range(2000):
        t_ret, t_fwd = k * 0.06 + 0.02, (k + 1) * 0.06
        assert np.array_equal(p.uniform(t_ret), fwd), k
        assert np.array_equal(p.uniform(t_ret + 1e-6), ret), k
        assert np.array_equal(p.uniform(t_fwd), ret), k
        assert np.array_equal(p.uniform(t_fwd + 1e-6), fwd), k
        assert np.array_equal(p.uniform(t_ret - 1e-6), fwd), k
    # an arbitrary forward direction (normalised), a later start
    q = force_program({"type": "two_stroke", "f1": 3.0, "dt1": 1.0, "dt2": 2.0,
                       "direction": [0.0, -2.0], "t0": 0.5})
    assert np.array_equal(q.uniform(0.5), [0, 0]) and np.array_equal(q.uniform(0.2), [0, 0])
    assert np.allclose(q.uniform(1.0), [0.0, -3.0], rtol=1e-15)
    assert np.allclose(q.uniform(2.0), [0.0, 1.5], rtol=1e-15)   # f2 = f1 dt1 / dt2


def test_two_stroke_next_switch():
    p = force_program({"type": "two_stroke", "f1": 4e5, "dt1": 0.02, "dt2": 0.04})
    # walking from switch to switch (each value fed back as a stepper would) gives every
    # switch once, in order, with no sliver between consecutive ones
    t, seen = 0.0, []
    for _ in range(600):
        t = p.next_switch(t)
        seen.append(t)
    seen = np.array(seen)
    k = np.arange(300)
    exact = np.sort(np.concatenate([k * 0.06 + 0.02, (k + 1) * 0.06]))
    assert np.allclose(seen, exact, rtol=0, atol=1e-12)   # round-off of t0 + c P, c ~ 300
    assert np.min(np.diff(seen)) > 0.0199
    # a time a round-off away from a switch counts as the switch (no sliver step)
    for tk in (0.62, 0.62 * (1 + 1e-15), 0.62 * (1 - 1e-15)):
        assert p.next_switch(tk) == pytest.approx(0.66, rel=1e-12)
    # strictly between switches: the next one; before t0: t0
    assert p.next_switch(0.03) == pytest.approx(0.06, rel=1e-15)
    assert p.next_switch(0.061) == pytest.approx(0.08, rel=1e-14)
    q = force_program({"type": "two_stroke", "f1": 1.0, "dt1": 1.0, "dt2": 2.0, "t0": 5.0})
    assert q.next_switch(0.0) == 5.0 and q.next_switch(5.0) == 6.0
    assert q.next_switch(6.5) == 8.0


def test_next_switch_of_the_other_programs():
    assert force_program({"type": "step", "f0": 1.0, "t0": 0.3}).next_switch(0.0) == 0.3
    assert force_program({"type": "step", "f0": 1.0, "t0": 0.3}).next_switch(0.3) == math.inf
    assert force_program({"type": "step", "f0": 1.0}).next_switch(0.0) == math.inf
    assert force_program({"type": "rotating", "f0": 1.0, "omega": 2.0}).next_switch(0.1) \
        == math.inf
    assert force_program(None).next_switch(0.0) == math.inf
    el = {"type": "electrostatic", "epsilon": 1.0, "voltage": 1.0, "thickness": 1.0}
    assert force_program(el).next_switch(0.0) == math.inf                 # always on
    e = force_program({**el, "schedule": [[0.1, 0.2], [0.5, 0.7]]})
    assert [e.next_switch(t) for t in (0.0, 0.1, 0.15, 0.2, 0.6, 0.7)] == \
        [0.1, 0.2, 0.2, 0.5, 0.7, math.inf]
    s = force_program({"type": "sum", "terms": [
        {"type": "two_stroke", "f1": 1.0, "dt1": 1.0, "dt2": 1.0},
        {**el, "schedule": [[0.5, 3.0]]}]})
    assert [s.next_switch(t) for t in (0.0, 0.5, 1.0, 2.0, 3.0)] == [0.5, 1.0, 2.0, 3.0, 4.0]
    assert SWITCH_RTOL <= 1e-6  # a switch is only merged with a time a round-off away


def test_step_controller_lands_exactly_on_the_stop():
    c = StepController(dt=0.007, adaptive=False)
    # from t = 0.014 the stop 0.02 is 0.006 < dt away: the step is shortened to land on it
    t, times = 0.0, []
    for _ in range(3):
        t = c.next_time(t, 0.02)
        times.append(t)
    assert times[:2] == [0.007, 0.014] and times[2] == 0.02  # exactly, not 0.014 + 0.006
    # a stop whose difference from t does not round-trip in floats
    t0, stop = 0.177, 0.761
    assert t0 + (stop - t0) != stop       # 0.7610000000000001: the case being guarded
    assert StepController(dt=1.0).next_time(t0, stop) == stop


def test_step_controller_restarts_after_a_switch():
    c = StepController(dt=1e-3, tolerance=1.0, length_scale=1.0, dt_max=1.0, growth=1.5)
    for _ in range(5):                       # slow motion: the step grows by 2^(4/8) a step
        assert c.accept(1e-9, 1, c.dt)
    assert c.dt == pytest.approx(1e-3 * 2 ** 2.5, rel=1e-12)
    c.restart()                              # the load jumped: back to the first step
    assert c.dt == 1e-3
    c._set(5e-4)
    c.restart()                              # never longer than the current step
    assert c.dt == 5e-4
    fixed = StepController(dt=2e-3, adaptive=False)
    fixed.restart()
    assert fixed.dt == 2e-3


# ---------------------------------------------------------------------------------------------
# a run lands on the switches: the force is not smeared over a step (issue 19)

# a thick short cilium (T = 0.08, L = 0.3) in a unit periodic channel on a 20 x 20 mesh
# (h = 0.05 < T / 1.5); fixed steps of 4 ms do not divide the forward stroke of 10 ms, so only
# landing puts a sample on the switch; the run ends 2.5 ms into the return stroke
TWO_STROKE_SMALL = small_scene(
    scene={"name": "two_stroke_small"}, mesh={"n": [20, 20]}, cilium0={"thickness": 0.08},
    actuation={"type": "two_stroke", "f1": 1e3, "dt1": 0.01, "dt2": 0.02},
    time={"end": 0.0125, "dt": 4e-3, "adaptive": False, "dt_max": 4e-3},
    output={"field_interval": 0.0125, "checkpoint_interval": 0.0125, "plots": False,
            "fields": ["u"]})


def test_run_lands_on_the_stroke_switches(tmp_path):
    from fsi_cutfem.io import read_timeseries
    from fsi_cutfem.scenes.runner import Simulation
    from fsi_cutfem.scenes.schema import load_scene
    scene = load_scene(TWO_STROKE_SMALL)
    s = Simulation(scene, out=tmp_path, progress=False).run()
    assert s["status"] == "finished"
    ts = read_timeseries(tmp_path / "timeseries.csv")
    t, fx = ts["t"], ts["fx"]
    # steps 0.004, 0.008, then shortened to land on the switch to the return stroke at
    # t = dt1 = 0.01 exactly, then to the end 0.0125
    assert t.tolist() == [0.0, 0.004, 0.008, 0.01, 0.0125]
    # backward Euler evaluates the load at the end of a step: every step up to the switch
    # carries +f1, every later one -f2 (the recorded fx is the load of the step ending there)
    assert fx.tolist() == [0.0, 1e3, 1e3, 1e3, -500.0]
    # so the impulse the steps apply is that of the force program, f1 dt1 - f2 (t - dt1):
    # without landing, the step across the switch would carry (f1 + f2) x its part before
    # the switch in the wrong stroke (here 1.5e3 x 2e-3 = 3 N s m^-3 of 8.75)
    impulse = float(np.sum(fx[1:] * np.diff(t)))
    assert impulse == pytest.approx(1e3 * 0.01 - 500.0 * 0.0025, rel=1e-12)
    # the cilium follows the switch: tip moving +x in the step ending at the switch, -x in
    # the next one (the return stroke's load acts from its first step on)
    assert ts["tip_u"][3] > 0 and ts["tip_u"][4] < 0


# ---------------------------------------------------------------------------------------------
# the chapter-7 scene


def test_ch7_newtonian_scene():
    from fsi_cutfem.scenes.schema import load_scene
    s = load_scene(ROOT / "scenes" / "ch7_newtonian.toml")
    a = s["actuation"]
    # thesis section 7.1: 1 mm x 1 mm periodic channel, L x T_c = 0.5 mm x 10 um, eta = 0.1,
    # dt1 = 0.02 s, dt2 = 0.04 s, f1 = 4e5 -> f2 = 2e5 N m^-3, 20 cycles
    assert s["domain"] == {"kind": "channel", "width": 1e-3, "height": 1e-3}
    c = s["cilium"][0]
    assert (c["x"], c["length"], c["thickness"]) == (5e-4, 5e-4, 1e-5)
    assert s["fluid"]["model"] == "newtonian" and s["fluid"]["viscosity"] == 0.1
    assert (a["type"], a["f1"], a["dt1"], a["dt2"]) == ("two_stroke", 4e5, 0.02, 0.04)
    assert a["f2"] == pytest.approx(2e5, rel=1e-15) and a["direction"] == [1.0, 0.0]
    assert a["period"] == pytest.approx(0.06, rel=1e-15)
    assert s["time"]["end"] == pytest.approx(1.2, rel=1e-15)
    # derived R5 = t3 / dt1, R6 = t3 / dt2, t3 = eta / G_s (thesis eqs. 7.1, 7.2)
    t3 = 0.1 / c["modulus"]
    assert a["R5"] == pytest.approx(t3 / 0.02, rel=1e-12)
    assert a["R6"] == pytest.approx(t3 / 0.04, rel=1e-12)
    # the static tip deflection 3 f1 L^4 / (8 G T^2) the scene comment quotes: 0.19 L
    assert 3 * 4e5 * 5e-4**4 / (8 * c["modulus"] * 1e-5**2) / 5e-4 == pytest.approx(0.1875)
    # output frames at every stroke switch (t = k dt1), a checkpoint at every cycle's end
    assert s["output"]["field_interval"] == 0.02
    assert s["output"]["checkpoint_interval"] == a["period"]
    # the f1 sweep of figure 7.6 is a valid override (f2 follows)
    for f1 in (2e5, 3e5, 5e5):
        sw = load_scene(ROOT / "scenes" / "ch7_newtonian.toml", [f"actuation.f1={f1}"])
        assert sw["actuation"]["f2"] == pytest.approx(f1 / 2, rel=1e-15)


def test_two_stroke_R5_R6_keys():
    from fsi_cutfem.scenes.schema import SceneError, load_scene
    s = load_scene(TWO_STROKE_SMALL)
    a = s["actuation"]
    assert a["R5"] == pytest.approx(1.0 / 1e4 / 0.01) and a["R6"] == pytest.approx(5e-3)
    assert load_scene(s) == s                      # derived keys round-trip
    bad = json.loads(json.dumps(TWO_STROKE_SMALL))
    bad["actuation"]["R5"] = 0.5
    with pytest.raises(SceneError, match=r"R5 is derived \(t3 / dt1 = 0.01\)") as info:
        load_scene(bad)
    assert info.value.key == "actuation.R5"
    # R5/R6 belong to two_stroke only; a stale R5 goes with an override of dt1
    rot = {**TWO_STROKE_SMALL, "actuation": {"type": "rotating", "f0": 1.0, "omega": 1.0,
                                             "R6": 1.0}}
    with pytest.raises(SceneError, match="R6 is derived for type 'two_stroke' only"):
        load_scene(rot)
    s2 = load_scene(s, ["actuation.dt1=0.02"])
    assert s2["actuation"]["R5"] == pytest.approx(5e-3)
