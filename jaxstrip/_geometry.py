"""Small vector and rotation helpers with gradients that stay finite at the singular points."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = [
    "safe_norm",
    "normalise",
    "rotation_matrix",
    "rotation_log",
    "rotation_quaternion",
    "minimal_rotation",
    "clamp_frame",
    "frame_matrix",
    "small_matmul",
    "small_matvec",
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


# [w]_x = sum_k w_k E_k: the generators of so(3), E[i, j, k] = -epsilon_ijk.
_SO3_GENERATORS = -np.array([[[0, 0, 0], [0, 0, 1], [0, -1, 0]],
                             [[0, 0, -1], [0, 0, 0], [1, 0, 0]],
                             [[0, 1, 0], [-1, 0, 0], [0, 0, 0]]], dtype=float)


def _hat(w):
    """The cross-product matrix [w]_x (..., 3, 3), as a contraction with the constant generators
    (one broadcast product and a sum: a short trace, and element-wise under autodiff)."""
    return jnp.sum(w[..., None, None, :] * _SO3_GENERATORS.astype(w.dtype), -1)


def small_matmul(A, B):
    """A @ B for small matrices (..., m, k) @ (..., k, n), as a broadcast product and a sum.

    XLA:CPU makes every dot a kernel (a library call) of its own; written element-wise, the
    products of 3 x 3 and 4 x 4 blocks fuse with their neighbours (in a scan body: into one or two
    kernels per step), which compiles and runs faster for blocks this small."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def small_matvec(A, v):
    """A @ v for small matrices (..., m, k) and vectors (..., k) (see ``small_matmul``)."""
    return jnp.sum(A * v[..., None, :], axis=-1)


def small_einsum(spec: str, *operands):
    """``jnp.einsum(spec, *operands)`` for small operands, as broadcast products and sums, the
    operands taken pairwise from the left (each pair summed over the letters that neither the
    output nor a later operand has).  Explicit specs only (``"nab,nbc->nac"``: no ellipsis, no
    letter twice in one operand).

    For the per-step blocks of the derivatives pass (batches of 4 x 4, 6 x 6 and 6 x 2q
    matrices), a dot is a library call with a fixed cost of tens of microseconds on XLA:CPU,
    three to four times the cost of the same product written element-wise, which also fuses with
    its neighbours.  Large contractions (the assembly's one-hot products over the unknowns) stay
    dots: element-wise they cost more than the library call."""
    inputs, out = spec.replace(" ", "").split("->")
    terms = list(zip(inputs.split(","), (jnp.asarray(x) for x in operands), strict=True))
    for letters, x in terms:
        if x.ndim != len(letters) or len(set(letters)) != len(letters):
            raise ValueError(f"small_einsum: operand {letters!r} of {spec!r} has shape {x.shape}")
    while len(terms) > 1:
        (la, a), (lb, b) = terms[0], terms[1]
        later = "".join(s for s, _ in terms[2:]) + out
        both = la + "".join(c for c in lb if c not in la)
        kept = "".join(c for c in both if c in later)
        union = kept + "".join(c for c in both if c not in later)  # (the summed letters minor-most)
        prod = _spread(a, la, union) * _spread(b, lb, union)
        summed = tuple(range(len(kept), len(union)))
        terms = [(kept, jnp.sum(prod, axis=summed) if summed else prod)] + terms[2:]
    letters, x = terms[0]
    summed = tuple(i for i, c in enumerate(letters) if c not in out)
    if summed:
        x = jnp.sum(x, axis=summed)
        letters = "".join(c for c in letters if c in out)
    return jnp.transpose(x, [letters.index(c) for c in out])


def _spread(x, letters, union):
    """x (indexed by ``letters``) transposed into ``union``'s order, with unit axes for the
    letters it lacks (for broadcasting)."""
    own = [c for c in union if c in letters]
    x = jnp.transpose(x, [letters.index(c) for c in own])
    return jnp.reshape(x, [x.shape[own.index(c)] if c in letters else 1 for c in union])


def rotation_matrix(w):
    """exp([w]_x): rotation by the angle |w| about the axis w/|w| (Rodrigues), smooth at w = 0."""
    th2 = jnp.sum(w * w, axis=-1)[..., None, None]
    small = th2 < 1e-12
    safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / safe)
    K = _hat(w)
    return jnp.eye(3) + a * K + b * small_matmul(K, K)


