"""``solve``: the public entry point, as plan + run.

``_plan.plan`` chooses the formulation, the driver and the start; ``run`` executes the plan with
the chosen driver and assembles the Solution (energy, reactions and diagnostics from one
function, ``_finish``, on every route)."""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ._adaptive import solve_adaptive
from ._clips import solve_spans
from ._compile import ChainStart, jit as _jit, jit_chain as _jit_chain, outside_transformations
from ._diagnostics import EDGE_MARGIN, closure_tolerance, hessian_stats, hessian_stats_compiled
from ._implicit import equilibrium, output_jacobians, with_jacobians
from ._ipopt import solve_ipopt, uniform_start
from ._plan import (Plan, check_method, concrete_values, fallback_model, further_refinement, is_traced,
                    make_formulation, plan, refinement)
from ._planar import planar_equilibrium
from ._problem import scene_data
from ._resolution import DEFAULT_ACCURACY, error_estimate, refined, transfer
from ._reactions import reactions as _reactions
from ._scene import Discretisation, InvalidSceneError, Model, Scene
from ._solution import Reaction, Reactions, Solution, SolveError, _Meta
from ._linalg import as_dense, second_order_zeros
from ._solver import RESULTS, SolverOptions, Stage, default_tolerances

__all__ = ["solve", "run"]

def _finish(problem, z, lam, mu, result, data, H, C, steps, stages, bending_stiffness, length, closure_tol,
            accuracy, with_hessian=True, estimate=True, snaps=None):
    """Energy, reactions and diagnostics of a solver's end point (shared by every method and
    route, so that one rule decides what is an answer).
    ``closure_tol``: the largest end pose error (``_end_pose_error``) of an equilibrium.
    ``accuracy``: the relative accuracy of the energy and the reactions that the error estimate
    (``_resolution.error_estimate``) must meet (inf: reported, not required); ``estimate=False``:
    no estimate (NaN) and nothing required of it or of the isometry residuals.
    ``with_hessian=False`` leaves out the Hessian diagnostics (``Solution.stats`` then
    evaluates them from the returned H and C when first read).  ``snaps``: how often the
    continuation snapped past a fold of its homotopy (None: a route without continuation).

    The rule: an end point is an answer (result 0) when the solver converged, the strip is
    regular (regularity margin > 0), its energy is finite, its end meets the end clamp
    (independently of the end conditions), the isometry residuals of the returned surface are
    below the formulation's ``isometry_tolerance`` and the estimated discretisation errors are
    below ``accuracy``.  Otherwise it is refused; a refusal whose state lies within EDGE_MARGIN of
    the regularity limit is reported as RESULTS.edge_of_regression, whatever stopped it."""
    sg = jax.lax.stop_gradient
    diag = problem.diagnostics(sg(z), sg(data))
    if with_hessian:
        diag.update(hessian_stats(problem, H, C))
    energy, load, ((f0, m0), (f1, m1)) = _mechanics(problem, z, lam, mu, data)
    ok = (result == 0)
    result = jnp.where(ok & ~(diag["regularity_margin"] > 0), int(RESULTS.regularity_violated), result)
    result = jnp.where((result == 0) & ~jnp.isfinite(energy), int(RESULTS.nonfinite), result)
    if "end_pose_error" in diag:
        result = jnp.where((result == 0) & ~(diag["end_pose_error"] <= closure_tol), int(RESULTS.end_pose_missed), result)
    keys = ("developability", "geodesic_curvature", "stretch", "speed_deviation", "clamp_closure")
    worst = jnp.max(jnp.stack([diag[k] for k in keys if k in diag]))
    isometry = jnp.max(jnp.stack([diag[k] for k in ("developability", "geodesic_curvature", "stretch",
                                                     "speed_deviation") if k in diag]))
    if estimate:
        est = error_estimate(problem, _refined_problem(problem), z, lam, data, energy + load, ((f0, m0), (f1, m1)))
        resolved = ((est["energy_error_estimate"] <= accuracy) & (est["reaction_error_estimate"] <= accuracy)
                    & (isometry <= problem.isometry_tolerance))
        result = jnp.where((result == 0) & ~resolved, int(RESULTS.unresolved), result)
    else:
        nan = jnp.full((), jnp.nan)
        est = dict(energy_error_estimate=nan, reaction_error_estimate=nan, refined_energy=nan)
    # A refusal next to the edge of regression (the state it reached, which the diagnostics
    # describe): the reason says so instead of suggesting a fold or a finer discretisation.
    result = jnp.where((result != 0) & (diag["regularity_margin"] < EDGE_MARGIN), int(RESULTS.edge_of_regression),
                       result)
    diag.update(est, isometry_residual=isometry, accuracy=jnp.asarray(accuracy if estimate else jnp.inf, float))
    control, energy, reactions, potential = _in_units(problem, z, data, energy, load, ((f0, m0), (f1, m1)),
                                                      bending_stiffness, length)
    diag = dict(diag, iterations=steps, continuation_stages=stages, max_constraint_violation=worst,
                potential=potential)
    if snaps is not None:
        diag["homotopy_snaps"] = snaps
    return (control, lam, mu, result, energy, reactions, diag, sg(H), sg(C))


