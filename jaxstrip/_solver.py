"""One solver driver: continuation in the clamp poses around an augmented-Lagrangian loop around
a globalised Newton (or L-BFGS) minimisation, all inside ``jax.lax.while_loop``.

    continuation   h: 0 -> 1 moves the clamps from an equilibrium (the unstressed strip, or a
                   previous Solution) to the requested poses; the step grows after a success and
                   halves after a failure, so the branch reached is the one connected to the start.
    augmented      lam <- lam + mu c after each inner minimisation; mu grows tenfold when the
    Lagrangian     constraint violation fell by less than 4x.  ``constraints="penalty"`` is the
                   paper's method instead: lam = 0 and mu raised on a schedule.
    Newton         exact Hessian (assembled from point Hessians); Cholesky with a growing diagonal
                   shift where it is indefinite; Armijo backtracking that rejects non-finite values
                   (the Wunderlich term is +inf past the edge of regression, so the line search
                   keeps every iterate regular); at a saddle (small gradient, negative curvature)
                   a step along the most negative curvature direction.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from ._geometry import interpolate_pose
from ._problem import Problem, SceneData
from ._linalg import (as_dense, factorise, kkt_dense_solve, kkt_solve, second_order_zeros, shifted_newton_step,
                      solve_factor)

__all__ = ["RESULTS", "MESSAGES", "SolverOptions", "Tolerances", "default_tolerances", "follow", "Stepper",
           "Corrector", "kkt_newton", "kkt_root_iteration", "run_solver"]


class RESULTS(enum.IntEnum):
    """Outcome of a solve.  ``MESSAGES[r]`` says what happened and what to try."""

    successful = 0
    max_steps_reached = 1
    nonfinite = 2
    constraints_not_met = 3
    regularity_violated = 4
    line_search_failed = 5
    continuation_failed = 6
    ipopt_failed = 7
    end_pose_missed = 8
    edge_of_regression = 9
    unresolved = 10


MESSAGES = {
    RESULTS.successful: "converged",
    RESULTS.max_steps_reached: (
        "the minimiser reached its iteration limit before the gradient tolerance; loosen the "
        "tolerance, or start from a nearby Solution (init=...)"
    ),
    RESULTS.nonfinite: (
        "the iterate became non-finite (NaN or inf); the scene may be too far from any regular "
        "strip: check the clamp poses and the width"
    ),
    RESULTS.constraints_not_met: (
        "the isometry constraints were not met to the tolerance within the multiplier updates; "
        "use constraints='augmented_lagrangian' or more control points"
    ),
    RESULTS.regularity_violated: (
        "the strip has an edge of regression inside it (|w (d0' - kg (1 + d0^2))| >= 1): the width "
        "is beyond the regularity limit for this scene; use a narrower strip"
    ),
    RESULTS.line_search_failed: (
        "the line search found no decrease at a point that is not stationary; the problem may be "
        "badly scaled or the tolerance below round-off"
    ),
    RESULTS.continuation_failed: (
        "the continuation step shrank below its minimum without converging: the clamp poses may "
        "be unreachable or pass through a fold; try more control points or a path of poses"
    ),
    RESULTS.end_pose_missed: (
        "the strip's end misses the end clamp when measured independently of the end conditions (a "
        "finer quadrature of the position, the frame's angle): the curvature is too high for the "
        "discretisation, or the end frame is turned by pi; use more control points "
        "(discretisation=jaxstrip.Discretisation(n_control=...)) or reach the pose by a path"
    ),
    RESULTS.ipopt_failed: (
        "IPOPT stopped without reaching the tolerance (stats['ipopt_message'] says why); loosen "
        "the tolerance, lower the penalty weight, or cross-check with method='newton'"
    ),
    RESULTS.edge_of_regression: (
        "the continuation stopped next to the strip's edge of regression (the last state it "
        "reached is within 5% of the regularity limit, |w (d0' - kg (1 + d0^2))| > 0.95): these "
        "clamp poses drive this strip to or beyond its regularity limit; use a narrower strip or "
        "other clamp poses"
    ),
    RESULTS.unresolved: (
        "the discrete equilibrium was found but the answer is not resolved: the estimated "
        "discretisation error of the energy or of the reactions (stats['energy_error_estimate'], "
        "stats['reaction_error_estimate'], relative) exceeds the requested accuracy, or the isometry "
        "residuals of the returned surface exceed their tolerance; use more control values "
        "(discretisation=jaxstrip.Discretisation(n_control=...)), or model_tol=... to choose them"
    ),
}


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static solver choices (changing them compiles a new solver)."""

    method: str = "newton"  # "newton" | "lbfgs"
    constraints: str = "augmented_lagrangian"  # | "penalty"
    max_newton: int = 60
    max_lbfgs: int = 4000
    max_outer: int = 30
    max_continuation: int = 40
    first_step: float = 0.25  # continuation step from the unstressed strip
    max_step: float = 0.5
    min_step: float = 1.0 / 256.0
    max_correction: float = 0.1  # largest change of any unknown (units of L) from predictor to corrector
    predictor: bool = True  # tangent predictor between continuation stages
    # Newton on the KKT conditions without descent safeguards: converges to the equilibrium near
    # the start whether it is stable or not (``solve(..., stationary=True)``).
    stationary: bool = False
    # The a-posteriori estimate of the discretisation error at the end of the solve
    # (``_resolution.py``); off for ``solve(..., accuracy=None)``.  Read only by the end of the
    # solve, not by the continuation loop (which the solves with and without it share).
    estimate: bool = True
    # The Newton iteration keeps the Darboux formulation's Hessian in its structure and factorises
    # it by the O(n) Riccati recursion (``_linalg.factor_spans``) instead of as a dense matrix
    # (set by ``solve`` from the problem size: ``_plan.STRUCTURED_MIN_CONTROL``).
    structured: bool = False
    # The predictor's gradients in the clamp poses without integrating (``pose_gradients``: a
    # smaller, faster program), for the Darboux formulation's clamped ends when the homotopy keeps
    # the dimensionless reference curvature; otherwise the predictor differentiates the gradient
    # through the integrator (decided by ``_plan.plan``).
    pose_predictor: bool = True
    # The KKT iteration's merit function at the iterate from the end conditions its derivatives
    # pass has integrated (``objective_from``; clamped ends of the Darboux formulation and the
    # planar reduction; decided by ``_plan.plan``).
    merit_from_constraints: bool = True




