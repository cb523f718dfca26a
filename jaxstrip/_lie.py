r"""Rigid motions for the frame ODE: se(3) brackets, the SE(3) exponential, and a sixth-order
Magnus step.

A pose is (F, x): a rotation F (3 x 3, columns are the body axes in world coordinates) and a
position x.  The body-frame ODE of the strip's centre line is

    F' = F [\omega]_\times,    x' = F v,

with the Darboux vector \omega and the body velocity v (both in body axes).  Its solution over one
step of length h is (F, x) composed with exp(\Omega) for a twist \Omega = (\Omega_\omega, \Omega_v)
given by the Magnus series of the twist field \xi(s) = (\omega(s), v(s)).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._geometry import _hat, small_matmul, small_matvec

__all__ = ["bracket", "se3_exp", "magnus6", "MAGNUS_NODES", "compose", "prefix_compose", "product", "prefix_matmul",
           "small_matmul", "small_matvec", "Jet", "jet_bracket", "exp_pairing_derivatives"]

# Gauss–Legendre nodes of the sixth-order Magnus step on [0, 1].
MAGNUS_NODES = np.array([0.5 - np.sqrt(15.0) / 10.0, 0.5, 0.5 + np.sqrt(15.0) / 10.0])


def bracket(a, b):
    """Lie bracket of twists a = (w_a, v_a), b = (w_b, v_b) as (..., 6) arrays:
    [a, b] = (w_a x w_b, w_a x v_b - w_b x v_a) (the matrix commutator of [[w^, v], [0, 0]])."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return jnp.concatenate([jnp.cross(wa, wb), jnp.cross(wa, vb) - jnp.cross(wb, va)], axis=-1)


def magnus6(x1, x2, x3, h, bracket=bracket):
    r"""Sixth-order Magnus twist over a step of length h for the right-multiplied ODE
    Y' = Y \hat\xi(s), from \xi at the three Gauss nodes (``MAGNUS_NODES``).

    The classical formula (Blanes, Casas & Ros 2000; Blanes et al., Phys. Rep. 470 (2009), eq. 257)
    is for Y' = A Y; transposing turns Y' = Y A into that form with every bracket reversed, so the
    formula is applied with [a, b] replaced by [b, a].  The order is checked in tests/test_darboux.py.
    With ``bracket=jet_bracket`` and ``Jet`` nodes it gives the twist's first and second
    derivatives as well (the formula only adds, scales and brackets).
    """
    br = lambda a, b: bracket(b, a)  # noqa: E731  (reversed bracket: right multiplication)
    s15 = np.sqrt(15.0)
    a1 = h * x2
    a2 = (s15 * h / 3.0) * (x3 - x1)
    a3 = (10.0 * h / 3.0) * (x3 - 2.0 * x2 + x1)
    c1 = br(a1, a2)
    c2 = -(1.0 / 60.0) * br(a1, 2.0 * a3 + c1)
    return a1 + a3 / 12.0 + (1.0 / 240.0) * br(-20.0 * a1 - a3 + c1, a2 + c2)


@dataclasses.dataclass(frozen=True)
class Jet:
    """A twist (..., 6) with its derivatives in D directions, d (..., D, 6), and its second
    derivatives dd (..., D, D, 6): closed under the linear operations and ``jet_bracket``
    (bilinear), which is all the Magnus formula needs."""

    x: jnp.ndarray
    d: jnp.ndarray
    dd: jnp.ndarray
    __array_ufunc__ = None  # (numpy scalars defer to __rmul__)

    def __add__(self, o):
        return Jet(self.x + o.x, self.d + o.d, self.dd + o.dd)

    def __sub__(self, o):
        return Jet(self.x - o.x, self.d - o.d, self.dd - o.dd)

    def __neg__(self):
        return Jet(-self.x, -self.d, -self.dd)

    def __mul__(self, c):  # c: a scalar
        return Jet(c * self.x, c * self.d, c * self.dd)

    __rmul__ = __mul__

    def __truediv__(self, c):
        return self * (1.0 / c)


def jet_bracket(a: Jet, b: Jet) -> Jet:
    """[a, b] of two jets (``bracket`` is bilinear: d[a, b] = [da, b] + [a, db], and
    dd[a, b] = [dda, b] + [da_i, db_j] + [da_j, db_i] + [a, ddb])."""
    x = bracket(a.x, b.x)
    d = bracket(a.d, b.x[..., None, :]) + bracket(a.x[..., None, :], b.d)
    cross = bracket(a.d[..., :, None, :], b.d[..., None, :, :])
    dd = (bracket(a.dd, b.x[..., None, None, :]) + cross + jnp.swapaxes(cross, -3, -2)
          + bracket(a.x[..., None, None, :], b.dd))
    return Jet(x, d, dd)