def _mechanics(problem, z, lam, mu, data):
    """Energy, the loads' potential (the total potential, the minimised functional, is their sum)
    and the clamp reactions ((f0, m0), (f1, m1)) of an equilibrium, dimensionless (B / L, B / L^2)."""
    return problem.energy(z, data), problem.load_potential(z, data), _reactions(problem, z, data, lam, mu)


def _in_units(problem, z, data, energy, load, forces, bending_stiffness, length):
    """The outputs of a solve in the scene's units: control values, energy, reactions, potential."""
    (f0, m0), (f1, m1) = forces
    scale_e = bending_stiffness / length
    reactions = Reactions(Reaction(f0 * scale_e / length, m0 * scale_e),
                          Reaction(f1 * scale_e / length, m1 * scale_e))
    return problem.expand(z, data), energy * scale_e, reactions, (energy + load) * scale_e


@functools.lru_cache(maxsize=None)
def _refined_problem(problem):
    """The problem on the discretisation with every knot span halved (the error estimate's)."""
    return make_formulation(refined(problem.disc), problem.model, problem.loaded, problem.loads)


@functools.lru_cache(maxsize=None)
def _compiled(problem, opts: SolverOptions):
    """The jitted solve for one discretisation, model and method (cached): the continuation loop
    and the end of the solve as two programs compiled concurrently (``_compile.jit_chain``).
    The loop does not depend on ``opts.estimate`` (``_loop``): with and without the estimate
    (``accuracy=None``) the solves share its executables."""

    def finish(found, z0, lam0, data0, data, tols, first_step, bending_stiffness, length, start=None):
        z, lam, mu, result, H, C, steps, stages, snaps = found
        # (Without the Hessian diagnostics: three dense eigenproblems and an SVD, about half of
        # this program's run time in an incremental solve, which Solution.stats evaluates from
        # the returned H and C only when they are asked for.  Nothing here depends on them.)
        out = _finish(problem, z, lam, mu, result, data, as_dense(H), C, steps, stages,
                      bending_stiffness, length, closure_tolerance(tols.constraint), tols.accuracy,
                      with_hessian=False, estimate=opts.estimate, snaps=snaps)
        # The structured Hessian too, for a later exact warm start (``_exact_start``).
        return (*out, jax.lax.stop_gradient(H) if opts.structured else None)

    def hessian_stats_program():
        # The program Solution.stats runs on the returned H and C, compiled while the loop still
        # compiles (on the worker thread), so that the first stats after a cold solve cost no
        # compile of their own.  (jax.jit's call finds the executable compiled here.)
        H = jax.ShapeDtypeStruct((problem.n_free, problem.n_free), jnp.float64)
        C = jax.ShapeDtypeStruct((problem.n_constraints, problem.n_free), jnp.float64)
        hessian_stats_compiled(problem, False).lower(H, C).compile()

    return _jit_chain(_loop(problem, dataclasses.replace(opts, estimate=True)), finish, hessian_stats_program,
                      _program_key("solve", problem, opts))


@functools.lru_cache(maxsize=None)
def _loop(problem, opts: SolverOptions):
    """The continuation loop's program (``ChainStart``), shared by the solves whose options
    differ only in what the end of the solve computes."""

    def loop(z0, lam0, data0, data, tols, first_step, bending_stiffness, length, start=None):
        # The equilibrium is differentiable in the scene (implicit function theorem, _implicit.py);
        # the diagnostics are not (they describe the solve, and eigenvalues have kinks).
        stage, steps, stages, snaps = equilibrium(problem, opts)(data, z0, lam0, data0, tols, first_step, start)
        return stage.z, stage.lam, stage.mu, stage.result, stage.hessian, stage.jacobian, steps, stages, snaps

    return ChainStart(loop, _program_key("loop", problem, opts))


def _program_key(kind, problem, opts):
    """What identifies a solve program across processes (``_compile._ProgramStore``): for the
    package's own formulations only (a subclass defined elsewhere may compute something else
    under the same settings)."""
    cls = type(problem)
    return (kind, cls.__qualname__, problem.settings, opts) if cls.__module__.startswith("jaxstrip.") else None