class Tolerances(NamedTuple):
    """Dynamic tolerances (arrays: changing them does not recompile)."""

    gradient: jax.Array  # inf-norm of the augmented Lagrangian's gradient, units B / L
    constraint: jax.Array  # inf-norm of the (averaged) constraint residuals, units 1 / L
    loose_gradient: jax.Array  # intermediate continuation steps
    loose_constraint: jax.Array
    mu0: jax.Array
    mu_max: jax.Array
    # The requested relative accuracy of the answer (energy and reactions), which the
    # a-posteriori error estimate must meet (``_resolution.py``); inf: not checked.
    accuracy: jax.Array = 1e-6
    # How often the continuation may snap past a fold of the homotopy (``follow``): a default
    # start's homotopy is an artificial path, a warm start's follows init's branch (0).
    snaps: jax.Array = 0


def default_tolerances(tol=1e-10, accuracy=1e-6, snaps=0):
    tol = jnp.asarray(tol, dtype=float)
    return Tolerances(
        gradient=tol, constraint=tol, loose_gradient=jnp.maximum(1e3 * tol, 1e-6),
        loose_constraint=jnp.maximum(1e3 * tol, 1e-6), mu0=jnp.asarray(1e4), mu_max=jnp.asarray(1e12),
        accuracy=jnp.asarray(accuracy, dtype=float), snaps=jnp.asarray(snaps, dtype=int),
    )


# ---------------------------------------------------------------------------------------------
# inner minimisers


class _Inner(NamedTuple):
    z: jax.Array
    steps: jax.Array
    result: jax.Array  # RESULTS
    grad_norm: jax.Array


def _lowest_eigenvector(H):
    """Unit eigenvector of the smallest eigenvalue of the symmetric H (with LAPACK's sign)."""
    return jnp.linalg.eigh(as_dense(H))[1][:, 0]


@jax.custom_batching.custom_vmap
def saddle_direction(at_saddle, H):
    """The eigenvector of H's most negative eigenvalue where ``at_saddle``, zeros elsewhere.

    The eigendecomposition (0.3 ms for the 40 unknowns of the full model on a CPU, about a
    Cholesky factorisation's cost) is needed only at saddles.  Alone, ``lax.cond`` skips it; under
    ``vmap`` a cond with a batched predicate runs both branches for every member, every
    iteration.  The batching rule below decides once per batch instead: it decomposes (every
    member's H, as the unbatched function would) only when some member is at a saddle, so each
    member's result is what it is alone."""
    return jax.lax.cond(at_saddle, _lowest_eigenvector, lambda H: jnp.zeros(H.shape[-1], H.dtype), H)


@saddle_direction.def_vmap
def _saddle_direction_vmap(axis_size, in_batched, at_saddle, H):
    pred_batched, H_batched = in_batched
    if not pred_batched:
        at_saddle = jnp.broadcast_to(at_saddle, (axis_size,))
    # (H may be a SpanHessian: broadcast its unbatched leaves.)
    H = jax.tree_util.tree_map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + x.shape), H, H_batched)
    v = jax.lax.cond(jnp.any(at_saddle), jax.vmap(_lowest_eigenvector),
                     lambda H: jnp.zeros((axis_size, H.shape[-1]), H.dtype), H)
    return jnp.where(at_saddle[:, None], v, jnp.zeros_like(v)), True


def newton_minimise(problem: Problem, z, data, lam, mu, gtol, max_steps):
    """Globalised Newton on the augmented Lagrangian for fixed multipliers."""
    phi = lambda z: problem.objective(z, data, lam, mu)
    grad = jax.grad(phi)

    def safe_phi(z):
        v = phi(z)
        return jnp.where(jnp.isfinite(v), v, jnp.inf)

    def cond(s):
        return (s.result == -1) & (s.steps < max_steps)

    def body(s):
        z = s.z
        f = safe_phi(z)
        g = grad(z)
        gnorm = jnp.max(jnp.abs(g))
        done = gnorm <= gtol * jnp.maximum(1.0, jnp.abs(f))
        H = problem.hessian(z, data, lam, mu)
        p, shifted, chol_ok = shifted_newton_step(H, g)

        # At a saddle (tiny gradient, negative curvature) the Newton step is useless: go along
        # the eigenvector of the most negative eigenvalue instead, in the direction that lowers
        # phi more (a symmetric pitchfork picks one branch deterministically).
        at_saddle = shifted & (gnorm < 1e-6)

        def curvature_step(_):
            v = saddle_direction(at_saddle, H)  # (under vmap: decomposed only if a member is at a saddle)
            v = v * 0.05 / jnp.maximum(jnp.linalg.norm(v), 1e-300)
            fp, fm = safe_phi(z + v), safe_phi(z - v)
            return jnp.where(fm < fp, -v, v)

        p = jax.lax.cond(at_saddle, curvature_step, lambda _: p, None)
        slope = jnp.dot(g, p)
        slope = jnp.where(at_saddle, 0.0, slope)

        def ls_cond(c):
            a, fa, k = c
            return (~(fa <= f + 1e-4 * a * slope) | ~jnp.isfinite(fa)) & (k < 40)

        def ls_body(c):
            a, _, k = c
            a = 0.5 * a
            return a, safe_phi(z + a * p), k + 1

        a, fa, k = jax.lax.while_loop(ls_cond, ls_body, (jnp.asarray(1.0), safe_phi(z + p), jnp.asarray(0)))
        ls_ok = (fa <= f + 1e-4 * a * slope) & jnp.isfinite(fa)
        # A step that changes nothing at round-off level counts as converged when the gradient is
        # already small (the tolerance may sit below what float64 can resolve).
        tiny = (jnp.max(jnp.abs(a * p)) < 1e-14 * jnp.maximum(1.0, jnp.max(jnp.abs(z)))) & (gnorm < 1e3 * gtol)
        z_new = jnp.where(done | ~ls_ok, z, z + a * p)
        result = jnp.where(
            done | tiny, 0,
            jnp.where(~jnp.isfinite(f) | ~jnp.all(jnp.isfinite(g)), int(RESULTS.nonfinite),
                      jnp.where(ls_ok, -1, int(RESULTS.line_search_failed))),
        )
        return _Inner(z_new, s.steps + 1 - done.astype(int), result, gnorm)

    s = jax.lax.while_loop(cond, body, _Inner(z, jnp.asarray(0), jnp.asarray(-1), jnp.asarray(jnp.inf)))
    result = jnp.where(s.result == -1, int(RESULTS.max_steps_reached), s.result)
    return s._replace(result=result)


class SearchMode(enum.IntEnum):
    """The trial point of ``_line_search``'s next pass."""

    DONE = -1
    SADDLE_PLUS = 0  # z + v, v along the most negative curvature
    SADDLE_MINUS = 1  # z - v; the better of the two is the step
    FULL = 2  # the full step z + dz
    SECOND_ORDER = 3  # z + dz + soc, the full step's second-order correction
    BACKTRACK = 4  # z + a dz, a halved up to 40 times


