"""Adaptive step control (fsi_cutfem.timestepping) and the band grading of scenes."""

import math

import numpy as np
import pytest

from fsi_cutfem.geometry.background import band_map
from fsi_cutfem.scenes.schema import SceneError, load_scene
from fsi_cutfem.timestepping import StepController, StepTooSmallError, quantize


def test_controller_grows_shrinks_rejects():
    c = StepController(dt=1e-3, tolerance=0.5, length_scale=0.02, dt_min=1e-6, dt_max=1e-2)
    target = 0.01
    assert c.accept(move=0.1 * target, iterations=3, dt_used=1e-3)
    # growth capped at 1.5, rounded down to a power of 2^(1/8): 2^(4/8)
    assert math.isclose(c.dt, 1e-3 * 2 ** 0.5)
    assert c.accept(move=target, iterations=3, dt_used=c.dt)
    assert math.isclose(c.dt, 1e-3 * 2 ** (2 / 8))  # 0.9 x target / move -> 2^(-2/8)
    dt = c.dt
    assert not c.accept(move=2.0 * target, iterations=3, dt_used=dt)  # > 1.5 target: reject
    assert c.dt < dt and c.rejected == 1
    assert c.accept(move=0.1 * target, iterations=9, dt_used=c.dt)  # too many iterations
    assert c.dt <= dt  # ... never grows


def test_step_sequence_insensitive_to_newton_noise():
    """Moves perturbed by 1e-6 relative (the Newton stopping error, different on 1 and 2
    ranks) give the same steps, bit for bit; without rounding they would differ by 1e-6."""
    rng = np.random.default_rng(1)
    moves = 0.01 * rng.uniform(0.2, 1.4, 200)
    seqs = []
    for pert in (0.0, 1e-6):
        c = StepController(dt=1e-3, tolerance=0.5, length_scale=0.02, dt_min=1e-8)
        seq = []
        for m in moves * (1 + pert * rng.uniform(-1, 1, moves.size)):
            dt = c.dt
            c.accept(move=m * dt / 1e-3, iterations=3, dt_used=dt)
            seq.append(c.dt)
        seqs.append(seq)
    # a 1e-6 perturbation straddles a level (spacing ln2 / 8 = 8.7 %) with probability
    # ~1e-5 per step: none among these 200 (fixed seed)
    assert seqs[0] == seqs[1]
    assert all(x <= y for x, y in zip([quantize(f) for f in (0.51, 0.9, 1.0, 1.49)],
                                      (0.51, 0.9, 1.0, 1.49)))
    assert quantize(0.5) == 0.5 and quantize(1.0) == 1.0


def test_controller_lands_on_stop_time_and_fails_loudly():
    c = StepController(dt=1e-3, dt_min=1e-4, dt_max=1e-2)
    assert math.isclose(c.propose(0.0, 0.0005), 0.0005)
    assert math.isclose(c.propose(0.0, 0.0012), 0.0006)  # no sliver: two equal steps
    c.failed(1e-3)
    assert math.isclose(c.dt, 5e-4)
    with pytest.raises(StepTooSmallError, match="dt_min"):
        c.failed(1e-4)
    fixed = StepController(dt=1e-3, adaptive=False)
    assert fixed.accept(move=1e9, iterations=3, dt_used=1e-3) and fixed.dt == 1e-3
    with pytest.raises(StepTooSmallError, match="fixed step"):
        fixed.failed(1e-3)


def test_band_map_cell_sizes():
    f = band_map(0.0, 1.0, 0.0, 0.6, 3.0)
    x = f(np.linspace(0, 1, 59))
    h = np.diff(x)
    assert x[0] == 0.0 and math.isclose(x[-1], 1.0)
    assert np.all(h > 0)
    # density 3 on [0, 0.6], 1 beyond a 0.1 ramp: total 0.6*3 + 0.1*2 + 0.3 = 2.3, so the band
    # cells are 2.3 / (3 * 58) = 0.01322 (up to the 1/8000 tabulation of the map)
    assert abs(h[:40].max() - 2.3 / (3 * 58)) < 1e-4
    assert abs(h[-5:].min() - 2.3 / 58) < 1e-4


def test_default_scene_resolution_and_band_errors():
    sc = load_scene("scenes/default.toml")
    assert sc["mesh"]["band_y"] == [0.0, 0.6, 3.0]
    with pytest.raises(SceneError) as e:  # 2x coarser in y: the band no longer resolves T
        load_scene("scenes/default.toml", overrides=["mesh.n=[76, 29]"])
    assert e.value.key == "mesh.n"
    with pytest.raises(SceneError) as e:
        load_scene("scenes/default.toml", overrides=["mesh.band_y=[0.0, 2.0, 3.0]"])
    assert e.value.key == "mesh.band_y" and "hi" not in e.value.key