@functools.lru_cache(maxsize=None)
def _compiled_planar(problem, opts: SolverOptions):
    """The planar reduction's jitted solve (``planar_equilibrium``), set-up included: from the
    start state (``cold`` true; z0, lam0 and data0 are then placeholders of their shapes,
    ``planar_placeholders``) or from a previous Solution's unknowns.  One program for both, so
    that the first warm solve (an incremental solve, a derivative from ``init=``) compiles no
    solve of its own.  Concrete scenes, or their values (``attach_derivatives``)."""

    def run(scene, tol, z0, lam0, data0, first_step, cold, accuracy=DEFAULT_ACCURACY):
        data = scene_data(scene)

        def start(_):
            control, (p1, t1, e1) = problem.initial_state(data)
            d0 = dataclasses.replace(data, p1=p1, t1=t1, e1=e1)
            z = problem.compress(control, d0)
            return z, problem.start_multipliers(z), d0  # an exact equilibrium: no re-solve at h = 0

        z0, lam0, data0 = jax.lax.cond(cold, start, lambda _: (z0, lam0, data0), None)
        tols = default_tolerances(tol, accuracy)
        z, lam, H, C, result, steps, stages = planar_equilibrium(problem, opts, z0, lam0, data0, data, tols, first_step,
                                                                 exact_start=cold)
        # The matrix the general driver factorises (and reports): H + mu0 C^T C.
        mu = tols.mu0
        out = _finish(problem, z, lam, mu, result, data, H + mu * (C.T @ C), C, steps, stages,
                      scene.strip.bending_stiffness, jnp.asarray(scene.strip.length, float),
                      closure_tolerance(tols.constraint), tols.accuracy, estimate=opts.estimate,
                      snaps=jnp.asarray(0))  # (its continuation never snaps)
        # (An unresolved equilibrium is the general driver's too: the same problem.)
        accept = ((out[3] == 0) | (out[3] == int(RESULTS.unresolved))) & out[6]["stable"]
        return (*out, accept)

    return _jit(run, key=_program_key("planar", problem, opts))


@functools.lru_cache(maxsize=None)
def _compiled_ipopt_finish(problem, estimate: bool = True):
    """Jitted post-processing of an IPOPT end point: the Hessian of the Lagrangian (of the
    penalised objective for the penalty variant) and the constraint Jacobian, then ``_finish``
    (with the error estimate and the resolution requirement unless ``accuracy=None``, as on the
    other routes)."""

    def run(z, lam, mu, result, data, steps, bending_stiffness, length, tol, accuracy):
        H, C = problem.hessian_and_jacobian(z, data, lam, mu)
        return _finish(problem, z, lam, mu, result, data, H, C, steps, jnp.asarray(0),
                       bending_stiffness, length, closure_tolerance(tol), accuracy, estimate=estimate)

    return _jit(run)


def _solve_ipopt(scene, problem, data, init, constraints, tol, penalty, L, options, accuracy):
    x0 = problem.ipopt_start(data, None if init is None else init.control, _default_start(problem),
                             functools.partial(uniform_start, problem))
    mu = (1.0 / float(tol)) if penalty is None else float(penalty)
    z, lam, mu, result, info = solve_ipopt(problem, data, x0, constraints, float(tol), mu, options=options)
    estimate = bool(np.all(np.isfinite(np.asarray(accuracy, float))))  # (accuracy=None arrives as inf)
    out = _compiled_ipopt_finish(problem, estimate)(z, lam, mu, jnp.asarray(result), data, jnp.asarray(info["iterations"]),
                                          scene.strip.bending_stiffness, L, jnp.asarray(tol, float),
                                          jnp.asarray(accuracy, float))
    control, lam, mu, result, energy, reactions, diag, H, C = out
    diag = dict(diag, solve_time_s=info["solve_time_s"], ipopt_status=jnp.asarray(info["ipopt_status"]),
                function_evaluations=jnp.asarray(info["evaluations"]), penalty_weight=mu)
    if constraints == "penalty":
        # The penalised conditions themselves (the weak isometry averages c_i, dimensionless),
        # which the penalty leaves at O(1 / weight).  Not the fine-grid violation above: that
        # one also measures the local discretisation's error between the quadrature points
        # (0.14 on the spatial example at n = 20 with the constraints exact, at every weight).
        penalised = float(jnp.max(jnp.abs(problem.constraints(z, data)), initial=0.0))
        diag = dict(diag, penalised_violation=jnp.asarray(penalised))
        if int(result) == 0 and not penalised <= PENALTY_VIOLATION:
            # IPOPT converged on the penalised objective, to a state far off the isometry: not
            # the modelled strip (seen at weight 1e6 with violations of order one).
            result = jnp.asarray(int(RESULTS.constraints_not_met))
    return control, lam, mu, result, energy, reactions, diag, H, C


# The largest violation of the penalised (weak) isometry conditions (dimensionless) that the
# fixed-penalty IPOPT variant may leave and still call its end point an equilibrium of the strip.
PENALTY_VIOLATION = 0.1


