"""Diagnostics of an equilibrium shared by every formulation: the second variation (stability,
singularity, conditioning), the closure tolerance of the end pose, and the typed record
``SolveStats`` that ``Solution.stats`` returns."""

from __future__ import annotations

import collections.abc
import dataclasses
import functools
import math
import weakref

import jax
import jax.numpy as jnp

from ._compile import jit as _jit
from ._implicit import constrained_basis, is_singular

__all__ = ["SolveStats", "HESSIAN_STATS", "hessian_stats", "closure_tolerance", "EDGE_MARGIN"]

# The regularity margin (1 - max |w (d0' - kg (1 + d0^2))|) below which a failed continuation is
# reported as stopped at the edge of regression (RESULTS.edge_of_regression).
EDGE_MARGIN = 0.05

# The Hessian diagnostics: three dense eigenproblems and an SVD of the returned Hessian and
# constraint Jacobian.  The general driver leaves them out of its compiled program (they would be
# about half of the end-of-solve time of an incremental solve); ``Solution.stats`` evaluates them
# when first read, with the same function of the same matrices.
HESSIAN_STATS = ("hessian_condition", "hessian_min_eigenvalue", "stability_eigenvalue", "reduced_condition",
                 "clamp_jacobian_condition", "stable", "singular")


def closure_tolerance(ctol):
    """The largest end pose error of an equilibrium: 100 times the constraint tolerance, at least
    1e-6 (L or rad).  The end conditions themselves are met to ctol; the independent measure
    differs from them by integration error (up to 3e-8 in the full model, whose sampling
    integrates to arbitrary s with its own steps; 1e-15 in the planar reduction) unless the
    quadrature is too coarse for the curvature or (planar reduction) the end tangent is turned by
    pi."""
    return jnp.maximum(1e-6, 100.0 * jnp.asarray(ctol, float))


def _hessian_diagnostics(H, C, M=None):
    """Condition of the factorised matrix, and the second variation on the constraint manifold.

    ``stability_eigenvalue`` is the smallest eigenvalue of Z^T H Z relative to the metric Z^T M Z
    of the unknown fields (M: ``problem.metric()``, the L2 norm of kappa_n and d0; Z an orthonormal
    basis of null(C)): min (dz^T H dz) / (dz^T M dz) over the perturbations that keep the clamps,
    in units B / L.  It has the sign of the Euclidean eigenvalue (Sylvester's law of inertia), so
    ``stable`` is the same either way, but it converges under refinement and falls to zero at a
    fold, while the Euclidean one sits near the mass matrix's smallest eigenvalue."""
    # Condition number of the Jacobi-scaled Hessian, the matrix the Newton solver factorises.
    D = jnp.sqrt(jnp.maximum(jnp.abs(jnp.diag(H)), 1e-30))
    eig = jnp.linalg.eigvalsh(H / D[:, None] / D[None, :])
    absmax = jnp.max(jnp.abs(eig))
    absmin = jnp.min(jnp.abs(eig))
    # Second variation on the constraint manifold: stability, and whether the equilibrium is a
    # regular point of the scene -> equilibrium map (so that implicit derivatives exist).
    # (One basis of null(C) for both restricted spectra.)
    Z, c_cond = constrained_basis(C)
    A = Z.T @ H @ Z
    red = jnp.linalg.eigvalsh(A)
    singular = is_singular(red, c_cond)  # then stability is not decided by the second variation
    lam = red[0]
    if M is not None:
        Lm = jnp.linalg.cholesky(Z.T @ jnp.asarray(M) @ Z)
        X = jax.scipy.linalg.solve_triangular(Lm, jax.scipy.linalg.solve_triangular(Lm, 0.5 * (A + A.T), lower=True).T,
                                              lower=True)
        lam = jnp.linalg.eigvalsh(0.5 * (X + X.T))[0]
    return dict(hessian_condition=absmax / absmin, hessian_min_eigenvalue=eig[0],
                stability_eigenvalue=lam, reduced_condition=jnp.max(jnp.abs(red)) / jnp.min(jnp.abs(red)),
                clamp_jacobian_condition=c_cond, stable=(lam > 0) & ~singular, singular=singular)


