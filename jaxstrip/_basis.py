"""Clamped B-spline bases on the parameter interval [0, 1] and their quadrature.

A field f(u) = sum_i N_{i,p}(u) c_i is represented by its control values c_i.  Everything here is
set-up work done once per discretisation in NumPy (the knots are static); the solver only sees the
resulting dense basis tables, which it contracts with control values inside jitted code.
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np
from scipy.interpolate import BSpline

__all__ = ["Basis", "make_basis", "evaluate_basis"]


def clamped_uniform_knots(n: int, p: int) -> np.ndarray:
    """Open uniform knot vector with ``n`` basis functions of degree ``p`` on [0, 1]."""
    n_elem = n - p
    inner = np.linspace(0.0, 1.0, n_elem + 1)
    return np.concatenate([np.zeros(p), inner, np.ones(p)])


@dataclasses.dataclass(frozen=True, eq=False)
class Basis:
    """Static tables of a clamped B-spline basis evaluated at Gauss points.

    Attributes (NumPy arrays; Q = n_elem * n_gauss quadrature points):
      knots      (n + p + 1,)  knot vector
      u          (Q,)          quadrature abscissae in [0, 1]
      weight     (Q,)          quadrature weights (sum to 1)
      values     (3, Q, n)     N_i, N_i', N_i'' at the abscissae (dense)
      local      (3, Q, p + 1) the p + 1 non-zero entries of each row of ``values``
      element    (Q,)          element index e of each point; its non-zero basis functions are
                               e, ..., e + p
      integral   (n,)          integral of each basis function over [0, 1]
    """

    n: int
    degree: int
    n_gauss: int
    knots: np.ndarray
    u: np.ndarray
    weight: np.ndarray
    values: np.ndarray
    local: np.ndarray
    element: np.ndarray
    integral: np.ndarray

    @property
    def n_elem(self) -> int:
        return self.n - self.degree

    def greville(self) -> np.ndarray:
        """Greville abscissae (knot averages): where control values sit along [0, 1]."""
        p, t = self.degree, self.knots
        return np.array([t[i + 1 : i + p + 1].mean() for i in range(self.n)])


def _design(knots: np.ndarray, p: int, u: np.ndarray, nu: int) -> np.ndarray:
    n = len(knots) - p - 1
    spline = BSpline(knots, np.eye(n), p, extrapolate=True)
    return spline(u, nu=nu)


@functools.lru_cache(maxsize=64)
def make_basis(n: int, degree: int, n_gauss: int) -> Basis:
    """Build the basis tables for ``n`` control values of degree ``degree``.

    ``n_gauss`` Gauss–Legendre points per knot span integrate polynomials of degree
    2 n_gauss - 1 exactly; the energy density is rational in the control values, so the rule is
    chosen by the convergence study (docs/convergence.md), not by exactness.
    """
    if degree < 3:
        raise ValueError(f"B-spline degree must be at least 3 (C2 centre line), got {degree}")
    if n < degree + 1 + 3:
        raise ValueError(
            f"need at least degree + 4 = {degree + 4} control points per field, got {n}"
        )
    knots = clamped_uniform_knots(n, degree)
    n_elem = n - degree
    xg, wg = np.polynomial.legendre.leggauss(n_gauss)
    h = 1.0 / n_elem
    left = np.arange(n_elem) * h
    u = (left[:, None] + 0.5 * h * (xg[None, :] + 1.0)).ravel()
    weight = np.tile(0.5 * h * wg, n_elem)
    element = np.repeat(np.arange(n_elem), n_gauss)
    values = np.stack([_design(knots, degree, u, k) for k in range(3)])
    cols = element[:, None] + np.arange(degree + 1)[None, :]
    local = np.take_along_axis(values, np.broadcast_to(cols, (3,) + cols.shape), axis=2)
    # Every row of the dense table must be supported on exactly these p + 1 columns.
    assert np.allclose(np.abs(values).sum(axis=2), np.abs(local).sum(axis=2))
    integral = values[0].T @ weight
    return Basis(n, degree, n_gauss, knots, u, weight, values, local, element, integral)


@functools.lru_cache(maxsize=64)
def _span_polynomials(n: int, degree: int) -> np.ndarray:
    """Power-basis coefficients C[e, a, k] of the p + 1 non-zero basis functions on span e:
    N_{e+a}(u) = sum_k C[e, a, k] x^k with x = (u - u_e) / h in [0, 1] (uniform spans)."""
    p = degree
    knots = clamped_uniform_knots(n, p)
    n_elem = n - p
    x = np.linspace(0.0, 1.0, p + 1)
    vander = np.vander(x, p + 1, increasing=True)
    C = np.zeros((n_elem, p + 1, p + 1))
    for e in range(n_elem):
        u = (e + x) / n_elem
        vals = _design(knots, p, u, 0)[:, e : e + p + 1]  # (p+1 points, p+1 functions)
        C[e] = np.linalg.solve(vander, vals).T
    return C


def evaluate_basis(basis: Basis, u, nu: int = 0):
    """Dense basis rows d^nu N_i / du^nu at traced parameters ``u`` (any shape), in JAX.

    Uses the exact per-span power-basis form of the uniform clamped B-splines: one gather and a
    small polynomial evaluation, cheap to compile and to differentiate.
    """
    n, p = basis.n, basis.degree
    n_elem = n - p
    C = jnp.asarray(_span_polynomials(n, p))
    u = jnp.asarray(u)
    flat = jnp.ravel(u)
    e = jnp.clip(jnp.floor(flat * n_elem).astype(int), 0, n_elem - 1)
    x = flat * n_elem - e
    k = np.arange(p + 1)
    # d^nu/dx^nu x^k = k!/(k-nu)! x^(k-nu); du = dx / n_elem.
    fact = np.array([np.prod(np.arange(kk - nu + 1, kk + 1)) if kk >= nu else 0.0 for kk in k])
    powers = jnp.where(k[None, :] >= nu, x[:, None] ** np.maximum(k - nu, 0)[None, :], 0.0)
    local = jnp.einsum("mak,mk->ma", C[e], powers * fact[None, :]) * float(n_elem) ** nu
    rows = jnp.zeros((flat.shape[0], n), dtype=local.dtype)
    cols = e[:, None] + jnp.arange(p + 1)[None, :]
    rows = rows.at[jnp.arange(flat.shape[0])[:, None], cols].set(local)
    return rows.reshape(u.shape + (n,))
