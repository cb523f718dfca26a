"""``solve``: the public entry point."""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ._compile import jit as _jit, jit_chain as _jit_chain
from ._basis import make_basis
from ._energy import local_values, point_quantities_batched
from ._geometry import frame_matrix, rotation_log, safe_norm
from ._darboux import DarbouxProblem, _regularity_variable, make_darboux_problem
from ._planar import PlanarProblem, is_planar, make_planar_problem, planar_equilibrium
from ._problem import Problem, SceneData, make_problem
from ._scene import Discretisation, InvalidSceneError, Model, Scene
from ._solution import Reaction, Reactions, Solution, SolveError, _Meta, scene_data
from ._ipopt import IPOPT_CONSTRAINTS
from ._implicit import constrained_basis, equilibrium, is_singular
from ._solver import RESULTS, SolverOptions, as_dense, default_tolerances, second_order_zeros

__all__ = ["solve"]

METHODS = ("newton", "lbfgs", "ipopt")
CONSTRAINTS = {"newton": ("augmented_lagrangian", "penalty"), "lbfgs": ("augmented_lagrangian", "penalty"),
               "ipopt": IPOPT_CONSTRAINTS}


def _is_traced(*trees):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def _rotate_frame(data: SceneData, which: str, w):
    """A clamp's frame turned by the small rotation w, to first order: (I + [w]_x) t = t + w x t.
    Only its derivative at w = 0 is used (the reactions), where it equals exp([w]_x)'s."""
    turn = lambda v: v + jnp.cross(w, v)  # noqa: E731
    if which == "start":
        return dataclasses.replace(data, t0=turn(data.t0), e0=turn(data.e0))
    return dataclasses.replace(data, t1=turn(data.t1), e1=turn(data.e1))


def _reactions(problem: Problem, z, data, lam, mu):
    """Reactions as derivatives of the augmented Lagrangian with respect to the clamp poses, at
    fixed free unknowns: by the envelope theorem this is the derivative of the equilibrium energy
    (the eliminated control values move with the clamps).

    Under load control the objective is the total potential: its derivative in the end clamp's
    position is the clamp's reaction across the force (it slides freely along it), and the force on
    the strip at the end is that plus the applied force; the start clamp's force balances both."""
    # (The Darboux formulation: only the end conditions and the load see the poses, through the
    # end transform integrated once.)
    at = problem.pose_objective(z, data, lam, mu) if getattr(problem, "pose_objective", None) else \
        (lambda d: problem.objective(z, d, lam, mu))

    def f(p0, p1, w0, w1):
        d = _rotate_frame(_rotate_frame(data, "start", w0), "end", w1)
        d = dataclasses.replace(d, p0=d.p0 + p0, p1=d.p1 + p1)
        return at(d)

    zero = jnp.zeros(3)
    f0, f1, m0, m1 = jax.grad(f, argnums=(0, 1, 2, 3))(zero, zero, zero, zero)
    if getattr(problem, "loaded", False):
        f1 = f1 + data.f1
    return (f0, m0), (f1, m1)


def make_any_problem(disc: Discretisation, model: Model, loaded: bool = False):
    """The discrete problem of a model's formulation (cached per settings); ``loaded``: the end
    clamp under load control (``Scene(end_force=...)``), a static choice like the model."""
    if model.formulation == "darboux":
        return make_darboux_problem(disc, model, loaded=loaded)
    if model.formulation == "planar":
        return make_planar_problem(disc, model, loaded)
    if loaded:
        raise InvalidSceneError("end_force (load control) needs the Darboux formulation or the planar "
                                "reduction; the local formulation has no load control")
    return make_problem(disc, model)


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


