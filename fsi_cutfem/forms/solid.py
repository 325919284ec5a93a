"""Pure-UFL weak forms of the incompressible hyperelastic solid (total Lagrangian, plane strain).

Domain: the reference configuration Omega_s (coordinates X, metres) of one cilium; the unknowns
are the displacement d (m) and the solid pressure p_s (Pa). Plane strain: the 3D deformation
gradient is ``F3 = [[F, 0], [0, 1]]`` with ``F = I + Grad d`` the 2x2 in-plane gradient, so the
incompressibility constraint det F3 = 1 is det F = 1 (thesis eq. 2.3).

Constitutive models (thesis section 2.1.1, eq. 2.10) are defined by strain energies per unit
reference volume (J m^-3 = Pa), written with the 3D invariants of C3 = F3^T F3::

    W_MR = G_sI/2 (I1 - 3 - 2 ln J) + G_sII/2 (I2* - 3 + 2 ln J),
    I1 = tr C3 = tr C + 1,          I2* = tr C3^-1 = tr C^-1 + 1,

and the neo-Hookean model is G_sII = 0. On the constraint surface J = 1, I2* equals the second
invariant I2 of C3 and the ln J terms vanish, so W is the classical incompressible Mooney-Rivlin
energy W = C10 (I1 - 3) + C01 (I2 - 3) with C10 = G_sI / 2, C01 = G_sII / 2. The ln J terms only
shift the Lagrange multiplier so that the reference state is stress free at p_s = 0. With the
first Piola stress P = dW/dF - p_s J F^-T, the Cauchy stress sigma = P F^T / J is exactly::

    sigma_s = G_sI (B - I) - G_sII (B^-1 - I) - p_s I        (J = 1)

which is eq. 2.10 with the missing operator restored as a *minus* sign. The thesis prints no
operator in eq. 2.10 and a plus sign in section 6.2; a plus sign would be C01 < 0, a strain
energy that is not positive for G_sII > 0. Small-strain shear modulus: G = G_sI + G_sII (the
plane-strain Young's modulus of the incompressible material is E' = E / (1 - nu^2) = 4 G).

Plane-strain note (checked in tests/test_solid.py): for an incompressible in-plane deformation
I1 = I2 (lambda1 lambda2 = 1, lambda3 = 1), so in plane strain the Mooney-Rivlin model behaves
like a neo-Hookean model with modulus G_sI + G_sII. It is stiffer than the neo-Hookean model
with the same G_sI in compression (the property section 2.1.1 relies on) by the constant factor
(G_sI + G_sII) / G_sI; the compression-specific stiffening of the Mooney plot is a 3D effect.

Only ``ufl``, ``basix.ufl`` and ``math`` are imported here (tests/test_foundation.py).
"""

from __future__ import annotations

import math

import ufl
from ufl.variable import Variable as _Variable

__all__ = [
    "deformation_gradient", "strain_energy", "first_piola", "cauchy_stress",
    "incompressibility_residual", "elastic_residual", "penalty_strain_energy",
    "body_force_residual", "inertia_residual", "wet_traction_residual",
    "reference_traction_residual", "electrostatic_body_force", "newmark_update",
    "plane_strain_beam_modulus", "euler_bernoulli_tip_deflection",
    "euler_bernoulli_first_frequency", "MODELS", "LAWS", "lame_lambda",
    "svk_strain_energy", "compressible_first_piola", "compressibility_residual",
]

#: the solid laws of :class:`~fsi_cutfem.solid.SolidProblem`: the (nearly) incompressible
#: Mooney-Rivlin / neo-Hookean of eq. 2.10 with the mixed pressure, and St Venant-Kirchhoff
LAWS = ("neo_hookean", "svk")

MODELS = ("neo-hookean", "mooney-rivlin")  # G_II = 0 and G_II > 0 of strain_energy


