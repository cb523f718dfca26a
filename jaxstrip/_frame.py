r"""Rotation-minimising (Bishop, relatively parallel) frames by the double-reflection method.

A relatively parallel frame (t, m_1, m_2) of a C^2 curve satisfies, with primes for d/ds,

    t' = k_1 m_1 + k_2 m_2,    m_1' = -k_1 t,    m_2' = -k_2 t,

i.e. m_1 is parallel transported along the curve: it never rotates about t.  It is fixed by its
value at one point, and m_2 = t \times m_1.  (With u not arc length every right-hand side carries
the speed |\dot\gamma|; see NOTES.md.)

The double-reflection method (W. Wang, B. Jüttler, D. Zheng, Y. Liu, "Computation of rotation
minimizing frames", ACM Trans. Graph. 27(1), 2008) transports a reference vector r_i from a point
x_i with unit tangent t_i to the next point x_{i+1} with unit tangent t_{i+1} by two reflections:

    v_1 = x_{i+1} - x_i,                 R_1 y = y - 2 (v_1 . y) / (v_1 . v_1) v_1,
    r^L = R_1 r_i,  t^L = R_1 t_i,
    v_2 = t_{i+1} - t^L,                 R_2 y = y - 2 (v_2 . y) / (v_2 . v_2) v_2,
    r_{i+1} = R_2 r^L.

R_2 R_1 is a rotation taking t_i to t_{i+1} exactly (R_2 maps t^L to t_{i+1} because both are unit
vectors), so every r_i stays a unit vector normal to t_i up to round-off, with no drift to correct.
The first reflection, in the bisector plane of the chord, is what makes the method accurate: for
points sampled from a smooth curve with spacing h (in arc length), the local error of one step is
O(h^5) and the global error of the frame after O(1/h) steps is O(h^4) (Wang et al., section 4).
The global error is measured on a helix in tests/test_bishop.py.

Only point values of the curve and its tangent enter; no derivative of the frame is formed.  The
frame is a sequential recursion, implemented with ``jax.lax.scan`` so that it traces to a loop of
constant size and can be differentiated to any order (its derivatives couple every point to all
earlier ones: a Hessian through this frame is dense).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import Basis, _design
from ._geometry import normalise, safe_norm

__all__ = ["double_reflection", "transport_parameters", "bishop_frame"]

# A reflection vector whose squared length is below this is treated as vanishing.  The bound only
# guards the division: reflections through vectors of any representable length above it are
# evaluated to full relative accuracy (v (v.y) / (v.v) is scale invariant).
_TINY = 1e-200


def double_reflection(points, tangents, r0):
    """Reference vectors r_i of the rotation-minimising frame along a sampled curve.

    Args:
      points: (N, 3) ordered points x_i on the curve.
      tangents: (N, 3) unit tangents t_i at those points (not renormalised here).
      r0: (3,) reference vector at the first point.  It is projected onto the plane normal to
        t_0 and normalised, so that a nearby vector (e.g. a clamp's frame while the curve moves)
        gives the frame closest to it.

    Returns:
      (N, 3) unit vectors r_i normal to t_i; the frame at x_i is (t_i, m_1 = r_i, m_2 = t_i x r_i).
      Global accuracy O(h^4) in the point spacing h (module docstring).

    Degenerate steps: coincident points (v_1 = 0) have no chord, so the first reflection falls
    back to the plane normal to t_i (the limit of the chord's bisector plane as x_{i+1} -> x_i
    along a regular curve), which keeps R_2 R_1 a rotation.  A vanishing v_2 (t_{i+1} equal to the
    mirrored t^L, which a sampling that resolves the curve never produces: then t^L ~ -t_{i+1})
    skips the second reflection, since r^L is then already normal to t_{i+1}.
    """
    points = jnp.asarray(points)
    tangents = jnp.asarray(tangents)
    t0 = tangents[0]
    r0 = normalise(r0 - jnp.dot(r0, t0) * t0)

    def step(r, inputs):
        x, t, x_next, t_next = inputs
        # Both fallbacks use the double-where trick: the replaced vector and its squared length
        # are swapped before the division, so the discarded branch never divides by ~0 and no
        # NaN or inf reaches the derivatives.
        v1 = x_next - x
        c1 = jnp.dot(v1, v1)
        has_chord = c1 > _TINY
        v1 = jnp.where(has_chord, v1, t)
        c1 = jnp.where(has_chord, c1, jnp.dot(t, t))
        rL = r - (2.0 * jnp.dot(v1, r) / c1) * v1
        tL = t - (2.0 * jnp.dot(v1, t) / c1) * v1
        v2 = t_next - tL
        c2 = jnp.dot(v2, v2)
        ok2 = c2 > _TINY
        v2 = jnp.where(ok2, v2, 0.0)  # v2 = 0 with c2 = 1: the reflection becomes the identity
        c2 = jnp.where(ok2, c2, 1.0)
        r_next = rL - (2.0 * jnp.dot(v2, rL) / c2) * v2
        return r_next, r_next

    _, rs = jax.lax.scan(step, r0, (points[:-1], tangents[:-1], points[1:], tangents[1:]))
    return jnp.concatenate([r0[None], rs], axis=0)


@functools.lru_cache(maxsize=64)
def _transport_tables(basis: Basis) -> tuple[np.ndarray, np.ndarray]:
    """Basis rows N_i and N_i' at the transport parameters (static, cached per basis)."""
    u = transport_parameters(basis)
    return _design(basis.knots, basis.degree, u, 0), _design(basis.knots, basis.degree, u, 1)


def transport_parameters(basis: Basis) -> np.ndarray:
    """The ordered parameters the frame is transported through: 0, the Gauss points, 1.

    The Gauss points are where the functional needs the frame; the end points carry the clamp
    frames.  Their spacing is below the knot spacing (at most about 1 / (n_elem (n_gauss / 2))),
    so the frame's O(h^4) error is far below the B-spline error of the curve itself.
    """
    return np.concatenate([[0.0], basis.u, [1.0]])


def bishop_frame(G, basis: Basis, m1_start):
    """Bishop frame of the B-spline centre line with control points G, at u = 0, the Gauss points
    of ``basis`` (in order) and u = 1.

    Args:
      G: (n, 3) control points of gamma.
      basis: the ``Basis`` the functional integrates with.
      m1_start: (3,) m_1 at u = 0 (projected normal to t(0) and normalised, see
        ``double_reflection``).

    Returns:
      (t, m1, m2), each (Q + 2, 3): unit tangent and frame at ``transport_parameters(basis)``.
      Row 0 is u = 0, rows 1..Q the Gauss points, row Q + 1 is u = 1.
    """
    N0, N1 = _transport_tables(basis)
    x = jnp.asarray(N0) @ G
    gd = jnp.asarray(N1) @ G
    t = gd / safe_norm(gd, keepdims=True)
    m1 = double_reflection(x, t, m1_start)
    m2 = jnp.cross(t, m1)
    return t, m1, m2