def _darboux_diagnostics(problem: DarbouxProblem, z, data):
    """Pointwise isometry residuals of the returned surface, measured on 16 points per span by
    differentiating the sampled pose in s (they vanish by construction up to the integration
    error), the second clamp's closure error, and the regularity margin."""
    control = problem.expand(z)
    (F, x), (dF, dx), (Fn, xn) = problem.sampled_poses(control, data)
    d0, d0p = problem.check_fields(control[1])
    t, e, dt, de = F[:, :, 0], F[:, :, 1], dF[:, :, 0], dF[:, :, 1]
    speed = jnp.linalg.norm(dx, axis=1)
    d = d0[:, None] * t + e
    dd = d0p[:, None] * t + d0[:, None] * dt + de
    dev = jnp.abs(jnp.einsum("mi,mi->m", t, jnp.cross(d, dd)))
    kg = jnp.einsum("mi,mi->m", dt, e) / speed
    # (The end conditions at the last integration node: the solver's c, composed in another order.)
    c = problem._end_terms(Fn[-1], xn[-1], data)[0]
    regularity = _regularity_variable(data, d0, d0p)
    return dict(
        stretch=jnp.asarray(0.0),  # arc length is the integration variable: s(1) = 1 exactly
        speed_deviation=jnp.max(jnp.abs(speed - 1.0)),
        developability=jnp.max(dev),
        geodesic_curvature=jnp.max(jnp.abs(kg - data.kg0)),
        clamp_closure=jnp.max(jnp.abs(c)),
        end_pose_error=_end_pose_error(problem, F[-1], x[-1], data),
        regularity_margin=1.0 - jnp.max(jnp.abs(regularity)),
    )


def _end_pose_error(problem, F_end, x_end, data):
    """How far the sampled end is from the end clamp: position (units L; across the force line
    under load control) and the angle of the frame mismatch (rad).  Independent of the end
    conditions: it measures the sampled pose with its own integration (the planar reduction's
    sin(theta_1 - theta_end) = 0 also holds for an end tangent turned by pi; the full model's
    conditions, vee(skew(R)) = 0 before session 7, did so for any frame turned by pi)."""
    d = x_end - data.p1
    if getattr(problem, "loaded", False):
        d = d - jnp.dot(d, data.a1) * data.a1
    R = frame_matrix(data.t1, data.e1).T @ F_end
    # (From the quaternion: arccos of the trace resolves angles only down to 2e-8.)
    angle = safe_norm(rotation_log(R))
    return jnp.maximum(jnp.linalg.norm(d), angle)


def _planar_diagnostics(problem: PlanarProblem, z, data):
    """The planar reduction's state is isometric and developable by construction: d0 = 0 (a
    cylinder with rulings along the width direction), kappa_g = 0 and t = (cos theta, sin theta)
    of unit length, so the pointwise residuals vanish identically and only the end conditions and
    the second variation are left to report.  (``Solution.sample`` integrates the same theta with
    the Darboux formulation's Magnus method, to 1e-12.)"""
    zero = jnp.zeros((), z.dtype)
    return dict(stretch=zero, speed_deviation=zero, developability=zero, geodesic_curvature=zero,
                clamp_closure=jnp.max(jnp.abs(problem.constraints(z, data))),
                end_pose_error=problem.end_pose_error(z, data),
                regularity_margin=jnp.ones((), z.dtype))


def hessian_stats(problem, H, C):
    """``_hessian_diagnostics`` of a problem's Hessian and clamp Jacobian (with the metric of its
    unknown fields where it has one): the keys ``Solution.HESSIAN_STATS``."""
    sg = jax.lax.stop_gradient
    return _hessian_diagnostics(sg(H), sg(C), problem.metric() if isinstance(problem, DarbouxProblem) else None)


@functools.lru_cache(maxsize=None)
def _hessian_stats_compiled(problem, batched):
    f = functools.partial(hessian_stats, problem)
    return _jit(jax.vmap(f) if batched else f)


def solution_hessian_stats(sol: Solution) -> dict:
    """The Hessian diagnostics of a Solution whose solve left them out (``Solution.stats``
    evaluates them on first access): one compiled call on its stored Hessian and Jacobian, the
    same numbers the solve would have returned; vmapped for a batched Solution."""
    batched = jnp.ndim(sol.result) == 1
    return _hessian_stats_compiled(sol.meta.problem, batched)(sol.hessian, sol.constraint_jacobian)


