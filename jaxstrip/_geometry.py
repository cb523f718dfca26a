"""Small vector and rotation helpers with gradients that stay finite at the singular points."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "safe_norm",
    "normalise",
    "rotation_matrix",
    "rotation_log",
    "minimal_rotation",
    "clamp_frame",
    "frame_matrix",
]


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm whose gradient is 0 (not NaN) at x = 0 (the double-``where`` trick)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    nonzero = sq > 0
    safe_sq = jnp.where(nonzero, sq, 1.0)
    out = jnp.where(nonzero, jnp.sqrt(safe_sq), 0.0)
    return out if keepdims else jnp.squeeze(out, axis=axis)


def normalise(x, axis=-1):
    return x / jnp.maximum(safe_norm(x, axis=axis, keepdims=True), 1e-300)


def _hat(w):
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def rotation_matrix(w):
    """exp([w]_x): rotation by the angle |w| about the axis w/|w| (Rodrigues), smooth at w = 0."""
    th2 = jnp.sum(w * w, axis=-1)[..., None, None]
    small = th2 < 1e-12
    safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / safe)
    K = _hat(w)
    return jnp.eye(3) + a * K + b * (K @ K)


def rotation_log(R):
    """Rotation vector w with exp([w]_x) = R, for rotation angles below pi.

    Angles of exactly pi (a half-turn) have no unique log; callers that interpolate clamp poses
    must split such turns (the continuation does).
    """
    c = jnp.clip(0.5 * (jnp.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    vee = 0.5 * jnp.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    th = jnp.arccos(c)
    small = th < 1e-6
    s = jnp.where(small, 1.0, jnp.sin(th))
    factor = jnp.where(small, 1.0 + th**2 / 6.0, th / s)
    return factor[..., None] * vee


def minimal_rotation(a, b, v):
    """Rotate v by the smallest rotation taking unit vector a to unit vector b (a != -b)."""
    axis = jnp.cross(a, b)
    c = jnp.dot(a, b)
    k = 1.0 / (1.0 + c)
    return v * c + jnp.cross(axis, v) + axis * jnp.dot(axis, v) * k


def clamp_frame(tangent, width_direction):
    """Orthonormal clamp frame (t, e, n = t x e) from a tangent and a width direction.

    Both are normalised; the width direction is then re-orthogonalised against the tangent to
    remove round-off (the Clamp constructor has already rejected vectors that are not orthogonal).
    """
    t = normalise(tangent)
    e = width_direction - jnp.dot(width_direction, t) * t
    e = normalise(e)
    return t, e, jnp.cross(t, e)


def frame_matrix(t, e):
    """The rotation [t, e, t x e] whose columns are a clamp's (or the Darboux) frame axes."""
    return jnp.stack([t, e, jnp.cross(t, e)], axis=1)


def interpolate_pose(pa, ta, ea, pb, tb, eb, h):
    """Clamp pose at h in [0, 1] between (pa, ta, ea) and (pb, tb, eb): the position linearly, the
    frame along the rotation geodesic R(h) = exp(h log(R_b R_a^T)) R_a.  Returns (p, t, e)."""
    Ra, Rb = frame_matrix(ta, ea), frame_matrix(tb, eb)
    w = rotation_log(Rb @ Ra.T)
    R = rotation_matrix(h * w) @ Ra
    return (1 - h) * pa + h * pb, R[:, 0], R[:, 1]
