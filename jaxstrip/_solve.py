"""``solve``: the public entry point."""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import make_basis
from ._energy import local_values, point_quantities_batched
from ._geometry import rotation_matrix
from ._darboux import DarbouxProblem, make_darboux_problem
from ._problem import Problem, SceneData, make_problem
from ._scene import Discretisation, InvalidSceneError, Model, Scene
from ._solution import Reaction, Reactions, Solution, SolveError, _Meta, scene_data
from ._implicit import constrained_spectrum, equilibrium, is_singular
from ._solver import RESULTS, SolverOptions, default_tolerances

__all__ = ["solve"]

METHODS = ("newton", "lbfgs")
CONSTRAINTS = ("augmented_lagrangian", "penalty")


def _is_traced(*trees):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def _rotate_frame(data: SceneData, which: str, w):
    R = rotation_matrix(w)
    if which == "start":
        return SceneData(data.wbar, data.kg0, data.p0, R @ data.t0, R @ data.e0, data.p1, data.t1, data.e1)
    return SceneData(data.wbar, data.kg0, data.p0, data.t0, data.e0, data.p1, R @ data.t1, R @ data.e1)


def _reactions(problem: Problem, z, data, lam, mu):
    """Reactions as derivatives of the augmented Lagrangian with respect to the clamp poses, at
    fixed free unknowns: by the envelope theorem this is the derivative of the equilibrium energy
    (the eliminated control values move with the clamps)."""
    def f(p0, p1, w0, w1):
        d = _rotate_frame(_rotate_frame(data, "start", w0), "end", w1)
        d = SceneData(d.wbar, d.kg0, d.p0 + p0, d.t0, d.e0, d.p1 + p1, d.t1, d.e1)
        return problem.objective(z, d, lam, mu)

    zero = jnp.zeros(3)
    f0, f1, m0, m1 = jax.grad(f, argnums=(0, 1, 2, 3))(zero, zero, zero, zero)
    return (f0, m0), (f1, m1)


def make_any_problem(disc: Discretisation, model: Model):
    """The discrete problem of a model's formulation (cached per settings)."""
    if model.formulation == "darboux":
        return make_darboux_problem(disc, model)
    return make_problem(disc, model)


def _hessian_diagnostics(H, C):
    # Condition number of the Jacobi-scaled Hessian, the matrix the Newton solver factorises.
    D = jnp.sqrt(jnp.maximum(jnp.abs(jnp.diag(H)), 1e-30))
    eig = jnp.linalg.eigvalsh(H / D[:, None] / D[None, :])
    absmax = jnp.max(jnp.abs(eig))
    absmin = jnp.min(jnp.abs(eig))
    # Second variation on the constraint manifold: stability, and whether the equilibrium is a
    # regular point of the scene -> equilibrium map (so that implicit derivatives exist).
    red, c_cond = constrained_spectrum(H, C)
    singular = is_singular(red, c_cond)  # then stability is not decided by the second variation
    return dict(hessian_condition=absmax / absmin, hessian_min_eigenvalue=eig[0],
                stability_eigenvalue=red[0], reduced_condition=jnp.max(jnp.abs(red)) / jnp.min(jnp.abs(red)),
                clamp_jacobian_condition=c_cond, stable=(red[0] > 0) & ~singular, singular=singular)


def _darboux_diagnostics(problem: DarbouxProblem, z, data, lam, mu, H, C):
    """Pointwise isometry residuals of the returned surface, measured on 16 points per span by
    differentiating the sampled pose in s (they vanish by construction up to the integration
    error), the second clamp's closure error, and the regularity margin."""
    control = problem.expand(z)
    s = jnp.linspace(0.0, 1.0, 16 * problem.basis.n_elem + 1)

    # Each pose depends only on its own s, so one forward-mode pass with unit tangents gives all
    # the s-derivatives (the integration nodes are computed once, not once per point).
    (F, x), (dF, dx) = jax.jvp(lambda ss: problem.poses_at(control, data, ss), (s,), (jnp.ones_like(s),))
    ev = problem.evaluate(control, data, s)
    d0, d0p = ev["d0"], ev["d0_prime"]
    t, e, dt, de = F[:, :, 0], F[:, :, 1], dF[:, :, 0], dF[:, :, 1]
    speed = jnp.linalg.norm(dx, axis=1)
    d = d0[:, None] * t + e
    dd = d0p[:, None] * t + d0[:, None] * dt + de
    dev = jnp.abs(jnp.einsum("mi,mi->m", t, jnp.cross(d, dd)))
    kg = jnp.einsum("mi,mi->m", dt, e) / speed
    c = problem.constraints(z, data)
    return dict(
        stretch=jnp.asarray(0.0),  # arc length is the integration variable: s(1) = 1 exactly
        speed_deviation=jnp.max(jnp.abs(speed - 1.0)),
        developability=jnp.max(dev),
        geodesic_curvature=jnp.max(jnp.abs(kg - data.kg0)),
        clamp_closure=jnp.max(jnp.abs(c)),
        regularity_margin=1.0 - jnp.max(jnp.abs(ev["regularity"])),
        **_hessian_diagnostics(H, C),
    )


def _diagnostics(problem, z, data, lam, mu, H, C):
    if isinstance(problem, DarbouxProblem):
        return _darboux_diagnostics(problem, z, data, lam, mu, H, C)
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
        **_hessian_diagnostics(H, C),
    )


