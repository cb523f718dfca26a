"""Independent reference solutions (SciPy), used by the tests and experiments to check jaxstrip.

Nothing here shares code with the solver: the planar elastica is solved by shooting on its ODE
with an adaptive high-order integrator.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

__all__ = ["Elastica", "clamped_elastica", "elastica_second_variation", "Cantilever", "loaded_cantilever",
           "lateral_buckling_load"]


@dataclasses.dataclass(frozen=True)
class Elastica:
    """A planar clamped–clamped elastica with unit length and unit bending stiffness.

    theta(s) is the tangent angle in the (x, z) plane, from +x towards +z.  ``energy`` is
    (1/2) int theta'^2 ds; ``force`` (fx, fz) = dE/d(end position) is the force the end clamp
    exerts on the strip; ``moment`` = dE/d(end angle) = theta'(1).
    """

    energy: float
    force: np.ndarray
    moment: float
    s: np.ndarray
    x: np.ndarray
    z: np.ndarray
    theta: np.ndarray
    start_curvature: float


def _shoot(k0, fx, fz, s_eval=None):
    # theta' = k, k' = fx sin(theta) - fz cos(theta), from the Euler–Lagrange equation of
    # (1/2) int theta'^2 - fx (int cos theta - X) - fz (int sin theta - Z).
    def rhs(s, y):
        th, k, x, z, e = y
        return [k, fx * np.sin(th) - fz * np.cos(th), np.cos(th), np.sin(th), 0.5 * k * k]

    return solve_ivp(rhs, (0.0, 1.0), [0.0, k0, 0.0, 0.0, 0.0], method="DOP853", rtol=1e-13,
                     atol=1e-14, dense_output=True, t_eval=s_eval)


def clamped_elastica(end_x, end_z, end_angle, guess=(0.0, 0.0, 0.0), steps=100):
    """Shoot for the elastica from (0, 0) with angle 0 to (end_x, end_z) with ``end_angle``.

    The unknowns (theta'(0), fx, fz) are continued from the straight strip (end at (1, 0), angle
    0) to the requested end in ``steps`` increments, starting from ``guess`` at the first step;
    the branch reached is the one connected to the straight strip along that path.
    """
    unknowns = np.asarray(guess, dtype=float)
    previous = unknowns
    for i, h in enumerate(np.linspace(0.0, 1.0, steps + 1)[1:]):
        # Secant predictor along the path keeps fsolve on the branch it started on.
        predicted = unknowns if i == 0 else 2 * unknowns - previous
        previous = unknowns
        X = (1 - h) * 1.0 + h * end_x
        Z = h * end_z
        A = h * end_angle

        def residual(q):
            sol = _shoot(*q)
            th, k, x, z, e = sol.y[:, -1]
            return [th - A, x - X, z - Z]

        unknowns, info, ier, msg = fsolve(residual, predicted, full_output=True, xtol=1e-14)
        if ier != 1 and np.max(np.abs(residual(unknowns))) > 1e-11:
            raise RuntimeError(f"elastica shooting failed at h={h}: {msg}")
    k0, fx, fz = unknowns
    s = np.linspace(0.0, 1.0, 201)
    sol = _shoot(k0, fx, fz, s)
    th, k, x, z, e = sol.y
    end = _shoot(k0, fx, fz).y[:, -1]
    return Elastica(energy=float(end[4]), force=np.array([fx, fz]), moment=float(end[1]),
                    s=s, x=x, z=z, theta=th, start_curvature=float(k0))


def elastica_second_variation(el: Elastica, n: int = 2000, count: int = 3):
    """Smallest eigenvalues of the second variation of a clamped elastica (stability reference).

    With E = (1/2) int theta'^2 and the end conditions int cos(theta) = X, int sin(theta) = Z
    enforced by multipliers (lambda_x, lambda_z) = -(fx, fz), the second variation along an angle
    perturbation eta(s) is

        Q(eta) = int eta'^2 + (fx cos(theta) + fz sin(theta)) eta^2 ds,

    on eta(0) = eta(1) = 0 (clamped angles) with int eta sin(theta) = int eta cos(theta) = 0 (fixed
    end position).  The equilibrium is stable when Q > 0 on that space.  Q is discretised by
    second-order finite differences on n intervals (theta from a fresh shooting on that grid),
    restricted to the constraints with an orthonormal null-space basis, and its eigenvalues
    (with respect to the L2 product) are returned, ascending.
    """
    s = np.linspace(0.0, 1.0, n + 1)
    fx, fz = el.force
    theta = _shoot(el.start_curvature, fx, fz, s).y[0]
    h = 1.0 / n
    th = theta[1:-1]
    q = fx * np.cos(th) + fz * np.sin(th)
    m = n - 1
    A = (np.diag(np.full(m, 2.0)) - np.diag(np.ones(m - 1), 1) - np.diag(np.ones(m - 1), -1)) / h**2 + np.diag(q)
    B = np.stack([np.sin(th), np.cos(th)])
    _, _, Vt = np.linalg.svd(B, full_matrices=True)
    Z = Vt[2:].T
    return np.linalg.eigvalsh(Z.T @ A @ Z)[:count]


@dataclasses.dataclass(frozen=True)
class Cantilever:
    """A planar cantilever of unit length and unit bending stiffness under a uniform dead load q
    per unit length and a dead force P at its free end, both downwards (-z), clamped at the origin
    along +x, free at s = 1.

    theta(s) is the tangent angle from +x towards +z (negative: the strip hangs down).
    ``potential`` is (1/2) int theta'^2 ds minus the loads' work, (1/2) int theta'^2 + q int z ds
    + P z(1); ``tip`` the end position (x, z) and ``tip_angle`` theta(1)."""

    load: float
    tip: np.ndarray
    tip_angle: float
    potential: float
    root_curvature: float


def loaded_cantilever(load: float, tip: float = 0.0, at: float = 1.0) -> Cantilever:
    """The large-deflection cantilever under a uniform dead load q = ``load`` (in units B / L^3)
    and a dead force P = ``tip`` (units B / L^2) at arc length ``at`` (units L; default the free
    end), both downwards, by shooting on the curvature at the clamp: theta'' = (q (1 - s) + P
    [s < at]) cos theta (the bending moment of the loads beyond s), theta(0) = 0, theta'(1) = 0
    (no moment at the free end), integrated with DOP853 at rtol 1e-13 piecewise on [0, at] and
    [at, 1] (the force makes theta'' jump at ``at``) together with x' = cos theta, z' = sin theta,
    the bending energy and int z ds.  ``potential`` is then (1/2) int theta'^2 + q int z ds + P z(at);
    ``tip`` the end position.  Independent of the solver."""
    q, P, a = float(load), float(tip), float(at)

    def run(k0):
        def rhs(s, y, force):
            th, k, x, z, e, zint = y
            return [k, (q * (1.0 - s) + force) * np.cos(th), np.cos(th), np.sin(th), 0.5 * k * k, z]
        y = np.array([0.0, k0, 0.0, 0.0, 0.0, 0.0])
        z_at = 0.0
        for lo, hi, force in ((0.0, a, P), (a, 1.0, 0.0)):
            if hi > lo:
                y = solve_ivp(rhs, (lo, hi), y, args=(force,), method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
            if hi == a:
                z_at = y[3]
        return y, z_at

    # (The root curvature lies in [-(q/2 + P a), 0]: the small-load value is -(q/2 + P a) and the lever arm only
    # shortens as the strip hangs down.)
    top = 0.5 * q + P * a
    k0 = 0.0 if top == 0 else brentq(lambda k: run(k)[0][1], -top - 1e-12, 0.0, xtol=1e-16, rtol=1e-15)
    y, z_at = run(k0)
    return Cantilever(load=q, tip=np.array([y[2], y[3]]), tip_angle=float(y[0]),
                      potential=float(y[4] + q * y[5] + P * z_at),
                      root_curvature=float(k0))


def lateral_buckling_load() -> float:
    """The lateral-torsional buckling load of a cantilever rod under a uniform dead load through
    its centre line, q_c L^3 / sqrt(EI GJ), from the linearised Kirchhoff equations: the twist
    angle obeys GJ phi'' + (M(s)^2 / EI) phi = 0 with the bending moment M = q (L - s)^2 / 2,
    phi(0) = 0 (clamped) and phi'(L) = 0 (free).  With k = q^2 L^6 / (4 EI GJ) this is
    phi'' + k (1 - s)^4 phi = 0; the smallest k with phi'(1) = 0 is found by shooting
    (DOP853, rtol 1e-13) and bracketing, and q_c L^3 / sqrt(EI GJ) = 2 sqrt(k) (Timoshenko &
    Gere's 12.85)."""

    def end_slope(k):
        r = solve_ivp(lambda s, y: [y[1], -k * (1.0 - s) ** 4 * y[0]], (0.0, 1.0), [0.0, 1.0], method="DOP853",
                      rtol=1e-13, atol=1e-15)
        return r.y[1, -1]

    ks = np.linspace(1.0, 100.0, 100)
    v = [end_slope(k) for k in ks]
    i = next(j for j in range(len(ks) - 1) if v[j] * v[j + 1] < 0)
    return 2.0 * np.sqrt(brentq(end_slope, ks[i], ks[i + 1], xtol=1e-14, rtol=1e-15))
