"""Semi-analytic reference solutions for the fluid models (verification).

:func:`channel_profile`: fully developed flow of a generalised Newtonian fluid between two
parallel plates a distance H apart, driven by a pressure gradient (or an equivalent body force)
G = -dp/dx [Pa m^-1]. The momentum balance across the gap gives a shear stress linear in the
distance y from one plate, tau_xy(y) = G (H/2 - y), and the shear rate follows from inverting
tau = eta(gamma_dot) gamma_dot, which is monotone for the Carreau law with n > 0 (its slope is
d tau / d gamma_dot >= n eta > 0). The velocity is u(y) = int_0^y gamma_dot(s) ds, symmetric
about the centre line. Beyond a wall (y < 0 or y > H, up to H/2) the profile continues with the
same linear stress, the smooth extension of the solution that Dirichlet data on nodes
outside a cut fluid domain must take.

The inversion is a vectorised bisection in log(gamma_dot) to round-off, and the integral is a
composite Gauss-Legendre rule on a fine partition of [0, H/2], so the profile is exact to
~1e-13 relative for the smooth laws here (checked against the Newtonian parabola and the
power-law limit in tests/test_shear_thinning.py).
"""

from __future__ import annotations

import numpy as np

from fsi_cutfem.fluid.models import as_model

__all__ = ["shear_rate_at_stress", "channel_profile"]


def shear_rate_at_stress(model, tau) -> np.ndarray:
    """gamma_dot >= 0 with eta(gamma_dot) gamma_dot = |tau| [s^-1], elementwise."""
    model = as_model(model)
    P = model.parameters
    tau = np.abs(np.asarray(tau, dtype=float))
    out = np.zeros_like(tau)
    pos = tau > 0
    if not pos.any():
        return out
    t = tau[pos]
    # brackets: eta_min <= eta <= eta_max, so t / eta_max <= gamma_dot <= t / eta_min
    e_hi = max(model.zero_shear_viscosity, model.infinite_shear_viscosity)
    e_lo = min(model.zero_shear_viscosity, model.infinite_shear_viscosity)
    lo, hi = np.log(t / e_hi), np.log(t / e_lo)
    lo, hi = lo - 1e-12 * np.abs(lo) - 1e-300, hi + 1e-12 * np.abs(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        g = np.exp(mid)
        f = np.asarray(model.viscosity(g * g, P), float) * g - t
        hi = np.where(f > 0, mid, hi)
        lo = np.where(f > 0, lo, mid)
        if np.all(hi - lo <= 1e-15 * np.maximum(1.0, np.abs(hi))):
            break
    out[pos] = np.exp(0.5 * (lo + hi))
    return out


def channel_profile(model, G: float, H: float, pieces: int = 400, order: int = 12):
    """The velocity profile u(y) [m/s] of pressure-driven plane channel flow, 0 <= y <= H.

    Args:
        model: fluid model (or a Newtonian viscosity).
        G: driving pressure gradient -dp/dx (or body force density) [Pa m^-1] (> 0: flow in
            +x).
        H: gap width [m].
        pieces, order: composite Gauss-Legendre rule on [0, H/2] (pieces x order points).

    Returns:
        A callable u(y) (numpy arrays) with attributes
        ``wall_shear_rate`` [s^-1] and ``mean_velocity`` [m/s].
    """
    model = as_model(model)
    half = 0.5 * H
    edges = np.linspace(0.0, half, pieces + 1)
    xg, wg = np.polynomial.legendre.leggauss(order)

    def gdot(y):  # shear rate du/dy at distance y from the wall (y < 0: beyond it)
        return np.sign(G) * shear_rate_at_stress(model, G * (half - y))

    a, b = edges[:-1], edges[1:]
    pts = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * xg[None, :]
    cum = np.concatenate([[0.0], np.cumsum((0.5 * (b - a)[:, None] * wg[None, :]
                                             * gdot(pts)).sum(axis=1))])

    def u(y):
        y = np.asarray(y, dtype=float)
        if np.any(y < -0.5 * H) or np.any(y > 1.5 * H):
            raise ValueError("channel_profile: y outside [-H/2, 3H/2]")
        z = np.minimum(y, H - y)  # signed distance to the nearer wall (< 0 beyond it)
        inside = z >= 0
        zi = np.where(inside, z, 0.0)
        k = np.clip(np.searchsorted(edges, zi, side="right") - 1, 0, pieces - 1)
        lo = edges[k]
        # Gauss rule on [lo, z] for the remainder of the interval
        s = 0.5 * (lo + zi)[..., None] + 0.5 * (zi - lo)[..., None] * xg
        rem = (0.5 * (zi - lo)[..., None] * wg * gdot(s)).sum(axis=-1)
        out = cum[k] + rem
        # beyond a wall: the same momentum balance continued (tau linear in the distance),
        # u(z) = -int_z^0 gamma_dot, on composite Gauss pieces: the smooth extension that
        # Dirichlet data at nodes outside a cut fluid domain need
        zo = np.where(inside, 0.0, z)
        sub = np.linspace(0.0, 1.0, 9)
        ext = np.zeros_like(zo)
        for a, b in zip(sub[:-1], sub[1:]):
            s = (zo * a)[..., None] + (zo * (b - a))[..., None] * 0.5 * (xg + 1.0)
            ext += (0.5 * (b - a) * zo)[...] * (wg * gdot(s)).sum(axis=-1)
        return np.where(inside, out, ext)

    u.wall_shear_rate = float(abs(gdot(np.array([0.0]))[0]))
    # mean velocity: (2 / H) int_0^{H/2} u dy = (2 / H) int_0^{H/2} (H/2 - s) gdot(s) ds
    u.mean_velocity = float((2.0 / H) * (0.5 * (b - a)[:, None] * wg[None, :]
                                          * (half - pts) * gdot(pts)).sum())
    return u
