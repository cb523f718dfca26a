r"""The linear algebra of the Newton solvers: shifted Cholesky factorisations, KKT solves.

    shift ladder   ``smallest_shift``: the first delta in {0, first, 10 first, ...} for which a
                   factorisation of A + delta I exists; ``shifted_cholesky`` on a dense matrix.
                   The KKT iteration factorises the Jacobi-scaled Hessian (first = 1e-10, 20
                   shifts: ``factorise``); the unconstrained Newton iteration of the penalty and
                   multiplier-update variants the unscaled one (first = 1e-10 max |diag H|, 25
                   shifts: ``shifted_newton_step``).
    factors        ``factorise`` returns (L, D) for a dense Hessian, a ``SpanFactor`` (the O(n)
                   Riccati recursion, below) for a ``SpanHessian``; ``solve_factor`` applies the
                   inverse of either, ``kkt_solve`` the inverse of the KKT matrix through it.
    dense KKT      ``kkt_matrix`` [H A^T; A 0] and ``kkt_dense_solve`` (LU): the stationary
                   iteration, the implicit derivatives and the planar reduction's corrector.

``factor_spans`` factorises D^-1 H D^-1 + delta I for H = ``_structured.SpanHessian`` by a
Riccati recursion over the spans in O(n (p + 6)^3) (derivation: ``_structured``'s docstring); it
succeeds exactly where the dense Cholesky factorisation does, so it drives the same shifts.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ._structured import Layout, SpanHessian

__all__ = ["SpanFactor", "as_dense", "factor_spans", "factorise", "jacobi_scaling", "kkt_dense_solve",
           "kkt_matrix", "kkt_solve", "second_order_zeros", "shifted_cholesky", "shifted_newton_step",
           "smallest_shift", "solve_factor", "solve_spans"]


def as_dense(H):
    """H as a dense matrix (a ``SpanHessian`` written out; a dense one as it is)."""
    return H.dense() if isinstance(H, SpanHessian) else H


def _cho(L, b):
    return jax.scipy.linalg.cho_solve((L, True), b)


# ---------------------------------------------------------------------------------------------
# the shift ladder


def smallest_shift(attempt, dtype, first=1e-10, tries=20):
    """(factor, ok, delta) of the first delta in {0, first, 10 first, ...} (at most ``tries``
    shifts) for which ``attempt(delta) -> (factor, ok)`` succeeds; ok False where none did."""

    def cond(c):
        return (~c[1]) & (c[2] < tries)

    def body(c):
        _, _, k, delta = c
        delta = jnp.where(delta == 0, first, 10.0 * delta)
        F, ok = attempt(delta)
        return F, ok, k + 1, delta

    F0, ok0 = attempt(jnp.asarray(0.0, dtype))
    F, ok, _, delta = jax.lax.while_loop(cond, body, (F0, ok0, jnp.asarray(0), jnp.asarray(0.0, dtype)))
    return F, ok, delta


def shifted_cholesky(A, first=1e-10, tries=20):
    """Lower Cholesky factor of A + delta I on ``smallest_shift``'s ladder: (L, ok, delta)."""
    eye = jnp.eye(A.shape[0], dtype=A.dtype)

    def attempt(delta):
        L = jnp.linalg.cholesky(A + delta * eye)
        return L, jnp.all(jnp.isfinite(L))

    return smallest_shift(attempt, A.dtype, first, tries)


def shifted_newton_step(H, g):
    """p = -(H + delta I)^-1 g with the smallest delta in {0, 1e-10 s, 1e-9 s, ...} (25 shifts,
    s = max |diag H|) that makes the factorisation succeed.  Returns p, whether a shift was
    needed, and whether the last factorisation succeeded."""
    scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(H))), 1e-12)
    L, ok, delta = shifted_cholesky(H, 1e-10 * scale, 25)
    return -_cho(L, g), delta > 0, ok


# ---------------------------------------------------------------------------------------------
# Jacobi-scaled factors of the Hessian


def jacobi_scaling(diag, groups):
    """D with D^2 = |diag H| averaged over each group (a control point's 3-vector), floored at
    1e-12 of its largest entry."""
    dH = jnp.abs(diag)
    n_groups = dH.shape[0]
    dH = (jax.ops.segment_sum(dH, groups, n_groups) / jax.ops.segment_sum(jnp.ones_like(dH), groups, n_groups))[groups]
    return jnp.sqrt(jnp.maximum(dH, 1e-12 * jnp.max(dH)))


