r"""Whether an equilibrium is resolved: an a-posteriori estimate of its discretisation error.

A solve on a discretisation with N knot spans finds the discrete equilibrium z_h.  Its distance
from the continuum equilibrium is estimated from the discretisation with 2N spans (every span
halved; the frame integration's steps halve with them), on which z_h is exactly representable:
the coarse splines are splines of the fine space (knot insertion), so the prolongation P, the
collocation of the coarse basis at the fine basis' Greville abscissae, is exact.  From
z_f = P z_h one Newton step on the fine problem's KKT conditions,

    [H  C^T; C  0] [dz; dlam] = -[grad L(z_f, lam); c(z_f)],

gives the fine equilibrium to second order in the step, and its functional

    Pi_f  ~  Pi(z_f + dz) + (lam + dlam) . c(z_f + dz)

(the energy, plus the end force's potential under load control; the last term is the first-order
change of Pi when the remaining constraint error of the step is removed).  The estimate of the
relative error of the answer is

    energy_error_estimate = |Pi_h - Pi_f| / max(|Pi_f|, ENERGY_FLOOR),

and likewise for the clamp reactions (relative to their largest component, forces in B / L^2
and moments in B / L together).
Where z_h is in the asymptotic range the fine error is smaller by 2^{-r} (r the convergence
order of the energy, at least 2 (p + 1) - 2 for degree p), so the estimate is the coarse error to
within that factor (tests/test_resolution.py checks it against refinement studies).  Where it is
not (a singular or unresolved continuum solution), the step is large and so is the estimate.

The cost is one pass of the fine problem's derivatives, a dense KKT solve and one integration:
about two Newton iterations of the coarse problem.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import _design, clamped_uniform_knots, interior_spans, knot_layout
from ._linalg import as_dense, kkt_dense_solve
from ._reactions import reactions
from ._scene import Discretisation

__all__ = ["refined", "prolongation", "transfer", "error_estimate", "ENERGY_FLOOR", "DEFAULT_ACCURACY", "ISOMETRY_TOLERANCE"]

# The requested relative accuracy of the energy and the reactions when the caller gives none.
DEFAULT_ACCURACY = 1e-6
# The largest isometry residual (developability, geodesic curvature, speed deviation; measured on
# the returned surface, dimensionless) of a resolved answer of a formulation that is isometric by
# construction, where the residuals are the frame integration's error.
ISOMETRY_TOLERANCE = 1e-7
# Energies (units B / L) below this are compared absolutely: an unstressed strip has energy 0.
ENERGY_FLOOR = 1e-9


def refined(disc: Discretisation) -> Discretisation:
    """The discretisation with every knot span halved: 2 (n - p) + p control values per field (on
    graded knots, the same grading: the coarse knots are among the fine ones)."""
    p = disc.degree
    n_elem = interior_spans(disc.n_control, p, disc.kinks, disc.jumps)
    return dataclasses.replace(disc, n_control=disc.n_control + n_elem)


@functools.lru_cache(maxsize=None)
def _transfer(n_from: int, n_to: int, p: int, grading_from: float = 0.0, grading_to: float = 0.0,
              kinks_from: tuple = (), kinks_to: tuple = (), jumps_from: tuple = (), jumps_to: tuple = (),
              extra_from: tuple = (), extra_to: tuple = ()) -> np.ndarray:
    knots = clamped_uniform_knots(n_to, p, grading_to, kinks_to, jumps_to, extra_to)
    source = clamped_uniform_knots(n_from, p, grading_from, kinks_from, jumps_from, extra_from)
    if not jumps_to:
        g = np.array([knots[i + 1: i + p + 1].mean() for i in range(n_to)])  # the target's Greville abscissae
        return np.linalg.solve(_design(knots, p, g, 0), _design(source, p, g, 0))
    # (At a jump a Greville abscissa sits on the discontinuity: least squares on p + 1 Gauss points
    # of every target span instead, exact where the source's knots are among the target's.)
    bounds = knot_layout(n_to, p, grading_to, kinks_to, jumps_to, extra_to)[1]
    x, _ = np.polynomial.legendre.leggauss(p + 1)
    u = (bounds[:-1, None] + np.diff(bounds)[:, None] * 0.5 * (x[None, :] + 1.0)).ravel()
    return np.linalg.lstsq(_design(knots, p, u, 0), _design(source, p, u, 0), rcond=None)[0]


def transfer(source: Discretisation, target: Discretisation) -> np.ndarray:
    """T (n_target, n_source): control values on ``target`` of a spline on ``source`` (same
    degree), by collocation at the target's Greville abscissae: exact where the source's knots
    are among the target's (``prolongation``), the spline interpolant otherwise (a warm start
    from a Solution of another discretisation)."""
    return _transfer(source.n_control, target.n_control, target.degree, source.grading, target.grading,
                     source.kinks, target.kinks, source.jumps, target.jumps, source.extra_knots, target.extra_knots)


def prolongation(disc: Discretisation) -> np.ndarray:
    """P (n_fine, n): the fine control values of a coarse spline (exact: knot insertion)."""
    return transfer(disc, refined(disc))


def error_estimate(problem, fine, z, lam, data, functional, reaction_pair):
    """The estimates (``energy_error_estimate``, ``reaction_error_estimate``, ``refined_energy``)
    of the equilibrium z (multipliers lam) of ``problem``, from one Newton step on ``fine`` (the
    problem on ``refined(problem.disc)``); ``functional``: Pi at z, ``reaction_pair``: the
    reactions ((f0, m0), (f1, m1)) at z (dimensionless).  Constant in the scene (no derivatives
    flow through it)."""
    sg = jax.lax.stop_gradient
    z, lam, data = sg(z), sg(lam), sg(data)
    P = jnp.asarray(prolongation(problem.disc))
    control = problem.expand(z, data)
    zf = fine.compress(tuple(P @ f for f in control), data)
    m = fine.constraint_weights()
    if fine.n_constraints == problem.n_constraints:
        lam_f = lam  # (the same end conditions: the clamp's force and moment)
    else:  # (the local formulation's weak isometry conditions: as many as test functions)
        g0, _, _, C0 = fine.derivatives(zf, data, jnp.zeros(fine.n_constraints), 0.0)
        lam_f = -jnp.linalg.lstsq((C0 * m[:, None]).T, g0)[0]
    # (The multipliers' convention: Phi = Pi + lam . M c, M the constraint weights.)
    g, c, H, C = fine.derivatives(zf, data, lam_f, 0.0)
    dz, dlam = kkt_dense_solve(as_dense(H), C * m[:, None], g, m * c)
    z1, lam1 = zf + dz, lam_f + dlam
    c1 = fine.constraints(z1, data)
    pi_f = fine.energy(z1, data) + fine.load_potential(z1, data) + jnp.dot(lam1, m * c1)
    (f0, m0), (f1, m1) = reactions(fine, z1, data, lam1, 0.0)
    # The reactions' error relative to the largest reaction component, forces (units B / L^2) and
    # moments (B / L) together: a clamp that transmits only a moment (the ring) has forces of
    # round-off size, whose relative error says nothing.
    fine_r = jnp.concatenate([f0, m0, f1, m1])
    order = jnp.concatenate([x.ravel() for x in (*reaction_pair[0], *reaction_pair[1])])
    reactions_err = jnp.max(jnp.abs(order - fine_r)) / jnp.maximum(jnp.max(jnp.abs(fine_r)), ENERGY_FLOOR)
    energy = jnp.abs(functional - pi_f) / jnp.maximum(jnp.abs(pi_f), ENERGY_FLOOR)
    bad = ~jnp.isfinite(pi_f)
    nan = jnp.asarray(jnp.inf, z.dtype)
    return dict(energy_error_estimate=jnp.where(bad, nan, energy),
                reaction_error_estimate=jnp.where(bad, nan, reactions_err),
                refined_energy=pi_f)