def _diagnostics(problem, z, data):
    """Residuals, closure and regularity of an end point (the Hessian's: ``hessian_stats``)."""
    if isinstance(problem, PlanarProblem):
        return _planar_diagnostics(problem, z, data)
    if isinstance(problem, DarbouxProblem):
        return _darboux_diagnostics(problem, z, data)
    b = problem.basis
    fine = make_basis(b.n, b.degree, 16)
    G, E, d0 = problem.expand(z, data)
    v = local_values(fine.values, G, E, d0)
    pq = point_quantities_batched(v, data.wbar, data.kg0, problem.model.width_term)
    s = pq["speed"]
    return dict(
        stretch=jnp.abs(jnp.dot(jnp.asarray(fine.weight), s) - 1.0),
        speed_deviation=jnp.max(jnp.abs(s - 1.0)),
        developability=jnp.max(jnp.abs(pq["dev"] / s)),
        geodesic_curvature=jnp.max(jnp.abs(pq["geo"] / s)),
        regularity_margin=1.0 - jnp.max(jnp.abs(pq["x"])),
        width_gauge=jnp.max(pq["gauge"]),
    )


def closure_tolerance(ctol):
    """The largest end pose error of an equilibrium: 100 times the constraint tolerance, at least
    1e-6 (L or rad).  The end conditions themselves are met to ctol; the independent measure
    differs from them by integration error (up to 3e-8 in the full model, whose sampling
    integrates to arbitrary s with its own steps; 1e-15 in the planar reduction) unless the
    quadrature is too coarse for the curvature or (planar reduction) the end tangent is turned by
    pi."""
    return jnp.maximum(1e-6, 100.0 * jnp.asarray(ctol, float))


# The regularity margin (1 - max |w (d0' - kg (1 + d0^2))|) below which a failed continuation is
# reported as stopped at the edge of regression (RESULTS.edge_of_regression).
EDGE_MARGIN = 0.05


def _finish(problem, z, lam, mu, result, data, H, C, steps, stages, bending_stiffness, length, closure_tol,
            with_hessian=True):
    """Energy, reactions and diagnostics of a solver's end point (shared by every method).
    ``closure_tol``: the largest end pose error (``_end_pose_error``) of an equilibrium.
    ``with_hessian=False`` leaves out the Hessian diagnostics (``Solution.stats`` then
    evaluates them from the returned H and C when first asked: ``solution_hessian_stats``)."""
    sg = jax.lax.stop_gradient
    diag = _diagnostics(problem, sg(z), sg(data))
    if with_hessian:
        diag.update(hessian_stats(problem, H, C))
    energy = problem.energy(z, data)
    # Total potential (the minimised functional): the energy, less the end force's work under
    # load control, F . (gamma(L) - start.position).
    load = problem.load_potential(z, data) if hasattr(problem, "load_potential") else 0.0
    ok = (result == 0)
    result = jnp.where(ok & ~(diag["regularity_margin"] > 0), int(RESULTS.regularity_violated), result)
    result = jnp.where((result == 0) & ~jnp.isfinite(energy), int(RESULTS.nonfinite), result)
    if "end_pose_error" in diag:
        result = jnp.where((result == 0) & ~(diag["end_pose_error"] <= closure_tol), int(RESULTS.end_pose_missed), result)
    # A continuation that gave up next to the edge of regression (the last state it reached, which
    # the diagnostics describe): the reason says so instead of suggesting a fold.
    result = jnp.where((result == int(RESULTS.continuation_failed)) & (diag["regularity_margin"] < EDGE_MARGIN),
                       int(RESULTS.edge_of_regression), result)
    (f0, m0), (f1, m1) = _reactions(problem, z, data, lam, mu)
    scale_e = bending_stiffness / length
    reactions = Reactions(Reaction(f0 * scale_e / length, m0 * scale_e),
                          Reaction(f1 * scale_e / length, m1 * scale_e))
    keys = ("developability", "geodesic_curvature", "stretch", "speed_deviation", "clamp_closure")
    worst = jnp.max(jnp.stack([diag[k] for k in keys if k in diag]))
    diag = dict(diag, iterations=steps, continuation_stages=stages, max_constraint_violation=worst,
                potential=(energy + load) * scale_e)
    return (problem.expand(z, data), lam, mu, result, energy * scale_e, reactions, diag, sg(H), sg(C))