@functools.lru_cache(maxsize=None)
def _compiled(problem: Problem, opts: SolverOptions):
    """The jitted solve for one discretisation, model and method (cached)."""

    def run(z0, lam0, data0, data, tols, first_step, bending_stiffness, length):
        # The equilibrium is differentiable in the scene (implicit function theorem, _implicit.py);
        # the diagnostics are not (they describe the solve, and eigenvalues have kinks).
        stage, steps, stages = equilibrium(problem, opts)(data, z0, lam0, data0, tols, first_step)
        z, lam, mu, result = stage.z, stage.lam, stage.mu, stage.result
        sg = jax.lax.stop_gradient
        diag = _diagnostics(problem, sg(z), sg(data), sg(lam), sg(mu), sg(stage.hessian), sg(stage.jacobian))
        energy = problem.energy(z, data)
        ok = (result == 0)
        result = jnp.where(ok & ~(diag["regularity_margin"] > 0), int(RESULTS.regularity_violated), result)
        result = jnp.where((result == 0) & ~jnp.isfinite(energy), int(RESULTS.nonfinite), result)
        (f0, m0), (f1, m1) = _reactions(problem, z, data, lam, mu)
        scale_e = bending_stiffness / length
        reactions = Reactions(Reaction(f0 * scale_e / length, m0 * scale_e),
                              Reaction(f1 * scale_e / length, m1 * scale_e))
        keys = ("developability", "geodesic_curvature", "stretch", "speed_deviation", "clamp_closure")
        worst = jnp.max(jnp.stack([diag[k] for k in keys if k in diag]))
        diag = dict(diag, iterations=steps, continuation_stages=stages, max_constraint_violation=worst)
        return (problem.expand(z, data), lam, mu, result, energy * scale_e, reactions, diag,
                sg(stage.hessian), sg(stage.jacobian))

    return jax.jit(run)


def solve(scene: Scene, method: str = "newton", init: Solution | None = None, *,
          model: Model | None = None, discretisation: Discretisation | None = None,
          constraints: str = "augmented_lagrangian", tol=1e-10, throw: bool = True) -> Solution:
    """Static equilibrium of a clamped developable strip.

    Args:
      scene: the strip and its two clamps.
      method: ``"newton"`` (exact Hessian, default) or ``"lbfgs"`` (optax L-BFGS on the same
        functional).
      init: a previous Solution with the same model and discretisation to start from (its clamp
        poses are continued to this scene's).  By default the solve starts from the unstressed
        flat strip at the start clamp and continues the end clamp to its pose, which selects the
        branch connected to the unstressed strip.
      model: width term (Wunderlich or Sadowsky) and the ruling condition at the clamps.
      discretisation: B-spline control values per field, degree, Gauss points per span.
      constraints: ``"augmented_lagrangian"`` (default; primal-dual Newton on the KKT system) or
        ``"penalty"`` (the paper's rising penalty weights).
      tol: tolerance on the gradient (relative to the energy scale B / L) and on the averaged
        constraint residuals (dimensionless); may be an array.
      throw: raise SolveError when the solve fails (only outside jit / vmap; under
        transformations check ``Solution.converged``).

    Returns a Solution.  A failed solve has ``converged == False`` and a ``reason``; its
    ``sample`` refuses to present the last iterate as an equilibrium.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    if method not in METHODS:
        raise InvalidSceneError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if constraints not in CONSTRAINTS:
        raise InvalidSceneError(f"unknown constraints {constraints!r}; choose one of {', '.join(CONSTRAINTS)}")
    model = model or Model()
    discretisation = discretisation or Discretisation()
    problem = make_any_problem(discretisation, model)
    opts = SolverOptions(method=method, constraints=constraints)
    data = scene_data(scene)
    L = jnp.asarray(scene.strip.length, float)
    if init is None:
        control, (p1, t1, e1) = problem.initial_state(data)
        data0 = SceneData(data.wbar, data.kg0, data.p0, data.t0, data.e0, p1, t1, e1)
        lam0 = jnp.zeros(problem.n_constraints)
        first_step = opts.first_step
    else:
        if not isinstance(init, Solution):
            raise TypeError(f"init must be a jaxstrip Solution, got {type(init).__name__}")
        if init.meta.problem is not problem:
            raise InvalidSceneError(
                "init was solved with another model or discretisation; pass the same model= and "
                "discretisation= as for init"
            )
        shift = (jnp.asarray(init.scene.start.position, float) - jnp.asarray(scene.start.position, float)) / L
        ratio = jnp.asarray(init.scene.strip.length, float) / L
        old = scene_data(init.scene)
        if isinstance(problem, DarbouxProblem):
            # Intrinsic unknowns: the old dimensionless shape, placed at the new start.
            control = init.control
            data0 = SceneData(data.wbar, data.kg0, shift, old.t0, old.e0, shift + old.p1, old.t1, old.e1)
        else:
            G0, E, d0 = init.control
            control = (shift[None] + ratio * G0, E, d0)
            data0 = SceneData(data.wbar, data.kg0, shift, old.t0, old.e0, shift + ratio * old.p1, old.t1, old.e1)
        lam0 = init.multipliers
        first_step = 1.0
    z0 = problem.compress(control, data0)
    tols = default_tolerances(tol)
    traced = _is_traced(scene, init, tol)
    t_start = time.perf_counter()
    control, lam, mu, result, energy, reactions, diag, H, C = _compiled(problem, opts)(
        z0, lam0, data0, data, tols, jnp.asarray(first_step, float),
        scene.strip.bending_stiffness, L)
    if not traced:
        jax.block_until_ready(energy)
        diag = dict(diag, solve_time_s=time.perf_counter() - t_start)
    sol = Solution(scene, control, lam, mu, result, energy, reactions, diag, _Meta(problem, method, constraints), H, C)
    if throw and not traced and not bool(np.all(np.asarray(result) == 0)):
        raise SolveError(f"solve failed: {sol.reason}")
    return sol