class _Search(NamedTuple):
    """State of ``_line_search``: the next trial (``SearchMode``), the step length a, the
    direction dz, the correction soc, Phi at the point that goes with a, Phi at z + v (after
    SADDLE_PLUS), and the number of halvings k."""

    mode: jax.Array
    a: jax.Array
    dz: jax.Array
    soc: jax.Array
    fa: jax.Array
    fp: jax.Array
    k: jax.Array


def _line_search(trial, accept, correction, dz, v, at_saddle):
    """The line search of ``kkt_newton_minimise``, one trial point per pass.

    At a saddle z + v and z - v (SADDLE_PLUS, SADDLE_MINUS; then the better one is the step);
    otherwise the full step (FULL); where that is rejected because the constraints curve away
    from their linearisation (the Maratos effect: the end-clamp conditions are rotations), the
    second-order correction (SECOND_ORDER, Nocedal & Wright, sec. 18.3): z + dz projected back
    towards c = 0 with the same factorisation; else backtracking (BACKTRACK), halving the step up
    to 40 times.

    ``trial(x) -> (Phi, c)`` at z + x; ``accept(a, Phi)`` the sufficient-decrease test of step
    length a; ``correction(c) -> soc`` the correction for the constraint values c at z + dz.
    Returns the step length a, Phi there, and the direction dz (v or -v at a saddle, dz + soc
    where the correction was taken)."""
    M = SearchMode

    def body(t):
        x = jnp.where(t.mode == M.SADDLE_PLUS, v, jnp.where(t.mode == M.SADDLE_MINUS, -v, jnp.where(
            t.mode == M.FULL, t.dz, jnp.where(t.mode == M.SECOND_ORDER, t.dz + t.soc, t.a * t.dz))))
        f, c_x = trial(x)
        full_ok = accept(1.0, f)
        # (The correction's solve only where the full step is rejected.)
        soc = jax.lax.cond((t.mode == M.FULL) & ~full_ok, correction, lambda c_x: t.soc, c_x)
        use_soc = (t.mode == M.SECOND_ORDER) & full_ok & jnp.all(jnp.isfinite(t.soc))
        dz_next = jnp.where(t.mode == M.SADDLE_MINUS, jnp.where(f < t.fp, -v, v),
                            jnp.where(use_soc, t.dz + t.soc, t.dz))
        halved = (t.mode == M.BACKTRACK) & ~accept(t.a, f) & (t.k < 40)
        mode = jnp.where(t.mode == M.SADDLE_PLUS, M.SADDLE_MINUS, jnp.where(
            t.mode == M.SADDLE_MINUS, M.FULL, jnp.where(
                t.mode == M.FULL, jnp.where(full_ok, M.DONE, M.SECOND_ORDER), jnp.where(
                    t.mode == M.SECOND_ORDER, jnp.where(use_soc, M.DONE, M.BACKTRACK),
                    jnp.where(halved, M.BACKTRACK, M.DONE)))))
        start_backtracking = (t.mode == M.SECOND_ORDER) & ~use_soc
        a = jnp.where(start_backtracking, 0.5, jnp.where(halved, 0.5 * t.a, t.a))
        k = jnp.where(start_backtracking, 1, jnp.where(halved, t.k + 1, t.k))
        # The value that goes with a: the accepted point's, or (backtracking) the last one's.
        fa = jnp.where(t.mode == M.SECOND_ORDER, jnp.where(use_soc, f, t.fa), f)
        return _Search(mode, a, dz_next, soc, fa, jnp.where(t.mode == M.SADDLE_PLUS, f, t.fp), k)

    inf = jnp.asarray(jnp.inf, dz.dtype)
    t = jax.lax.while_loop(lambda t: t.mode != M.DONE, body, _Search(
        jnp.where(at_saddle, M.SADDLE_PLUS, M.FULL), jnp.asarray(1.0, dz.dtype), dz, jnp.zeros_like(dz), inf, inf,
        jnp.asarray(0)))
    return t.a, t.fa, t.dz


# ---------------------------------------------------------------------------------------------
# the KKT-Newton corrector: one loop, two globalisations


class Corrector(NamedTuple):
    """How ``kkt_newton`` globalises the Newton step on the KKT conditions of  min Xi  s.t.  c = 0.

    ``at(z, lam) -> terms``: the KKT terms at an iterate (a pytree: the gradient, the constraint
    values, their Jacobian, the Hessian, and whatever the step needs from them).
    ``converged(z, terms) -> bool``: the stopping test at an iterate.
    ``step(z, lam, terms) -> (z, lam, result, terms)``: one globalised Newton step; result -1 to
    go on (0: converged, else a RESULTS code), and the terms at the new iterate where
    ``carries_terms`` (the search evaluated them at its accepted point), else the old ones (the
    next iteration evaluates them with ``at``)."""

    at: Callable
    converged: Callable
    step: Callable
    carries_terms: bool


class Newton(NamedTuple):
    """The state of ``kkt_newton``: the iterate, the KKT terms at it, the steps taken and the
    result (-1 while iterating, 0 converged, else a RESULTS code)."""

    z: jax.Array
    lam: jax.Array
    terms: Any
    steps: jax.Array
    result: jax.Array


def kkt_newton(corrector: Corrector, z, lam, max_steps, terms) -> Newton:
    """Newton's method on the KKT conditions, globalised by ``corrector``: the corrector of the
    general driver (``kkt_newton_minimise``, ``kkt_root``) and of the planar reduction
    (``_planar._correct``).

    Each iteration takes the terms at the iterate (carried from the previous step's search, or
    evaluated), tests convergence, and steps; after ``max_steps`` steps the last iterate is still
    tested.  ``terms``: the terms at (z, lam) where the corrector ``carries_terms``, placeholders
    of their shape otherwise."""

    def body(s):
        t = s.terms if corrector.carries_terms else corrector.at(s.z, s.lam)
        done = corrector.converged(s.z, t)
        stop = done | (s.steps >= max_steps)

        def halt(_):
            return s.z, s.lam, jnp.where(done, 0, int(RESULTS.max_steps_reached)), t

        z, lam, result, t_next = jax.lax.cond(stop, halt, lambda _: corrector.step(s.z, s.lam, t), None)
        return Newton(z, lam, t_next, s.steps + (~stop).astype(int), result)

    return jax.lax.while_loop(lambda s: s.result == -1, body, Newton(z, lam, terms, jnp.asarray(0), jnp.asarray(-1)))


class _MeritTerms(NamedTuple):
    """The minimiser's terms at an iterate: the gradient of Phi, c, the Hessian H (dense or a
    ``SpanHessian``), the Jacobian C, Phi at the merit penalty, H's factor and its shift."""

    g: jax.Array
    c: jax.Array
    hessian: Any
    jacobian: jax.Array
    merit: jax.Array
    factor: Any
    delta: jax.Array


