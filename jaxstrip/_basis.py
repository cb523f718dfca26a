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

__all__ = ["Basis", "make_basis", "evaluate_basis", "element_breaks", "subdivide", "gauss_rule"]


def element_breaks(n_elem: int, grading: float = 0.0) -> np.ndarray:
    r"""The knot spans' boundaries (n_elem + 1,) on [0, 1]: uniform, or graded towards both ends,

        u_i = x_i - g sin(2 pi x_i) / (2 pi),   x_i = i / n_elem,

    a smooth map whose spans shrink to (1 - g) / n_elem at the ends and grow to (1 + g) / n_elem
    in the middle (boundary layers at the clamps, for example the ruling angle's, whose width
    is of the order of the strip's width).  Halving every span (x on the twice finer grid) keeps
    the coarse breaks, so refinements are nested."""
    x = np.linspace(0.0, 1.0, n_elem + 1)
    if grading == 0.0:
        return x
    u = x - grading * np.sin(2.0 * np.pi * x) / (2.0 * np.pi)
    u[0], u[-1] = 0.0, 1.0
    return u


def subdivide(bounds: np.ndarray, per_span: int) -> np.ndarray:
    """The points splitting every span [bounds_e, bounds_e+1] into ``per_span`` equal parts: the
    spans' left ends and the inner points, in order, (n_elem * per_span,) (the last bound not
    included)."""
    b = np.asarray(bounds, float)
    return (b[:-1, None] + np.diff(b)[:, None] * np.arange(per_span)[None, :] / per_span).ravel()