@functools.lru_cache(maxsize=None)
def _compiled(problem: Problem, opts: SolverOptions):
    """The jitted solve for one discretisation, model and method (cached): the continuation loop
    and the end of the solve as two programs compiled concurrently (``_compile.jit_chain``)."""

    def loop(z0, lam0, data0, data, tols, first_step, bending_stiffness, length, start=None):
        # The equilibrium is differentiable in the scene (implicit function theorem, _implicit.py);
        # the diagnostics are not (they describe the solve, and eigenvalues have kinks).
        stage, steps, stages = equilibrium(problem, opts)(data, z0, lam0, data0, tols, first_step, start)
        return stage.z, stage.lam, stage.mu, stage.result, stage.hessian, stage.jacobian, steps, stages

    def finish(found, z0, lam0, data0, data, tols, first_step, bending_stiffness, length, start=None):
        z, lam, mu, result, H, C, steps, stages = found
        # (Without the Hessian diagnostics: three dense eigenproblems and an SVD, about half of
        # this program's run time in an incremental solve, which Solution.stats evaluates from
        # the returned H and C only when they are asked for.  Nothing here depends on them.)
        out = _finish(problem, z, lam, mu, result, data, as_dense(H), C, steps, stages,
                      bending_stiffness, length, closure_tolerance(tols.constraint), with_hessian=False)
        # The structured Hessian too, for a later exact warm start (``_exact_start``).
        return (*out, jax.lax.stop_gradient(H) if opts.structured else None)

    def hessian_stats_program():
        # The program Solution.stats runs on the returned H and C, compiled while the loop still
        # compiles (on the worker thread), so that the first stats after a cold solve cost no
        # compile of their own.  (jax.jit's call finds the executable compiled here.)
        H = jax.ShapeDtypeStruct((problem.n_free, problem.n_free), jnp.float64)
        C = jax.ShapeDtypeStruct((problem.n_constraints, problem.n_free), jnp.float64)
        _hessian_stats_compiled(problem, False).lower(H, C).compile()

    return _jit_chain(loop, finish, hessian_stats_program)


@functools.lru_cache(maxsize=None)
def _compiled_planar(problem: PlanarProblem, opts: SolverOptions, cold: bool):
    """The planar reduction's jitted solve (``planar_equilibrium``), set-up included: from the
    start state (``cold``) or from a previous Solution's unknowns.  Concrete scenes only (no
    custom_jvp: traced scenes use the full model)."""

    def run(scene, tol, z0, lam0, data0, first_step):
        data = scene_data(scene)
        if cold:
            control, (p1, t1, e1) = problem.initial_state(data)
            data0 = dataclasses.replace(data, p1=p1, t1=t1, e1=e1)
            z0 = problem.compress(control, data0)
            lam0 = problem.start_multipliers(z0)  # an exact equilibrium: no re-solve at h = 0
        tols = default_tolerances(tol)
        z, lam, H, C, result, steps, stages = planar_equilibrium(problem, opts, z0, lam0, data0, data, tols, first_step,
                                                                 exact_start=cold)
        # The matrix the general driver factorises (and reports): H + mu0 C^T C.
        mu = tols.mu0
        out = _finish(problem, z, lam, mu, result, data, H + mu * (C.T @ C), C, steps, stages,
                      scene.strip.bending_stiffness, jnp.asarray(scene.strip.length, float),
                      closure_tolerance(tols.constraint))
        accept = (out[3] == 0) & out[6]["stable"]
        return (*out, accept)

    return _jit(run)


@functools.lru_cache(maxsize=None)
def _compiled_ipopt_finish(problem: Problem):
    """Jitted post-processing of an IPOPT end point: the Hessian of the Lagrangian (of the
    penalised objective for the penalty variant) and the constraint Jacobian, then ``_finish``."""

    def run(z, lam, mu, result, data, steps, bending_stiffness, length, tol):
        H, C = problem.hessian_and_jacobian(z, data, lam, mu)
        return _finish(problem, z, lam, mu, result, data, H, C, steps, jnp.asarray(0),
                       bending_stiffness, length, closure_tolerance(tol))

    return _jit(run)