class _KKT(NamedTuple):
    z: jax.Array
    lam: jax.Array
    steps: jax.Array
    result: jax.Array
    grad_norm: jax.Array
    cmax: jax.Array
    hessian: jax.Array  # at z when result == successful (the last iteration does not move)
    factor: tuple  # (L, D): Cholesky factor of the Jacobi-scaled, shifted hessian
    jacobian: jax.Array  # constraint Jacobian dc/dz at z
    shifted: jax.Array


def kkt_newton_minimise(problem: Problem, z, lam, mu, data, gtol, ctol, max_steps, structured=False,
                        merit_from_constraints=True):
    """Primal-dual Newton on the KKT conditions of  min Xi  s.t.  c(z) = 0.

    Each step solves  [H  C^T M; M C  0] [dz; dnu] = -[grad Phi; M c]  by a Schur complement on
    the Cholesky factor of H (the Hessian of the augmented Lagrangian Phi, Jacobi-scaled and
    shifted where it is indefinite), updates the multipliers to nu + dnu, and backtracks on Phi
    with the new multipliers.  mu only convexifies Phi and is not raised, so the Hessian stays
    well conditioned while the constraints converge quadratically with z.

    ``structured``: the Hessian as a ``SpanHessian`` (``problem.structured_derivatives``) and its
    O(n) factorisation; the same iteration otherwise.
    """
    m = problem.constraint_weights()

    # The merit function may use a smaller penalty than the Hessian: mu C^T M C only convexifies
    # the KKT matrix (it cancels from the step), while a stiff penalty in the merit function
    # rejects good steps when the constraints are strongly nonlinear (the Maratos effect).
    mu_merit = mu * problem.merit_scale

    def evaluate(z, lam, mu_e=mu_merit):
        """Phi (inf where not finite) and c at a trial point: the one place where the iteration
        evaluates the functional (one integration for the Darboux formulation; every trial point
        of the line search goes through it, so that it is compiled once)."""
        v, c = problem.objective_and_constraints(z, data, lam, mu_e)
        return jnp.where(jnp.isfinite(v), v, jnp.inf), c

    def at(z, lam):
        if structured:
            g, c, H, C = problem.structured_derivatives(z, data, lam, mu)
        else:  # (Darboux: one pass, no autodiff through the integrator)
            g, c, H, C = problem.derivatives(z, data, lam, mu)
        # Phi at the iterate from the end conditions its derivatives have already integrated
        # (``merit_from_constraints``), or evaluated again.
        if merit_from_constraints:
            f0 = problem.objective_from(z, data, lam, mu_merit, c)
            f0 = jnp.where(jnp.isfinite(f0), f0, jnp.inf)
        else:
            f0 = evaluate(z, lam)[0]
        factor, delta = factorise(H, jnp.asarray(problem.groups))
        return _MeritTerms(g, c, H, C, f0, factor, delta)

    def converged(z, t):
        return (jnp.max(jnp.abs(t.g)) <= gtol * jnp.maximum(1.0, jnp.abs(t.merit))) & (jnp.max(jnp.abs(t.c), initial=0.0) <= ctol)

    def step(z, lam, t):
        # The Newton step with its line search on the merit function (the derivatives at z
        # are also the stage's Hessian and Jacobian when z is the last iterate).
        g, c, H, C, f0, factor, delta = t
        gnorm = jnp.max(jnp.abs(g))
        cmax = jnp.max(jnp.abs(c), initial=0.0)
        CM = C * m[:, None]
        dz, dnu = kkt_solve(factor, C, m, g, c)
        # (H + mu C^T M C) dz + C^T M dnu = -grad Phi with C dz = -c is the Newton step on the
        # KKT conditions with the new multipliers lam + dnu (the mu terms cancel).
        lam_new = lam + dnu

        # Saddle of Phi (negative curvature, stationary): step along the most negative
        # eigenvector, in the sense (tried both ways in the search below) that lowers Phi.
        at_saddle = (delta > 0) & (gnorm < 1e-6) & (cmax < 1e-6)
        v = saddle_direction(at_saddle, H)  # (zero unless at a saddle; under vmap: decomposed only if a member is)
        v = v * 0.05 / jnp.maximum(jnp.linalg.norm(v), 1e-300)
        lam_new = jnp.where(at_saddle, lam, lam_new)
        # Dual safeguard: a multiplier step far larger than the multipliers themselves comes from a
        # nearly rank-deficient constraint Jacobian (flat states) and would make the merit function
        # unbounded; take the primal Newton step with the current multipliers instead.
        nu0 = lam + mu * c
        wild = jnp.max(jnp.abs(dnu), initial=0.0) > 10.0 * jnp.maximum(1.0, jnp.max(jnp.abs(nu0), initial=0.0))
        wild = wild & problem.dual_safeguard
        # (once the primal problem is solved, the first-order update lam + mu c still applies).
        primal_done = gnorm <= 1e-6 * jnp.maximum(1.0, jnp.abs(f0))
        lam_new = jnp.where(wild, jnp.where(primal_done, nu0, lam), lam_new)
        # (With the structured factorisation the rarely needed fallback solves run under
        # lax.cond: a solve is then a recursion over the spans.  A dense triangular solve is
        # cheaper than the conditional.)
        def fallback(pred, dz, rhs):
            if structured:
                return jax.lax.cond(pred, lambda dz: -solve_factor(factor, rhs), lambda dz: dz, dz)
            return jnp.where(pred, -solve_factor(factor, rhs), dz)

        dz = fallback(wild & ~at_saddle, dz, g)
        # Gradient of the merit function at the new multipliers (grad Phi is affine in lam, mu).
        g_new = g + CM.T @ (lam_new - lam + (mu_merit - mu) * c)
        slope = jnp.dot(g_new, dz)
        # The merit penalty of this step.  With C dz = -c the slope falls with the merit
        # penalty, d slope / d mu_e = -c^T M c, and where the Lagrangian curves down across
        # the constraints (its Hessian need not be positive off their tangent space) the
        # KKT step may ascend the soft merit function at mu_merit; a larger penalty for this
        # step makes it a descent direction (the usual SQP choice of the merit penalty,
        # Nocedal & Wright, eq. 18.36), up to the Hessian's mu.  (The primal step below
        # instead keeps the multipliers' error: seen to stall with the gradient at 4e-4
        # next to the curved band's equilibrium after a move of 1e-5 L along its end tangent.)
        cMc = jnp.dot(m * c, c)
        mu_lift = mu_merit + 2.0 * jnp.maximum(slope, 0.0) / jnp.maximum(cMc, 1e-300)
        lift = (slope >= 0) & (cMc > 0) & (mu_lift <= mu) & ~wild & ~at_saddle
        mu_step = jnp.where(lift, mu_lift, mu_merit)
        g_new = g_new + (mu_step - mu_merit) * (CM.T @ c)
        slope = jnp.dot(g_new, dz)
        # Not a descent direction for the merit function: fall back to the primal Newton step.
        dz = fallback(~((slope < 0) | at_saddle), dz, g_new)
        slope = jnp.where(at_saddle, 0.0, jnp.dot(g_new, dz))
        # Phi at the new multipliers and the step's penalty, without another evaluation (Phi
        # is affine in lam and mu).
        f1 = jnp.where(jnp.isfinite(f0), f0 + jnp.dot(m * (lam_new - lam), c) + 0.5 * (mu_step - mu_merit) * cMc,
                       jnp.inf)
        # When the predicted decrease is below the round-off of Phi, the merit function cannot
        # judge the step; near a solution the full Newton step is then the right one.
        roundoff = (slope <= 0) & (-slope <= 1e-13 * jnp.maximum(1.0, jnp.abs(f1)))

        def accept(a, fa):
            return (fa <= f1 + 1e-4 * a * slope) | (roundoff & jnp.isfinite(fa) & (a == 1.0))

        # The second-order correction: dz_soc = -H^-1 C^T S^-1 c(z + dz).
        a, fa, dz = _line_search(lambda x: evaluate(z + x, lam_new, mu_step), accept,
                                 lambda c_x: kkt_solve(factor, C, m, jnp.zeros_like(g), c_x)[0], dz, v, at_saddle)
        ls_ok = accept(a, fa)
        tiny = (jnp.max(jnp.abs(a * dz)) < 1e-14 * jnp.maximum(1.0, jnp.max(jnp.abs(z)))) & \
               (gnorm < 1e3 * gtol) & (cmax < 1e3 * ctol)
        finite = jnp.isfinite(f0) & jnp.all(jnp.isfinite(g))
        advance = ls_ok & finite  # (this branch runs only where not done)
        result = jnp.where(
            tiny, 0,
            jnp.where(~finite, int(RESULTS.nonfinite), jnp.where(ls_ok, -1, int(RESULTS.line_search_failed))),
        )
        return jnp.where(advance, z + a * dz, z), jnp.where(advance, lam_new, lam), result, t

    n, k = z.shape[0], m.shape[0]
    H0, factor0 = second_order_zeros(problem, structured, n, z.dtype)
    placeholder = _MeritTerms(jnp.zeros(n, z.dtype), jnp.zeros(k, z.dtype), H0, jnp.zeros((k, n), z.dtype),
                              jnp.asarray(jnp.inf, z.dtype), factor0, jnp.asarray(0.0, z.dtype))
    s = kkt_newton(Corrector(at, converged, step, carries_terms=False), z, lam, max_steps, placeholder)
    t = s.terms
    return _KKT(s.z, s.lam, s.steps, s.result, jnp.max(jnp.abs(t.g)), jnp.max(jnp.abs(t.c), initial=0.0), t.hessian, t.factor,
                t.jacobian, t.delta > 0)