def factorise(H, groups):
    """Cholesky factor of D^-1 H D^-1 + delta I (Jacobi scaling), with the smallest delta in
    {0, 1e-10, 1e-9, ...} for which the factorisation exists.

    D^2 averages |diag H| over each control point's 3-vector (``groups``), so the scaling, and
    with it every decision of the solver, is invariant under rotations of the scene.
    Returns ((L, D), delta), or for a ``SpanHessian`` its Riccati factorisation (a ``SpanFactor``:
    the same matrix, the same shifts, in O(n)).  ``solve_factor`` applies the inverse."""
    if isinstance(H, SpanHessian):
        D = jacobi_scaling(H.diagonal(), groups)
        F, _, delta = smallest_shift(lambda delta: factor_spans(H, D, delta), H.dtype)
        return F, delta
    D = jacobi_scaling(jnp.diag(H), groups)
    Hs = H / D[:, None] / D[None, :]
    L, _, delta = shifted_cholesky(Hs)
    return (L, D), delta


def solve_factor(factor, b):
    """H^-1 b (b (n,) or (n, m)) with H from ``factorise``'s factor (shift included)."""
    if isinstance(factor, SpanFactor):
        return solve_spans(factor, b)
    L, D = factor
    Db = b / D if b.ndim == 1 else b / D[:, None]
    x = _cho(L, Db)
    return x / D if b.ndim == 1 else x / D[:, None]


def second_order_zeros(problem, structured, n, dtype):
    """Placeholder (Hessian, factor) for the solver states before the first evaluation."""
    if structured:
        lay = problem.layout()
        return SpanHessian.zeros(lay, dtype), SpanFactor.zeros(lay, dtype)
    zeros = jnp.zeros((n, n), dtype)
    return zeros, (zeros, jnp.ones(n, dtype))


# ---------------------------------------------------------------------------------------------
# KKT systems


def kkt_solve(factor, C, m, g, c):
    """Solve [H  C^T M; M C  0] [dz; dnu] = -[g; M c] with H^-1 from ``factor``."""
    CM = C * m[:, None]
    Hg = solve_factor(factor, g)
    HC = solve_factor(factor, CM.T)
    S = CM @ HC
    # Dual regularisation [H C^T M; M C -delta I]: at flat states the linearised constraints are
    # rank deficient (out-of-plane motions enter them only quadratically), and without it the
    # multiplier step would be arbitrary there.
    S = S + 1e-8 * jnp.max(jnp.abs(jnp.diag(S)), initial=0.0) * jnp.eye(S.shape[0])
    dnu = jnp.linalg.solve(S, m * c - CM @ Hg)
    return -(Hg + HC @ dnu), dnu


def kkt_matrix(H, A):
    """The KKT matrix [H A^T; A 0] (A: the weighted constraint Jacobian, k x n)."""
    k = A.shape[0]
    return jnp.block([[H, A.T], [A, jnp.zeros((k, k), H.dtype)]])


def kkt_dense_solve(H, A, g, c):
    """Solve [H A^T; A 0] [dz; dnu] = -[g; c] by a dense LU factorisation: (dz, dnu)."""
    n = H.shape[0]
    x = -jnp.linalg.solve(kkt_matrix(H, A), jnp.concatenate([g, c]))
    return x[:n], x[n:]


# ---------------------------------------------------------------------------------------------
# the Riccati recursion over the spans of a SpanHessian


@dataclasses.dataclass(frozen=True)
class SpanFactor:
    """The Riccati recursion of D^-1 H D^-1 + delta I (module docstring): per span the gain
    K_J (2, d) and the Cholesky factor of the 2 x 2 pivot, and the factor of the first p values'
    block; D the Jacobi scaling (n_free,)."""

    gain: jax.Array  # (N_s, 2, d), d = 6 + 2p
    pivot: jax.Array  # (N_s, 2, 2)
    head: jax.Array  # (2p, 2p)
    E: jax.Array  # (N_s, 6, 2q): the scaled span velocities
    D: jax.Array  # (n_free,)
    layout: Layout

    @classmethod
    def zeros(cls, layout, dtype):
        ns, p = layout.n_spans, layout.p
        d = 6 + 2 * p
        return cls(jnp.zeros((ns, 2, d), dtype), jnp.zeros((ns, 2, 2), dtype), jnp.zeros((2 * p, 2 * p), dtype),
                   jnp.zeros((ns, 6, 2 * p + 2), dtype), jnp.ones(layout.n_free, dtype), layout)


jax.tree_util.register_dataclass(SpanFactor, data_fields=["gain", "pivot", "head", "E", "D"], meta_fields=["layout"])


def _transition(E, sigma, u):
    """sigma' = Phi [sigma; u]: P' = P + E y, w' = y[2:] with y = (w, u) (columns: right-hand sides)."""
    y = jnp.concatenate([sigma[6:], u])
    return jnp.concatenate([sigma[:6] + E @ y, y[2:]])