def _exp_coefficients(u):
    """f_m(u) = sum_k (-u)^k / (2k + m)!, m = 1, 2, 3 (sin t / t, (1 - cos t)/t^2, (t - sin t)/t^3
    at t^2 = u) with their first and second derivatives in u: a Taylor series (13 terms,
    truncation below 1e-18) for u < 4, else closed forms through f_m' = (f_{m-1} - m f_m) / (2u)
    and f_m'' = (f_{m-1}' - (m + 2) f_m') / (2u)."""
    small = u < 4.0
    us = jnp.where(small, u, 1.0)
    series = []
    for m in (1, 2, 3):
        c = [(-1.0) ** k / math.factorial(2 * k + m) for k in range(13)]
        horner = lambda cs: functools.reduce(lambda acc, ck: acc * us + ck, cs[::-1][1:], jnp.full_like(us, cs[-1]))  # noqa: E731
        series.append((horner(c), horner([k * c[k] for k in range(1, 13)]), horner([k * (k - 1) * c[k] for k in range(2, 13)])))
    ul = jnp.where(small, 4.0, u)  # (double where: the unused branch stays finite)
    t = jnp.sqrt(ul)
    sn, cs = jnp.sin(t), jnp.cos(t)
    f0, f1, f2, f3 = cs, sn / t, (1.0 - cs) / ul, (t - sn) / (ul * t)
    d0 = -0.5 * f1
    d1, d2, d3 = (f0 - f1) / (2 * ul), (f1 - 2 * f2) / (2 * ul), (f2 - 3 * f3) / (2 * ul)
    e1, e2, e3 = (d0 - 3 * d1) / (2 * ul), (d1 - 4 * d2) / (2 * ul), (d2 - 5 * d3) / (2 * ul)
    closed = [(f1, d1, e1), (f2, d2, e2), (f3, d3, e3)]
    return [tuple(jnp.where(small, a, b) for a, b in zip(S, C)) for S, C in zip(series, closed)]


def exp_pairing_derivatives(xi, W):
    r"""Gradient (..., 6) and Hessian (..., 6, 6) in the twist xi = (w, v) of the pairing

        f(xi) = <W_R, R> + w_p . p,   (R, p) = se3_exp(xi),   W_R = W[:3, :3],  w_p = W[:3, 3],

    in closed form (W: (..., 4, 4), paired with the step's 4 x 4 matrix; its last row does not
    enter).  With K = [w]_x, K^2 = w w^T - u I, u = |w|^2 and the coefficients a, b, c of
    ``se3_exp`` as functions of u:

        <W_R, R> = tr W_R + a alpha . w + b w^T S w,        alpha = vee(W_R - W_R^T),
                                                             S = sym(W_R) - tr(W_R) I,
        w_p . p  = w_p . v + b w . (v x w_p) + c ((w_p . w)(w . v) - u w_p . v),

    differentiated by hand (a few batched elementwise operations instead of the autodiff
    Hessian of the exponential).  Exact to round-off at w = 0 and for large angles."""
    w, v = xi[..., :3], xi[..., 3:]
    A = W[..., :3, :3]
    wp = W[..., :3, 3]
    u = jnp.sum(w * w, -1)
    (a, a1, a2), (b, b1, b2), (c, c1, c2) = _exp_coefficients(u)
    s1 = lambda x: x[..., None]  # noqa: E731  (scalar -> vector / matrix broadcasting)
    s2 = lambda x: x[..., None, None]  # noqa: E731
    outer = lambda x, y: x[..., :, None] * y[..., None, :]  # noqa: E731
    sym = lambda X: X + jnp.swapaxes(X, -1, -2)  # noqa: E731
    eye = jnp.eye(3, dtype=xi.dtype)
    alpha = jnp.stack([A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]], -1)
    S = 0.5 * sym(A) - s2(jnp.trace(A, axis1=-2, axis2=-1)) * eye
    Sw = jnp.sum(S * w[..., None, :], -1)
    P, Qs = jnp.sum(alpha * w, -1), jnp.sum(w * Sw, -1)
    ww = outer(w, w)
    # rotation part
    g_w = s1(a) * alpha + s1(2 * a1 * P) * w + s1(2 * b) * Sw + s1(2 * b1 * Qs) * w
    H_w = (s2(2 * a1) * sym(outer(alpha, w)) + s2(2 * a1 * P + 2 * b1 * Qs) * eye + s2(4 * a2 * P + 4 * b2 * Qs) * ww
           + s2(2 * b) * S + s2(4 * b1) * sym(outer(Sw, w)))
    # translation part: beta = w . (v x w_p), gamma = (w_p . w)(w . v) - u (w_p . v)
    bw, bv = jnp.cross(v, wp), jnp.cross(wp, w)  # d beta / dw, d beta / dv
    beta = jnp.sum(w * bw, -1)
    wpw, wv, wpv = jnp.sum(wp * w, -1), jnp.sum(w * v, -1), jnp.sum(wp * v, -1)
    gamma = wpw * wv - u * wpv
    gw = s1(wv) * wp + s1(wpw) * v - s1(2 * wpv) * w  # d gamma / dw
    gv = s1(wpw) * w - s1(u) * wp  # d gamma / dv
    g_w = g_w + s1(b) * bw + s1(c) * gw + s1(2 * b1 * beta + 2 * c1 * gamma) * w
    g_v = wp + s1(b) * bv + s1(c) * gv
    H_w = H_w + (s2(2 * b1) * sym(outer(w, bw)) + s2(2 * c1) * sym(outer(w, gw))
                 + s2(2 * b1 * beta + 2 * c1 * gamma - 2 * c * wpv) * eye + s2(4 * b2 * beta + 4 * c2 * gamma) * ww
                 + s2(c) * sym(outer(wp, v)))
    # d^2 beta / dw_i dv_j = -[w_p]_x,ij;  d^2 gamma / dw_i dv_j = w_p,i w_j + (w_p . w) delta_ij - 2 w_i w_p,j
    H_wv = (-s2(b) * _hat(wp) + s2(2 * b1) * outer(w, bv) + s2(2 * c1) * outer(w, gv)
            + s2(c) * (outer(wp, w) + s2(wpw) * eye - 2 * outer(w, wp)))
    H = jnp.concatenate([jnp.concatenate([H_w, H_wv], -1),
                         jnp.concatenate([jnp.swapaxes(H_wv, -1, -2), jnp.zeros_like(H_w)], -1)], -2)
    return jnp.concatenate([g_w, g_v], -1), H