# The set-up of a solve, compiled: run eagerly, its few dozen small array operations (the clamp
# frames, the start state's grid of uniform states) would cost more than the planar solve itself.
_scene_data = jax.jit(scene_data)
_tolerances = jax.jit(default_tolerances)

# How often a default start's continuation may snap past a fold of its homotopy
# (``_solver.follow``): the homotopy from the fitted uniform state is an artificial path, and an
# equilibrium of the scene reached past a fold is as good an answer as one connected to the start.
HOMOTOPY_SNAPS = 4


@functools.lru_cache(maxsize=None)
def _default_start(problem):
    """Jitted: the start state of the continuation (unknowns, and the clamp poses it has)."""

    def start(data):
        control, (p1, t1, e1) = problem.initial_state(data)
        # The unstressed start carries no end force and no distributed load: the continuation
        # ramps them from zero.
        data0 = dataclasses.replace(data, p1=p1, t1=t1, e1=e1, f1=jnp.zeros_like(data.f1), q=jnp.zeros_like(data.q),
                                    tip=jnp.zeros_like(data.tip), points=jnp.zeros_like(data.points),
                                    moments=jnp.zeros_like(data.moments))
        return problem.compress(control, data0), data0

    return _jit(start, key=_program_key("start", problem, None))


# The planar solver's first continuation step from the start arc (the general driver's is 0.25): a
# rejected stage costs a whole corrector, and from the best-fitting arc the first quarter of the
# homotopy often moves the shape by more than the branch check allows (0.128 L on the planar
# example).  Measured on six planar scenes (the example, pure shortenings to 0.7 and 0.3, three
# tilted ends): 82 Newton iterations in 30 stages in all, against 107 in 35 with 0.25; same
# equilibria (tests/test_planar_reduction.py checks them against the general driver).
PLANAR_FIRST_STEP = 0.125


def _solve_planar(scene, problem, init, tol, accuracy, estimate, L=None):
    """The planar reduction's own small solver (``_planar.planar_equilibrium``, one compiled call
    with its set-up).  It returns only what it finds converged and stable, and None otherwise:
    the caller then runs the general driver, so the hard cases (folds, saddles, failures) behave
    exactly as with the general driver."""
    opts = SolverOptions(estimate=estimate)
    t_start = time.perf_counter()
    if init is None:
        z0, lam0, data0 = planar_placeholders(problem, scene)
        out = _compiled_planar(problem, opts)(scene, tol, z0, lam0, data0, np.asarray(PLANAR_FIRST_STEP), np.bool_(True),
                                              accuracy)
    else:
        _, z0, lam0, data0, _ = _warm_start_compiled(problem)(scene, _start_part(init), L, tol, accuracy)  # (concrete)
        out = _compiled_planar(problem, opts)(scene, tol, z0, lam0, data0, np.asarray(1.0), np.bool_(False), accuracy)
    control, lam, mu, result, energy, reactions, diag, H, C, accept = out
    if not bool(accept):
        return None
    diag = dict(diag, solve_time_s=time.perf_counter() - t_start)
    return Solution(scene, control, lam, mu, result, energy, reactions, diag,
                    _Meta(problem, "newton", "augmented_lagrangian", driver="planar"), H, C)


def planar_placeholders(problem, scene):
    """(z0, lam0, data0) of the shapes a warm start passes to ``_compiled_planar``, for a solve
    from the start state (which computes its own)."""
    return (jnp.zeros(problem.n_free), jnp.zeros(problem.n_constraints), _scene_data(scene))


def _warm_start_setup(problem, scene, init, L, tol, accuracy):
    """A warm start's set-up: the scene data, the start values from init (``_warm_start_values``)
    and the tolerances."""
    data = scene_data(scene)
    return (data, *_warm_start_values(problem, scene, init, data, L), default_tolerances(tol, accuracy))


@functools.lru_cache(maxsize=None)
def _warm_start_compiled(problem):
    """``_warm_start_setup`` in one jitted call, for concrete scenes (dispatched one by one its
    pieces cost more than a Newton step of the incremental solve)."""
    return _jit(functools.partial(_warm_start_setup, problem))


def _start_part(init: Solution) -> Solution:
    """init without what a warm start does not read (diagnostics, second-order data): fewer
    arrays to pass to the compiled set-up."""
    return dataclasses.replace(init, diagnostics={}, hessian=None, constraint_jacobian=None, span_hessian=None)

