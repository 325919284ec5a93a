"""Documentation: the measured tables in results/README.md are what the generator writes from
results/*.json now, the generator survives odd files, and the Sphinx site builds without a
warning."""

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tables():
    spec = importlib.util.spec_from_file_location("results_tables",
                                                  ROOT / "scripts" / "results_tables.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["results_tables"] = mod        # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_results_readme_is_current():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "results_tables.py"), "--check"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.stdout + r.stderr
                               + "\nregenerate: .venv/bin/python scripts/results_tables.py")


def test_results_tables_survive_odd_files(tmp_path):
    """Missing files, missing keys, unreadable and unknown files: a page, never a crash."""
    (tmp_path / "cylinder_convergence.json").write_text(json.dumps({"gw_modified": {"h": [1]}}))
    (tmp_path / "r4_sweep.json").write_text(json.dumps({"cases": [{"R4": 1e-3}], "checks": 3}))
    (tmp_path / "cilia_mixing.json").write_text(json.dumps([1, 2, 3]))
    (tmp_path / "step_force.json").write_text("{not json")
    (tmp_path / "brand_new_study.json").write_text(json.dumps({"answer": 42, "nested": {}}))
    (tmp_path / "shear_thinning.json").write_text(json.dumps({
        "channel": {"h": [0.1, 0.05], "err_u": [1e-3, 2.5e-4], "rate": 2.0,
                    "tilted": {"h": [0.1, 0.05], "err_u": [2e-3, 5e-4], "rate": 2.0,
                               "angle_deg": 20.0}},
        "newton": {"1": [1.0, 1e-3, 1e-9], "1000": [1.0, 0.1, 1e-4, 1e-10]},
        "kappa": {"accurate_factor_range": {"1000": {"local": [0.1, 10.0]}}},
        "cost_ratio": 1.25, "newton_ratio": 1.1,
        "cost": {"carreau": {"steps": 10, "newton_per_step": 3.0, "seconds_per_step": 2.0}},
        "scaling": {"collapse_spread": 0.03, "u0_scaled_spread": 0.01}}))
    (tmp_path / "cylinder_kappa.json").write_text(json.dumps({"h": 0.1}))
    mod = _tables()

    def broken(d):
        raise ValueError("a table that cannot be built")

    kappa = next(s for s in mod.STUDIES if s.name == "cylinder_kappa")
    kappa.render = broken
    text = mod.generate(tmp_path)
    assert "Not measured yet: run `.venv/bin/python benchmarks/cut_quadrature.py`" in text
    assert "Could not read the file" in text                       # step_force.json
    assert "the table could not be built: ValueError" in text      # cylinder_kappa
    assert "| `h` | 0.1 |" in text                                 # ... and its keys instead
    assert "| `gw_modified` | 1 | n/a |" in text                   # missing keys
    assert "## Mixing by two cilia" in text                        # a list, not an object
    assert "Other: brand_new_study" in text and "| `answer` | 42 |" in text
    assert "| tilted (cut walls) | 0.05 | 0.0005 | 2 | 20 |" in text
    assert "| carreau | 10 | 3 | 2 |" in text
    # and back to the real folder: the module keeps no state from the call above
    mod = _tables()
    assert mod.generate() == (ROOT / "results" / "README.md").read_text()


def test_check_mode_detects_a_stale_page(tmp_path):
    shutil.copy(ROOT / "results" / "cylinder_kappa.json", tmp_path)
    script = str(ROOT / "scripts" / "results_tables.py")

    def run(*a):
        return subprocess.run([sys.executable, script, "--results", str(tmp_path), *a],
                              capture_output=True, text=True, timeout=120)

    assert run("--check").returncode == 1                          # no README.md yet
    assert run().returncode == 0
    assert run("--check").returncode == 0
    (tmp_path / "README.md").write_text((tmp_path / "README.md").read_text() + "edited\n")
    assert run("--check").returncode == 1


def test_docs_site_builds_without_warnings(tmp_path):
    """``bash scripts/docs.sh`` minus the bootstrap: Sphinx with -W (about 15 s)."""
    if importlib.util.find_spec("sphinx") is None:
        pytest.skip("sphinx is not installed: bash scripts/bootstrap.sh installs the docs extra "
                    "(or .venv/bin/pip install -e '.[test,docs]')")
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"),
                        str(tmp_path / "html")],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-6000:]
    html = tmp_path / "html"
    api = (html / "api.html").read_text()
    for name in ("fsi_cutfem.fluid.CutStokes", "fsi_cutfem.solvers.MonolithicFSI",
                 "fsi_cutfem.solvers.MBFMSolver", "fsi_cutfem.forms.rheology.Carreau",
                 "fsi_cutfem.assembly.integration.FluidMeasure",
                 "fsi_cutfem.assembly.CutIntegration", "fsi_cutfem.geometry.box_mesh",
                 "fsi_cutfem.geometry.conforming.conforming_mesh",
                 "fsi_cutfem.geometry.conforming.Circle", "fsi_cutfem.geometry.conforming.Polygon",
                 "fsi_cutfem.geometry.conforming.Cilium", "fsi_cutfem.cut.Cutter",
                 "fsi_cutfem.metrics.SectionFlux", "fsi_cutfem.scenes.load_scene",
                 "fsi_cutfem.io.FieldWriter"):
        assert f'id="{name}"' in api, name
    # every literate demo (jupytext header) is a tutorial page, with its source not executed
    demos = [p for p in (ROOT / "demos").glob("*.py")
             if p.read_text().startswith("# ---\n# jupyter:")]
    assert demos
    for p in demos:
        assert (html / "_generated" / "tutorials" / f"{p.stem}.html").exists(), p.name
    for page in ("overview", "scenes", "results"):
        assert (html / "_generated" / f"{page}.html").exists(), page
