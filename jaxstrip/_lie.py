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

import jax.numpy as jnp
import numpy as np

from ._geometry import _hat

__all__ = ["bracket", "se3_exp", "magnus6", "MAGNUS_NODES", "compose"]

# Gauss–Legendre nodes of the sixth-order Magnus step on [0, 1].
MAGNUS_NODES = np.array([0.5 - np.sqrt(15.0) / 10.0, 0.5, 0.5 + np.sqrt(15.0) / 10.0])


def bracket(a, b):
    """Lie bracket of twists a = (w_a, v_a), b = (w_b, v_b) as (..., 6) arrays:
    [a, b] = (w_a x w_b, w_a x v_b - w_b x v_a) (the matrix commutator of [[w^, v], [0, 0]])."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return jnp.concatenate([jnp.cross(wa, wb), jnp.cross(wa, vb) - jnp.cross(wb, va)], axis=-1)


def magnus6(x1, x2, x3, h):
    r"""Sixth-order Magnus twist over a step of length h for the right-multiplied ODE
    Y' = Y \hat\xi(s), from \xi at the three Gauss nodes (``MAGNUS_NODES``).

    The classical formula (Blanes, Casas & Ros 2000; Blanes et al., Phys. Rep. 470 (2009), eq. 257)
    is for Y' = A Y; transposing turns Y' = Y A into that form with every bracket reversed, so the
    formula is applied with [a, b] replaced by [b, a].  The order is checked in tests/test_darboux.py.
    """
    br = lambda a, b: bracket(b, a)  # noqa: E731  (reversed bracket: right multiplication)
    s15 = np.sqrt(15.0)
    a1 = h * x2
    a2 = (s15 * h / 3.0) * (x3 - x1)
    a3 = (10.0 * h / 3.0) * (x3 - 2.0 * x2 + x1)
    c1 = br(a1, a2)
    c2 = -(1.0 / 60.0) * br(a1, 2.0 * a3 + c1)
    return a1 + a3 / 12.0 + (1.0 / 240.0) * br(-20.0 * a1 - a3 + c1, a2 + c2)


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
    K2 = K @ K
    eye = jnp.eye(3, dtype=xi.dtype)
    R = eye + a * K + b * K2
    V = eye + b * K + c * K2
    return R, jnp.einsum("...ij,...j->...i", V, v)


def compose(A, B):
    """(R_a, p_a) then (R_b, p_b) in body axes of a: (R_a R_b, p_a + R_a p_b)."""
    Ra, pa = A
    Rb, pb = B
    return Ra @ Rb, pa + jnp.einsum("...ij,...j->...i", Ra, pb)