def _warm_start_values(problem, scene, init, data, L):
    shift = (jnp.asarray(init.scene.start.position, float) - jnp.asarray(scene.start.position, float)) / L
    ratio = jnp.asarray(init.scene.strip.length, float) / L
    old = scene_data(init.scene)
    if init.meta.problem.disc != problem.disc:  # (another discretisation of the model: interpolated)
        T = jnp.asarray(transfer(init.meta.problem.disc, problem.disc))
        init = dataclasses.replace(init, control=tuple(T @ f for f in init.control))
    control, data0 = problem.warm_start_state(init, data, old, shift, ratio)
    # Multipliers carry over between the same constraints only: not the planar reduction's three
    # to the six end conditions, nor a clamped end's to a load-controlled one's.
    carry = (init.meta.problem.formulation, init.meta.problem.n_constraints) == (problem.formulation,
                                                                                problem.n_constraints)
    lam0 = init.multipliers if carry else jnp.zeros(problem.n_constraints)
    return problem.compress(control, data0), lam0, data0


def _inexact_start(problem, opts: SolverOptions):
    """``run_solver``'s ``start`` that says "not exact" (placeholders for the Hessian and the
    Jacobian), for problems whose warm starts can be exact (``Plan.may_start_exactly``): the
    default start and the warm starts then run one compiled program (the first incremental
    solve does not compile again)."""
    N = problem.n_free
    H0, _ = second_order_zeros(problem, opts.structured, N, jnp.float64)
    # (A numpy boolean, like _exact_start's for a concrete init: the same call signature.)
    return np.bool_(False), H0, jnp.zeros((problem.n_constraints, N))


def _exact_start(opts: SolverOptions, init: Solution):
    """``run_solver``'s ``start`` for an exact warm start (``Plan.exact_start``): (converged,
    Hessian, Jacobian) of init, whose end point is an equilibrium of the start poses of a problem
    with the same settings and solver, so its Hessian is the one the first stage would evaluate
    again.  (The structured iteration starts from init's structured Hessian, a dense one from
    the dense.)"""
    H0 = init.span_hessian if opts.structured else init.hessian
    # (On the host where init is concrete: a device computation would cost a dispatch.)
    exact = (jnp.all(jnp.asarray(init.result) == 0) if is_traced(init.result)
             else np.all(np.asarray(init.result) == 0))
    return exact, H0, init.constraint_jacobian


def _length(scene, traced):
    # (Concrete scalars as NumPy values: the compiled call transfers them with its other inputs,
    # where a jnp.asarray would be a dispatch of its own.)
    return jnp.asarray(scene.strip.length, float) if traced else np.asarray(scene.strip.length, float)


def _run_ipopt(p: Plan, scene, init, tol, accuracy, penalty, ipopt_options, throw):
    problem = p.problem
    out = _solve_ipopt(scene, problem, _scene_data(scene), init, p.constraints, tol, penalty,
                       _length(scene, False), ipopt_options, accuracy)
    sol = Solution(scene, *out[:7], _Meta(problem, p.method, p.constraints, driver="ipopt"), *out[7:])
    if throw and not sol.converged:
        raise SolveError(_failure(sol))
    return sol


def _failure(sol) -> str:
    """The one-line message of a failed solve (IPOPT's own status where IPOPT ran)."""
    ipopt = f" (IPOPT: {sol.stats['ipopt_message']})" if sol.meta.driver == "ipopt" else ""
    return f"solve failed: {sol.reason}{ipopt}"


def _run_general(p: Plan, scene, init, tol, accuracy):
    problem, opts, traced = p.problem, p.opts, p.traced
    L = _length(scene, traced)
    start = None
    if init is None:
        data = _scene_data(scene)
        z0, data0 = _default_start(problem)(data)
        lam0 = jnp.zeros(problem.n_constraints)
        first_step = opts.first_step
        tols = _tolerances(tol, accuracy, HOMOTOPY_SNAPS)
    else:
        setup = functools.partial(_warm_start_setup, problem) if traced else _warm_start_compiled(problem)
        data, z0, lam0, data0, tols = setup(scene, init if traced else _start_part(init), L, tol, accuracy)
        first_step = 1.0
        if p.exact_start:
            start = _exact_start(opts, init)
    if start is None and p.may_start_exactly:
        start = _inexact_start(problem, opts)
    t_start = time.perf_counter()
    control, lam, mu, result, energy, reactions, diag, H, C, HS = _compiled(problem, opts)(
        z0, lam0, data0, data, tols, np.asarray(first_step, float),
        scene.strip.bending_stiffness, L, start)
    if not traced:
        jax.block_until_ready(energy)
        diag = dict(diag, solve_time_s=time.perf_counter() - t_start)
    return Solution(scene, control, lam, mu, result, energy, reactions, diag, _Meta(problem, p.method, p.constraints),
                    H, C, HS)


def _outputs(problem, z, lam, mu, data, bending_stiffness, length):
    """The differentiable outputs of an equilibrium (z, lam) of ``problem``: control values,
    energy, clamp reactions and total potential in the scene's units."""
    return _in_units(problem, z, data, *_mechanics(problem, z, lam, mu, data), bending_stiffness, length)