# Shepperd's quaternion from R: 4 q_i^2 = 1 + P_i . diag(R) (q = (w, x, y, z)), and the products
# 4 q_i q_j = sum_ab R_ab M[a, b, i, j] for i != j: 4 wx = R21 - R12, 4 wy = R02 - R20,
# 4 wz = R10 - R01, 4 xy = R01 + R10, 4 xz = R02 + R20, 4 yz = R12 + R21.
_QUATERNION_PIVOTS = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
_QUATERNION_PRODUCTS = np.zeros((3, 3, 4, 4))
for (_i, _j), _terms in {(0, 1): ((2, 1, 1), (1, 2, -1)), (0, 2): ((0, 2, 1), (2, 0, -1)),
                         (0, 3): ((1, 0, 1), (0, 1, -1)), (1, 2): ((0, 1, 1), (1, 0, 1)),
                         (1, 3): ((0, 2, 1), (2, 0, 1)), (2, 3): ((1, 2, 1), (2, 1, 1))}.items():
    for _a, _b, _sign in _terms:
        _QUATERNION_PRODUCTS[_a, _b, _i, _j] = _QUATERNION_PRODUCTS[_a, _b, _j, _i] = _sign


def rotation_quaternion(R):
    """Unit quaternion (w, x, y, z) of the rotation R (..., 3, 3), with w >= 0: R is the rotation
    by theta = 2 atan2(|(x, y, z)|, w) in [0, pi] about (x, y, z).

    Shepperd's method: the quaternion component of largest magnitude is taken from its square
    (the largest of 4 w^2 = 1 + tr R, 4 x^2 = 1 + 2 R_00 - tr R, ...; they sum to 4, so it is at
    least 1) and the other three from the off-diagonal entries divided by it.  The usual
    w = sqrt(1 + tr R) / 2, (x, y, z) = vee(R - R^T) / (4 w) is 0 / 0 at a half turn, where rounding
    makes the axis, and anything built from it, vanish."""
    # 4 q_i^2 = pivot_i = 1 + P_i . diag(R), and 4 q_i q_j (i != j) = sum_ab R_ab M_abij, written
    # as contractions with constant tensors (``_QUATERNION_PIVOTS``, ``_QUATERNION_PRODUCTS``).
    diag = jnp.sum(R * jnp.eye(3, dtype=R.dtype), -1)  # (not jnp.diagonal: a gather)
    pivots = 1.0 + jnp.sum(diag[..., None, :] * _QUATERNION_PIVOTS, -1)
    # The pivot chosen as a one-hot weight rather than a gather: its derivatives are then
    # element-wise (a gather's transpose is a scatter, a costly kernel to compile).
    pick = (jnp.arange(4) == jnp.argmax(pivots, axis=-1)[..., None]).astype(R.dtype)
    # The chosen pivot is >= 1: the floor only keeps the gradient of the square root finite.
    r = jnp.sqrt(jnp.maximum(jnp.sum(pick * pivots, -1), 1e-300))
    # Row i: 4 q_i (w, x, y, z), with 4 q_i^2 = r^2 on the diagonal.
    rows = (jnp.sum(R[..., :, :, None, None] * _QUATERNION_PRODUCTS, axis=(-4, -3))
            + (r * r)[..., None, None] * jnp.eye(4, dtype=R.dtype))
    q = jnp.sum(pick[..., :, None] * rows, -2) / (2.0 * r[..., None])
    return q * jnp.where(q[..., :1] >= 0.0, 1.0, -1.0)


def rotation_log(R):
    """Rotation vector w with exp([w]_x) = R, |w| = theta in [0, pi].

    From the quaternion (``rotation_quaternion``), so it is accurate up to and at a half turn,
    where the log is not unique (either of the two opposite vectors of length pi).
    """
    q = rotation_quaternion(R)
    w, v = q[..., 0], q[..., 1:]
    s2 = jnp.sum(v * v, axis=-1)
    small = s2 < 1e-24
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    # 2 atan2(s, w) / s -> 2 / w as s -> 0 (then w ~ 1).
    factor = jnp.where(small, 2.0 / w, 2.0 * jnp.arctan2(s, w) / s)
    return factor[..., None] * v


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