def _solve_ipopt(scene, problem, data, init, constraints, tol, penalty, L, options):
    from ._ipopt import solve_ipopt, start_vector

    if isinstance(problem, DarbouxProblem):
        # The Newton solver's compiled start state, or the warm start's own unknowns.
        x0 = _default_start(problem)(data)[0] if init is None else problem.compress(init.control, data)
    else:
        x0 = start_vector(problem, data, None if init is None else init.control)
    mu = (1.0 / float(tol)) if penalty is None else float(penalty)
    z, lam, mu, result, info = solve_ipopt(problem, data, x0, constraints, float(tol), mu, options=options)
    out = _compiled_ipopt_finish(problem)(z, lam, mu, jnp.asarray(result), data, jnp.asarray(info["iterations"]),
                                          scene.strip.bending_stiffness, L, jnp.asarray(tol, float))
    control, lam, mu, result, energy, reactions, diag, H, C = out
    diag = dict(diag, solve_time_s=info["solve_time_s"], ipopt_status=jnp.asarray(info["ipopt_status"]),
                function_evaluations=jnp.asarray(info["evaluations"]), penalty_weight=mu)
    if constraints == "penalty":
        # The penalised conditions themselves (the weak isometry averages c_i, dimensionless),
        # which the penalty leaves at O(1 / weight).  Not the fine-grid violation above: that
        # one also measures the local discretisation's error between the quadrature points
        # (0.14 on the spatial example at n = 20 with the constraints exact, at every weight).
        penalised = float(jnp.max(jnp.abs(problem.constraints(z, data))))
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


@functools.lru_cache(maxsize=None)
def _default_start(problem):
    """Jitted: the start state of the continuation (unknowns, and the clamp poses it has)."""

    def start(data):
        control, (p1, t1, e1) = problem.initial_state(data)
        # The unstressed start carries no end force: the continuation ramps it from zero.
        data0 = dataclasses.replace(data, p1=p1, t1=t1, e1=e1, f1=jnp.zeros_like(data.f1))
        return problem.compress(control, data0), data0

    return _jit(start)


# The planar solver's first continuation step from the start arc (the general driver's is 0.25): a
# rejected stage costs a whole corrector, and from the best-fitting arc the first quarter of the
# homotopy often moves the shape by more than the branch check allows (0.128 L on the planar
# example).  Measured on six planar scenes (the example, pure shortenings to 0.7 and 0.3, three
# tilted ends): 82 Newton iterations in 30 stages in all, against 107 in 35 with 0.25; same
# equilibria (tests/test_planar_reduction.py checks them against the general driver).
PLANAR_FIRST_STEP = 0.125


def _solve_planar(scene, problem, init, tol, L=None):
    """The planar reduction's own small solver (``_planar.planar_equilibrium``, one compiled call
    with its set-up).  It returns only what it finds converged and stable, and None otherwise:
    the caller then runs the general driver, so the hard cases (folds, saddles, failures) behave
    exactly as with the general driver."""
    opts = SolverOptions()
    t_start = time.perf_counter()
    if init is None:
        out = _compiled_planar(problem, opts, True)(scene, tol, None, None, None, PLANAR_FIRST_STEP)
    else:
        _, z0, lam0, data0, _ = _warm_start_compiled(problem)(scene, _start_part(init), L, tol)  # (concrete only)
        out = _compiled_planar(problem, opts, False)(scene, tol, z0, lam0, data0, 1.0)
    control, lam, mu, result, energy, reactions, diag, H, C, accept = out
    if not bool(accept):
        return None
    diag = dict(diag, solve_time_s=time.perf_counter() - t_start)
    return Solution(scene, control, lam, mu, result, energy, reactions, diag,
                    _Meta(problem, "newton", "augmented_lagrangian", driver="planar"), H, C)