class Root(NamedTuple):
    """The state of ``kkt_root_iteration``: the iterate and the KKT terms at it."""

    z: jax.Array
    lam: jax.Array
    g: jax.Array  # gradient of the Lagrangian at (z, lam)
    c: jax.Array
    jacobian: jax.Array
    hessian: jax.Array  # of the Lagrangian at (z, lam)
    steps: jax.Array
    result: jax.Array  # 0 converged, -1 iterating, else a RESULTS code


def kkt_root_iteration(terms, energy, m, z, lam, gtol, ctol, max_steps, halvings, first=None) -> Root:
    """Newton's method on the KKT conditions  g = grad L(z, lam) = 0,  c(z) = 0  of the Lagrangian
    L, with backtracking on the squared residual |g|^2 + |m c|^2 (m the constraint weights, at most
    ``halvings`` halvings): it converges to the stationary point near the start, a minimum or a
    saddle alike.  Converged when |g| <= gtol max(1, |energy(z)|) and |c| <= ctol.

    ``terms(z, lam) -> (g, c, C, H)`` evaluates the gradient, the constraints, their Jacobian and
    the Hessian of the Lagrangian; it is called at every trial point of the line search, so that
    an accepted point carries its terms into the next iteration (``first``: the terms at the
    start, where known)."""
    def converged(z, t):
        g, c = t[0], t[1]
        return (jnp.max(jnp.abs(g)) <= gtol * jnp.maximum(1.0, jnp.abs(energy(z)))) & (jnp.max(jnp.abs(c), initial=0.0) <= ctol)

    def size(g, c):
        r = jnp.dot(g, g) + jnp.dot(m * c, m * c)
        return jnp.where(jnp.isfinite(r), r, jnp.inf)

    def step(z, lam, t):
        g0, c0, C0, H0 = t
        dz, dlam = kkt_dense_solve(H0, C0 * m[:, None], g0, m * c0)
        r0 = size(g0, c0)

        def at(a):
            g, c, C, H = terms(z + a * dz, lam + a * dlam)
            return a, g, c, C, H, size(g, c), 0

        def ls_cond(cc):
            a, ra, k = cc[0], cc[5], cc[6]
            return (ra > (1.0 - 1e-4 * a) * r0) & (k < halvings)

        def ls_body(cc):
            return at(0.5 * cc[0])[:6] + (cc[6] + 1,)

        a, g, c, C, H, ra, _ = jax.lax.while_loop(ls_cond, ls_body, at(1.0))
        finite = jnp.isfinite(r0)
        ok = (ra <= (1.0 - 1e-4 * a) * r0) & jnp.all(jnp.isfinite(dz)) & jnp.all(jnp.isfinite(dlam)) & finite
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        failed = jnp.where(finite, int(RESULTS.line_search_failed), int(RESULTS.nonfinite))
        return (keep(z + a * dz, z), keep(lam + a * dlam, lam), jnp.where(ok, -1, failed),
                (keep(g, g0), keep(c, c0), keep(C, C0), keep(H, H0)))

    first = terms(z, lam) if first is None else first
    s = kkt_newton(Corrector(terms, converged, step, carries_terms=True), z, lam, max_steps, tuple(first))
    g, c, C, H = s.terms
    return Root(s.z, s.lam, g, c, C, H, s.steps, s.result)


def kkt_root(problem: Problem, z, lam, data, gtol, ctol, max_steps):
    """``kkt_root_iteration`` on a problem's augmented Lagrangian at mu = 0 (the Lagrangian), for
    ``stationary=True``: unlike the minimiser's shifted Cholesky factor and negative-curvature
    step, which lead away from saddles on purpose, it converges to the stationary point near the
    start.  Same outputs as ``kkt_newton_minimise``; the Hessian returned is the Lagrangian's."""
    grad = jax.grad(problem.objective)

    def terms(z, lam):
        H, C = problem.hessian_and_jacobian(z, data, lam, 0.0)
        return grad(z, data, lam, 0.0), problem.constraints(z, data), C, H

    r = kkt_root_iteration(terms, lambda z: problem.energy(z, data), problem.constraint_weights(), z, lam, gtol,
                           ctol, max_steps, 40)
    # The factor is only needed at the end (the continuation's predictor): factorise once.
    factor, delta = factorise(r.hessian, jnp.asarray(problem.groups))
    return _KKT(r.z, r.lam, r.steps, r.result, jnp.max(jnp.abs(r.g)), jnp.max(jnp.abs(r.c), initial=0.0), r.hessian, factor,
                r.jacobian, delta > 0)


