"""Actuation force programs (issue 5): step (5.1), rotating (5.2), two-stroke (7.1),
electrostatic (3.6), sums; validation messages name the key and the allowed range."""

import math

import numpy as np
import pytest

from fsi_cutfem.actuation import PROGRAM_TYPES, ForceProgram, force_program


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
