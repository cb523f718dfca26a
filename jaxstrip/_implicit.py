r"""Derivatives of an equilibrium with respect to the scene, by the implicit function theorem.

At a converged solve the unknowns z and the multipliers lam satisfy the KKT conditions of

    min_z  Xi(z; d)   s.t.   c(z; d) = 0,        d = the dimensionless scene (``SceneData``),

    grad_z Phi(z, lam; d) = 0,     c(z; d) = 0,        Phi = Xi + lam . M c + mu/2 c . M c.

Differentiating them along a change dd of the scene gives the tangent (dz, dlam) from one linear
solve with the KKT matrix at the solution,

    [ H    C^T M ] [ dz   ]      [ d/dd grad_z Phi ]
    [ M C  0     ] [ dlam ]  = - [ M d/dd c        ],      H = grad_z^2 Phi,  C = dc/dz,

whatever path of iterates (continuation stages, warm starts) led there: the derivative is that of
the equilibrium, not of the iterations.  The rule is applied in two ways:

* Inside a user's ``jax.jit`` or ``jax.vmap`` (no values): ``equilibrium`` wraps the traced solver
  in ``jax.custom_jvp`` with this rule; reverse mode (``jax.grad``) transposes it, so a gradient
  costs one extra solve with the transposed KKT matrix.  Everything downstream (energy,
  reactions, sampled shapes) is an ordinary differentiable function of (z, lam, d).
* Under an eager ``jax.grad`` or ``jax.jvp`` (values known): the solve runs on the values, and
  ``output_jacobians`` forms the outputs' Jacobians in d as matrices (the tangent along each
  direction of d), which ``with_jacobians`` attaches (``_solve.attach_derivatives``).

At a singular KKT matrix (a fold or bifurcation of equilibria, or a flat strip where the linearised
clamp conditions lose rank) the derivative does not exist; the tangent is then NaN on purpose and
the Solution's stats say ``singular == True``, so no gradient is silently wrong.  The tangent of a
failed solve (``converged == False``) is NaN too.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ._linalg import as_dense, kkt_dense_solve
from ._solver import SolverOptions, Stage, grad_and_constraints, run_solver

__all__ = ["equilibrium", "constrained_spectrum", "SINGULAR_CONDITION", "output_jacobians", "with_jacobians"]

# A KKT system whose reduced Hessian (or clamp Jacobian) is conditioned worse than this loses every
# digit of a float64 solve: the derivative is reported as undefined.
SINGULAR_CONDITION = 1e12


def constrained_spectrum(H, C):
    """Eigenvalues of the Hessian restricted to the tangent space of the constraints, Z^T H Z with
    Z an orthonormal basis of null(C), ascending; and the condition number of C (its largest over
    its smallest singular value).

    The restricted Hessian decides stability (all eigenvalues > 0: a strict local minimum on the
    constraint manifold) and, with C of full rank, whether the KKT matrix is invertible.  The
    penalty part mu C^T C of H vanishes on null(C), so H may be the augmented Hessian."""
    Z, c_cond = constrained_basis(C)
    return jnp.linalg.eigvalsh(Z.T @ H @ Z), c_cond


def constrained_basis(C):
    """An orthonormal basis Z (columns) of null(C), and the condition number of C."""
    m, n = C.shape
    if m == 0:  # no constraints (a free end): the whole space, condition 1
        return jnp.eye(n, dtype=C.dtype), jnp.ones((), C.dtype)
    _, sv, Vt = jnp.linalg.svd(C, full_matrices=True)
    return Vt[m:].T, sv[0] / jnp.maximum(sv[-1], 1e-300)


def is_singular(eig, c_cond):
    absmax = jnp.max(jnp.abs(eig))
    absmin = jnp.min(jnp.abs(eig))
    return (absmin <= absmax / SINGULAR_CONDITION) | (c_cond >= SINGULAR_CONDITION) | ~jnp.all(jnp.isfinite(eig))


def _zero_tangent(x):
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(x.shape, dtype=jax.dtypes.float0)


@functools.lru_cache(maxsize=None)
def equilibrium(problem, opts: SolverOptions):
    """``f(data, z0, lam0, data0, tols, first_step, start=None) -> (Stage, steps, stages, snaps)``: the
    solver's final stage, differentiable in ``data`` by the implicit function theorem.  The start
    values (z0, lam0, data0, first_step, ``start``: see ``run_solver``) and the tolerances carry
    no derivative."""

    @jax.custom_jvp
    def solve(data, z0, lam0, data0, tols, first_step, start=None):
        return run_solver(problem, opts, z0, lam0, data0, data, tols, first_step, start)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        data = primals[0]
        ddata = tangents[0]
        stage, steps, stages, snaps = solve(*primals)
        dz, dlam = kkt_tangent(problem, stage, data, ddata)
        dstage = jax.tree_util.tree_map(_zero_tangent, stage)._replace(z=dz, lam=dlam)
        return (stage, steps, stages, snaps), (dstage, *map(_zero_tangent, (steps, stages, snaps)))

    return solve


def kkt_tangent(problem, stage: Stage, data, ddata):
    """(dz, dlam) of the equilibrium along the scene change ``ddata`` (NaN where singular)."""
    z, lam, mu = stage.z, stage.lam, stage.mu
    H, C = as_dense(stage.hessian), stage.jacobian
    m = problem.constraint_weights()
    # Mixed derivatives d/dd grad_z Phi and d/dd c: one forward pass, linear in ddata.
    _, (dg, dc) = jax.jvp(lambda d: grad_and_constraints(problem, z, d, lam, mu), (data,), (ddata,))
    dz, dlam = kkt_dense_solve(H, C * m[:, None], dg, m * dc)
    eig, c_cond = constrained_spectrum(H, C)
    # No derivative at a singular point, nor of a failed solve (its last iterate is not an
    # equilibrium: the implicit function theorem does not apply there).
    bad = is_singular(eig, c_cond) | (stage.result != 0)
    # (Scaling by a primal constant keeps the tangent linear, so reverse mode can transpose it.)
    undefined = jnp.where(bad, jnp.nan, 1.0)
    return dz * undefined, dlam * undefined


def output_jacobians(problem, stage: Stage, data, extra, outputs):
    """The Jacobians of an equilibrium's outputs with respect to the scene, as matrices.

    ``outputs(z, lam, data, extra)`` are the quantities to differentiate (``extra``: inputs
    besides the scene data, such as the bending stiffness); along each unit direction e of the
    flattened (data, extra), the tangent (dz, dlam) (``kkt_tangent``) and the outputs' forward
    derivative along (dz, dlam, e) give one column.  Returns the outputs' pytree with a trailing
    axis over the directions (NaN where the derivative does not exist).

    Why matrices: forward derivatives of a few dozen directions compile and run fast, and the
    derivative rule that applies them (``with_jacobians``) is a product with a constant matrix,
    whose transpose (reverse mode) is another product, not a transposed program of the solve's
    second derivatives."""
    flat, unravel = ravel_pytree((data, extra))

    def along(e):
        dd, dextra = unravel(e)
        dz, dlam = kkt_tangent(problem, stage, data, dd)
        return jax.jvp(outputs, (stage.z, stage.lam, data, extra), (dz, dlam, dd, dextra))[1]

    return jax.vmap(along, out_axes=-1)(jnp.eye(flat.size, dtype=flat.dtype))


def with_jacobians(values, jacobians, data, extra):
    """``values`` (the outputs at the concrete equilibrium), as a differentiable function of
    ``(data, extra)`` (traced by the caller's ``jax.grad``, ``jax.jvp`` or ``jax.jacfwd``) whose
    derivative is ``jacobians`` (``output_jacobians``)."""

    @jax.custom_jvp
    def outputs(data, extra):
        return values

    @outputs.defjvp
    def outputs_jvp(primals, tangents):
        t = ravel_pytree(tangents)[0]
        return values, jax.tree_util.tree_map(lambda J: J @ t, jacobians)

    return outputs(data, extra)