def hessian_stats(problem, H, C):
    """``_hessian_diagnostics`` of a problem's Hessian and clamp Jacobian, with the metric of its
    unknown fields (``problem.metric()``, None for a Euclidean one): the keys ``HESSIAN_STATS``."""
    sg = jax.lax.stop_gradient
    return _hessian_diagnostics(sg(H), sg(C), problem.metric())


@functools.lru_cache(maxsize=None)
def hessian_stats_compiled(problem, batched):
    """``hessian_stats`` of one problem, jitted (vmapped for a batch)."""
    f = functools.partial(hessian_stats, problem)
    return _jit(jax.vmap(f) if batched else f)


# Hessian diagnostics already evaluated, keyed by the identity of the Hessian they describe (an
# immutable array): reading ``stats`` twice evaluates them once, without writing onto the
# Solution.  An entry goes with its array.
_EVALUATED: dict = {}


def _is_traced(tree):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def solution_hessian_stats(problem, H, C, batched) -> dict:
    """The Hessian diagnostics of the stored Hessian and Jacobian of a Solution: one compiled call
    (the same numbers the solve would have returned), remembered per Hessian outside a trace."""
    if _is_traced((H, C)):
        return hessian_stats_compiled(problem, batched)(H, C)
    key = id(H)
    hit = _EVALUATED.get(key)
    if hit is not None and hit[0]() is H:
        return hit[1]
    out = hessian_stats_compiled(problem, batched)(H, C)
    try:
        ref = weakref.ref(H, lambda _, key=key: _EVALUATED.pop(key, None))
    except TypeError:  # (a value without weak references: not remembered)
        return out
    _EVALUATED[key] = (ref, out)
    return out


_NAN = math.nan