def se3_exp(xi):
    r"""exp of twists (..., 6) -> (R (..., 3, 3), p (..., 3)):

        R = I + a K + b K^2,   p = (I + b K + c K^2) v,   K = [\omega]_\times,
        a = sin(t)/t,  b = (1 - cos t)/t^2,  c = (t - sin t)/t^3,  t = |\omega|,

    with Taylor series below t = 1e-2 (double ``where``: value and derivatives stay exact at 0)."""
    w, v = xi[..., :3], xi[..., 3:]
    t2 = jnp.sum(w * w, axis=-1)[..., None, None]
    small = t2 < 1e-4
    safe2 = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(safe2)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(t)) / safe2)
    c = jnp.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - jnp.sin(t)) / (safe2 * t))
    K = _hat(w)
    K2 = small_matmul(K, K)
    eye = jnp.eye(3, dtype=xi.dtype)
    R = eye + a * K + b * K2
    V = eye + b * K + c * K2
    return R, small_matvec(V, v)


def compose(A, B):
    """(R_a, p_a) then (R_b, p_b) in body axes of a: (R_a R_b, p_a + R_a p_b)."""
    Ra, pa = A
    Rb, pb = B
    return small_matmul(Ra, Rb), pa + small_matvec(Ra, pb)


def _identity(R, p):
    return jnp.broadcast_to(jnp.eye(3, dtype=R.dtype), R.shape[1:]), jnp.zeros(p.shape[1:], p.dtype)


def prefix_compose(R, p):
    """Prefix products of rigid motions (R_j, p_j), j = 1..N (leading axis): (R_1 .. R_j, ...) for
    every j, by a sequential scan.

    Sequential rather than an associative scan (depth log N): the scan's body is a handful of
    fused element-wise kernels, where the tree's levels of slices, products and interleaves
    make many (for N = 60 on XLA:CPU: 9 kernels against 62, 60 against 364 ms to compile, 12
    against 32 us to run; under a jvp about 20 kernels against 135)."""
    def step(acc, m):
        acc = compose(acc, m)
        return acc, acc

    return jax.lax.scan(step, _identity(R, p), (R, p))[1]


def product(R, p):
    """The product (R_1 .. R_N, p) of rigid motions (R_j, p_j) (leading axis), by a sequential
    scan (see ``prefix_compose``)."""
    return jax.lax.scan(lambda acc, m: (compose(acc, m), None), _identity(R, p), (R, p))[0]


def prefix_matmul(T):
    """Prefix products T_1 .. T_j of small matrices T (N, k, k), by a sequential scan (see
    ``prefix_compose``)."""
    def step(acc, m):
        acc = small_matmul(acc, m)
        return acc, acc

    return jax.lax.scan(step, jnp.eye(T.shape[-1], dtype=T.dtype), T)[1]
