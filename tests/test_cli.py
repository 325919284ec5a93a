"""Run folders, restarts and the command line's first contact: a run folder is never mixed
with another run, a killed run loses minutes (wall-clock checkpoints), a finished run is left
alone, bad inputs exit with their own code and a message."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fsi_cutfem.cli import EXIT_CODES, UsageError, exit_code, main
from fsi_cutfem.io.timeseries import read_timeseries, read_timeseries_meta
from fsi_cutfem.scenes.runner import (NumericalFailure, RunFolderError, Simulation,
                                      fresh_folder_problem)
from fsi_cutfem.scenes.schema import SceneError, load_scene

from scenes_small import small_scene

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).parent / "fsi-cutfem"

# A tiny channel scene (the small scene of test_runner.py without tracking): a thick short
# cilium on a 32 x 32 mesh, a few adaptive steps to t = 0.004 s, a checkpoint at the end.
TINY = small_scene(
    scene={"name": "tiny"},
    time={"end": 0.004, "dt": 1e-3, "adaptive": True, "tolerance": 0.5, "dt_max": 2e-3},
    output={"field_interval": 0.002, "checkpoint_interval": 0.004, "plots": False,
            "fields": ["u"]})


def _tiny(**over):
    sc = json.loads(json.dumps(TINY))
    for k, v in over.items():
        a, b = k.split("__")
        sc[a][b] = v
    return sc


def _write(path: Path, scene: dict) -> Path:
    path.write_text(json.dumps(scene))
    return path


def _snapshot(folder: Path) -> dict:
    """Every file below folder: (bytes, mtime in ns)."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _clean_env():
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI", "MPI", "HYDRA", "OMPI"))}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