@dataclasses.dataclass(frozen=True)
class SolveStats(collections.abc.Mapping):
    """The diagnostics of a solve, the same fields on every route (``Solution.stats``).

    A field that does not apply to the route that produced the Solution is NaN (numbers) or None
    (text).  Read it as a record (``stats.stable``) or as a mapping (``stats["stable"]``,
    ``dict(stats)``).  For a batched Solution the numbers carry the batch axis.

    Solve:
      iterations, continuation_stages: Newton (or L-BFGS, IPOPT) iterations and continuation
        stages.
      homotopy_snaps: how often the continuation from the default start passed a fold of its
        homotopy by snapping to another branch (0: the answer is connected to the start state
        by the homotopy; a warm start never snaps, it keeps init's branch or fails).
      solve_time_s: wall time of the compiled solve (host side; NaN inside transformations).
      converged, reason: whether the solve reached an equilibrium, and the ``RESULTS`` message.
      method, constraints, formulation, driver: how it was solved (``driver`` "planar",
        "general" or "ipopt"; one entry per member for a sweep).
      model_reason: why the model was chosen (the planar reduction for a planar scene, the
        developable model in 3D, the regularised ribbon model where the developable one's answer
        was refused, or the model forced by ``model=`` or ``init=``).
      width_term, clamp_ruling, load_control, n_control, degree, n_gauss: the model and the
        discretisation.
    Equilibrium:
      potential: the total potential energy (the energy less the work of the loads; J for SI).
      max_constraint_violation: the largest of the residuals below.
      developability, geodesic_curvature, stretch, speed_deviation: pointwise isometry residuals
        of the returned surface (dimensionless).
      clamp_closure, end_pose_error: the end conditions' residual and the sampled end's distance
        from the end clamp (L or rad).
      regularity_margin: 1 - max |x| of the regularity variable (0 at the edge of regression).
      ribbon_convexity, ribbon_convexity_at, ribbon_twist_parameter: the regularised ribbon
        model's smallest eigenvalue of its density's Hessian in (kappa_n, tau_g) along the strip
        (units B L; negative: the answer crosses the density's non-convex ridge, where the
        one-dimensional model has no mesh-independent answer), the arc length / L where it is
        smallest, and lambda |tau_g| there.
      width_gauge: the local formulation's gauge residual.
    Resolution (``_resolution.py``):
      energy_error_estimate, reaction_error_estimate: a-posteriori estimates of the relative
        discretisation error of the energy (the total potential under load) and of the clamp
        reactions (relative to their largest component), from one Newton step on the
        discretisation with every knot span halved.
      refined_energy: that step's functional (dimensionless, units B / L).
      isometry_residual: the largest of developability, geodesic_curvature, stretch and
        speed_deviation.
      accuracy: the relative accuracy the estimates had to meet (inf: not required).
    Second variation (``HESSIAN_STATS``):
      hessian_condition, hessian_min_eigenvalue: of the Jacobi-scaled Hessian.
      stability_eigenvalue, stable, singular: the second variation on the clamp constraints
        (units B / L), whether the equilibrium is stable, and whether it is singular (no implicit
        derivatives).
      reduced_condition, clamp_jacobian_condition: conditions of the reduced Hessian and of the
        clamp constraint Jacobian.
    IPOPT (``method="ipopt"``):
      ipopt_status, ipopt_message, function_evaluations, penalty_weight, penalised_violation.
    Model choice (``model_tol=``):
      model_tol, discretisation_error_estimate, width_term_estimate, model_tol_met, model_solves.
    """

    iterations: object = _NAN
    continuation_stages: object = _NAN
    homotopy_snaps: object = _NAN
    solve_time_s: object = _NAN
    converged: object = None
    reason: object = None
    method: str = None
    constraints: str = None
    formulation: str = None
    model_reason: str = None
    driver: object = None
    width_term: str = None
    clamp_ruling: str = None
    load_control: bool = None
    n_control: int = None
    degree: int = None
    n_gauss: int = None
    potential: object = _NAN
    max_constraint_violation: object = _NAN
    developability: object = _NAN
    geodesic_curvature: object = _NAN
    stretch: object = _NAN
    speed_deviation: object = _NAN
    clamp_closure: object = _NAN
    end_pose_error: object = _NAN
    regularity_margin: object = _NAN
    ribbon_convexity: object = _NAN
    ribbon_convexity_at: object = _NAN
    ribbon_twist_parameter: object = _NAN
    width_gauge: object = _NAN
    energy_error_estimate: object = _NAN
    reaction_error_estimate: object = _NAN
    refined_energy: object = _NAN
    isometry_residual: object = _NAN
    accuracy: object = _NAN
    hessian_condition: object = _NAN
    hessian_min_eigenvalue: object = _NAN
    stability_eigenvalue: object = _NAN
    stable: object = None
    singular: object = None
    reduced_condition: object = _NAN
    clamp_jacobian_condition: object = _NAN
    ipopt_status: object = _NAN
    ipopt_message: str = None
    function_evaluations: object = _NAN
    penalty_weight: object = _NAN
    penalised_violation: object = _NAN
    model_tol: object = _NAN
    discretisation_error_estimate: object = _NAN
    width_term_estimate: object = _NAN
    model_tol_met: object = None
    model_solves: object = _NAN

    def __getitem__(self, key):
        if key not in _FIELDS:
            raise KeyError(f"{key!r} is not a solve statistic; the fields are {', '.join(_FIELDS)}")
        return getattr(self, key)

    def __iter__(self):
        return iter(_FIELDS)

    def __len__(self):
        return len(_FIELDS)

    def applicable(self) -> dict:
        """The fields that apply to this Solution's route (those that are not NaN or None)."""
        def applies(v):
            if v is None:
                return False
            return not (isinstance(v, float) and math.isnan(v))
        return {k: v for k, v in self.items() if applies(v)}


_FIELDS = tuple(f.name for f in dataclasses.fields(SolveStats))
