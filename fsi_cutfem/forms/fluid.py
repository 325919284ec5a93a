"""Fluid weak forms (pure UFL): Newtonian stress and the Stokes operator on the fluid domain.

Equations (thesis section 4.2, inertia neglected): -div sigma = f, div u = 0 in Omega_f
(4.13-4.14) with sigma = 2 eta D(u) - p I. The volume part of the weak form (4.19) is
(D(v), sigma)_{Omega_f} - (q, div u)_{Omega_f}; the boundary traction term on Gamma_fs is
added by the interface method (:mod:`fsi_cutfem.forms.interface`).
"""

from __future__ import annotations

import ufl

__all__ = ["D", "newtonian_stress", "stokes_volume"]


def D(u):
    """Rate-of-deformation tensor D(u) = (grad u + grad u^T) / 2."""
    return ufl.sym(ufl.grad(u))


def newtonian_stress(u, p, eta):
    """Cauchy stress of a Newtonian fluid, sigma = 2 eta D(u) - p I (section 4.2) [Pa]."""
    return 2 * eta * D(u) - p * ufl.Identity(len(u))


def stokes_volume(u, p, v, q, eta, dx, f=None):
    """Volume terms of eq. (4.19): (D(v), sigma(u, p)) - (q, div u) [- (v, f)] over ``dx``.

    Args:
        u, p: trial (or current) velocity [m/s] and pressure [Pa].
        v, q: test functions.
        eta: dynamic viscosity [Pa s].
        dx: fluid-domain measure (``CutIntegration.dx`` or a standard ``ufl.dx``).
        f: optional body force [N/m^3].
    """
    a = ufl.inner(D(v), newtonian_stress(u, p, eta)) * dx - q * ufl.div(u) * dx
    if f is not None:
        a = a - ufl.inner(f, v) * dx
    return a
