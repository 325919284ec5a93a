"""Scene files (TOML) and their validation: every problem is found before computing, all of
them reported at once with the key, the value got and the allowed range."""

import copy
import json
import math
import re
from pathlib import Path

import pytest

from fsi_cutfem.scenes import SCHEMA, SCHEMA_DOC, SceneError, load_scene, validate_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml"))

# a valid minimal scene (the default scene's physics, written as a dict)
BASE = {
    "domain": {"kind": "channel", "width": 1.0, "height": 1.0},
    "mesh": {"n": [76, 58], "band_y": [0.0, 0.6, 3.0]},
    "fluid": {"viscosity": 1.0},
    "cilium": [{"x": 0.5, "length": 0.5, "thickness": 0.02, "modulus": 1e4}],
    "actuation": {"type": "rotating", "f0": 8e3, "R4": 3e-4},
    "time": {"cycles": 2, "dt": 1e-5},
}

TWO_CILIA = {**BASE, "domain": {"kind": "box", "width": 1.5, "height": 1.0},
             "mesh": {"n": [114, 58], "band_y": [0.0, 0.6, 3.0]},
             "cilium": [{"x": 0.5, "length": 0.5, "thickness": 0.02, "modulus": 1e4},
                        {"x": 1.0, "length": 0.5, "thickness": 0.04, "modulus": 1e4}]}


def _edit(fn):
    d = copy.deepcopy(BASE)
    fn(d)
    return d


def _del(table, key):
    return lambda d: d[table].pop(key)


def _set(path, value):
    def f(d):
        node = d
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value
    return f