def gauss_rule(bounds: np.ndarray, points: int, uniform: bool) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre abscissae and weights, ``points`` per knot span of ``bounds`` (on uniform
    spans from the exact i / n_elem and 1 / n_elem)."""
    n_elem = len(bounds) - 1
    xg, wg = np.polynomial.legendre.leggauss(points)
    if uniform:
        h = np.full(n_elem, 1.0 / n_elem)
        left = np.arange(n_elem) * h
    else:
        h = np.diff(bounds)
        left = np.asarray(bounds[:-1])
    return (left[:, None] + 0.5 * h[:, None] * (xg[None, :] + 1.0)).ravel(), (0.5 * h[:, None] * wg[None, :]).ravel()


def clamped_uniform_knots(n: int, p: int, grading: float = 0.0, kinks: tuple = (), jumps: tuple = (),
                          extra: tuple = ()) -> np.ndarray:
    """Open knot vector with ``n`` basis functions of degree ``p`` on [0, 1] (``knot_layout``)."""
    return knot_layout(n, p, grading, kinks, jumps, extra)[0]


def _piece_spans(n_elem: int, lengths: tuple) -> np.ndarray:
    """Knot spans per piece: in proportion to the pieces' lengths, at least one each; for even
    n_elem twice the split of n_elem / 2 (where that one exists), so that halving every span
    (``_resolution.refined``) gives nested knots."""
    K1 = len(lengths)
    if n_elem % 2 == 0 and n_elem // 2 >= K1:
        return 2 * _piece_spans(n_elem // 2, lengths)
    lengths = np.asarray(lengths)
    m = np.maximum(1, np.floor(n_elem * lengths).astype(int))
    while m.sum() < n_elem:
        m[np.argmax(lengths / m)] += 1
    while m.sum() > n_elem:
        m[np.argmax(np.where(m > 1, m / lengths, -np.inf))] -= 1
    return m


def interior_spans(n: int, p: int, kinks: tuple = (), jumps: tuple = ()) -> int:
    """The number of knot spans of ``n`` B-splines of degree p whose knot vector has multiplicity p
    at ``kinks`` and p + 1 at ``jumps``."""
    return n - p - (p - 1) * len(kinks) - p * len(jumps)


@functools.lru_cache(maxsize=256)
def knot_layout(n: int, p: int, grading: float = 0.0, kinks: tuple = (), jumps: tuple = (), extra: tuple = ()):
    """(knots, bounds, first) of ``n`` clamped B-splines of degree ``p``: the knot vector, the knot
    spans' boundaries (n_elem + 1,) and the first non-zero basis function of each span (n_elem,).

    Without kinks and jumps the spans are ``element_breaks(n - p, grading)`` with simple interior
    knots.  At a kink (an arc length in (0, 1) where the fields may have a corner: an interior
    point force, whose force makes the curvature's slope jump) the knot has multiplicity p, so the
    splines are only continuous there; at a jump (a point moment: the curvature itself jumps)
    multiplicity p + 1, so they may jump.  ``extra``: simple knots (multiplicity 1: the splines
    keep their full smoothness) at given arc lengths, for local refinement.  The remaining spans
    (``interior_spans``) are shared between the pieces between breaks in proportion to their
    lengths (at least one each), uniform (or graded) within each piece."""
    if not kinks and not jumps and not extra:
        bounds = element_breaks(n - p, grading)
        return np.concatenate([np.zeros(p), bounds, np.ones(p)]), bounds, np.arange(n - p)
    mult = {float(k): p for k in kinks}
    mult.update({float(j): p + 1 for j in jumps})
    mult.update({float(k): 1 for k in extra})
    breaks = sorted(mult)
    n_elem = interior_spans(n, p, kinks, jumps)
    if n_elem < len(breaks) + 1:
        raise ValueError(f"{n} control values of degree {p} leave {n_elem} knot spans for {len(breaks) + 1} pieces "
                         "between the breaks; give more control values")
    cuts = np.concatenate([[0.0], np.asarray(breaks, float), [1.0]])
    lengths = np.diff(cuts)
    m = _piece_spans(n_elem, tuple(lengths))
    pieces = [cuts[k] + lengths[k] * element_breaks(int(m[k]), grading) for k in range(len(lengths))]
    bounds = np.concatenate([pieces[0]] + [piece[1:] for piece in pieces[1:]])
    bounds[0], bounds[-1] = 0.0, 1.0
    inner = []
    for k, piece in enumerate(pieces):
        inner += list(piece[1:-1])
        if k < len(breaks):
            inner += [cuts[k + 1]] * mult[breaks[k]]
            bounds[sum(m[:k + 1])] = cuts[k + 1]  # (the break exactly, not its rounded piece end)
    knots = np.concatenate([np.zeros(p + 1), inner, np.ones(p + 1)])
    assert len(knots) == n + p + 1
    first = np.searchsorted(knots, bounds[:-1], side="right") - 1 - p
    return knots, bounds, first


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
      grading    float         the knots' grading (``element_breaks``; 0: uniform)
      kinks      tuple         arc lengths of the knots of multiplicity p (``knot_layout``)
      jumps      tuple         arc lengths of the knots of multiplicity p + 1
      extra      tuple         arc lengths of extra simple knots (local refinement)
      bounds     (n_elem + 1,) the knot spans' boundaries
      first      (n_elem,)     the first non-zero basis function of each span (e without kinks)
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
    grading: float = 0.0
    kinks: tuple = ()
    jumps: tuple = ()
    bounds: np.ndarray | None = None
    first: np.ndarray | None = None
    extra: tuple = ()

    @property
    def n_elem(self) -> int:
        return interior_spans(self.n, self.degree, self.kinks, self.jumps)

    @property
    def uniform(self) -> bool:
        """Uniform spans with simple knots (the tables' exact uniform formulas apply)."""
        return self.grading == 0.0 and not self.kinks and not self.jumps and not self.extra

    def greville(self) -> np.ndarray:
        """Greville abscissae (knot averages): where control values sit along [0, 1]."""
        p, t = self.degree, self.knots
        return np.array([t[i + 1 : i + p + 1].mean() for i in range(self.n)])


def _design(knots: np.ndarray, p: int, u: np.ndarray, nu: int) -> np.ndarray:
    """The design matrix (len(u), n) of the nu-th derivatives of the n = len(knots) - p - 1
    B-splines of degree p at the points u.

    Each point is evaluated on the knot interval t_i <= u < t_{i+1} that holds it (right-
    continuous at interior knots, the last non-empty interval at the end u = t_n, and the first
    or last polynomial piece beyond the ends), by the Cox-de Boor recursion from N_{i,0} = 1 on
    that interval, and derivatives by d N_{i,k} = k (N_{i,k-1} / (t_{i+k} - t_i) -
    N_{i+1,k-1} / (t_{i+k+1} - t_{i+1})) (0 / 0 := 0).  The same values as
    ``scipy.interpolate.BSpline(knots, I, p, extrapolate=True)(u, nu)`` (tests/test_functional.py),
    without importing SciPy (about a second) on the way to a first solve."""
    t = np.asarray(knots, float)
    u = np.atleast_1d(np.asarray(u, float))
    n = len(t) - p - 1
    span = np.clip(np.searchsorted(t, u, side="right") - 1, p, n - 1)

    def ratio(num, den):  # num / den with 0 where den == 0 (repeated knots)
        safe = np.where(den > 0, den, 1.0)
        return np.where(den > 0, num / safe, 0.0)

    def basis(k, order):  # (len(u), len(t) - k - 1): order-th derivatives of degree k
        if order > k:
            return np.zeros((len(u), len(t) - k - 1))
        if k == 0:
            out = np.zeros((len(u), len(t) - 1))
            out[np.arange(len(u)), span] = 1.0
            return out
        prev = basis(k - 1, order - 1 if order else 0)
        left = t[k:-1] - t[:-k - 1]  # t_{i+k} - t_i, i = 0 .. len(t) - k - 2
        right = t[k + 1:] - t[1:-k]  # t_{i+k+1} - t_{i+1}
        if order:
            return k * (ratio(prev[:, :-1], left) - ratio(prev[:, 1:], right))
        return (ratio((u[:, None] - t[None, :-k - 1]) * prev[:, :-1], left)
                + ratio((t[None, k + 1:] - u[:, None]) * prev[:, 1:], right))

    return basis(p, nu)


@functools.lru_cache(maxsize=64)
def make_basis(n: int, degree: int, n_gauss: int, grading: float = 0.0, kinks: tuple = (), jumps: tuple = (),
               extra: tuple = ()) -> Basis:
    """Build the basis tables for ``n`` control values of degree ``degree`` on knots of the given
    ``grading``, ``kinks``, ``jumps`` and ``extra`` simple knots (``knot_layout``).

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
    knots, bounds, first = knot_layout(n, degree, grading, tuple(kinks), tuple(jumps), tuple(extra))
    n_elem = len(bounds) - 1
    u, weight = gauss_rule(bounds, n_gauss, grading == 0.0 and not kinks and not jumps and not extra)
    element = np.repeat(np.arange(n_elem), n_gauss)
    values = np.stack([_design(knots, degree, u, k) for k in range(3)])
    cols = first[element][:, None] + np.arange(degree + 1)[None, :]
    local = np.take_along_axis(values, np.broadcast_to(cols, (3,) + cols.shape), axis=2)
    # Every row of the dense table must be supported on exactly these p + 1 columns.
    assert np.allclose(np.abs(values).sum(axis=2), np.abs(local).sum(axis=2))
    integral = values[0].T @ weight
    return Basis(n, degree, n_gauss, knots, u, weight, values, local, element, integral, float(grading),
                 tuple(kinks), tuple(jumps), bounds, first, tuple(extra))


@functools.lru_cache(maxsize=64)
def _span_polynomials(n: int, degree: int, grading: float = 0.0, kinks: tuple = (), jumps: tuple = (),
                      extra: tuple = ()) -> np.ndarray:
    """Power-basis coefficients C[e, a, k] of the p + 1 non-zero basis functions on span e:
    N_{first_e+a}(u) = sum_k C[e, a, k] x^k with x = (u - u_e) / h_e in [0, 1]."""
    p = degree
    knots, bounds, first = knot_layout(n, p, grading, kinks, jumps, extra)
    n_elem = len(bounds) - 1
    uniform = grading == 0.0 and not kinks and not jumps and not extra
    x = np.linspace(0.0, 1.0, p + 1)
    vander = np.vander(x, p + 1, increasing=True)
    C = np.zeros((n_elem, p + 1, p + 1))
    for e in range(n_elem):
        if uniform:
            u = (e + x) / n_elem
        else:  # (at a jump the design matrix takes the next span's value at the span's right end:
            #     the polynomial is fitted from inside the span)
            u = np.minimum(bounds[e] + x * (bounds[e + 1] - bounds[e]), np.nextafter(bounds[e + 1], 0.0))
        vals = _design(knots, p, u, 0)[:, first[e] : first[e] + p + 1]  # (p+1 points, p+1 functions)
        C[e] = np.linalg.solve(vander, vals).T
    return C


def evaluate_basis(basis: Basis, u, nu: int = 0):
    """Dense basis rows d^nu N_i / du^nu at traced parameters ``u`` (any shape), in JAX.

    Uses the exact per-span power-basis form of the clamped B-splines: one gather and a small
    polynomial evaluation, cheap to compile and to differentiate.
    """
    n, p = basis.n, basis.degree
    n_elem = basis.n_elem
    C = jnp.asarray(_span_polynomials(n, p, basis.grading, basis.kinks, basis.jumps, basis.extra))
    u = jnp.asarray(u)
    flat = jnp.ravel(u)
    if basis.uniform:
        e = jnp.clip(jnp.floor(flat * n_elem).astype(int), 0, n_elem - 1)
        x = flat * n_elem - e
        scale = float(n_elem) ** nu
        first = e
    else:
        bounds = jnp.asarray(basis.bounds)
        e = jnp.clip(jnp.searchsorted(bounds, flat, side="right") - 1, 0, n_elem - 1)
        width = bounds[e + 1] - bounds[e]
        x = (flat - bounds[e]) / width
        scale = (1.0 / width[:, None]) ** nu
        first = jnp.asarray(basis.first)[e]
    k = np.arange(p + 1)
    # d^nu/dx^nu x^k = k!/(k-nu)! x^(k-nu); du = h_e dx.
    fact = np.array([np.prod(np.arange(kk - nu + 1, kk + 1)) if kk >= nu else 0.0 for kk in k])
    powers = jnp.where(k[None, :] >= nu, x[:, None] ** np.maximum(k - nu, 0)[None, :], 0.0)
    local = jnp.einsum("mak,mk->ma", C[e], powers * fact[None, :]) * scale
    rows = jnp.zeros((flat.shape[0], n), dtype=local.dtype)
    cols = first[:, None] + jnp.arange(p + 1)[None, :]
    rows = rows.at[jnp.arange(flat.shape[0])[:, None], cols].set(local)
    return rows.reshape(u.shape + (n,))
