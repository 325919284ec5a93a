"""The fluid model on the dolfinx side: parameters as Constants, stresses at interface points.

The constitutive laws themselves are in :mod:`fsi_cutfem.forms.rheology` (pure UFL, one
definition per law). This module gives the solvers what UFL cannot reach:

* :func:`as_model` (a number is shorthand for a Newtonian viscosity) and
  :func:`model_constants` (one ``fem.Constant`` per model parameter, so a continuation changes
  a value without recompiling);
* :func:`viscosity_and_slope` and :func:`stress_and_tangent`: the viscous stress and its
  derivative with respect to the velocity gradient at arbitrary points, from the same law
  evaluated on numpy arrays; d eta / d(gamma_dot^2) by the complex step (exact to round-off
  for the analytic laws here, no second definition of the law). The cross-mesh FSI blocks
  (fluid traction tested by the solid basis at the interface points) use them;
* :func:`interface_kappa`: the per-cut-cell Gerstenberger-Wall viscosity of the ``"local"``
  choice, kappa_K = eta(mean of gamma_dot^2 over the interface points of K), and its
  derivative with respect to the cell's velocity dofs (a consistent Newton linearisation).
"""

from __future__ import annotations

import numpy as np

import dolfinx.fem as fem
from fsi_cutfem.forms.rheology import FluidModel, Newtonian

__all__ = ["as_model", "model_constants", "viscosity_and_slope", "stress_and_tangent",
           "interface_kappa", "local_viscosity_range", "min_eigenvalue_sym2",
           "exp_sym2_values", "smallest_eigenvalue_and_place", "ConformationError",
           "check_positive_definite", "supg_fixed_point"]

#: complex-step size relative to 1 + gamma_dot^2: the derivative has no cancellation error,
#: its truncation error is O(h^2) relative
_CS_STEP = 1e-30


def as_model(fluid) -> FluidModel:
    """A :class:`~fsi_cutfem.forms.rheology.FluidModel`; a positive number is a Newtonian
    viscosity [Pa s]."""
    if isinstance(fluid, FluidModel):
        return fluid
    if isinstance(fluid, bool) or not isinstance(fluid, (int, float, np.floating)):
        raise TypeError(f"fluid must be a FluidModel or a viscosity [Pa s], got {fluid!r}")
    return Newtonian(float(fluid))


def model_constants(msh, model: FluidModel) -> dict:
    """One ``fem.Constant`` per parameter of ``model`` (the ``P`` of the form functions)."""
    return {k: fem.Constant(msh, float(v)) for k, v in model.parameters.items()}


def viscosity_and_slope(model: FluidModel, s, P: dict | None = None):
    """eta(s) [Pa s] and d eta / ds [Pa s^3] at gamma_dot^2 = s (numpy arrays)."""
    P = model.parameters if P is None else P
    s = np.asarray(s, dtype=float)
    if model.linear:
        eta = np.broadcast_to(np.asarray(model.viscosity(s, P), dtype=float), s.shape)
        return eta.copy(), np.zeros_like(s)
    h = _CS_STEP * (1.0 + np.abs(s))
    z = np.asarray(model.viscosity(s + 1j * h, P), dtype=complex)
    return z.real.copy(), z.imag / h


def stress_and_tangent(model: FluidModel, G: np.ndarray, P: dict | None = None,
                       theta: float = 1.0):
    """Viscous stress tau(G) = 2 eta(s) D and d tau_ij / d G_kl at velocity gradients G.

    With D = sym G and s = 2 D : D: d tau_ij / d G_kl = eta (d_ik d_jl + d_jk d_il)
    + 8 theta (d eta / ds) D_ij D_kl (theta = 1: the derivative; theta < 1: the Newton-Picard
    tangent of the solvers).

    Args:
        G: velocity gradients float[..., 2, 2] (G[i, j] = d u_i / d x_j).

    Returns:
        (tau[..., 2, 2], dtau[..., 2, 2, 2, 2], eta[...]).
    """
    D = 0.5 * (G + np.swapaxes(G, -1, -2))
    s = 2.0 * np.einsum("...ij,...ij->...", D, D)
    eta, deta = viscosity_and_slope(model, s, P)
    tau = 2.0 * eta[..., None, None] * D
    e = np.eye(2)
    sym4 = np.einsum("ik,jl->ijkl", e, e) + np.einsum("jk,il->ijkl", e, e)
    dtau = (eta[..., None, None, None, None] * sym4
            + 8.0 * theta * deta[..., None, None, None, None]
            * np.einsum("...ij,...kl->...ijkl", D, D))
    return tau, dtau, eta