def factor_spans(H: SpanHessian, D, delta):
    """Factorise D^-1 H D^-1 + delta I.  Returns (SpanFactor, ok); ok is False where the matrix is
    not positive definite (a pivot's Cholesky factorisation failed)."""
    lay = H.layout
    p, ns = lay.p, lay.n_spans
    d = 6 + 2 * p
    Df = lay.to_full(D)
    Df = jnp.where(jnp.asarray(lay.pinned), 1.0, Df)
    dJ = Df[lay.span_index()]  # (N_s, 2q)
    Ls = H.local / dJ[:, :, None] / dJ[:, None, :]
    Es = H.E / dJ[:, None, :]
    extra = jnp.asarray(lay.pinned, Ls.dtype) + delta  # (2n,): identity rows of pinned values, the shift
    ex_u = extra[2 * p:].reshape(ns, 2)  # value J + p is eliminated at span J
    QE = jnp.einsum("pq,jqa->jpa", H.Q, Es)
    eye6 = jnp.eye(6, dtype=Ls.dtype)
    # Phi = [[I, E_J], [0, Sh]] maps [sigma; u] to the next state; Sh selects y[2:].
    sh = jnp.concatenate([jnp.zeros((2 * p, 2), Ls.dtype), jnp.eye(2 * p, dtype=Ls.dtype)], axis=1)
    low = jnp.concatenate([jnp.zeros((2 * p, 6), Ls.dtype), sh], axis=1)

    def back(A, inp):
        L, Ej, QEj, ex = inp
        Phi = jnp.concatenate([jnp.concatenate([eye6, Ej], axis=1), low])
        Z = Phi.T @ A @ Phi
        Z = Z.at[6:, 6:].add(L)
        Z = Z.at[:6, 6:].add(QEj)
        Z = Z.at[6:, :6].add(QEj.T)
        Z = Z.at[d:, d:].add(jnp.diag(ex))
        Zuu, Zus, Zss = Z[d:, d:], Z[d:, :d], Z[:d, :d]
        Lu = jnp.linalg.cholesky(Zuu)
        K = -_cho(Lu, Zus)
        A = Zss + Zus.T @ K
        return 0.5 * (A + A.T), (K, Lu)

    A_end = jnp.zeros((d, d), Ls.dtype).at[:6, :6].set(H.T)
    A0, (K, Lu) = jax.lax.scan(back, A_end, (Ls, Es, QE, ex_u), reverse=True)
    head = jnp.linalg.cholesky(A0[6:, 6:] + jnp.diag(extra[: 2 * p]))
    ok = jnp.all(jnp.isfinite(Lu)) & jnp.all(jnp.isfinite(head))
    return SpanFactor(K, Lu, head, Es, D, lay), ok


def solve_spans(F: SpanFactor, b):
    """(D^-1 H D^-1 + delta I)^-1 applied as in ``solve_factor``: x = D^-1 (..)^-1 D^-1 b, for
    b (n_free,) or (n_free, m)."""
    lay = F.layout
    p, ns = lay.p, lay.n_spans
    vec = b.ndim == 1
    B = (b[:, None] if vec else b) / F.D[:, None]
    Bf = lay.to_full(B)  # (2n, m)
    b_u = Bf[2 * p:].reshape(ns, 2, -1)
    m = B.shape[1]
    d = 6 + 2 * p

    def back(beta, inp):
        K, Lu, Ej, bu = inp
        # l = Phi^T beta (d + 2, m), minus the right-hand side on u.
        lP, lw = beta[:6], beta[6:]
        ly = Ej.T @ lP + jnp.concatenate([jnp.zeros((2, m), B.dtype), lw])
        l_s = jnp.concatenate([lP, ly[:-2]])
        l_u = ly[-2:] - bu
        k = -_cho(Lu, l_u)
        return l_s + K.T @ l_u, k

    beta0, k = jax.lax.scan(back, jnp.zeros((d, m), B.dtype), (F.gain, F.pivot, F.E, b_u), reverse=True)
    w0 = -_cho(F.head, beta0[6:] - Bf[: 2 * p])

    def fwd(sigma, inp):
        K, kk, Ej = inp
        u = K @ sigma + kk
        return _transition(Ej, sigma, u), u

    sigma0 = jnp.concatenate([jnp.zeros((6, m), B.dtype), w0])
    _, u = jax.lax.scan(fwd, sigma0, (F.gain, k, F.E))
    x = lay.to_free(jnp.concatenate([w0, u.reshape(2 * ns, m)])) / F.D[:, None]
    return x[:, 0] if vec else x