# (id, scene dict or overrides on BASE, expected .key, phrase in the message)
BAD = [
    # 9. wrong types
    ("n-not-list", ["mesh.n=40"], "mesh.n", "must be a list of integers"),
    ("n-float-items", ["mesh.n=[40.5, 92]"], "mesh.n[0]", "must be an integer"),
    ("viscosity-string", ['fluid.viscosity="1"'], "fluid.viscosity",
     "must be a number (Pa s), got '1'"),
    ("adaptive-int", ["time.adaptive=1"], "time.adaptive", "must be true or false, got 1"),
    ("x-bool", ["cilium.0.x=true"], "cilium[0].x", "must be a number (m), got True"),
    ("kind-unknown", ["domain.kind=pipe"], "domain.kind",
     "must be one of 'channel', 'box', got 'pipe'"),
    ("cilium-not-array", _edit(_set(["cilium"], {"x": 0.5})), "cilium", "array of tables"),
    ("too-many-cilia", _edit(_set(["cilium"], [dict(BASE["cilium"][0], x=0.1 * i + 0.05)
                                                for i in range(9)])), "cilium", "1 to 8"),
    # 10. non-positive / non-finite
    ("viscosity-zero", ["fluid.viscosity=0"], "fluid.viscosity", "must be > 0 (Pa s), got 0.0"),
    ("modulus-negative", ["cilium.0.modulus=-1"], "cilium[0].modulus",
     "must be > 0 (Pa), got -1.0"),
    ("thickness-zero", ["cilium.0.thickness=0"], "cilium[0].thickness", "must be > 0 (m), got 0.0"),
    ("width-nan", ["domain.width=nan"], "domain.width", "must be finite (m), got nan"),
    ("height-inf", ["domain.height=inf"], "domain.height", "must be finite (m), got inf"),
    ("dt-negative", ["time.dt=-1e-5"], "time.dt", "must be > 0 (s)"),
    ("quadrature-range", ["mesh.quadrature_degree=11"], "mesh.quadrature_degree",
     "in [2, 10], got 11"),
    ("newton-rtol-range", ["time.newton_rtol=1"], "time.newton_rtol", "must be in (0, 1)"),
    ("grading-ratio", ["mesh.grading_x=[0.5, 0.5]"], "mesh.grading_x[1]", "ratio must be >= 1"),
    # unknown and missing keys
    ("unknown-key", _edit(_set(["mesh", "nn"], 3)), "mesh.nn", "allowed keys: n, grading_x"),
    ("unknown-cilium-key", _edit(_set(["cilium", 0, "E"], 3)), "cilium[0].E",
     "unknown key 'E' in [cilium]; allowed keys: x, length"),
    ("unknown-table", _edit(_set(["solver"], {"a": 1})), "solver", "unknown table [solver]"),
    ("missing-key", _edit(_del("fluid", "viscosity")), "fluid.viscosity",
     "missing required key 'viscosity'"),
    ("missing-table", _edit(lambda d: d.pop("domain")), "domain",
     "missing required table [domain]"),
    ("missing-end", _edit(_del("time", "cycles")), "time.end", "exactly one of time.cycles"),
    # not implemented
    ("fluid-oldroyd", ["fluid.model=oldroyd_b"], "fluid.model",
     "not yet in cilium scenes (viscoelastic FSI); available here: newtonian, carreau"),
    # fluid models: the keys of the chosen model
    ("carreau-viscosity", ["fluid.model=carreau", "fluid.preset=saliva"], "fluid.viscosity",
     "model 'carreau' has eta_0 / eta_inf instead of 'viscosity'"),
    ("carreau-missing", _edit(lambda d: d.update(fluid={"model": "carreau", "eta_0": 1.0})),
     "fluid.eta_inf", "missing key 'eta_inf' for model 'carreau' (give it, or a preset)"),
    ("carreau-ratio", _edit(lambda d: d.update(fluid={"model": "carreau", "eta_0": 1.0,
                                                      "eta_inf": 2.0, "lambda": 1.0,
                                                      "n": 0.5})),
     "fluid.eta_inf", "eta_inf must be in (0, eta_0 = 1.0]"),
    ("newtonian-carreau-key", ["fluid.eta_0=2.0"], "fluid.eta_0",
     "'eta_0' is a carreau key; it is not allowed for model 'newtonian'"),
    ("carreau-n", ["fluid.n=1.5"], "fluid.n", "must be in (0, 1]"),
    ("carreau-preset", ['fluid.preset="honey"'], "fluid.preset", "must be one of"),
    ("inertia", ["fluid.inertia=true"], "fluid.inertia",
     "fluid.inertia is replaced by fluid.density"),
    ("density", ["fluid.density=-1.0"], "fluid.density", "must be >= 0 (kg m^-3)"),
    ("rigid", ["cilium.0.rigid=true"], "cilium[0].rigid", "not implemented yet"),
    # 1. cilium outside the box
    ("cilium-outside", ["cilium.0.x=0.005", "mesh.grading_x=[0.0, 4.0]"], "cilium[0].x",
     "must lie strictly inside (0, domain.width)"),
    ("cilium-too-long", ["cilium.0.length=1.0"], "cilium[0].length",
     "must be < domain.height = 1.0"),
    # 2. overlapping cilia
    ("cilia-overlap", _edit(_set(["cilium"], [BASE["cilium"][0], dict(BASE["cilium"][0], x=0.51)])),
     "cilium[1].x", "overlapping cilia: cilium[0] and cilium[1] overlap"),
    ("cilia-too-close", _edit(_set(["cilium"], [BASE["cilium"][0],
                                                dict(BASE["cilium"][0], x=0.535)])),
     "cilium[1].x", ">= the larger thickness 0.02"),
    ("cilia-periodic-image", {**copy.deepcopy(BASE), "mesh": {"n": [130, 92]},
                              "cilium": [dict(BASE["cilium"][0], x=0.015),
                                         dict(BASE["cilium"][0], x=0.98)]},
     "cilium[1].x", "across the periodic left/right boundary"),
    # 3. time step vs output intervals
    ("dt-above-field-interval", ["output.field_interval=1e-6"], "time.dt",
     "dt = 1e-05 s must be <= output.field_interval = 1e-06"),
    ("dt-above-checkpoint", ["output.checkpoint_interval=5e-6"], "time.dt",
     "must be <= output.checkpoint_interval = 5e-06"),
    ("dt-max-above-field-interval", ["time.dt_max=0.1"], "time.dt_max",
     "must be <= output.field_interval"),
    ("dt-min-above-dt", ["time.dt_min=1e-4"], "time.dt_min", "must be <= time.dt = 1e-05"),
    ("dt-above-default-dt-max", ["time.dt=0.005"], "time.dt", "must be <= time.dt_max"),
    # 4. cycles without a period; 5. end < dt
    ("cycles-no-period", _edit(_set(["actuation"], {"type": "step", "f0": 4e3})), "time.cycles",
     "give time.end (s) instead"),
    ("end-below-dt", ["time.end=1e-6"], "time.end", "smaller than the step time.dt = 1e-05"),
    ("cycles-end-inconsistent", _edit(_set(["time", "end"], 0.5)), "time.end",
     "give exactly one of time.cycles and time.end"),
    # 6. mesh resolution
    ("mesh-too-coarse", ["mesh.n=[40, 40]"], "mesh.n", "n = [76, 58] would be enough"),
    ("grading-focus-outside", ["mesh.grading_x=[2.0, 4.0]"], "mesh.grading_x",
     "focus must lie in [0, domain.width]"),
    # 7. solid law and tip radius
    ("neo-hookean-modulus-II", ["cilium.0.modulus_II=5"], "cilium[0].modulus_II",
     "'neo_hookean' requires modulus_II = 0"),
    ("mooney-rivlin-no-modulus-II", ["cilium.0.model=mooney_rivlin"], "cilium[0].modulus_II",
     "'mooney_rivlin' requires modulus_II > 0"),
    ("tip-radius", ["cilium.0.tip_radius=0.011"], "cilium[0].tip_radius",
     "(0, thickness/2] = (0, 0.01] m, got 0.011"),
    # 8. flow-rate sections
    ("section-outside", ["metrics.sections=[0.5, 1.0]"], "metrics.sections[1]",
     "strictly inside (0, domain.width) = (0, 1.0) m"),
    # actuation (force_program errors become SceneErrors)
    ("actuation-type", ["actuation.type=wobble"], "actuation.type", "must be one of"),
    ("actuation-unknown-key", ["actuation.f1=2"], "actuation.f1", "unknown key 'f1'"),
    ("actuation-bad-value", ["actuation.f0=nan"], "actuation.f0", "must be finite"),
    ("R4-not-rotating", _edit(_set(["actuation"], {"type": "step", "f0": 1.0, "R4": 1e-3})),
     "actuation.R4", "only allowed for type 'rotating'"),
    ("R4-omega-inconsistent", _edit(_set(["actuation", "omega"], 3.1)), "actuation.R4",
     "give exactly one of omega and R4"),
    ("rotating-no-frequency", _edit(_del("actuation", "R4")), "actuation.omega",
     "needs exactly one of 'omega'"),
    ("period-mismatch", _edit(_set(["actuation", "period"], 0.3)), "actuation.period",
     "must match when given"),
    ("sum-term", _edit(_set(["actuation"], {"type": "sum", "terms": [
        {"type": "step", "f0": 1.0}, {"type": "rotating", "f0": 1.0}]})),
     "actuation.terms[1].omega", "missing required key 'omega'"),
    # tracking
    ("blob-outside", ["tracking.blob=[0.05, 0.5, 0.1]"], "tracking.blob",
     "must lie strictly inside the box"),
    ("blob-on-cilium", ["tracking.blob=[0.55, 0.3, 0.1]"], "tracking.blob", "touches cilium[0]"),
    ("blob-negative-radius", ["tracking.blob=[0.5, 0.8, -0.1]"], "tracking.blob[2]",
     "radius must be > 0"),
    ("particles-outside", ["tracking.particles=[0.1, 1.2, 0.6, 0.8]"], "tracking.particles",
     "must satisfy 0 < x0 < x1 < width"),
    ("particles-on-cilium", ["tracking.particles=[0.4, 0.6, 0.3, 0.4]"], "tracking.particles",
     "overlaps cilium[0]"),
    ("particles-n-zero", ["tracking.particles_n=[0, 10]"], "tracking.particles_n[0]",
     "must be in [1, 100000]"),
    # overrides
    ("override-unknown-key", ["fluid.viscosty=2"], "fluid.viscosty", "unknown key 'viscosty'"),
    ("override-bad-index", ["cilium.1.modulus=1e5"], "cilium[1].modulus", "index 1 out of range"),
    ("override-syntax", ["fluid.viscosity"], "fluid.viscosity",
     "must look like 'dotted.key=value'"),
]