def interface_kappa(model: FluidModel, gw, u_loc: np.ndarray, P: dict | None = None):
    """Per-cut-cell GW viscosity kappa_K and d kappa_K / d u_K (choice ``"local"``).

    kappa_K = kappa_factor eta(s_K), s_K the interface-weighted mean of gamma_dot^2 = 2 D : D over the
    interface points of K (the shear the weak no-slip acts on).

    Args:
        gw: the cut's :class:`~fsi_cutfem.assembly.gerstenberger_wall.GWLocal`.
        u_loc: velocity dofs of the cut cells, float[nc, 12] ((node, component) order).

    Returns:
        (kappa[nc], dkappa[nc, 12]).
    """
    G = gw.velocity_gradient_interface(u_loc)  # (nc, nq, 2, 2)
    D = 0.5 * (G + np.swapaxes(G, -1, -2))
    w = gw._wi
    wsum = np.maximum(w.sum(axis=1), 1e-300)
    s_pts = 2.0 * np.einsum("cqij,cqij->cq", D, D)
    s_K = (w * s_pts).sum(axis=1) / wsum
    eta, deta = viscosity_and_slope(model, s_K, P)
    f = float(model.kappa_factor)
    # d s / d u_(a, alpha) = 4 D : d D = 4 sum_j D_alpha,j d_j psi_a
    ds = 4.0 * np.einsum("cqij,cqaj->cqai", D, gw.grad_basis_interface)  # (nc, nq, 6, 2)
    ds_K = np.einsum("cq,cqai->cai", w, ds).reshape(-1, 12) / wsum[:, None]
    return f * eta, f * deta[:, None] * ds_K


def local_viscosity_range(model: FluidModel, G: np.ndarray, P: dict | None = None):
    """(min, max) of eta over velocity gradients G[..., 2, 2] (rank-local; (inf, -inf) if empty)."""
    if G.size == 0:
        return np.inf, -np.inf
    _, _, eta = stress_and_tangent(model, G, P)
    return float(eta.min()), float(eta.max())


def min_eigenvalue_sym2(c: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of symmetric 2 x 2 tensors stored as (xx, xy, yy) rows."""
    m = 0.5 * (c[:, 0] + c[:, 2])
    return m - np.sqrt(0.25 * (c[:, 0] - c[:, 2]) ** 2 + c[:, 1] ** 2)


def exp_sym2_values(psi: np.ndarray) -> np.ndarray:
    """exp of symmetric 2 x 2 tensors stored as (xx, xy, yy) rows (eigen-decomposition)."""
    A = np.stack([np.stack([psi[:, 0], psi[:, 1]], -1), np.stack([psi[:, 1], psi[:, 2]], -1)],
                 1)
    lam, Q = np.linalg.eigh(A)
    E = np.einsum("nij,nj,nkj->nik", Q, np.exp(lam), Q)
    return np.stack([E[:, 0, 0], E[:, 0, 1], E[:, 1, 1]], -1)


def smallest_eigenvalue_and_place(vals: np.ndarray, X: np.ndarray, comm) -> tuple:
    """The smallest eigenvalue over rank-local symmetric 2 x 2 tensors (xx, xy, yy rows) at
    points X and the point where it is, over all ranks (collective; a tensor that is not
    finite counts as -inf)."""
    if vals.shape[0]:
        lam = min_eigenvalue_sym2(vals)
        lam = np.where(np.isfinite(lam), lam, -np.inf)
        i = int(np.argmin(lam))
        mine = (float(lam[i]), np.asarray(X[i]).copy())
    else:
        mine = (np.inf, np.zeros(2))
    return min(comm.allgather(mine), key=lambda t: t[0])


class ConformationError(FloatingPointError):
    """The conformation tensor of a viscoelastic fluid lost positive definiteness (the
    message names the time, the place and what to change)."""


def check_positive_definite(lam: float, x, where: str) -> float:
    """``lam`` (the smallest eigenvalue of c, at ``x``) if it is positive; else
    :class:`ConformationError` naming ``where`` (solver, model, time), the value and the place
    and what to change. The solvers restore their last good state before it propagates."""
    if not (np.isfinite(lam) and lam > 0.0):
        raise ConformationError(
            f"{where}: the conformation tensor c lost positive definiteness: smallest "
            f"eigenvalue {lam:.3e} at x = ({x[0]:.6g}, {x[1]:.6g}). Reduce dt, or continue in "
            "the Weissenberg number from a converged state; refine the mesh there; or use "
            "formulation='log' (positive definite by construction). The last good state is "
            "kept")
    return float(lam)


def supg_fixed_point(solve, velocity, direction, take_direction, comm, tol: float,
                     max_updates: int, monitor=None, what: str = "steady solve"):
    """The steady SUPG fixed point u_supg = u shared by the cut and the body-fitted solvers.

    ``solve()`` solves with the current SUPG direction; ``velocity()`` and ``direction()``
    give the rank-local owned velocity values of the solution and of the direction;
    ``take_direction()`` sets the direction to the solution's velocity. After the first solve
    the direction is re-taken and the problem re-solved while max|u - u_supg| > tol max|u|
    (collective), at most ``max_updates`` times (then a warning). ``monitor(k, change)`` is
    called after every solve. Returns (re-solves made, the last relative change)."""
    import logging
    from mpi4py import MPI
    solve()
    updates = 0
    while True:
        u, d = velocity(), direction()
        du = comm.allreduce(float(np.max(np.abs(u - d), initial=0.0)), MPI.MAX)
        un = comm.allreduce(float(np.max(np.abs(u), initial=0.0)), MPI.MAX)
        change = du / un if un > 0 else 0.0
        if monitor is not None:
            monitor(updates, change)
        if change <= tol:
            break
        if updates == max_updates:
            logging.getLogger(__name__).warning(
                "%s: the SUPG direction changed by %.2e (> supg_tol %.1e) after %d re-solves",
                what, change, tol, updates)
            break
        take_direction()
        solve()
        updates += 1
    return updates, change