@functools.lru_cache(maxsize=None)
def _jacobians_program(problem, full=None):
    """Jitted: the Jacobians of an equilibrium's outputs (``_outputs``, with the multipliers
    unless ``full``) in the scene data, the bending stiffness and the length (``_implicit.output_jacobians``).

    ``full``: for an equilibrium of the planar reduction, the full model whose KKT system gives
    the derivatives instead: a planar equilibrium is a state of the full model with d0 = 0, and a
    derivative may leave the plane (the reduction sees only the in-plane part of the scene).  Its
    multipliers there: the least-squares solution of grad Xi + C^T M lam = 0 (the six end
    conditions' for the reduction's three); mu = 0 (the Hessian of the Lagrangian itself)."""

    def jacobians(z, lam, mu, result, H, C, data, extra):
        target = problem
        if full is not None:
            target = full
            z = full.compress((z, jnp.zeros_like(z)), data)
            # The full model's derivatives pass at multipliers 0 and at each unit multiplier, as
            # one batched pass (one copy of the pass in this program, which compiles in about
            # the time of one): the gradient and C at lam = 0, and, the Hessian of the Lagrangian
            # being affine in lam, H(lam) = H(0) + sum_i lam_i (H(e_i) - H(0)).
            k = full.n_constraints
            units = jnp.concatenate([jnp.zeros((1, k), z.dtype), jnp.eye(k, dtype=z.dtype)])
            gs, _, Hs, Cs = jax.vmap(lambda l: full.derivatives(z, data, l, 0.0))(units)
            g, C = gs[0], Cs[0]
            m = jnp.asarray(full.constraint_weights())
            lam = jnp.linalg.lstsq((C * m[:, None]).T, -g)[0]
            mu = jnp.zeros_like(jnp.asarray(mu, float))
            H = Hs[0] + jnp.einsum("i,iab->ab", lam, Hs[1:] - Hs[0])
        stage = Stage(z=z, lam=lam, mu=mu, result=result, steps=jnp.asarray(0), hessian=H, factor=(), jacobian=C)

        def outputs(z, lam, data, extra):
            # (With ``full`` the multipliers are the full model's six, not the Solution's three.)
            out = _outputs(target, z, lam, mu, data, *extra)
            return out if full is not None else (*out, lam)

        return output_jacobians(target, stage, data, extra, outputs)

    return _jit(jacobians)


def attach_derivatives(sol: Solution, scene: Scene, full=None) -> Solution:
    """``sol``, solved on the values of a scene whose leaves are tracers with known values (an
    eager ``jax.grad``, ``jax.jvp`` or ``jax.jacfwd``), with the implicit function theorem's
    derivatives in ``scene`` attached to its control values, energy, reactions, total potential
    and multipliers (``_jacobians_program``; the diagnostics carry none).  ``full``: the full
    model that differentiates an equilibrium of the planar reduction (then the multipliers, the
    reduction's, carry no derivative).

    Why not trace the solve: the programs compiled for the concrete solve then serve the
    derivative unchanged, and the derivative costs one small program of forward derivatives
    instead of the whole solve's derivative, transposed, compiled anew."""
    problem = sol.meta.problem
    data = _scene_data(scene)  # (traced: the derivatives' path from the scene)
    extra = (jnp.asarray(scene.strip.bending_stiffness, float), jnp.asarray(scene.strip.length, float))
    values = concrete_values((data, extra))
    with outside_transformations():  # (concrete: the program runs as outside the caller's grad)
        z = problem.compress(sol.control, values[0])
        J = _jacobians_program(problem, full)(z, sol.multipliers, sol.penalty, sol.result, sol.hessian,
                                              sol.constraint_jacobian, *values)
    primal = (sol.control, sol.energy, sol.reactions, sol.diagnostics["potential"])
    if full is None:
        primal = (*primal, sol.multipliers)
    control, energy, reactions, potential, *lam = with_jacobians(primal, J, data, extra)
    return dataclasses.replace(sol, scene=scene, control=control, energy=energy, reactions=reactions,
                               multipliers=lam[0] if lam else sol.multipliers,
                               diagnostics=dict(sol.diagnostics, potential=potential))


