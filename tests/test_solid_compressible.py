"""Compressible solids (issue 22): compressible neo-Hookean and St Venant-Kirchhoff in the
mixed (d, p) form of SolidProblem: the small-strain beam limit with Poisson's ratio, the
incompressible limit, the exact Jacobian, bad input."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from fsi_cutfem.forms import solid as sf
from fsi_cutfem.geometry import rounded_cilium
from fsi_cutfem.solid import SolidProblem

from test_solid import L, T, _cilium, taylor_remainder_ratio


def _tip_ratio(law, nu, h=T / 3, G=1e4):
    """Tip deflection of the L/T = 25 cantilever under a small uniform load against
    Euler-Bernoulli with the plane-strain modulus E' = E / (1 - nu^2), E = 2 G (1 + nu)."""
    f = 1e-4 * G * T ** 2 / L ** 3
    sp = SolidProblem(_cilium(h, 0.0, MPI.COMM_SELF), G, force={"type": "constant",
                                                                "f": [f, 0.0]},
                      law=law, poisson_ratio=nu)
    sp.solve()
    ux = sp.evaluate_displacement(np.array([[0.0, L]]))[0, 0]
    E_plane = 2 * G * (1 + nu) / (1 - nu * nu)
    eb = sf.euler_bernoulli_tip_deflection(f, L, T, G) * 4 * G / E_plane  # EB ~ 1 / E'
    return ux / eb


@pytest.mark.parametrize("law", ["neo_hookean", "svk"])
@pytest.mark.parametrize("nu", [0.0, 0.3])
def test_compressible_cantilever_euler_bernoulli(law, nu):
    """Both laws reduce to Hooke's law with (lambda, G) at small strain: the tip deflection
    matches Euler-Bernoulli with E' = E / (1 - nu^2) to 2 % (measured ratios 1.0013 at
    nu = 0 and 0.9996 at 0.3 for both laws; 0.995 at 0.45: the 2D clamp and shear effects
    grow towards the incompressible solid's 0.7 %, tests/test_solid.py)."""
    r = _tip_ratio(law, nu)
    assert abs(r - 1) < 0.02, r


def test_compressible_neo_hookean_tends_to_the_incompressible_solid():
    """nu -> 1/2: the compressible neo-Hookean cantilever's tip (large deflection, 0.1 of the
    EB load scale) tends to the incompressible one: the relative difference falls like
    1 - 2 nu (P2/P1 without locking)."""
    G, f = 1e4, 1e-1 * 1e4 * T ** 2 / L ** 3

    def tip(**kw):
        sp = SolidProblem(_cilium(T / 2, 0.0, MPI.COMM_SELF), G,
                          force={"type": "constant", "f": [f, 0.0]}, **kw)
        sp.solve()
        return sp.evaluate_displacement(np.array([[0.0, L]]))[0]
    ref = tip()
    d = [np.abs(tip(poisson_ratio=nu) - ref).max() / np.abs(ref).max()
         for nu in (0.49, 0.4999)]
    # measured 2.1e-2 at nu = 0.49 and 2.1e-3 at 0.499: linear in 1 - 2 nu
    assert d[1] < 0.02 * d[0] and d[1] < 5e-4, d


@pytest.mark.parametrize("law", ["neo_hookean", "svk"])
def test_compressible_jacobian_matches_finite_differences(law):
    """The UFL Jacobian of the compressible residual (with inertia) is exact: the Taylor
    remainder drops as e^2 (ratio 4 when e halves; 3.8-4.2 as in tests/test_solid.py)."""
    sm = rounded_cilium(L, T, tip_radius=0.0, base=(0.0, 0.05), angle_deg=0.0, h=T,
                        comm=MPI.COMM_SELF)
    sp = SolidProblem(sm, 1e4, force={"type": "constant", "f": [10.0, -20.0]}, density=10.0,
                      dt=1e-2, law=law, poisson_ratio=0.3)
    rng = np.random.default_rng(2)
    sp.w.x.array[:] = 1e-3 * rng.standard_normal(sp.w.x.array.size)
    assert 3.8 < taylor_remainder_ratio(sp, rng) < 4.2


def test_compressible_input_checks():
    sm = _cilium(T, 0.0, MPI.COMM_SELF)
    with pytest.raises(ValueError, match="poisson_ratio < 1/2"):
        SolidProblem(sm, 1e4, law="svk")
    with pytest.raises(ValueError, match="poisson_ratio"):
        SolidProblem(sm, 1e4, poisson_ratio=0.6)
    with pytest.raises(ValueError, match="law"):
        SolidProblem(sm, 1e4, law="ogden")
    with pytest.raises(ValueError, match="mixed"):
        SolidProblem(sm, 1e4, poisson_ratio=0.3, formulation="penalty", degree=1)
    assert sf.lame_lambda(1.0, 0.25) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="Poisson"):
        sf.lame_lambda(1.0, 0.5)
    sp = SolidProblem(sm, 1e4, poisson_ratio=0.3)
    assert sp.compressible and sp.model == "compressible neo-hookean"
    assert not SolidProblem(sm, 1e4).compressible
    assert math.isclose(float(sp.c_lambda.value), 2e4 * 0.3 / 0.4)
