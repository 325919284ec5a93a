"""Interface-condition forms on Gamma_fs (pure UFL), thesis section 4.2.

Sign convention: n is the unit normal pointing *out of the fluid* (into the solid), as in the
thesis (4.17). With the traction t = n . sigma, the fluid momentum equation reads
(D(v), sigma)_{Omega_f} - (v, t)_{Gamma_fs} + ... = 0 (4.19).

Modified Gerstenberger-Wall (4.27-4.33). Eliminating E from (4.29) gives
E - D(u) = -M^{-1} H(u - u_fs) with M = (phi, phi)_{K_f} and H(w) = (phi : sym(n (x) w))_{Gamma_K},
so the weak traction is t = n . sigma(u, p) + 2 kappa n . (E - D), and the fluid equation gets
-(v, n . sigma)_Gamma + 2 kappa H(v)^T M^{-1} H(u - u_fs), which is eq. (4.33). (Eqs. 4.30,
4.35 and 4.40 as printed carry the opposite sign in front of (E - D); 4.29 and 4.33 fix it.)
The elimination is done per cut cell by :mod:`fsi_cutfem.assembly.gerstenberger_wall`; here are
the UFL pieces it is built from, for form-level checks: (v n, kappa phi)_Gamma,
(phi, psi)_{K_f} and (phi, sym(n (x) u))_Gamma.
"""

from __future__ import annotations

import ufl

__all__ = ["consistency_traction", "interface_continuity", "nitsche_terms", "nitsche_traction", "gw_local_forms"]


def consistency_traction(v, sigma, n, dGamma):
    """-(v, n . sigma)_Gamma: the boundary term of (4.19) / (6.1) on Gamma_fs.

    Args:
        v: velocity test function.
        sigma: the fluid's Cauchy stress, the model's
            (:func:`fsi_cutfem.forms.rheology.cauchy_stress`).
        n: normal out of the fluid; dGamma: interface measure.
    """
    return -ufl.inner(v, ufl.dot(sigma, n)) * dGamma


def interface_continuity(q, u, n, dGamma, u_fs=None):
    """(q, (u - u_fs) . n)_Gamma, added to the continuity equation -(q, div u)_{Omega_f} = 0.

    Not in the thesis (its eq. 4.36 has no interface term): a consistent addition (zero for
    u = u_fs), the transpose of the pressure part (v . n, p)_Gamma of -(v, n . sigma)_Gamma,
    so the pressure-velocity coupling stays symmetric. With it the continuity equation
    tested with q = 1 on a region reads int_{dOmega_f} u . n = int_Gamma u_fs . n: the fluid
    volume balance uses the interface velocity, not the weakly imposed trace u_h, and the
    O(h^3) leak of the weak condition through Gamma disappears from the section fluxes.
    Returns (bilinear form, linear form) (linear form None when u_fs is None).
    """
    a = q * ufl.dot(u, n) * dGamma
    L = None if u_fs is None else q * ufl.dot(u_fs, n) * dGamma
    return a, L


def nitsche_terms(u, v, q, sigma_u, eta, n, dGamma, gamma, h, u_fs=None):
    """Symmetric Nitsche terms for u = u_fs on Gamma (comparison method).

    -(v, sigma(u, p) n) - (u - u_fs, sigma_adj(v, q) n) + gamma eta / h (v, u - u_fs), the
    adjoint term with sigma_adj(v, q) = 2 eta D(v) - q I (for a Newtonian fluid the Stokes
    system stays symmetric; for a shear-rate-dependent viscosity eta is the local viscosity
    and the adjoint term is still consistent, as it vanishes for u = u_fs).

    Args:
        u: velocity (trial function, or the current iterate for a nonlinear model).
        v, q: test functions; sigma_u: the model's Cauchy stress of (u, p).
        eta: the viscosity scale of the adjoint and penalty terms [Pa s].
    Returns (form, linear form) (linear form None when u_fs is None).
    """
    sig_v = 2.0 * eta * ufl.sym(ufl.grad(v)) - q * ufl.Identity(len(v))
    a = (-ufl.inner(v, ufl.dot(sigma_u, n)) - ufl.inner(u, ufl.dot(sig_v, n))
         + gamma * eta / h * ufl.inner(u, v)) * dGamma
    L = None
    if u_fs is not None:
        L = (-ufl.inner(u_fs, ufl.dot(sig_v, n)) + gamma * eta / h * ufl.inner(u_fs, v)) * dGamma
    return a, L


def nitsche_traction(sigma_u, u, eta, n, gamma, h, u_fs=None):
    """The traction of the symmetric Nitsche scheme on Gamma (n out of the fluid):
    t = n . sigma(u, p) - gamma eta / h (u - u_fs), the boundary flux whose action on a
    rigid test motion balances the fluid equation (so -int t ds is the force on the body)."""
    w = u if u_fs is None else u - u_fs
    return ufl.dot(sigma_u, n) - gamma * eta / h * w


def gw_local_forms(phi, psi, u, v, n, kappa, dK, dGamma):
    """UFL forms of the local Gerstenberger-Wall matrices (eq. 4.31-4.33).

    Args:
        phi, psi: test/trial functions of the discontinuous E space (symmetric tensors).
        u, v: velocity trial/test functions.
        n: interface normal (out of the fluid); kappa: stabilisation viscosity [Pa s].
        dK, dGamma: cut-cell fluid measure and interface measure.

    Returns:
        dict with ``M`` = (phi, psi)_{K_f}, ``H`` = (phi, sym(n (x) u))_Gamma and
        ``G`` = (v n, kappa psi)_Gamma (so the GW matrix is 2 G^T M^{-1} H).
    """
    return {"M": ufl.inner(phi, psi) * dK,
            "H": ufl.inner(phi, ufl.sym(ufl.outer(n, u))) * dGamma,
            "G": kappa * ufl.inner(ufl.outer(v, n), psi) * dGamma}