def run(p: Plan, scene: Scene, init: Solution | None = None, tol=1e-10, *, accuracy=DEFAULT_ACCURACY, penalty=None,
        ipopt_options=None, throw: bool = True) -> Solution:
    """Execute a plan (``_plan.plan``) on a scene: the driver it names, from the start it names.
    The planar driver returns only what it finds converged and stable; the rest (folds, saddles,
    failures) goes to the general driver on the same problem, so that those cases behave exactly
    as there.  A plan with ``attach`` runs on the values of its traced scene and attaches the
    derivatives (``attach_derivatives``)."""
    if p.attach:
        scene_v, init_v, tol_v, accuracy_v = concrete_values((scene, init, tol, accuracy))
        with outside_transformations():
            sol = run(dataclasses.replace(p, attach=False), scene_v, init_v, tol_v, accuracy=accuracy_v,
                      penalty=penalty, ipopt_options=ipopt_options, throw=throw)
        return attach_derivatives(sol, scene, p.attach_full if sol.meta.problem.formulation == "planar" else None)
    if p.driver == "ipopt":
        return _run_ipopt(p, scene, init, tol, accuracy, penalty, ipopt_options, throw)
    sol = None
    if p.driver == "planar":
        sol = _solve_planar(scene, p.problem, init, tol, accuracy, p.opts.estimate,
                            None if init is None else _length(scene, False))
    if sol is None:
        sol = _run_general(p, scene, init, tol, accuracy)
    if throw and not p.traced and not bool(np.all(np.asarray(sol.result) == 0)):
        raise SolveError(_failure(sol))
    return sol