def _warm_start_setup(problem, scene, init, L, tol):
    """A warm start's set-up: the scene data, the start values from init (``_warm_start_values``)
    and the tolerances."""
    data = scene_data(scene)
    return (data, *_warm_start_values(problem, scene, init, data, L), default_tolerances(tol))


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
    if isinstance(problem, DarbouxProblem):
        # Intrinsic unknowns: the old dimensionless shape, placed at the new start.  Under load
        # control the end force starts at init's end reaction (init is an equilibrium under
        # it, on the line along the new force; dimensionless with init's own length and
        # stiffness) and is ramped to the new one.  The width and reference curvature start at
        # init's as well (the continuation ramps them with the poses), so that init's shape is
        # an equilibrium of data0.
        control = init.control
        f_start = init.reactions.end.force * init.scene.strip.length**2 / init.scene.strip.bending_stiffness
        data0 = dataclasses.replace(data, wbar=old.wbar, kg0=old.kg0, p0=shift, t0=old.t0, e0=old.e0,
                                    p1=shift + old.p1, t1=old.t1, e1=old.e1, f1=f_start)
    else:
        G0, E, d0 = init.control
        control = (shift[None] + ratio * G0, E, d0)
        data0 = dataclasses.replace(data, p0=shift, t0=old.t0, e0=old.e0, p1=shift + ratio * old.p1,
                                    t1=old.t1, e1=old.e1)
    # The planar reduction's three multipliers do not carry over to the six end conditions,
    # nor a clamped end's to a load-controlled one's.
    from_planar = init.meta.problem.formulation == "planar" and problem.formulation != "planar"
    carry = not from_planar and init.meta.problem.n_constraints == problem.n_constraints
    lam0 = init.multipliers if carry else jnp.zeros(problem.n_constraints)
    return problem.compress(control, data0), lam0, data0


# From this many control values per field on, the Newton iteration of the Darboux formulation
# keeps its Hessian in structure and factorises it in O(n) (``_structured.py``); below, the dense
# Cholesky factorisation is faster (experiments/cost_growth.py measures both).
STRUCTURED_MIN_CONTROL = 48


def _curvature_changes(scene, init):
    """Whether the continuation from ``init`` changes the dimensionless reference curvature
    kappa_g0 L (``SolverOptions.curvature_path``), or may (traced).  The default start keeps the
    scene's."""
    if init is None:
        return False
    a, b = init.scene.strip, scene.strip
    if _is_traced(a.reference_curvature, a.length, b.reference_curvature, b.length):
        return True
    # (As ``scene_data`` computes it: the same float64 product.)
    kg = lambda st: np.float64(st.reference_curvature) * np.float64(st.length)  # noqa: E731
    return bool(kg(a) != kg(b))


def _structured(problem, method, constraints, stationary):
    return (isinstance(problem, DarbouxProblem) and problem.formulation == "darboux" and method == "newton"
            and constraints == "augmented_lagrangian" and not stationary
            and problem.disc.n_control >= STRUCTURED_MIN_CONTROL)


def _may_start_exactly(problem, opts: SolverOptions):
    """Whether a Solution of this problem and solver can start it exactly (``_exact_start``)."""
    return (isinstance(problem, DarbouxProblem) and problem.formulation == "darboux"
            and not getattr(problem, "loaded", False) and opts.method == "newton"
            and opts.constraints == "augmented_lagrangian" and not opts.stationary)


def _inexact_start(problem, opts: SolverOptions):
    """``run_solver``'s ``start`` that says "not exact" (placeholders for the Hessian and the
    Jacobian) where a warm start could be exact, so that the default start and the warm starts
    run one compiled program (the first incremental solve does not compile again); else None."""
    if not _may_start_exactly(problem, opts):
        return None
    N = problem.n_free
    H0, _ = second_order_zeros(problem, opts.structured, N, jnp.float64)
    # (A numpy boolean, like _exact_start's for a concrete init: the same call signature.)
    return np.bool_(False), H0, jnp.zeros((problem.n_constraints, N))


