"""Fluid inertia (pure UFL): the Navier-Stokes acceleration and its convection stabilisation.

Thesis eq. 3.2 (2.1 with inertia): rho (du/dt + u . grad u) = div sigma in Omega_f. The weak
momentum residual gains

    rho ((a_0 u + a_1 u^n + a_2 u^(n-1)) / dt + (grad u) u, v)_Omega_f

with the backward-differentiation weights a_k of :func:`bdf_weights` (appendix A: backward
Euler, A.1, and the second-order Gear / BDF2 scheme, A.2, here for a variable step) and the
convective term taken at the new state (Newton linearises it through UFL ``derivative``, the
A.4-A.5 linearisation). ``"steady"`` drops the time derivative (the steady Navier-Stokes
equations).

Convection stabilisation: continuous interior penalty (CIP; Burman, Fernandez & Hansbo 2006)
on the interior facets F of the active (fluid and cut) cells::

    j(u, v) = gamma rho sum_F h_F^2 (|u . n|_eps [grad u], [grad v])_F

with ``|s|_eps = sqrt(s^2 + eps^2)`` (differentiable, so Newton stays exact). It is chosen over
SUPG/PSPG because it needs no element residual: on a cut cell the strong residual (second
derivatives, the pressure gradient) would have to be integrated over the cut part and would
couple to the GW extra stress, whereas CIP lives on whole facets exactly as the ghost penalty
does. The jumps of the gradient of a smooth solution vanish, so CIP is consistent; the
manufactured case of ``demos/inertia.py`` shows the optimal rates with it on.
"""

from __future__ import annotations

import ufl

__all__ = ["TIME_SCHEMES", "bdf_weights", "inertia_residual", "convection_cip",
           "reynolds_number", "cell_reynolds_number"]

#: the time schemes of the fluid's acceleration
TIME_SCHEMES = ("backward_euler", "bdf2", "steady")


def bdf_weights(scheme: str, dt: float, dt_prev: float | None = None) -> tuple[float, float,
                                                                                  float]:
    """Weights (a_0, a_1, a_2) of du/dt ~ (a_0 u^(n+1) + a_1 u^n + a_2 u^(n-1)) / dt.

    ``backward_euler`` (A.1): (1, -1, 0). ``bdf2`` (A.2) for the step ratio w = dt / dt_prev:
    ((1 + 2 w) / (1 + w), -(1 + w), w^2 / (1 + w)), which is (3/2, -2, 1/2) at a constant step
    and differentiates quadratics in t exactly; without a previous step (``dt_prev`` None,
    the first step) it is backward Euler. ``steady``: (0, 0, 0).
    """
    if scheme not in TIME_SCHEMES:
        raise ValueError(f"time scheme must be one of {TIME_SCHEMES}, got {scheme!r}")
    if scheme == "steady":
        return 0.0, 0.0, 0.0
    if not (dt > 0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if scheme == "backward_euler" or dt_prev is None:
        return 1.0, -1.0, 0.0
    if not (dt_prev > 0):
        raise ValueError(f"dt_prev must be > 0, got {dt_prev!r}")
    w = dt / dt_prev
    return (1.0 + 2.0 * w) / (1.0 + w), -(1.0 + w), w * w / (1.0 + w)


def inertia_residual(rho, u, v, dx, history=(), weights=None, dt=None):
    """rho ((a_0 u + sum_k a_(k+1) history_k) / dt + (grad u) u, v) dx (eq. 3.2).

    Args:
        rho: fluid density [kg m^-3] (a UFL constant).
        u, v: velocity (the state) and test function.
        dx: the fluid measure.
        history: (u^n, u^(n-1), ...) for the weights; empty for a steady problem.
        weights: (a_0, a_1, a_2) as UFL scalars (constants the stepper sets), None if steady.
        dt: the step [s] (UFL scalar), None if steady.
    """
    acc = ufl.grad(u) * u
    if weights is not None:
        if dt is None:
            raise ValueError("a time derivative needs dt")
        rate = weights[0] * u
        for a_k, u_k in zip(weights[1:], history):
            rate = rate + a_k * u_k
        acc = acc + rate / dt
    return rho * ufl.inner(acc, v) * dx


def convection_cip(rho, u_adv, u, v, dS, gamma: float, eps):
    """The continuous interior penalty ``gamma rho h^2 (|u_adv . n|_eps [grad u], [grad v])_F``
    on the facets of ``dS`` (module doc). ``eps`` [m/s] smooths the absolute value at
    u_adv . n = 0."""
    msh = dS.ufl_domain()
    n = ufl.FacetNormal(msh)("+")
    h = ufl.avg(ufl.CellDiameter(msh))
    un = ufl.dot(ufl.avg(u_adv), n)
    speed = ufl.sqrt(un * un + eps * eps)
    ju = ufl.grad(u)("+") - ufl.grad(u)("-")
    jv = ufl.grad(v)("+") - ufl.grad(v)("-")
    return gamma * rho * h * h * speed * ufl.inner(ju, jv) * dS


def reynolds_number(rho: float, U: float, L: float, eta: float) -> float:
    """Re = rho U L / eta."""
    if eta <= 0:
        raise ValueError(f"viscosity must be > 0, got {eta!r}")
    return rho * U * L / eta


def cell_reynolds_number(rho: float, U: float, h: float, eta: float) -> float:
    """The cell Reynolds number rho U h / (2 eta) (above 1: convection dominates a cell)."""
    return reynolds_number(rho, U, h, eta) / 2.0
