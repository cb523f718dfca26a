"""Rotation helpers at and near a half turn, and the rotational end condition built on them."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrip._darboux import rotation_condition
from jaxstrip._geometry import rotation_log, rotation_matrix, rotation_quaternion, small_einsum


def _vee_skew(R):
    """The alternative end condition vee(skew(R)) = sin(theta) n, which vanishes at half turns."""
    return 0.5 * jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def _rodrigues(axis, angle):
    """Independent closed form (numpy): rotation by ``angle`` about the unit ``axis``."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K, n


def _angles(rng, count):
    """Uniform angles in [0, pi], angles within 1e-15 .. 1e-2 of pi, tiny angles and exactly pi."""
    return np.concatenate([rng.uniform(0.0, math.pi, count), math.pi - 10.0 ** rng.uniform(-15, -2, count),
                           10.0 ** rng.uniform(-15, -2, count), [math.pi, 0.0]])


def test_quaternion_and_log_against_rodrigues_up_to_a_half_turn():
    """rotation_quaternion gives (cos(theta/2), sin(theta/2) n) and rotation_log gives theta n for
    every angle in [0, pi], also within 1e-15 of a half turn (where the trace formula is 0 / 0),
    up to the sign of n at exactly pi, where both vectors are logs."""
    rng = np.random.default_rng(0)
    angles = _angles(rng, 300)
    axes = rng.standard_normal((angles.size, 3))
    R, N = zip(*(_rodrigues(a, t) for a, t in zip(axes, angles)))
    R, N = np.stack(R), np.stack(N)
    q = np.asarray(rotation_quaternion(jnp.asarray(R)))
    w = np.asarray(rotation_log(jnp.asarray(R)))
    half = angles[:, None] / 2.0
    q_ref = np.concatenate([np.cos(half), np.sin(half) * N], axis=1)
    # At (and within rounding of) pi, q and -q with w ~ 0 are both the quaternion: compare up to sign.
    err_q = np.minimum(np.abs(q - q_ref).max(axis=1), np.abs(q + q_ref).max(axis=1))
    assert err_q.max() < 1e-15 * 4
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    err_w = np.minimum(np.abs(w - angles[:, None] * N).max(axis=1), np.abs(w + angles[:, None] * N).max(axis=1))
    # Near pi the angle itself is determined to about 1e-8 by the rounded matrix (its entries carry
    # 1e-16 and theta enters through cos); the round trip to the matrix is exact to rounding.
    assert err_w.max() < 1e-7
    assert np.abs(np.asarray(rotation_matrix(jnp.asarray(w))) - R).max() < 4e-15
    away = angles < math.pi - 1e-6
    assert err_w[away].max() < 1e-14


def test_rotational_end_condition_vanishes_only_at_the_identity():
    """The rotational end condition is 2 sin(theta/2) n: length 2 for every half turn (where
    vee(skew(R)) = sin(theta) n vanishes), and the same value and first derivative as vee(skew(R))
    at R = I (central differences)."""
    rng = np.random.default_rng(1)
    for t in _angles(rng, 100):
        R, n = _rodrigues(rng.standard_normal(3), t)
        c = np.asarray(rotation_condition(jnp.asarray(R)))
        ref = 2.0 * math.sin(t / 2.0) * n
        assert min(np.abs(c - ref).max(), np.abs(c + ref).max()) < 4e-15
    R, _ = _rodrigues([0.3, -1.0, 0.2], math.pi)
    assert abs(np.linalg.norm(np.asarray(rotation_condition(jnp.asarray(R)))) - 2.0) < 1e-15
    assert np.abs(np.asarray(_vee_skew(jnp.asarray(R)))).max() < 1e-15
    # First derivative in a body rotation xi at the identity: both are xi to first order.
    h = 1e-6
    for f in (rotation_condition, _vee_skew):
        J = np.stack([(np.asarray(f(jnp.asarray(_rodrigues(e, h)[0]))) - np.asarray(f(jnp.asarray(_rodrigues(e, -h)[0]))))
                      / (2.0 * h) for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(J, np.eye(3), atol=1e-9)
    # Autodiff through Shepperd's branches: finite, and equal to central differences away from
    # the identity (0.7 rad) and near a half turn (pi - 1e-3: the x-pivot branch).
    for t in (0.7, math.pi - 1e-3):
        R0, _ = _rodrigues([1.0, 2.0, 3.0], t)
        J = np.asarray(jax.jacfwd(rotation_condition)(jnp.asarray(R0))).reshape(3, 9)
        E = np.eye(9).reshape(9, 3, 3)
        fd = np.stack([(np.asarray(rotation_condition(jnp.asarray(R0 + h * e))) - np.asarray(rotation_condition(jnp.asarray(R0 - h * e))))
                       / (2.0 * h) for e in E], axis=1)
        assert np.all(np.isfinite(J))
        np.testing.assert_allclose(J, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("spec, shapes", [
    ("nabr,nry->naby", [(5, 4, 4, 6), (5, 6, 12)]),  # the steps' matrix velocities through D
    ("nry,nrs,nsx->nyx", [(5, 6, 12), (5, 6, 6), (5, 6, 12)]),  # a congruence, three operands
    ("nba,bc,ndc->nad", [(5, 4, 4), (4, 4), (5, 4, 4)]),  # an unbatched middle operand
    ("ab,pqab->pq", [(4, 4), (6, 6, 4, 4)]),  # a full contraction of the pair's own axes
    ("p,pab->ab", [(6,), (6, 4, 4)]),
    ("jbpa,jbpc->jac", [(3, 4, 6, 12), (3, 4, 6, 12)]),  # two summed letters
    ("nij->nji", [(5, 3, 4)]),  # one operand: a transpose
    ("nij->n", [(5, 3, 4)]),  # one operand: a sum
])
def test_small_einsum_equals_einsum(spec, shapes):
    """The element-wise contraction of the derivatives pass against numpy's einsum (an
    independent implementation), for each pattern it is used with."""
    rng = np.random.default_rng(7)
    ops = [rng.standard_normal(s) for s in shapes]
    got = np.asarray(jax.jit(lambda *x: small_einsum(spec, *x))(*ops))
    want = np.einsum(spec, *ops)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_small_einsum_rejects_operands_that_do_not_match_the_spec():
    with pytest.raises(ValueError, match="operand 'nab' of 'nab,nbc->nac' has shape"):
        small_einsum("nab,nbc->nac", np.zeros((2, 3)), np.zeros((2, 3, 4)))