def solve(scene: Scene, method: str = "newton", init: Solution | None = None, *,
          model: Model | None = None, discretisation: Discretisation | None = None,
          constraints: str | None = None, tol=1e-10, penalty=None, ipopt_options: dict | None = None,
          stationary: bool = False, model_tol=None, accuracy=DEFAULT_ACCURACY, throw: bool = True) -> Solution:
    """Static equilibrium of a clamped developable strip.

    Args:
      scene: the strip and its two clamps (with ``end_force``: the end clamp under load control,
        see ``Scene``; newton and lbfgs, the Darboux formulation or the planar reduction).
      method: ``"newton"`` (exact Hessian, default), ``"lbfgs"`` (optax L-BFGS on the same
        functional) or ``"ipopt"`` (IPOPT through cyipopt on the same functional, the paper's
        solver: a host-side cross-check that cannot be jitted, vmapped or differentiated; needs
        the ``[ipopt]`` extra; see ``_ipopt.py`` for its variants).
      init: a previous Solution with the same model and discretisation to start from (its clamp
        poses are continued to this scene's).  By default the solve starts from the unstressed
        flat strip at the start clamp and continues the end clamp to its pose, which selects the
        branch connected to the unstressed strip.
      model: width term (Wunderlich or Sadowsky), the ruling condition at the clamps and the
        formulation.  By default (None) a concrete planar scene solved with ``method="newton"``
        uses the planar reduction (``Model(formulation="planar")``: exactly the elastica, about
        20 times faster), every other scene the full model ``Model()``; with ``init`` the
        model of ``init``.  ``stats["formulation"]`` says which was used.
      discretisation: B-spline control values per field, degree, Gauss points per span.
      constraints: for newton and lbfgs ``"augmented_lagrangian"`` (default; for newton the
        primal-dual Newton method on the KKT system) or ``"penalty"`` (the paper's rising penalty
        weights); for ipopt ``"exact"`` (default; the constraints are IPOPT equality constraints)
        or ``"penalty"`` (the paper's: the isometry conditions of
        ``Model(formulation="local")`` as one fixed penalty weight in the objective).
      tol: tolerance on the gradient (relative to the energy scale B / L) and on the averaged
        constraint residuals (dimensionless); may be an array.
      penalty: the fixed penalty weight of ``method="ipopt", constraints="penalty"``
        (default 1 / tol: the penalty's error in the energy is of order 1 / penalty).
      ipopt_options: extra IPOPT options for ``method="ipopt"`` (for example ``{"max_iter": 500}``
        or ``{"mu_strategy": "adaptive"}``), passed to IPOPT unchanged.
      stationary: converge to the equilibrium near the start (``init``) whether it is stable or
        not: Newton's method on the KKT conditions without the minimiser's descent safeguards.
        The default (False) minimises and steps off saddles where it detects them, but started
        right next to an unstable equilibrium it may converge to it as well; either way
        ``stats["stable"]`` says which kind was found.  Newton with the default constraints only.
      model_tol: a relative accuracy of the energy that the model and discretisation must deliver
        (for example 1e-6).  Then ``solve`` picks the cheapest adequate width term (the Sadowsky
        limit where the Wunderlich term changes the energy by less than model_tol / 2) and the
        fewest control points (an a-posteriori estimate from one refinement, below model_tol / 2),
        from several solves; ``model=`` and ``discretisation=`` force a choice.  stats report
        what was chosen and the estimates (``_adaptive.py``).  Default None: the given (or default)
        model and discretisation, one solve.  Concrete scenes only.
      accuracy: the relative accuracy that the answer's energy and clamp reactions must have
        (default 1e-6).  Every solve estimates its discretisation error a posteriori
        (``stats["energy_error_estimate"]``, ``stats["reaction_error_estimate"]``: one Newton
        step on the discretisation with every knot span halved, ``_resolution.py``) and measures
        the isometry residuals of the returned surface; an answer that misses either is refused
        with ``RESULTS.unresolved`` (raise the number of control values); a default solve (neither
        ``discretisation=`` nor ``init=``) refines an unresolved answer once.  ``None``: no
        estimate (NaN) and nothing required of it (converged then means only that the discrete
        equations are solved).  ``model_tol=`` makes its own estimate between the rungs of its
        ladder.  May be an array.
      throw: raise SolveError when the solve fails (only outside jit / vmap; under
        transformations check ``Solution.converged``).

    A scene with clips (``Scene(..., clips=[js.Clip(s, clamp)])``) is solved span by span, each
    span with these options, and returns a ``ClippedSolution`` (``_clips.py``).

    Returns a Solution.  A failed solve has ``converged == False`` and a ``reason``; its
    ``sample`` refuses to present the last iterate as an equilibrium.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    if scene.clips:  # span by span (``_clips``): each span an ordinary solve with these options
        return solve_spans(scene, solve, init=init, throw=throw, method=method, model=model,
                           discretisation=discretisation, constraints=constraints, tol=tol, penalty=penalty,
                           ipopt_options=ipopt_options, stationary=stationary, model_tol=model_tol,
                           accuracy=accuracy)
    if init is not None and not isinstance(init, Solution):
        raise TypeError(f"init must be a jaxstrip Solution, got {type(init).__name__}")
    options = dict(method=method, model=model, discretisation=discretisation, constraints=constraints,
                   stationary=stationary, penalty=penalty, ipopt_options=ipopt_options)
    if model_tol is not None:
        check_method(method, constraints, stationary, penalty, ipopt_options)  # (the options' errors first)
        if init is not None or stationary or is_traced(scene, tol, model_tol):
            raise InvalidSceneError("model_tol= selects a model from several solves of a concrete scene: it does not "
                                    "combine with init=, stationary=True or jax transformations; solve once with "
                                    "model_tol and pass the chosen Solution as init (it keeps its model)")
        return solve_adaptive(solve, scene, model_tol, model=model, discretisation=discretisation, throw=throw,
                              method=method, constraints=constraints, tol=tol, penalty=penalty,
                              ipopt_options=ipopt_options)
    estimate = accuracy is not None
    accuracy = np.inf if accuracy is None else accuracy
    run_kw = dict(accuracy=accuracy, penalty=penalty, ipopt_options=ipopt_options)

    def attempt(p):
        """Run the plan; an unresolved default answer is refined (``_plan.refinement``), and once
        more where the first refinement showed the B-spline rate (``_plan.further_refinement``)."""
        sol = run(p, scene, init, tol, throw=False, **run_kw)
        sol = dataclasses.replace(sol, meta=sol.meta.with_reason(p.model_reason))

        def refine(step, coarse):
            fine, warm = step
            start = coarse if warm else None
            q = plan(scene, init=start, tol=tol, estimate=estimate, **dict(options, model=p.problem.model,
                                                                            discretisation=fine))
            alt = run(q, scene, start, tol, throw=False, **run_kw)
            return q, dataclasses.replace(alt, meta=alt.meta.with_reason(
                f"{p.model_reason}; refined from n_control={p.problem.disc.n_control} (not resolved there) "
                f"to {fine.n_control}"))

        step = refinement(p, discretisation, init, sol)
        if step is None:
            return sol
        q, alt = refine(step, sol)
        if not alt.converged and not step[1]:
            return sol
        again = further_refinement(q, sol, alt)
        if again is None:
            return alt
        _, finer = refine(again, alt)
        return finer if finer.converged else alt  # (a second refinement that fails: the first one's answer)

    p = plan(scene, init=init, tol=tol, estimate=estimate, **options)
    sol = attempt(p)
    ribbon = fallback_model(p, model, init, discretisation, sol)
    if ribbon is not None:
        # The developable model's answer is refused: the regularised ribbon model, which a real
        # strip follows where the developable one is singular (or unresolved).
        q = plan(scene, init=None, tol=tol, estimate=estimate, **dict(options, model=ribbon))
        alt = attempt(q)
        refused = f"the developable strip's answer was refused ({sol.reason.split(';')[0].split(':')[0]})"
        if alt.converged:
            refined_note = "".join("; " + x for x in alt.meta.model_reason.split("; ")[1:])
            sol = dataclasses.replace(alt, meta=alt.meta.with_reason(
                f"{refused}: the regularised ribbon model (Audoly & Neukirch 2021) resolves the scene{refined_note}"))
        else:
            sol = dataclasses.replace(sol, meta=sol.meta.with_reason(
                f"{sol.meta.model_reason}; the regularised ribbon model was tried as well and failed: {alt.reason}"))
    if throw and not p.traced and not bool(np.all(np.asarray(sol.result) == 0)):
        raise SolveError(_failure(sol))
    return sol