@pytest.mark.parametrize("source, key, phrase", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scene(source, key, phrase):
    with pytest.raises(SceneError) as info:
        if isinstance(source, list):
            load_scene(BASE, source)
        else:
            load_scene(source)
    err = info.value
    assert err.key == key, str(err)
    assert phrase in str(err), str(err)
    assert isinstance(err, ValueError)
    assert err.problems and err.problems[0][0] == key
    assert len(str(err).splitlines()) == 1 + len(err.problems)   # one problem per line


def test_all_problems_reported_at_once():
    with pytest.raises(SceneError) as info:
        load_scene(BASE, ["fluid.viscosity=0", "cilium.0.modulus=-1", "time.adaptive=1",
                          "output.format=png", "metrics.sections=[2.0]"])
    keys = [k for k, _ in info.value.problems]
    assert keys == ["fluid.viscosity", "cilium[0].modulus", "time.adaptive", "output.format",
                    "metrics.sections[0]"]
    assert info.value.key == "fluid.viscosity"
    for k in keys:
        assert k in str(info.value)


def test_file_errors(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "nope.toml")
    assert info.value.key == "<file>" and "nope.toml" in str(info.value)
    assert "not found" in str(info.value)
    bad = tmp_path / "broken.toml"
    bad.write_text("[domain]\nkind = \"channel\"\nwidth = \n")
    with pytest.raises(SceneError) as info:
        load_scene(bad)
    assert info.value.key == "<file>"
    assert "broken.toml" in str(info.value) and "line 3" in str(info.value)


def test_non_utf8_file(tmp_path):
    """A scene file in another encoding is a SceneError naming the file and the byte (it was
    a UnicodeDecodeError: a traceback and exit code 3)."""
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('[scene]\nname = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(SceneError) as info:
        load_scene(bad)
    assert info.value.key == "<file>"
    assert "latin1.toml" in str(info.value) and "not UTF-8" in str(info.value)
    assert "0xe9" in str(info.value)


def test_size_guard(monkeypatch):
    """The validator estimates cells, dofs and memory and refuses a scene that does not fit
    in the memory available (both examples used to pass: the first died in mesh creation
    with MemoryError, the second meshed for minutes), naming the estimate, the key to change
    and the override; scene.allow_large = true lets it through."""
    from fsi_cutfem.scenes import schema
    monkeypatch.setattr(schema, "available_memory_mb", lambda: 16 * 1024.0)
    with pytest.raises(SceneError) as info:
        load_scene(BASE, ["mesh.n=[1000000, 1000000]"])
    msg = str(info.value)
    assert info.value.key == "mesh.n" and len(info.value.problems) == 1
    assert "2e+12 fluid cells" in msg and "GB of memory" in msg and "16 GB are available" in msg
    assert "scene.allow_large = true" in msg and "--allow-large" in msg
    with pytest.raises(SceneError) as info:
        load_scene(BASE, ["cilium.0.cells_across=2000"])
    assert info.value.key == "cilium[0].cells_across"
    assert "2.5e+08 solid cells" in str(info.value)
    s = load_scene(BASE, ["mesh.n=[1000000, 1000000]", "scene.allow_large=true"])
    assert s["scene"]["allow_large"] and load_scene(s) == s
    # the threshold is the estimate itself; no refusal when the memory is unknown
    est = schema.size_estimate(load_scene(BASE))
    assert est["fluid_cells"] == 2 * 76 * 58 and est["dofs"] == est["fluid_dofs"] + est[
        "solid_dofs"]
    monkeypatch.setattr(schema, "available_memory_mb", lambda: est["memory_mb"] * 0.999)
    with pytest.raises(SceneError, match="too large for this machine"):
        load_scene(BASE)
    monkeypatch.setattr(schema, "available_memory_mb", lambda: est["memory_mb"] * 1.001)
    load_scene(BASE)
    monkeypatch.setattr(schema, "available_memory_mb", lambda: None)
    load_scene(BASE, ["mesh.n=[1000000, 1000000]"])
    # tracer particles count too: 1e10 of them
    monkeypatch.setattr(schema, "available_memory_mb", lambda: 16 * 1024.0)
    with pytest.raises(SceneError) as info:
        load_scene({**BASE, "tracking": {"particles": [0.05, 0.15, 0.7, 0.9],
                                          "particles_n": [100000, 100000]}})
    assert info.value.key == "tracking.particles_n"


def test_size_estimate_of_the_default_scene_fits_the_measured_memory():
    """The estimate is an upper fit of benchmarks/memory_model.py's measurements (its JSON
    holds each case's peak / estimate); the fluid dof count is exact (checked against a
    built simulation in test_runner.py)."""
    from fsi_cutfem.scenes.schema import size_estimate
    res = json.loads((ROOT / "results" / "memory_model.json").read_text())
    for c in res["cases"]:
        sc = load_scene(ROOT / "scenes" / "default.toml", c["sets"])
        est = size_estimate(sc, ranks=c["ranks"])
        assert est["fluid_dofs"] == c["fluid_dofs"], c["sets"]
        assert c["solid_dofs"] <= est["solid_dofs"] <= 2 * c["solid_dofs"], c["sets"]
        # peak of all ranks (ranks x the larger rank's peak) below the estimate
        assert c["ranks"] * c["rss_peak_mb"] <= est["memory_mb"], c["sets"]


def _scene_numbers():
    """(key path, field) of every numeric key of the schema."""
    for t in SCHEMA:
        for f in t.fields:
            if f.type in ("float", "int", "float_list", "int_list"):
                yield t, f


@pytest.mark.parametrize("value", [1e308, -1e308, 10 ** 400, 10 ** 19, 1e-308, 5e-324],
                         ids=["1e308", "-1e308", "10^400", "10^19", "1e-308", "denormal"])
def test_gigantic_values_do_not_crash_the_validator(value):
    """Every numeric key set to an extreme value (JSON allows integers beyond the float
    range): the validator answers with a SceneError or a valid scene whose every number is
    finite, quickly; before, some of these raised OverflowError, MemoryError (a 7 PiB array
    for the resolution check) or ValueError, and derived values (omega, period) became inf."""
    import time
    base = copy.deepcopy(BASE)
    base["tracking"] = {"blob": [0.2, 0.8, 0.05], "particles": [0.05, 0.15, 0.7, 0.9]}
    cases = []
    for t, f in _scene_numbers():
        d = copy.deepcopy(base)
        node = d[t.name][0] if t.array else d.setdefault(t.name, {})
        node[f.name] = [value] * (f.length or 1) if f.type.endswith("list") else value
        cases.append((f"{t.name}.{f.name}", d))
    d = copy.deepcopy(base)
    d["actuation"]["f0"] = value  # a free-form force-program key
    cases.append(("actuation.f0", d))
    for key, d in cases:
        t0 = time.perf_counter()
        try:
            s = load_scene(d)
        except SceneError:
            pass
        else:
            assert all(math.isfinite(v) for v in _numbers(s)), key
        assert time.perf_counter() - t0 < 5.0, key  # measured < 0.05 s each


def test_defaults_filled():
    s = load_scene(BASE)
    assert s["scene"] == {"name": "scene", "description": "", "allow_large": False}
    assert s["mesh"]["quadrature_degree"] == 4
    assert s["fluid"] == {"model": "newtonian", "viscosity": 1.0, "kappa": 1.0,
                          "kappa_viscosity": "zero_shear", "inertia": False,
                          "density": 0.0, "inertia_scheme": "bdf2",
                          "interface_scheme": "conservative"}
    c = s["cilium"][0]
    assert c["tip_radius"] == 0.01 and c["model"] == "neo_hookean" and c["modulus_II"] == 0.0
    assert c["cells_across"] == 3 and c["rigid"] is False
    t = s["time"]
    period = 1 / 3
    assert t["adaptive"] is True and t["tolerance"] == 0.05
    assert t["max_newton"] == 12 and t["newton_rtol"] == 1e-6
    assert t["dt_min"] == pytest.approx(1e-8, rel=1e-15)
    assert t["dt_max"] == pytest.approx(period / 100, rel=1e-15)
    o = s["output"]
    assert o["dir"] == "output/scene" and o["format"] == "vtk" and o["plots"] is True
    assert o["fields"] == ["u", "p", "vorticity", "shear_rate"]
    assert o["field_interval"] == pytest.approx(period / 20, rel=1e-15)
    assert o["checkpoint_interval"] == pytest.approx(5 * period / 20, rel=1e-15)
    assert o["checkpoint_wall_interval"] == 300.0
    assert s["metrics"] == {"sections": [0.25], "periodicity_tolerance": 1e-2}
    ungraded = copy.deepcopy(BASE)
    ungraded["mesh"] = {"n": [130, 80]}
    assert "grading_x" not in load_scene(ungraded)["mesh"]     # optional, no default
    json.dumps(s)                       # JSON-serialisable
    assert isinstance(s["cilium"][0]["modulus"], float) and isinstance(t["cycles"], float)


def test_no_period_defaults():
    s = load_scene({**BASE, "actuation": {"type": "step", "f0": 4e3},
                    "time": {"end": 0.01, "dt": 1e-5}})
    assert "period" not in s["actuation"] and "R4" not in s["actuation"]
    assert s["actuation"] == {"type": "step", "f0": 4e3, "direction": [1.0, 0.0], "t0": 0.0}
    assert s["output"]["field_interval"] == pytest.approx(0.01 / 20, rel=1e-15)
    assert s["time"]["dt_max"] == pytest.approx(0.01 / 50, rel=1e-15)
    # the default dt_max is at most the output interval
    s = load_scene({**BASE, "actuation": {"type": "step", "f0": 4e3},
                    "time": {"end": 1.0, "dt": 1e-5}, "output": {"field_interval": 0.01}})
    assert s["time"]["dt_max"] == 0.01                       # not end/50 = 0.02


def test_R4_to_omega_exact():
    s = load_scene(BASE)        # R4 = 3e-4, G = 1e4, eta = 1
    a = s["actuation"]
    assert a["omega"] == 3.0 and a["R4"] == 3e-4
    assert a["period"] == 1 / 3.0
    # omega given: R4 = omega eta / G added; the first cilium's modulus is used
    s = load_scene(TWO_CILIA, ["actuation.omega=6.0", "cilium.1.modulus=5e3",
                               "fluid.viscosity=2.0"])
    assert s["actuation"]["omega"] == 6.0
    assert s["actuation"]["R4"] == pytest.approx(6.0 * 2.0 / 1e4, rel=1e-15)
    # both given and consistent: accepted
    load_scene({**BASE, "actuation": {"type": "rotating", "f0": 8e3, "R4": 3e-4, "omega": 3.0}})


def test_cycles_to_end():
    s = load_scene(BASE)
    assert s["time"]["cycles"] == 2.0
    assert s["time"]["end"] == pytest.approx(2 / 3, rel=1e-15)
    ts = load_scene({**BASE, "actuation": {"type": "two_stroke", "f1": 1e3, "dt1": 0.1,
                                           "dt2": 0.2}})
    assert ts["actuation"]["period"] == pytest.approx(0.3, rel=1e-15)
    assert ts["actuation"]["f2"] == pytest.approx(500.0, rel=1e-12)
    assert ts["time"]["end"] == pytest.approx(0.6, rel=1e-15)


def test_overrides():
    s = load_scene(TWO_CILIA, ["cilium.1.modulus=1e5", "actuation.R4=1e-3", "mesh.n.1=100",
                               "scene.name=sweep_a", "output.fields=['u', 'p']"])
    assert s["cilium"][1]["modulus"] == 1e5 and s["cilium"][0]["modulus"] == 1e4
    assert s["actuation"]["R4"] == 1e-3 and s["actuation"]["omega"] == 10.0
    assert s["mesh"]["n"] == [114, 100]
    assert s["scene"]["name"] == "sweep_a" and s["output"]["dir"] == "output/sweep_a"
    assert s["output"]["fields"] == ["u", "p"]
    # end replaces cycles (and vice versa); omega replaces R4
    s = load_scene(BASE, ["time.end=0.5", "actuation.omega=2"])
    assert "cycles" not in s["time"] and s["time"]["end"] == 0.5
    assert s["actuation"]["omega"] == 2.0 and s["actuation"]["R4"] == pytest.approx(2e-4)
    # the input is not modified
    before = copy.deepcopy(BASE)
    load_scene(BASE, ["fluid.viscosity=3"])
    assert BASE == before
    # several bad overrides are all reported
    with pytest.raises(SceneError) as info:
        load_scene(BASE, ["nosuch.key=1", "cilium.0.colour=red", "fluid.viscosity=0"])
    assert [k for k, _ in info.value.problems] == ["nosuch.key", "cilium[0].colour",
                                                   "fluid.viscosity"]


def test_resolution_hint_is_enough():
    with pytest.raises(SceneError) as info:
        load_scene(TWO_CILIA, ["mesh.n=[40, 40]"])
    m = re.search(r"n = \[(\d+), (\d+)\] would be enough", str(info.value))
    assert m, str(info.value)
    nx, ny = int(m[1]), int(m[2])
    load_scene(TWO_CILIA, [f"mesh.n=[{nx}, {ny}]"])                 # enough ...
    for bad in ([nx - 1, ny], [nx, ny - 1]):                         # ... and the smallest
        with pytest.raises(SceneError, match="does not resolve"):
            load_scene(TWO_CILIA, [f"mesh.n={bad}"])


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_shipped_scenes_load_and_round_trip(path, tmp_path):
    s = load_scene(path)
    assert s["scene"]["name"] == path.stem
    assert load_scene(s) == s
    assert validate_scene(s) == s
    # the run's scene.json is a valid input too
    js = tmp_path / "scene.json"
    js.write_text(json.dumps(s))
    assert load_scene(js) == s
    assert all(math.isfinite(v) for v in _numbers(s))


def test_shipped_scenes_present():
    names = {p.name for p in SCENES}
    mixing = {f"mixing_{c}.toml" for c in ("A1", "A2", "A3", "A4", "B2", "B3", "C1", "C2", "C3")}
    assert {"default.toml", "step_force.toml", "rotating_sweep.toml"} | mixing <= names
    d = load_scene(ROOT / "scenes" / "default.toml")
    assert d["actuation"]["omega"] == 3.0 and d["time"]["end"] == pytest.approx(2 / 3)
    # the R4 sweep's base is the default scene run for 4 cycles: same mesh, physics and step
    # control (an unset step tolerance once fell back to the schema default, 15x smaller); only
    # its first step is 1e-4 s instead of 2e-4 s, so that it stays below period/100 up to
    # R4 = 1e-2 (dt_min follows it)
    sw = load_scene(ROOT / "scenes" / "rotating_sweep.toml")
    for key in ("domain", "mesh", "fluid", "cilium", "actuation", "boundary"):
        assert sw.get(key) == d.get(key), key
    assert sw["time"]["dt"] == 1e-4
    load_scene(ROOT / "scenes" / "rotating_sweep.toml", ["actuation.R4=1e-2"])  # valid
    strip = ("cycles", "end", "dt", "dt_min")
    assert ({k: v for k, v in sw["time"].items() if k not in strip}
            == {k: v for k, v in d["time"].items() if k not in strip})
    assert sw["time"]["cycles"] == 4
    st = load_scene(ROOT / "scenes" / "step_force.toml")
    assert st["time"]["end"] == pytest.approx(20 * 1.0 / (4e3 * 0.5), rel=1e-12)
    # thesis tables 5.1-5.3: moduli in f0 L (f0 L = 4e3 Pa), thicknesses in L, R4 from the
    # left cilium
    for case, (G2, T2, R4) in {"A4": (2500 * 4e3, 0.04 * 0.5, 3e-4),
                               "B3": (2.5 * 4e3, 0.08 * 0.5, 3e-4),
                               "C2": (2.5 * 4e3, 0.06 * 0.5, 1e-3)}.items():
        mb = load_scene(ROOT / "scenes" / f"mixing_{case}.toml")
        assert mb["domain"]["kind"] == "box" and len(mb["cilium"]) == 2
        left, right = mb["cilium"]
        assert (left["modulus"], left["thickness"]) == (1e4, 0.02)
        assert right["modulus"] == pytest.approx(G2) and right["thickness"] == pytest.approx(T2)
        assert mb["actuation"]["R4"] == R4 and mb["actuation"]["omega"] == pytest.approx(R4 * 1e4)
        assert mb["tracking"]["blob"] == [0.75, 0.6, 0.1]


def test_round_trip_variants():
    for src in (BASE, TWO_CILIA,
                {**BASE, "actuation": {"type": "two_stroke", "f1": 1e3, "dt1": 0.1, "dt2": 0.2}},
                {**BASE, "actuation": {"type": "rotating", "f0": 1.0, "omega": 0.0},
                 "time": {"end": 0.1, "dt": 1e-4, "adaptive": False}},
                {**BASE, "actuation": {"type": "electrostatic", "epsilon": 1e-11,
                                       "voltage": 100.0, "thickness": 0.02},
                 "time": {"end": 0.1, "dt": 1e-4}}):
        s = load_scene(src)
        assert load_scene(s) == s
        assert json.loads(json.dumps(s)) == s


def test_schema_doc_covers_every_key():
    for table in SCHEMA:
        assert (f"[[{table.name}]]" if table.array else f"[{table.name}]") in SCHEMA_DOC
        for f in table.fields:
            assert re.search(rf"^  {re.escape(f.name)} \(", SCHEMA_DOC, re.M), f.name
    readme = (ROOT / "scenes" / "README.md").read_text()
    assert SCHEMA_DOC.strip() in readme, "scenes/README.md is out of date with SCHEMA_DOC"
    for p in SCENES:
        assert p.name in readme


def _numbers(v):
    if isinstance(v, dict):
        for x in v.values():
            yield from _numbers(x)
    elif isinstance(v, list):
        for x in v:
            yield from _numbers(x)
    elif isinstance(v, float):
        yield v


def test_carreau_scene_from_preset_key_by_key():
    """A saliva preset fills the carreau keys not given; R4 uses eta_0 (the viscosity of the
    time scale t3 = eta_0 / G_s); the model built from the scene is the validated one."""
    from fsi_cutfem.scenes.schema import fluid_model
    sc = copy.deepcopy(BASE)
    sc["fluid"] = {"model": "carreau", "preset": "saliva", "eta_0": 50.0}
    v = validate_scene(sc)
    fl = v["fluid"]
    assert (fl["eta_0"], fl["eta_inf"], fl["lambda"], fl["n"]) == (50.0, 1e-3, 100.0, 0.2)
    assert "kappa" not in fl and fl["kappa_viscosity"] == "zero_shear"
    m = fluid_model(v)
    assert (m.name, m.eta_0, m.kappa) == ("carreau", 50.0, "zero_shear")
    # omega = R4 G_s / eta_0
    assert v["actuation"]["omega"] == pytest.approx(3e-4 * 1e4 / 50.0)
    # the validated scene is itself a valid scene and loads to the same dict
    assert validate_scene(v) == v


def _refined(**mesh):
    return _edit(lambda d: d["mesh"].update(mesh))


def test_refine_keys_validated():
    """mesh.refine_levels in [0, 4] (default 0 = off); refine_width (m) required and > 0 when
    refine_levels > 0; the errors name the key."""
    s = load_scene(BASE)
    assert s["mesh"]["refine_levels"] == 0 and "refine_width" not in s["mesh"]
    s = load_scene(_refined(refine_levels=2, refine_width=0.01))
    assert s["mesh"]["refine_levels"] == 2 and s["mesh"]["refine_width"] == 0.01
    assert load_scene(s) == s
    # a width without levels is accepted (and ignored): sweeps over refine_levels include 0
    load_scene(_refined(refine_levels=0, refine_width=0.01))
    with pytest.raises(SceneError) as info:
        load_scene(_refined(refine_levels=1))
    assert info.value.key == "mesh.refine_width" and len(info.value.problems) == 1
    assert "required when mesh.refine_levels = 1 > 0" in str(info.value)
    for w in (0.0, -0.01):
        with pytest.raises(SceneError) as info:
            load_scene(_refined(refine_levels=1, refine_width=w))
        assert info.value.key == "mesh.refine_width" and len(info.value.problems) == 1
        assert "must be > 0" in str(info.value)
    for lv in (-1, 5):
        with pytest.raises(SceneError) as info:
            load_scene(_refined(refine_levels=lv, refine_width=0.01))
        assert info.value.key == "mesh.refine_levels" and "[0, 4]" in str(info.value)
    with pytest.raises(SceneError) as info:
        load_scene(_refined(refine_levels=1.5, refine_width=0.01))
    assert info.value.key == "mesh.refine_levels"
    # overrides reach the keys
    s = load_scene(BASE, ["mesh.refine_levels=1", "mesh.refine_width=0.02"])
    assert s["mesh"]["refine_levels"] == 1


def test_size_estimate_grows_with_refine_levels(monkeypatch):
    """The estimate adds an upper bound of the cells and dofs the band refinement creates:
    levels = 0 leaves it unchanged, each level adds more (about 4x the band), a wider band
    more; the size guard can name mesh.refine_levels. (test_runner.py checks the bound
    against a refined mesh.)"""
    from fsi_cutfem.scenes import schema
    e0 = schema.size_estimate(load_scene(BASE))
    assert e0["refine_added_cells"] == 0 and e0["fluid_cells"] == e0["fluid_cells_coarse"]
    assert schema.size_estimate(load_scene(_refined(refine_levels=0, refine_width=0.05))) == e0
    ests = [schema.size_estimate(load_scene(_refined(refine_levels=k, refine_width=0.01)))
            for k in range(5)]
    for a, b in zip(ests, ests[1:]):
        assert b["fluid_cells"] > a["fluid_cells"] and b["fluid_dofs"] > a["fluid_dofs"]
        assert b["memory_mb"] > a["memory_mb"]
    band = ests[1]["refine_band_cells"]
    assert band > 0 and all(e["refine_band_cells"] == band for e in ests[1:])
    for k, e in enumerate(ests):
        assert e["refine_added_cells"] == (4 ** k - 1) * band
        assert e["fluid_cells"] == e0["fluid_cells"] + e["refine_added_cells"]
    wide = schema.size_estimate(load_scene(_refined(refine_levels=2, refine_width=0.1)))
    assert wide["refine_band_cells"] > band
    # the band of a cilium near a periodic side is wrapped, not lost
    near = copy.deepcopy(_refined(refine_levels=2, refine_width=0.1))
    near["cilium"][0]["x"] = 0.05
    assert schema.size_estimate(load_scene(near))["refine_band_cells"] >= \
        wide["refine_band_cells"] * 0.9
    assert ests[4]["largest"] == "mesh.refine_levels"
    monkeypatch.setattr(schema, "available_memory_mb",
                        lambda: 0.5 * (ests[3]["memory_mb"] + ests[4]["memory_mb"]))
    load_scene(_refined(refine_levels=3, refine_width=0.01))
    with pytest.raises(SceneError) as info:
        load_scene(_refined(refine_levels=4, refine_width=0.01))
    assert info.value.key == "mesh.refine_levels"
    assert "of the band refinement" in str(info.value)