def lbfgs_minimise(problem: Problem, z, data, lam, mu, gtol, max_steps):
    """optax L-BFGS (zoom line search) on the same augmented Lagrangian."""
    phi = lambda z: problem.objective(z, data, lam, mu)
    opt = optax.lbfgs()
    value_and_grad = optax.value_and_grad_from_state(phi)

    class S(NamedTuple):
        z: jax.Array
        opt_state: optax.OptState
        steps: jax.Array
        gnorm: jax.Array
        f: jax.Array

    def cond(s):
        return (s.gnorm > gtol * jnp.maximum(1.0, jnp.abs(s.f))) & (s.steps < max_steps) & jnp.isfinite(s.f)

    def body(s):
        value, g = value_and_grad(s.z, state=s.opt_state)
        updates, opt_state = opt.update(g, s.opt_state, s.z, value=value, grad=g, value_fn=phi)
        z = optax.apply_updates(s.z, updates)
        g_new = jax.grad(phi)(z)
        return S(z, opt_state, s.steps + 1, jnp.max(jnp.abs(g_new)), phi(z))

    g0 = jax.grad(phi)(z)
    s = jax.lax.while_loop(cond, body, S(z, opt.init(z), jnp.asarray(0), jnp.max(jnp.abs(g0)), phi(z)))
    conv = s.gnorm <= gtol * jnp.maximum(1.0, jnp.abs(s.f))
    result = jnp.where(conv, 0, jnp.where(jnp.isfinite(s.f), int(RESULTS.max_steps_reached), int(RESULTS.nonfinite)))
    return _Inner(s.z, s.steps, result, s.gnorm)


# ---------------------------------------------------------------------------------------------
# augmented Lagrangian


class _Outer(NamedTuple):
    z: jax.Array
    lam: jax.Array
    mu: jax.Array
    cmax: jax.Array
    steps: jax.Array  # inner iterations, summed
    outer: jax.Array
    result: jax.Array


class Stage(NamedTuple):
    """A constrained minimisation at fixed clamp poses, with the Hessian at its end point."""

    z: jax.Array
    lam: jax.Array
    mu: jax.Array
    result: jax.Array
    steps: jax.Array
    hessian: jax.Array
    factor: tuple
    jacobian: jax.Array


def grad_and_constraints(problem, z, data, lam, mu):
    """grad_z Phi and the end conditions c at z (one integration for both where the problem
    evaluates them together, ``objective_and_constraints``)."""
    return jax.grad(lambda z: problem.objective_and_constraints(z, data, lam, mu), has_aux=True)(z)


def constrained_minimise(problem: Problem, opts: SolverOptions, z, lam, mu, data, gtol, ctol, mu_max) -> Stage:
    if opts.method == "newton" and opts.constraints == "augmented_lagrangian":
        if opts.stationary:
            r = kkt_root(problem, z, lam, data, gtol, ctol, opts.max_newton)
        else:
            r = kkt_newton_minimise(problem, z, lam, mu, data, gtol, ctol, opts.max_newton, opts.structured,
                                    opts.merit_from_constraints)
        return Stage(r.z, r.lam, mu, r.result, r.steps, r.hessian, r.factor, r.jacobian)

    # Multiplier (or penalty) updates around an unconstrained inner minimiser.
    inner = newton_minimise if opts.method == "newton" else lbfgs_minimise
    max_inner = opts.max_newton if opts.method == "newton" else opts.max_lbfgs
    penalty = opts.constraints == "penalty"
    if penalty:
        lam = jnp.zeros_like(lam)

    def cond(s):
        return (s.result == -1) & (s.outer < opts.max_outer)

    def body(s):
        r = inner(problem, s.z, data, s.lam, s.mu, gtol, max_inner)
        c = problem.constraints(r.z, data)
        cmax = jnp.max(jnp.abs(c), initial=0.0)
        inner_ok = r.result == 0
        met = inner_ok & (cmax <= ctol)
        failed = (~inner_ok) & (r.result != int(RESULTS.max_steps_reached))
        lam_new = s.lam if penalty else s.lam + s.mu * c
        grow = (cmax > 0.25 * s.cmax) | penalty
        mu_new = jnp.where(grow, jnp.minimum(10.0 * s.mu, mu_max), s.mu)
        stuck = (~met) & (s.mu >= mu_max) & (cmax > 0.25 * s.cmax)
        result = jnp.where(met, 0, jnp.where(failed, r.result, jnp.where(stuck, int(RESULTS.constraints_not_met), -1)))
        keep = met | failed
        return _Outer(r.z, jnp.where(keep, s.lam, lam_new), jnp.where(keep, s.mu, mu_new), cmax,
                      s.steps + r.steps, s.outer + 1, result)

    s = jax.lax.while_loop(
        cond, body, _Outer(z, lam, mu, jnp.asarray(jnp.inf), jnp.asarray(0), jnp.asarray(0), jnp.asarray(-1))
    )
    result = jnp.where(s.result == -1, int(RESULTS.constraints_not_met), s.result)
    H, C = problem.hessian_and_jacobian(s.z, data, s.lam, s.mu)
    factor, _ = factorise(H, jnp.asarray(problem.groups))
    return Stage(s.z, s.lam, s.mu, result, s.steps, H, factor, C)


# ---------------------------------------------------------------------------------------------
# continuation in the clamp poses