#: simulated times of the checkpoints the finished fixture's run wrote
CHECKPOINTS: list[float] = []


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run (made once; tests copy it); records its checkpoint times."""
    out = tmp_path_factory.mktemp("finished") / "run"
    sim = Simulation(load_scene(TINY), out=out, progress=False)
    write = sim._checkpoint

    def spy(*a, **k):
        CHECKPOINTS.append(sim.fsi.t)
        return write(*a, **k)
    sim._checkpoint = spy
    s = sim.run()
    assert s["status"] == "finished"
    return out


def test_checkpoint_after_the_first_output(finished):
    """Besides every checkpoint_interval (here 0.004 s = the end), a checkpoint follows the
    first field output (0.002 s), so a short run has one early (the wall-clock interval,
    300 s, is not reached in this run)."""
    assert CHECKPOINTS == pytest.approx([0.002, 0.004], rel=1e-12)


def _copy(src: Path, dst: Path) -> Path:
    import shutil
    shutil.copytree(src, dst)
    return dst


def test_run_id_in_every_record(finished):
    """One id per run, in run.json, the checkpoint, the summary and the time series (whose
    readers skip the comment line)."""
    rid = json.loads((finished / "run.json").read_text())["run_id"]
    assert len(rid) > 20
    assert json.loads((finished / "summary.json").read_text())["run_id"] == rid
    assert json.loads((finished / "checkpoint" / "meta.json").read_text())["run_id"] == rid
    assert read_timeseries_meta(finished / "timeseries.csv") == {"run_id": rid}
    assert (finished / "timeseries.csv").read_text().splitlines()[0] == f"# run_id={rid}"
    ts = read_timeseries(finished / "timeseries.csv")
    assert ts["t"][0] == 0.0 and ts["t"][-1] == pytest.approx(0.004, rel=1e-12)
    # numpy reads it with the comment line skipped, as the module docstring says
    arr = np.genfromtxt(finished / "timeseries.csv", delimiter=",", names=True, skip_header=1)
    assert np.array_equal(arr["t"], ts["t"])


def test_run_refuses_an_existing_run_folder(finished, tmp_path, capsys):
    """A run from t = 0 into a folder holding a run is refused (exit 4) and changes nothing;
    --overwrite empties the folder first (the old frames and checkpoint go), with a new run
    id; a non-empty folder that is not a run folder is refused even with --overwrite."""
    folder = _copy(finished, tmp_path / "run")
    old_id = json.loads((folder / "run.json").read_text())["run_id"]
    (folder / "frames" / "stale_00099.vtu").write_text("old")  # a file the new run would not
    before = _snapshot(folder)
    scene = _write(tmp_path / "tiny.json", TINY)
    with pytest.raises(RunFolderError, match="already holds a run"):
        Simulation(load_scene(TINY), out=folder, progress=False).run()
    assert main(["run", str(scene), "--out", str(folder)]) == 4
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--overwrite" in err and "resume" in err
    assert _snapshot(folder) == before
    # --overwrite: the folder is emptied, then the new run writes it (stopped after one step)
    assert main(["run", str(scene), "--out", str(folder), "--overwrite",
                 "--stop-after", "1"]) == 130
    assert not (folder / "frames" / "stale_00099.vtu").exists()
    meta = json.loads((folder / "checkpoint" / "meta.json").read_text())
    new_id = json.loads((folder / "run.json").read_text())["run_id"]
    assert new_id != old_id and meta["run_id"] == new_id and meta["step"] == 1
    assert read_timeseries(folder / "timeseries.csv")["step"].tolist() == [0, 1]
    # not a run folder: refused, nothing deleted
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    assert main(["run", str(scene), "--out", str(other), "--overwrite"]) == 4
    assert "holds no run" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    # an empty existing folder is fine
    empty = tmp_path / "empty"
    empty.mkdir()
    assert fresh_folder_problem(empty) is None and fresh_folder_problem(tmp_path / "new") is None


def test_resume_refuses_a_checkpoint_of_another_run(finished, tmp_path, capsys, caplog):
    """The defect: a run folder with another run's checkpoint (the old code left it there
    when a run was started into an existing folder) was resumed into the new time series.
    Now resume compares the run ids and refuses (exit 4), changing nothing. A folder written
    before run ids existed resumes, with a warning."""
    import shutil
    a = tmp_path / "a"
    assert Simulation(load_scene(TINY), out=a, progress=False, stop_after=1).run()[
        "status"] == "interrupted"
    b = _copy(finished, tmp_path / "b")
    (b / "summary.json").unlink()  # as if killed before its end
    shutil.rmtree(b / "checkpoint")
    shutil.copytree(a / "checkpoint", b / "checkpoint")  # a's checkpoint in b's folder
    before = _snapshot(b)
    with pytest.raises(RunFolderError, match="another run"):
        Simulation(load_scene(TINY), out=b, progress=False).run(resume=True)
    assert main(["resume", str(b)]) == 4
    assert "belongs to another run" in capsys.readouterr().err
    assert _snapshot(b) == before
    # a folder from before run ids (no run.json, no ids): resumes with a warning
    (a / "run.json").unlink()
    meta = json.loads((a / "checkpoint" / "meta.json").read_text())
    del meta["run_id"]
    (a / "checkpoint" / "meta.json").write_text(json.dumps(meta))
    lines = (a / "timeseries.csv").read_text().splitlines(keepends=True)
    (a / "timeseries.csv").write_text("".join(lines[1:]))
    with caplog.at_level("WARNING", logger="fsi_cutfem"):
        s = Simulation(load_scene(TINY), out=a, progress=False).run(resume=True)
    assert s["status"] == "finished"
    assert "before run ids existed" in caplog.text
    ref = read_timeseries(finished / "timeseries.csv")
    got = read_timeseries(a / "timeseries.csv")
    assert np.array_equal(ref["step"], got["step"])
    # the resumed run equals the uninterrupted one (1e-10: test_runner.py's resume bound)
    assert np.max(np.abs(ref["tip_x"] - got["tip_x"])) <= 1e-10 * np.max(np.abs(ref["tip_x"]))


def test_resume_of_a_finished_run_changes_nothing(finished, tmp_path, capsys):
    """Before: resume rewrote summary.json (and appended to run.log). Now it says the run is
    finished and how to continue it, exits 0 and touches no file."""
    folder = _copy(finished, tmp_path / "run")
    before = _snapshot(folder)
    time.sleep(0.01)  # a rewrite would get a later mtime
    assert main(["resume", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "is finished" in out and "--cycles N" in out and "--end T" in out
    assert _snapshot(folder) == before
    s = Simulation(load_scene(TINY), out=folder, progress=False).run(resume=True)
    assert s == json.loads((folder / "summary.json").read_text())
    assert _snapshot(folder) == before


def test_killed_run_resumes_from_its_wall_clock_checkpoint(finished, tmp_path):
    """A run killed by SIGKILL (the machine, a time limit) before its first output: the
    wall-clock checkpoint (here after every step: interval 1 ms) lets resume continue it, and
    the result equals the uninterrupted run (the finished fixture: the same scene, as the
    wall interval does not change the steps). Before, the first checkpoint came at the first
    checkpoint_interval of simulated time (here the end), so the killed run had none."""
    sc = _tiny(output__checkpoint_wall_interval=1e-3)
    path = _write(tmp_path / "kill.json", sc)
    run = tmp_path / "killed"
    p = subprocess.Popen([str(EXE), "run", str(path), "--out", str(run)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_clean_env())
    meta = run / "checkpoint" / "meta.json"
    deadline = time.monotonic() + 300
    while not meta.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)  # (a step takes > 0.2 s: the kill comes within the next one)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL, p.stderr.read().decode()[-2000:]
    ck = json.loads(meta.read_text())
    # killed mid-run, after the first step's checkpoint, before the first output at 0.002 s
    assert ck["step"] == 1 and ck["t"] < 0.002
    assert not (run / "summary.json").exists()
    assert main(["resume", str(run)]) == 0
    a, b = read_timeseries(finished / "timeseries.csv"), read_timeseries(run / "timeseries.csv")
    assert np.array_equal(a["step"], b["step"])
    # same steps from the same state: equal up to the round-off of a different summation
    # order; 1e-10 relative as test_runner.py's resume tests
    for k in ("t", "tip_x", "tip_y", "Q_right"):
        scale = max(np.max(np.abs(a[k])), 1e-300)
        assert np.max(np.abs(a[k] - b[k])) <= 1e-10 * scale, k
    assert json.loads((run / "summary.json").read_text())["status"] == "finished"


def test_cli_version_and_exit_code_table(capsys):
    import fsi_cutfem
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith(f"fsi-cutfem {fsi_cutfem.__version__}")
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    import fsi_cutfem.cli as cli
    for code, _ in EXIT_CODES:  # one table: --help and the module docstring
        assert f"\n  {code} " in text and f"\n  {code} " in cli.__doc__, code
    assert len({c for c, _ in EXIT_CODES}) == len(EXIT_CODES)


def test_exit_code_classes():
    """3 only for a numerical failure; every other class its own code."""
    assert exit_code(SceneError([("mesh.n", "x")])) == 2
    assert exit_code(NumericalFailure("StepTooSmallError: ...")) == 3
    assert exit_code(RunFolderError("exists")) == 4
    assert exit_code(FileNotFoundError("scene.json")) == 4
    assert exit_code(MemoryError()) == 5
    assert exit_code(OSError(28, "No space left on device")) == 6
    assert exit_code(PermissionError("denied")) == 6
    assert exit_code(UsageError("--param")) == 2
    assert exit_code(TypeError("bug")) == 1
    assert exit_code(RuntimeError("bug outside the time stepping")) == 1
    assert exit_code(KeyboardInterrupt()) == 130

    class PetscError(RuntimeError):  # petsc4py.PETSc.Error carries the PETSc code as ierr
        ierr = 55  # PETSC_ERR_MEM
    assert exit_code(PetscError()) == 5


def test_cli_failure_paths(finished, tmp_path, capsys, monkeypatch):
    """Each class of failure, end to end through main(): a non-UTF-8 scene file (was a
    traceback and exit 3), a numerical failure, memory, I/O, a bug, a checkpoint of another
    rank count."""
    latin = tmp_path / "latin1.toml"
    latin.write_bytes('[scene]\nname = "caf\xe9"\n'.encode("latin-1"))
    assert main(["run", str(latin), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not UTF-8" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
    # a valid scene the solver cannot set up (the cut reaches the periodic side): exit 2, was
    # a traceback and exit 3
    side = _write(tmp_path / "side.json", {**TINY, "cilium": [dict(TINY["cilium"][0], x=0.03)]})
    assert main(["run", str(side), "--out", str(tmp_path / "side")]) == 2
    err = capsys.readouterr().err
    assert "<build>" in err and "periodic side" in err and "Traceback" not in err
    assert main(["sweep", str(side), "--param", "actuation.f0"]) == 2
    assert "--param must be" in capsys.readouterr().err
    # numerical: one Newton iteration cannot reach 1e-14; halving the step falls below dt_min
    bad = _write(tmp_path / "newton.json", _tiny(time__max_newton=1, time__newton_rtol=1e-14,
                                                 time__dt_min=6e-4))
    assert main(["run", str(bad), "--out", str(tmp_path / "num")]) == 3
    err = capsys.readouterr().err
    assert "numerical failure: StepTooSmallError" in err and "Traceback" not in err
    s = json.loads((tmp_path / "num" / "summary.json").read_text())
    assert s["status"].startswith("failed: StepTooSmallError")
    # memory (as in mesh creation of a huge scene run with --allow-large), I/O, a bug
    scene = _write(tmp_path / "tiny.json", TINY)
    for exc, code, phrase in ((MemoryError(), 5, "out of memory"),
                              (OSError(28, "No space left on device"), 6, "input/output"),
                              (TypeError("a bug"), 1, "internal error")):
        def boom(self, *a, **k):
            raise exc
        monkeypatch.setattr(Simulation, "__init__", boom)
        assert main(["run", str(scene), "--out", str(tmp_path / f"x{code}")]) == code
        err = capsys.readouterr().err
        assert phrase in err and ("Traceback" in err) == (code == 1)
    monkeypatch.undo()
    # a checkpoint written by 2 ranks, resumed by 1
    run = _copy(finished, tmp_path / "ranks")
    (run / "summary.json").unlink()  # (a finished run is not resumed at all)
    meta = json.loads((run / "checkpoint" / "meta.json").read_text())
    meta["ranks"] = 2
    (run / "checkpoint" / "meta.json").write_text(json.dumps(meta))
    assert main(["resume", str(run)]) == 4
    assert "mpiexec -n 2" in capsys.readouterr().err
    assert main(["resume", str(tmp_path / "nowhere")]) == 4


def test_cli_size_guard(finished, tmp_path, capsys):
    """A mesh that would need terabytes is refused before anything is built (exit 2, the
    estimate named); --allow-large lets it through validation (info is not run here). A run
    of a million steps is not refused but warned about (here into a folder that holds a run,
    so that nothing runs after the warning)."""
    long = _write(tmp_path / "long.json", _tiny(time__end=1000.0, time__adaptive=False,
                                                output__field_interval=1.0))
    assert main(["run", str(long), "--out", str(finished)]) == 4
    cap = capsys.readouterr()
    assert ">= 1e+06 steps" in cap.out
    assert "warning: this run will take at least" in cap.err and "time.dt_max" in cap.err
    scene = _write(tmp_path / "huge.json", _tiny(mesh__n=[1000000, 1000000]))
    assert main(["run", str(scene), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "mesh.n: the scene is too large" in err and "GB of memory" in err
    assert "--allow-large" in err
    assert not (tmp_path / "o").exists()
    sc = load_scene(scene, ["scene.allow_large=true"])
    assert sc["scene"]["allow_large"] is True


@pytest.mark.mpi
def test_folder_checks_on_every_rank(comm, tmp_path_shared):
    """Rank 0 checks the folder, every rank raises the same RunFolderError (no rank goes on
    into a collective while another stops): a folder holding a run, a resume without a
    checkpoint, a checkpoint of another run; the run id is the same on every rank."""
    folder = Path(tmp_path_shared) / "run"
    sim = Simulation(load_scene(TINY), out=folder, comm=comm, progress=False, stop_after=1)
    with pytest.raises(RunFolderError, match="is not a run folder"):
        sim.run(resume=True)
    assert sim.run()["status"] == "interrupted"
    ids = comm.allgather(sim.run_id)
    assert ids[0] is not None and ids == [ids[0]] * comm.size
    with pytest.raises(RunFolderError, match="already holds a run"):
        sim.run()
    comm.barrier()
    if comm.rank == 0:
        meta = json.loads((folder / "checkpoint" / "meta.json").read_text())
        meta["run_id"] = "another"
        (folder / "checkpoint" / "meta.json").write_text(json.dumps(meta))
    comm.barrier()
    with pytest.raises(RunFolderError, match="belongs to another run"):
        Simulation(load_scene(TINY), out=folder, comm=comm, progress=False).run(resume=True)