def _exact_start(problem, opts: SolverOptions, init: Solution):
    """``run_solver``'s ``start`` for a warm start from ``init``: (converged, Hessian, Jacobian)
    when init's end point is an equilibrium of the start poses of this very problem with the
    same solver (so its Hessian is the one the first stage would evaluate again), else None.
    The Darboux formulation only: its unknowns are intrinsic, so init's Hessian and Jacobian do
    not change when the warm start places the old shape at the new start position.  Not under
    load control: there the start data carry init's end reaction on the new force's line, whose
    end conditions and load term differ from the ones init's Hessian and Jacobian belong to."""
    same = (_may_start_exactly(problem, opts) and init.meta.problem is problem
            and init.meta.method == opts.method and init.meta.constraints == opts.constraints
            and init.hessian is not None and init.constraint_jacobian is not None)
    # (The structured iteration starts from init's structured Hessian, a dense one from the dense.)
    H0 = init.span_hessian if opts.structured else init.hessian
    if not same or H0 is None:
        return None
    # (On the host where init is concrete: a device computation would cost a dispatch.)
    exact = (jnp.all(jnp.asarray(init.result) == 0) if _is_traced(init.result)
             else np.all(np.asarray(init.result) == 0))
    return exact, H0, init.constraint_jacobian


def solve(scene: Scene, method: str = "newton", init: Solution | None = None, *,
          model: Model | None = None, discretisation: Discretisation | None = None,
          constraints: str | None = None, tol=1e-10, penalty=None, ipopt_options: dict | None = None,
          stationary: bool = False, model_tol=None, throw: bool = True) -> Solution:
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
      throw: raise SolveError when the solve fails (only outside jit / vmap; under
        transformations check ``Solution.converged``).

    Returns a Solution.  A failed solve has ``converged == False`` and a ``reason``; its
    ``sample`` refuses to present the last iterate as an equilibrium.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    if method not in METHODS:
        raise InvalidSceneError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if constraints is None:
        constraints = CONSTRAINTS[method][0]
    if constraints not in CONSTRAINTS[method]:
        raise InvalidSceneError(f"unknown constraints {constraints!r} for method={method!r}; "
                                f"choose one of {', '.join(CONSTRAINTS[method])}")
    if stationary and (method != "newton" or constraints != "augmented_lagrangian"):
        raise InvalidSceneError("stationary=True needs method='newton' with the default constraints")
    if init is not None and not isinstance(init, Solution):
        raise TypeError(f"init must be a jaxstrip Solution, got {type(init).__name__}")
    if model_tol is not None:
        from ._adaptive import solve_adaptive

        if init is not None or stationary or _is_traced(scene, tol, model_tol):
            raise InvalidSceneError("model_tol= selects a model from several solves of a concrete scene: it does not "
                                    "combine with init=, stationary=True or jax transformations; solve once with "
                                    "model_tol and pass the chosen Solution as init (it keeps its model)")
        return solve_adaptive(solve, scene, model_tol, model=model, discretisation=discretisation, throw=throw,
                              method=method, constraints=constraints, tol=tol, penalty=penalty,
                              ipopt_options=ipopt_options)
    concrete = not _is_traced(scene, init, tol)
    planar = concrete and is_planar(scene)  # host-side: decides the model before any dispatch
    discretisation = discretisation or Discretisation()
    if (model is None and init is None and planar and method == "newton" and constraints == "augmented_lagrangian"
            and not stationary and ipopt_options is None and penalty is None and scene.end_force is None):
        # The common case, without the general set-up: the planar reduction's own solver.
        problem = make_any_problem(discretisation, Model(formulation="planar"))
        sol = _solve_planar(scene, problem, None, tol)
        if sol is not None:
            return sol
    loaded = scene.end_force is not None  # load control: static, like the model
    if loaded and method == "ipopt":
        raise InvalidSceneError("end_force (load control) is solved with method='newton' or 'lbfgs'; "
                                "method='ipopt' supports clamped ends only")
    if model is None:
        # No more model than the scene needs: a concrete planar scene solved with the default
        # method is exactly the elastica (_planar.py).  Traced scenes keep the full model, so that
        # derivatives in out-of-plane directions are those of the full model.
        if init is not None:
            model = init.meta.problem.model
            if model.formulation == "planar" and not planar:
                # A planar equilibrium is a state of the full model too (d0 = 0): warm-start the
                # full model from it when the scene leaves the plane or is traced.
                model = Model(width_term=model.width_term)
        elif method == "newton" and constraints == "augmented_lagrangian" and planar:
            model = Model(formulation="planar")
        else:
            model = Model()
    if model.formulation == "planar" and concrete and not planar:
        raise InvalidSceneError(
            "the planar reduction needs a planar scene (both clamps in the start clamp's bending plane, "
            "equal width directions, reference_curvature 0); use model=jaxstrip.Model() for this scene"
            + (" and a Solution of the full model as init" if init is not None else ""))
    problem = make_any_problem(discretisation, model, loaded)
    traced = not concrete
    # (Concrete scalars as NumPy values: the compiled call transfers them with its other inputs,
    # where a jnp.asarray would be a dispatch of its own.)
    L = jnp.asarray(scene.strip.length, float) if traced else np.asarray(scene.strip.length, float)
    if init is not None:
        from_planar = (init.meta.problem.formulation == "planar" and isinstance(problem, DarbouxProblem)
                       and problem.formulation == "darboux" and model.clamp_ruling == "free"
                       and init.meta.problem.disc == problem.disc)
        # A clamped-end Solution starts a load-controlled solve and vice versa (same unknowns).
        other_end = (isinstance(problem, DarbouxProblem)
                     and init.meta.problem is make_any_problem(discretisation, model, not loaded))
        if init.meta.problem is not problem and not from_planar and not other_end:
            raise InvalidSceneError(
                "init was solved with another model or discretisation; pass the same model= and "
                "discretisation= as for init"
            )
    if method == "ipopt":
        if _is_traced(scene, init, tol, penalty):
            raise InvalidSceneError(
                "method='ipopt' runs on the host through cyipopt and cannot be jit-compiled, vmapped "
                "or differentiated; use method='newton' inside jax transformations")
        if penalty is not None and constraints != "penalty":
            raise InvalidSceneError("penalty= is the weight of constraints='penalty'; drop it or set constraints='penalty'")
        out = _solve_ipopt(scene, problem, _scene_data(scene), init, constraints, tol, penalty, L, ipopt_options)
        sol = Solution(scene, *out[:7], _Meta(problem, method, constraints), *out[7:])
        if throw and not sol.converged:
            raise SolveError(f"solve failed: {sol.reason} (IPOPT: {sol.stats['ipopt_message']})")
        return sol
    if ipopt_options is not None:
        raise InvalidSceneError("ipopt_options= applies to method='ipopt' only")
    if penalty is not None:
        raise InvalidSceneError("penalty= applies to method='ipopt' only (newton and lbfgs raise their weights on a schedule)")
    opts = SolverOptions(method=method, constraints=constraints, stationary=bool(stationary),
                         structured=_structured(problem, method, constraints, stationary),
                         curvature_path=_curvature_changes(scene, init))
    if (isinstance(problem, PlanarProblem) and not problem.loaded and method == "newton"
            and constraints == "augmented_lagrangian" and not stationary and concrete):
        sol = _solve_planar(scene, problem, init, tol, L)
        if sol is not None:
            return sol
    start = None
    if init is None:
        data = _scene_data(scene)
        z0, data0 = _default_start(problem)(data)
        lam0 = jnp.zeros(problem.n_constraints)
        first_step = opts.first_step
        tols = _tolerances(tol)
    else:
        setup = functools.partial(_warm_start_setup, problem) if traced else _warm_start_compiled(problem)
        data, z0, lam0, data0, tols = setup(scene, init if traced else _start_part(init), L, tol)
        first_step = 1.0
        start = _exact_start(problem, opts, init)
    if start is None:
        start = _inexact_start(problem, opts)
    t_start = time.perf_counter()
    control, lam, mu, result, energy, reactions, diag, H, C, HS = _compiled(problem, opts)(
        z0, lam0, data0, data, tols, np.asarray(first_step, float),
        scene.strip.bending_stiffness, L, start)
    if not traced:
        jax.block_until_ready(energy)
        diag = dict(diag, solve_time_s=time.perf_counter() - t_start)
    sol = Solution(scene, control, lam, mu, result, energy, reactions, diag, _Meta(problem, method, constraints), H, C, HS)
    if throw and not traced and not bool(np.all(np.asarray(result) == 0)):
        raise SolveError(f"solve failed: {sol.reason}")
    return sol