def interpolate_data(a: SceneData, b: SceneData, h):
    """Clamp poses at homotopy parameter h: positions linearly, frames along the geodesic
    R(h) = exp(h log(R_b R_a^T)) R_a; the end force, the width and the reference curvature
    linearly.  At h >= 1 exactly b: the last stage
    solves for the requested poses, not for their rounded interpolation.

    Where the distributed load changes (the default start ramps it from zero) and the clamps
    move, the load comes first: it is ramped over h in [0, 1/2] with the clamps at a's poses, and the clamps move over
    [1/2, 1] under the full load, so that the strip sags along its load before the clamps buckle
    it (an arch pushed up by the start's shape and loaded afterwards can snap through, or stay on
    the branch bent against its weight)."""
    h_load = h
    if a.q is not None and b.q is not None:
        # (Only where the clamps move as well: a cantilever's homotopy is the load's alone.)
        moves = jnp.any(jnp.stack([jnp.any(x != y) for x, y in ((a.p0, b.p0), (a.t0, b.t0), (a.e0, b.e0),
                                                                (a.p1, b.p1), (a.t1, b.t1), (a.e1, b.e1))]))
        changes = jnp.any(a.q != b.q) if a.tip is None or b.tip is None else jnp.any(a.q != b.q) | jnp.any(a.tip != b.tip)
        for x, y in ((a.points, b.points), (a.moments, b.moments)):
            if x is not None and y is not None and x.shape == y.shape:
                changes = changes | jnp.any(x != y)
        loads_first = changes & moves
        h_load = jnp.where(loads_first, jnp.minimum(1.0, 2.0 * h), h)
        h = jnp.where(loads_first, jnp.maximum(0.0, 2.0 * h - 1.0), h)
    p0, t0, e0 = interpolate_pose(a.p0, a.t0, a.e0, b.p0, b.t0, b.e0, h)
    p1, t1, e1 = interpolate_pose(a.p1, a.t1, a.e1, b.p1, b.t1, b.e1, h)
    # The end force (load control) linearly; its line's direction is the target's throughout.
    f1 = b.f1 if a.f1 is None or b.f1 is None else (1 - h) * a.f1 + h * b.f1
    # Width and reference curvature linearly as well (a warm start from a Solution of another
    # width starts at that width, where it is an equilibrium); written a + h (b - a) so that
    # equal values stay exactly equal.
    wbar = a.wbar + h * (b.wbar - a.wbar)
    kg0 = a.kg0 + h * (b.kg0 - a.kg0)
    # (The ribbon's stretching parameter with the width; the Poisson ratio is the target's.)
    lam = b.stretching if a.stretching is None or b.stretching is None else a.stretching + h * (b.stretching - a.stretching)
    # (The distributed load linearly, from zero at the default start.)
    q = b.q if a.q is None or b.q is None else (1 - h_load) * a.q + h_load * b.q
    tip = b.tip if a.tip is None or b.tip is None else (1 - h_load) * a.tip + h_load * b.tip
    def ramp(x, y):  # (point forces and moments with the load, where both have them)
        return y if x is None or y is None or x.shape != y.shape else (1 - h_load) * x + h_load * y

    d = SceneData(wbar, kg0, p0, t0, e0, p1, t1, e1, f1, b.a1, lam, b.nu, q, tip, ramp(a.points, b.points),
                  ramp(a.moments, b.moments))
    return jax.tree.map(lambda x, y: jnp.where(h >= 1.0, x, y), b, d)


class _Cont(NamedTuple):
    h: jax.Array
    dh: jax.Array
    started: jax.Array
    stage: NamedTuple
    steps: jax.Array
    stages: jax.Array
    result: jax.Array
    snaps: jax.Array
    far_z: jax.Array  # the last converged corrector far from its prediction (``follow``)
    far_lam: jax.Array
    far_h: jax.Array  # its h (-1: none since the last accepted stage)


class Stepper(NamedTuple):
    """How the stages of a continuation (``follow``) predict and correct.

    ``scenes(h_try, h)``: the stage's scene data at h_try and whatever ``predict`` needs of the
    path at h; ``tolerances(final, started)``: the corrector's (gradient, constraint) tolerances;
    ``predict(stage, pair)``: the tangent (dz, dlam) of the equilibrium path at the last accepted
    stage; ``correct(z, lam, stage, d, gtol, ctol)``: the corrector from the prediction, a stage
    with ``z``, ``lam``, ``result`` (0 when converged) and ``steps``."""

    scenes: object
    tolerances: object
    predict: object
    correct: object


def follow(problem, opts: SolverOptions, stepper: Stepper, stage0, started, first_step, data, snaps=0):
    """The continuation driver: follow the clamp poses along the homotopy h in [0, 1] by
    predictor-corrector stages, from ``stage0`` (an equilibrium at h = 0 where ``started``, else
    re-solved there first; after a snap likewise at the h it snapped to) to ``data`` at h = 1.

    Each stage tries h + dh: the tangent predictor, capped so that the predicted change of the
    shape stays within 4 ``max_correction`` (rotation invariant), then the corrector.  A stage is
    accepted only if the corrector converged near the prediction (``shape_distance`` at most
    ``max_correction``): a corrector that travels far has jumped to another branch of equilibria
    (or a fold), and the step is halved.  Accepted steps double, up to ``max_step``; a step below
    ``min_step`` gives up, except that past a fold of the homotopy (a corrector of this stage or
    an earlier rejected one converged far from its prediction) the continuation restarts from
    that corrector's equilibrium instead, up to ``snaps`` times: the strip snaps to another
    branch.  Returns (final stage with its result, corrector iterations, stages, snaps)."""

    def cond(s):
        return (s.result == -1) & (s.stages < opts.max_continuation)

    def body(s):
        h_try = jnp.where(s.started, jnp.minimum(1.0, s.h + s.dh), s.h)
        final = h_try >= 1.0
        d, pair = stepper.scenes(h_try, s.h)
        gtol, ctol = stepper.tolerances(final, s.started)
        st = s.stage
        dz, dnu = stepper.predict(st, pair)
        step = h_try - s.h
        size = step * problem.shape_change(st.z, dz, data)
        # (The cap is looser than the branch check below: a capped predictor that falls short
        # would make the corrector travel further than the check allows.)
        cap = jnp.minimum(1.0, 4.0 * opts.max_correction / jnp.maximum(size, 1e-300))
        pred_ok = s.started & jnp.all(jnp.isfinite(dz)) & jnp.all(jnp.isfinite(dnu)) & opts.predictor
        z_pred = jnp.where(pred_ok, st.z + cap * step * dz, st.z)
        lam_pred = jnp.where(pred_ok, st.lam + cap * step * dnu, st.lam)
        r = stepper.correct(z_pred, lam_pred, st, d, gtol, ctol)
        near = problem.shape_distance(r.z, z_pred, d) <= opts.max_correction
        ok = (r.result == 0) & (near | ~s.started)
        h = jnp.where(ok, h_try, s.h)
        dh = jnp.where(ok | ~s.started, jnp.where(s.started, jnp.minimum(2.0 * s.dh, opts.max_step), s.dh), 0.5 * s.dh)
        # Giving up at the last stage, the corrector's own failure says why (a converged corrector
        # that left the branch is a failed continuation).
        why = jnp.where(final & (r.result != 0), r.result, int(RESULTS.continuation_failed))
        result = jnp.where(ok & final, 0, jnp.where(dh < opts.min_step, why, -1))
        # A failed first stage (at h = 0, or where a snap restarts) means its state is not an
        # equilibrium at all.
        result = jnp.where(~s.started & ~ok, r.result, result)
        stage = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), r, st)
        # Past a fold of the homotopy its branch ends.  The last converged corrector that landed
        # far from its prediction since the last accepted stage is kept; where the continuation
        # would give up, the strip snaps to it instead (another branch), at most ``snaps`` times:
        # the next stage starts there afresh (its derivatives evaluated at h, as the first stage
        # does at h = 0).  A continuation that does not give up is unchanged by this.
        far_now = s.started & (r.result == 0) & ~near
        far_z = jnp.where(far_now, r.z, s.far_z)
        far_lam = jnp.where(far_now, r.lam, s.far_lam)
        far_h = jnp.where(ok, -1.0, jnp.where(far_now, h_try, s.far_h))
        snap = s.started & ~ok & (dh < opts.min_step) & (far_h > s.h) & (s.snaps < snaps)
        h = jnp.where(snap, far_h, h)
        dh = jnp.where(snap, 4.0 * opts.min_step, dh)
        stage = stage._replace(z=jnp.where(snap, far_z, stage.z), lam=jnp.where(snap, far_lam, stage.lam))
        result = jnp.where(snap, -1, result)
        far_h = jnp.where(snap, -1.0, far_h)
        return _Cont(h, dh, ~snap, stage, s.steps + r.steps, s.stages + 1, result,
                     s.snaps + snap.astype(s.snaps.dtype), far_z, far_lam, far_h)

    s0 = _Cont(jnp.asarray(0.0), jnp.asarray(first_step, dtype=float), jnp.asarray(started), stage0,
               jnp.asarray(0), jnp.asarray(0), jnp.asarray(-1), jnp.asarray(0), stage0.z, stage0.lam,
               jnp.asarray(-1.0))
    s = jax.lax.while_loop(cond, body, s0)
    result = jnp.where(s.result == -1, int(RESULTS.continuation_failed), s.result)
    return s.stage._replace(result=result), s.steps, s.stages, s.snaps