def deformation_gradient(d: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    """In-plane deformation gradient F = I + Grad d (dimensionless, 2x2).

    Args:
        d: displacement (m) on the reference mesh.
    """
    return ufl.Identity(len(d)) + ufl.grad(d)


def strain_energy(F: ufl.core.expr.Expr, G_I, G_II=0.0) -> ufl.core.expr.Expr:
    """Mooney-Rivlin strain energy per reference volume (Pa), thesis eq. 2.10 (see module doc).

    W = G_I/2 (tr C + 1 - 3 - 2 ln J) + G_II/2 (tr C^-1 + 1 - 3 + 2 ln J), plane strain.
    ``G_II = 0`` is the neo-Hookean model.

    Args:
        F: 2x2 deformation gradient.
        G_I: modulus G_sI (Pa), UFL constant or float.
        G_II: modulus G_sII (Pa) >= 0.
    """
    C = F.T * F
    J = ufl.det(F)
    W = 0.5 * G_I * (ufl.tr(C) - 2.0 - 2.0 * ufl.ln(J))
    if not (isinstance(G_II, (int, float)) and G_II == 0.0):
        W = W + 0.5 * G_II * (ufl.tr(ufl.inv(C)) - 2.0 + 2.0 * ufl.ln(J))
    return W


def penalty_strain_energy(F: ufl.core.expr.Expr, G_I, kappa) -> ufl.core.expr.Expr:
    """Nearly incompressible neo-Hookean energy (Pa) for the displacement-only variant.

    W = G_I/2 (tr C - 2 - 2 ln J) + kappa/2 (J - 1)^2. A penalty substitute for eq. 2.3; with
    P1 displacements and kappa >> G_I it locks (used only to demonstrate locking).

    Args:
        F: 2x2 deformation gradient.
        G_I: shear modulus (Pa).
        kappa: bulk (penalty) modulus (Pa).
    """
    J = ufl.det(F)
    return strain_energy(F, G_I) + 0.5 * kappa * (J - 1.0) ** 2


def first_piola(F: ufl.core.expr.Expr, p, G_I, G_II=0.0) -> ufl.core.expr.Expr:
    """First Piola-Kirchhoff stress P = dW/dF - p J F^-T (Pa), from eq. 2.10 by UFL differentiation.

    Args:
        F: 2x2 deformation gradient (must be a UFL ``variable`` or is wrapped into one).
        p: solid pressure p_s (Pa).
        G_I, G_II: moduli (Pa).
    """
    Fv = F if isinstance(F, _Variable) else ufl.variable(F)
    W = strain_energy(Fv, G_I, G_II)
    J = ufl.det(Fv)
    return ufl.diff(W, Fv) - p * J * ufl.inv(Fv).T


def cauchy_stress(F: ufl.core.expr.Expr, p, G_I, G_II=0.0) -> ufl.core.expr.Expr:
    """Cauchy stress sigma_s = P F^T / J (Pa), thesis eq. 2.10 (minus sign before G_sII)."""
    return first_piola(F, p, G_I, G_II) * F.T / ufl.det(F)


def lame_lambda(G, nu: float) -> float:
    """Lame's first parameter lambda = 2 G nu / (1 - 2 nu) (Pa) for Poisson's ratio nu < 1/2
    (plane strain: the 3D material with F33 = 1)."""
    if not (-1.0 < nu < 0.5):
        raise ValueError(f"Poisson's ratio must be in (-1, 1/2) for a compressible solid, "
                         f"got {nu!r}")
    return 2.0 * G * nu / (1.0 - 2.0 * nu)


def svk_strain_energy(F, G, lam) -> ufl.core.expr.Expr:
    """St Venant-Kirchhoff energy W = lambda/2 (tr E)^2 + G tr(E^2), E = (C - I)/2 (Pa), plane
    strain (E33 = 0). Its small-strain limit is Hooke's law with (lambda, G); it is not
    polyconvex (it softens in strong compression), the usual FSI benchmark solid."""
    E = 0.5 * (F.T * F - ufl.Identity(2))
    return 0.5 * lam * ufl.tr(E) ** 2 + G * ufl.inner(E, E)


def compressible_first_piola(F, p, law: str, G_I, G_II=0.0, lam=None):
    """First Piola stress of a compressible law in the mixed (d, p) form.

    ``"neo_hookean"`` (Mooney-Rivlin for G_II > 0): dW/dF - p J F^-T with W of eq. 2.10; the
    pressure is the volumetric stress p = -lambda (J - 1) (:func:`compressibility_residual`),
    so W + lambda/2 (J - 1)^2 is the compressible neo-Hookean energy, Hooke's law with
    (lambda, G_I + G_II) at small strain. ``"svk"``: dW_SVK/dF (p is not used: it is zero)."""
    Fv = F if isinstance(F, _Variable) else ufl.variable(F)
    if law == "svk":
        return ufl.diff(svk_strain_energy(Fv, G_I, lam), Fv)
    if law != "neo_hookean":
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    return first_piola(Fv, p, G_I, G_II)


def compressibility_residual(d, p, q, law: str, lam, G, dx=None) -> ufl.Form:
    """The pressure equation of a compressible law in the sign of
    :func:`incompressibility_residual`: -(q, (lambda (J - 1) + p) / (lambda + G)) for
    ``"neo_hookean"`` (p = -lambda (J - 1); it becomes the incompressible constraint as
    lambda -> inf and stays well defined at lambda = 0, nu = 0), -(q, p / (lambda + G)) for
    ``"svk"`` (p = 0: SVK has no pressure)."""
    dx = dx or ufl.dx
    if law == "svk":
        return -q * p / (lam + G) * dx
    J = ufl.det(deformation_gradient(d))
    return -q * (lam * (J - 1.0) + p) / (lam + G) * dx


def elastic_residual(d, p, w, G_I, G_II=0.0, dx=None) -> ufl.Form:
    """Stress part of the solid momentum residual, (P(F, p), Grad w)_Omega_s (N m^-1 per depth).

    Total-Lagrangian form of the term (D_w, sigma_s)_Omega_s of thesis eq. 4.43 (eq. 2.4
    multiplied by w and integrated by parts over the reference domain).

    Args:
        d: displacement trial/solution (m); p: pressure (Pa); w: displacement test function.
        G_I, G_II: moduli (Pa); dx: reference volume measure (default ``ufl.dx``).
    """
    dx = dx or ufl.dx
    F = ufl.variable(deformation_gradient(d))
    return ufl.inner(first_piola(F, p, G_I, G_II), ufl.grad(w)) * dx


def incompressibility_residual(d, q, dx=None) -> ufl.Form:
    """Weak incompressibility constraint (q_s, det F - 1)_Omega_s, thesis eqs. 2.3 and 4.44.

    The sign is chosen so that the Jacobian of [elastic_residual; this] is symmetric
    (d/dp of (P, Grad w) is -(J F^-T : Grad w)); multiply by -1 would give 4.44 verbatim.

    Args:
        d: displacement (m); q: pressure test function (Pa^-1 scaling is irrelevant).
        dx: reference volume measure.
    """
    dx = dx or ufl.dx
    return -q * (ufl.det(deformation_gradient(d)) - 1.0) * dx


def body_force_residual(f, w, dx=None) -> ufl.Form:
    """Actuation body force term -(w, f_s)_Omega_s of thesis eq. 2.4 (f_s in N m^-3).

    The force density is per current volume; with det F = 1 it equals the density per
    reference volume, so it is integrated over the reference domain.
    """
    dx = dx or ufl.dx
    return -ufl.inner(f, w) * dx


def inertia_residual(rho, a, w, dx=None) -> ufl.Form:
    """Solid inertia (w, rho_s D^2 d / Dt^2)_Omega_s of thesis eq. 2.4 (rho_s in kg m^-3).

    Args:
        rho: reference density rho_s (kg m^-3); with table 2.1, rho_s = El G_s t_2^2 / L^2.
        a: acceleration expression (m s^-2), e.g. from :func:`newmark_update`.
        w: displacement test function.
    """
    dx = dx or ufl.dx
    return rho * ufl.inner(a, w) * dx


def newmark_update(d, d_n, v_n, a_n, dt, beta=0.25, gamma=0.5):
    """Newmark-beta acceleration and velocity at t_{n+1} as UFL expressions of d = d_{n+1}.

    a = (d - d_n - dt v_n) / (beta dt^2) - (1/(2 beta) - 1) a_n,
    v = v_n + dt ((1 - gamma) a_n + gamma a).
    beta = 1/4, gamma = 1/2 (trapezoidal / average acceleration) is unconditionally stable and
    free of numerical damping (period error ~ (omega dt)^2 / 12).

    Returns:
        (a, v): acceleration (m s^-2) and velocity (m s^-1).
    """
    a = (d - d_n - dt * v_n) / (beta * dt * dt) - (0.5 / beta - 1.0) * a_n
    v = v_n + dt * ((1.0 - gamma) * a_n + gamma * a)
    return a, v


def wet_traction_residual(traction, w, ds_wet) -> ufl.Form:
    """Fluid traction on the wet boundary, the term replacing -(w, n_s . sigma_s)_Gamma_fs.

    Thesis eq. 4.43: with n_s = -n_f and traction continuity, -(w, n_s . sigma_s)_Gamma_fs
    becomes +(w, t_f)_Gamma_fs, where t_f = n_f . sigma_f is the weak fluid traction (n_f out
    of the fluid) including the Gerstenberger-Wall correction 2 kappa n_f . (E - D). Eq. 4.43
    prints that correction with a minus sign; ``fsi_cutfem.forms.interface`` documents the
    sign fixed by eqs. 4.29/4.33 - pass whatever that module defines as the weak traction.

    ``ds_wet`` is the measure on Gamma_fs. For the solid's own reference-boundary measure
    (``SolidProblem.ds_wet``) ``traction`` must be nominal (force per reference length, i.e.
    t_f times the current/reference length ratio); for a current-configuration rule (cut
    interface points) it is t_f itself (N m^-2).

    Returns:
        +(w, traction) ds_wet, to be added to the solid momentum residual.
    """
    return ufl.inner(traction, w) * ds_wet


def reference_traction_residual(T, w, ds) -> ufl.Form:
    """Applied nominal (dead-load) traction -(w, T)_Gamma_s, T = P N (N m^-2 of reference area).

    The boundary term -(w, n_s . sigma_s)_Gamma_s of eq. 4.43 on a Neumann boundary, written in
    the reference configuration (used by the patch test).
    """
    return -ufl.inner(T, w) * ds


def electrostatic_body_force(x_current, k_es, floor_y=0.0, dielectric=0.0, h_min=None):
    """Parallel-plate electrostatic body force, thesis eq. 3.6 (N m^-3).

    f = -k_es / h^2 e_y, with k_es = eps dV^2 / (2 T_c) (N m^-1) and h the current gap to the
    floor: h = max(y - floor_y + dielectric, h_min), y the current vertical coordinate (X + d)_y.
    ``dielectric`` adds the thickness of a dielectric layer on the floor (the thesis takes the
    force length scale equal to it, section 3.1.2). ``h_min`` (> 0) caps the force when a point
    reaches the floor (contact is not modelled here).

    Args:
        x_current: current position X + d (UFL vector, m).
        k_es: eps dV^2 / (2 T_c) (UFL constant or float, N m^-1); 0 switches the force off.
        floor_y, dielectric, h_min: metres.
    """
    h = x_current[1] - floor_y + dielectric
    if h_min is not None:
        h = ufl.max_value(h, h_min)
    return ufl.as_vector((0.0 * h, -k_es / (h * h)))


def plane_strain_beam_modulus(G: float) -> float:
    """E' = E / (1 - nu^2) = 4 G for an incompressible material (nu = 1/2, E = 3 G), in Pa."""
    return 4.0 * G


def euler_bernoulli_tip_deflection(f: float, L: float, T: float, G: float) -> float:
    """Tip deflection (m) of a clamped beam under a uniform body force f (N m^-3), plane strain.

    delta = q L^4 / (8 E' I) with q = f T, I = T^3 / 12, E' = 4 G: delta = 3 f L^4 / (8 G T^2).
    """
    return 3.0 * f * L**4 / (8.0 * G * T**2)


def euler_bernoulli_first_frequency(L: float, T: float, G: float, rho: float) -> float:
    """First bending frequency (Hz) of a plane-strain cantilever.

    f1 = beta1^2 sqrt(E' I / (rho A L^4)) / (2 pi), beta1 = 1.8751, E' = 4 G, I / A = T^2 / 12.
    """
    beta1 = 1.8751040687119611
    return beta1**2 * math.sqrt(plane_strain_beam_modulus(G) * T**2 / (12.0 * rho * L**4)) / (
        2.0 * math.pi)