def run_solver(problem: Problem, opts: SolverOptions, z0, lam0, data0: SceneData, data: SceneData,
               tols: Tolerances, first_step, start=None) -> tuple[Stage, jax.Array, jax.Array, jax.Array]:
    """Follow the clamp poses from ``data0`` (where z0, lam0 is an equilibrium) to ``data`` with
    the constrained minimiser as corrector (``follow``).

    The first stage re-solves at h = 0, which also provides the Hessian for the first predictor.
    Every later stage predicts with the tangent of the equilibrium path, dz/dh = -H^-1 d(grad)/dh
    (implicit function theorem; d(grad)/dh by a forward difference of the gradient), and corrects
    with the constrained minimiser.  Returns (final stage, inner iterations, stages, snaps past
    a fold of the homotopy, at most ``tols.snaps``).

    ``start = (exact, H0, C0)``: where ``exact`` (a boolean array) holds, (z0, lam0) is a
    converged equilibrium of ``data0`` with Hessian H0 and constraint Jacobian C0 (a previous
    Solution's), and the re-solve at h = 0 is skipped: the first stage predicts from it at once.
    It would only evaluate the same derivatives again (a third of an incremental solve's time).
    """
    # (The predictor's gradients without integrating, where the problem has them: ``pose_gradients``.)
    by_poses = opts.pose_predictor
    eps = 1e-7

    def scenes(h_try, h):
        # The stage's scene, and both ends of the predictor's difference quotient, in one batched
        # interpolation (compiled once instead of three times).
        both = jax.vmap(lambda h: interpolate_data(data0, data, h))(jnp.stack([h_try, h + eps, h]))
        return jax.tree.map(lambda x: x[0], both), jax.tree.map(lambda x: x[1:], both)

    def tolerances(final, started):
        # The start state is taken as it is (tolerances inf: the stage only evaluates the
        # Hessian for the first predictor).  For a curved band the fitted unstressed arc satisfies
        # the discrete constraints only to discretisation accuracy, and flat states are where the
        # linearised constraints are rank deficient, so insisting on convergence there is futile.
        start_g = tols.loose_gradient if problem.solve_start else jnp.inf
        start_c = tols.loose_constraint if problem.solve_start else jnp.inf
        return (jnp.where(final, tols.gradient, jnp.where(started, tols.loose_gradient, start_g)),
                jnp.where(final, tols.constraint, jnp.where(started, tols.loose_constraint, start_c)))

    def predict(st, pair):
        # Euler predictor along the tangent of the equilibrium path of Phi at fixed multipliers,
        # dz/dh = -H^-1 d(grad Phi)/dh (forward difference in h).  The tangent of the full KKT
        # system would be singular at the straight strip under end shortening (a bifurcation);
        # Phi's Hessian is not, and its tangent leans towards the branch the clamps' rotation
        # selects, so the continuation picks the branch connected to the unstressed strip.
        # (Both ends of the difference in one batched evaluation: compiled once.)
        if by_poses:
            gs, cs = problem.pose_gradients(st.z, st.lam, st.mu, st.jacobian, pair)
        else:
            gs, cs = jax.vmap(lambda d: grad_and_constraints(problem, st.z, d, st.lam, st.mu))(pair)
        dg = (gs[0] - gs[1]) / eps
        if problem.solve_start:
            # Regular start (no bifurcation at the start state): the tangent of the full KKT
            # system, which also moves the multipliers and keeps the constraints linearised.
            dc = (cs[0] - cs[1]) / eps
            return kkt_solve(st.factor, st.jacobian, problem.constraint_weights(), dg, dc)
        return -solve_factor(st.factor, dg), jnp.zeros_like(st.lam)

    def correct(z, lam, st, d, gtol, ctol):
        return constrained_minimise(problem, opts, z, lam, st.mu, d, gtol, ctol, tols.mu_max)

    N = z0.shape[0]
    H_zero, factor_zero = second_order_zeros(problem, opts.structured, N, z0.dtype)
    stage0 = Stage(z0, lam0, tols.mu0, jnp.asarray(-1), jnp.asarray(0), H_zero, factor_zero,
                   jnp.zeros((problem.n_constraints, N), z0.dtype))
    started = jnp.asarray(False)
    if start is not None:
        exact, H0, C0 = start
        exact = jnp.asarray(exact, bool)
        # (Factorised only where it is used: H0 of a failed Solution may be anything.)
        factor0 = jax.lax.cond(exact, lambda H: factorise(H, jnp.asarray(problem.groups))[0],
                               lambda H: stage0.factor, H0)
        given = Stage(z0, lam0, tols.mu0, jnp.asarray(0), jnp.asarray(0), H0, factor0, C0)
        stage0 = jax.tree_util.tree_map(lambda a, b: jnp.where(exact, a, b), given, stage0)
        started = exact
    return follow(problem, opts, Stepper(scenes, tolerances, predict, correct), stage0, started, first_step, data,
                  tols.snaps)
