"""Planning a solve: the formulation, driver and start that a scene and its options get.

Every entry point (``solve``, ``sweep``, ``path``, ``solve(..., model_tol=)``) asks ``plan`` and
runs what it returns; nothing else chooses between the numerics.  The rules:

* **Formulation.**  The simplest model that is valid for the scene: ``model=`` if given; else
  the model of ``init``; else, for a concrete planar scene solved with the default method
  (Newton, augmented Lagrangian), the planar reduction (``Model(formulation="planar")``: exactly
  the elastica); else the developable model ``Model()``, and where a concrete 3D scene's
  developable answer is refused (unresolved, at the edge of regression, or not found: the
  rulings of a twisted inflection point), the regularised ribbon model
  (``Model(formulation="ribbon")``, ``fallback_model``).  ``stats["model_reason"]`` says which
  and why.  A planar Solution warm-starts the full model when the scene leaves the plane or is
  traced (a planar equilibrium is a state of the full model with d0 = 0).
* **Driver.**  ``"ipopt"`` for ``method="ipopt"``; ``"planar"`` (the planar reduction's own
  small solver, which hands what it does not accept to the general driver) for a concrete scene
  on the planar reduction with clamped ends and the default method; ``"general"`` (the
  continuation driver, ``_solver.run_solver``) otherwise.
* **Start.**  ``"default"`` (the unstressed strip at the start clamp, continued to the scene) or
  ``"warm"`` (init's shape, continued from init's clamps).  A warm start is accepted when init
  was solved with a problem of equal settings (``settings``), a planar Solution for the full
  model, or a clamped-end Solution for a load-controlled scene and vice versa.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from ._darboux import make_darboux_problem
from ._loads import NO_LOADS, Loads, loads_of
from ._planar import is_planar, make_planar_problem
from ._problem import make_problem
from ._scene import CONSTRAINTS, METHODS, Discretisation, InvalidSceneError, Model, Scene
from ._resolution import refined
from ._solver import RESULTS, SolverOptions

__all__ = ["METHODS", "CONSTRAINTS", "Plan", "plan", "make_formulation", "is_traced", "is_planar", "reduction"]

# From this many control values per field on, the Newton iteration of the Darboux formulation
# keeps its Hessian in structure and factorises it in O(n) (``_structured.py``); below, the dense
# Cholesky factorisation is faster (experiments/cost_growth.py measures both).
STRUCTURED_MIN_CONTROL = 48


def is_traced(*trees) -> bool:
    """Whether any leaf is a JAX tracer (the call runs inside jit, vmap or grad)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


try:  # (jax's own reading of a tracer's value; private, so guarded: without it, every tracer is abstract)
    from jax._src.core import to_concrete_value as _to_concrete_value
except ImportError:  # pragma: no cover
    def _to_concrete_value(x):
        return None


def concrete_values(tree):
    """``tree`` with every tracer replaced by the value it carries, or None where a leaf has no
    value (inside ``jax.jit`` or ``jax.vmap``).  Under an eager ``jax.grad``, ``jax.jvp`` or
    ``jax.jacfwd`` the tracers carry their primal values: a solve there is planned and run on
    the values like a concrete one, and its derivatives are attached afterwards
    (``_solve.attach_derivatives``)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    out = []
    for x in leaves:
        if isinstance(x, jax.core.Tracer):
            x = _to_concrete_value(x)
            if x is None:
                return None
        out.append(x)
    return jax.tree_util.tree_unflatten(treedef, out)


def make_formulation(disc: Discretisation, model: Model, loaded: bool = False, loads: Loads = NO_LOADS):
    """The discrete problem of a model's formulation (cached per settings); ``loaded``: the end
    clamp under load control (``Scene(end_force=...)``), ``loads``: the loads along the strip and
    a free end (``_loads.Loads``), static choices like the model."""
    if model.formulation in ("darboux", "ribbon"):
        return make_darboux_problem(disc, model, loaded=loaded, loads=loads)
    if model.formulation == "planar":
        return make_planar_problem(disc, model, loaded, loads)
    if loaded:
        raise InvalidSceneError("end_force (load control) needs the Darboux formulation or the planar "
                                "reduction; the local formulation has no load control")
    if loads.any:
        raise InvalidSceneError("distributed loads and free ends need the Darboux formulation or the planar reduction; "
                                "the local formulation has clamped ends only")
    return make_problem(disc, model)


@dataclasses.dataclass(frozen=True)
class Plan:
    """What ``run`` executes for one solve (hashable, static).

    Attributes:
      problem: the discrete problem of the chosen formulation.
      method, constraints: the solver and its treatment of the clamp constraints.
      driver: ``"planar"`` (then ``"general"`` for what it does not accept), ``"general"`` or
        ``"ipopt"``.
      opts: the general driver's options (None for IPOPT).
      start: ``"default"`` or ``"warm"``.
      exact_start: a warm start whose init holds the Hessian and Jacobian of this very problem
        and solver (``problem.supports_exact_start``), so that the first stage need not
        evaluate them again.
      may_start_exactly: the problem and solver admit exact warm starts (then the default start
        passes placeholders of the same shapes, so that both run one compiled program).
      traced: the scene, init or tolerance are traced (inside a user's jit or vmap, or under a
        grad whose values are not known).
      model_reason: why the model was chosen (``choose_model``).
      attach: the scene, init or tolerance are tracers whose values are known (an eager
        ``jax.grad``, ``jax.jvp`` or ``jax.jacfwd``): the plan is that of the values, ``run``
        solves the values with the programs of a concrete solve and attaches the implicit
        derivatives to the answer (``_solve.attach_derivatives``).
      attach_full: with ``attach``, for the planar reduction chosen by default, the full model
        whose KKT system gives the derivatives (a derivative in a traced clamp pose or load may
        leave the plane); None where the solve's own problem gives them (a model given, point
        moments, which only the reduction has, or only strip parameters traced).
    """

    problem: object
    method: str
    constraints: str
    driver: str
    opts: SolverOptions | None
    start: str
    exact_start: bool
    traced: bool
    may_start_exactly: bool = False
    model_reason: str | None = None
    attach: bool = False
    attach_full: object = None


def check_method(method, constraints, stationary, penalty=None, ipopt_options=None) -> str:
    """The constraints' treatment for ``method`` (its default where None); one-line errors for
    combinations that do not exist."""
    if method not in METHODS:
        raise InvalidSceneError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if constraints is None:
        constraints = CONSTRAINTS[method][0]
    if constraints not in CONSTRAINTS[method]:
        raise InvalidSceneError(f"unknown constraints {constraints!r} for method={method!r}; "
                                f"choose one of {', '.join(CONSTRAINTS[method])}")
    if stationary and (method != "newton" or constraints != "augmented_lagrangian"):
        raise InvalidSceneError("stationary=True needs method='newton' with the default constraints")
    if method == "ipopt":
        if penalty is not None and constraints != "penalty":
            raise InvalidSceneError("penalty= is the weight of constraints='penalty'; drop it or set constraints='penalty'")
    else:
        if ipopt_options is not None:
            raise InvalidSceneError("ipopt_options= applies to method='ipopt' only")
        if penalty is not None:
            raise InvalidSceneError("penalty= applies to method='ipopt' only (newton and lbfgs raise their weights on "
                                    "a schedule)")
    return constraints


def _default_method(method, constraints, stationary) -> bool:
    return method == "newton" and constraints == "augmented_lagrangian" and not stationary


def reduction(planar: bool) -> Model | None:
    """The model that is no more than a planar scene needs: the planar reduction (exactly the
    elastica), or None for a scene that is not planar."""
    return Model(formulation="planar") if planar else None


def choose_model(scene: Scene, method: str, constraints: str, stationary: bool, init, model: Model | None,
                 planar: bool) -> tuple[Model, str]:
    """The model of a solve (the module docstring's rule) and why; ``planar``: the scene is
    concrete and planar (``is_planar``)."""
    if model is not None:
        return model, "given (model=)"
    if init is not None:
        model = init.meta.problem.model
        if model.formulation == "planar" and not planar:
            return Model(width_term=model.width_term), "init's planar model, extended to the full model off the plane"
        return model, "the model of init"
    if _default_method(method, constraints, stationary) and planar:
        return reduction(planar), "a planar scene: the planar reduction (exactly the elastica)"
    return Model(), "a 3D scene: the developable strip (Wunderlich energy)"


# A refused default answer is refined (``refinement``) when its estimated error is below this:
# the discretisation then converges and one halving of the spans gains a factor 2^-r (r ~ 13).
REFINE_BELOW = 1e-2


def refinement(p: Plan, discretisation, init, sol) -> tuple[Discretisation, bool] | None:
    """The discretisation that a refused default answer ``sol`` is refined to, once: every knot
    span halved (``_resolution.refined``), and whether to warm-start from ``sol`` (its fields
    interpolated exactly).  Only where the discretisation was not chosen (neither
    ``discretisation=`` nor ``init=``), for concrete scenes: an unresolved answer whose estimate
    says the discretisation converges (below REFINE_BELOW), warm; a continuation that gave up on
    the coarse discretisation (a boundary layer it cannot follow), cold.  Not where the ribbon
    model's answer crosses its density's non-convex ridge (``ribbon_convexity`` < 0)."""
    if discretisation is not None or init is not None or p.traced or p.driver == "ipopt":
        return None
    if float(sol.stats["ribbon_convexity"]) < 0:  # (no mesh-independent answer to refine towards: Solution.reason)
        return None
    result = int(sol.result)
    if result == int(RESULTS.unresolved) and _worst_estimate(sol) < REFINE_BELOW:
        return refined(p.problem.disc), True
    if result == int(RESULTS.continuation_failed):
        return refined(p.problem.disc), False
    return None


# A second refinement only where the first cut the worst estimate by at least this factor (the
# answer converges at the B-spline rate: each halving of the spans cuts a smooth answer's error
# by 2^(p+1) = 64 at degree 5, 8 is well inside the asymptotic range).
REFINE_RATE = 8.0


def further_refinement(p: Plan, coarse, fine) -> tuple[Discretisation, bool] | None:
    """After one refinement (``refinement``) whose answer ``fine`` (solved with plan ``p``) is still
    unresolved: every span halved once more, warm from ``fine``, where the estimate fell by at
    least REFINE_RATE from ``coarse``'s and the answer is not across the ribbon density's
    non-convex ridge; else None."""
    if int(fine.result) != int(RESULTS.unresolved) or float(fine.stats["ribbon_convexity"]) < 0:
        return None
    if not _worst_estimate(fine) * REFINE_RATE <= _worst_estimate(coarse):  # (also False where one is NaN)
        return None
    return refined(p.problem.disc), True


def _worst_estimate(sol) -> float:
    """The larger of an answer's estimated relative errors of the energy and the reactions."""
    st = sol.stats
    return max(float(st["energy_error_estimate"]), float(st["reaction_error_estimate"]))


def fallback_model(p: Plan, model: Model | None, init, discretisation, sol) -> Model | None:
    """The regularised ribbon model, where a refused answer ``sol`` of the developable model falls
    back to it: concrete scenes, the model not given (nor init's), the default method.  Its
    energy depends on the thickness and has neither an edge of regression nor the rulings'
    singularity at a twisted inflection point (``_ribbon_energy.py``).  With a discretisation the
    user chose, an answer that is only unresolved there is refused as such (the remedy is more
    control values, not another model)."""
    if not (model is None and init is None and not p.traced and p.problem.formulation == "darboux"
            and _default_method(p.method, p.constraints, p.opts is not None and p.opts.stationary)
            and p.driver == "general"):
        return None  # (a traced solve has no values to decide on)
    if sol.converged or (discretisation is not None and int(sol.result) == int(RESULTS.unresolved)):
        return None
    return Model(formulation="ribbon")


def _compatible(init_problem, problem) -> bool:
    """Whether a Solution of ``init_problem`` can start a solve of ``problem``."""
    if init_problem.settings == problem.settings:
        return True
    same_disc = init_problem.disc == problem.disc
    # A planar equilibrium is a state of the full model (d0 = 0).
    from_planar = (init_problem.formulation == "planar" and problem.formulation == "darboux"
                   and problem.model.clamp_ruling == "free" and same_disc)
    # A Solution of another discretisation (same degree) of the same model: its fields are
    # interpolated onto this one (``_resolution.transfer``).
    other_disc = (init_problem.formulation == problem.formulation and init_problem.model == problem.model
                  and init_problem.loaded == problem.loaded and not same_disc
                  and init_problem.loads == problem.loads
                  and init_problem.disc.degree == problem.disc.degree)
    # A clamped-end Solution starts a load-controlled solve and vice versa (same unknowns).
    other_end = (problem.formulation != "local" and init_problem.formulation == problem.formulation and same_disc
                 and init_problem.model == problem.model and init_problem.loaded != problem.loaded
                 and init_problem.loads == problem.loads)
    # A Solution without a distributed load starts one with a load (the load is ramped from
    # zero) and vice versa: the same unknowns and end conditions.
    other_load = (problem.formulation != "local" and init_problem.formulation == problem.formulation and same_disc
                  and init_problem.model == problem.model and init_problem.loaded == problem.loaded
                  and init_problem.loads.free_end == problem.loads.free_end)
    return from_planar or other_end or other_disc or other_load


def curvature_changes(scene: Scene, init) -> bool:
    """Whether the continuation from ``init`` changes the dimensionless reference curvature
    kappa_g0 L (then the predictor integrates: ``SolverOptions.pose_predictor``), or may (traced).  The default start keeps the
    scene's."""
    if init is None:
        return False
    a, b = init.scene.strip, scene.strip
    if is_traced(a.reference_curvature, a.length, b.reference_curvature, b.length):
        return True
    # (As ``scene_data`` computes it: the same float64 product.)
    kg = lambda st: np.float64(st.reference_curvature) * np.float64(st.length)  # noqa: E731
    return bool(kg(a) != kg(b))


@functools.lru_cache(maxsize=None)
def _options(method, constraints, stationary, structured, pose_predictor, merit_from_constraints,
             estimate=True) -> SolverOptions:
    # (Cached: a warm planar solve takes about a millisecond, and building the options each time
    # would be a visible part of it.)
    return SolverOptions(method=method, constraints=constraints, stationary=stationary, structured=structured,
                         pose_predictor=pose_predictor, merit_from_constraints=merit_from_constraints,
                         estimate=estimate)


def with_kinks(disc: Discretisation, kinks, jumps=()) -> Discretisation:
    """The discretisation with knots of multiplicity p at ``kinks`` and p + 1 at ``jumps`` as well
    (its own kept; a jump is a kink too, and a kink an extra knot)."""
    new_jumps = tuple(sorted(set(disc.jumps) | set(jumps)))
    new_kinks = tuple(sorted((set(disc.kinks) | set(kinks)) - set(new_jumps)))
    if (new_kinks, new_jumps) == (disc.kinks, disc.jumps):
        return disc
    extra = tuple(k for k in disc.extra_knots if k not in set(new_kinks) | set(new_jumps))
    return dataclasses.replace(disc, kinks=new_kinks, jumps=new_jumps, extra_knots=extra)


def _may_leave_the_plane(scene: Scene) -> bool:
    """Whether a derivative in the traced leaves of a planar scene may leave its plane: a traced
    clamp pose, load or reference curvature may; the strip's other fields (length, width,
    thickness, modulus, Poisson ratio, density) keep the scene planar, so the planar reduction's
    own derivatives are those of the full model there."""
    return is_traced(scene.start, scene.end, scene.end_force, scene.distributed_load, scene.gravity,
                     scene.point_loads, scene.strip.reference_curvature)


def plan(scene: Scene, method: str = "newton", init=None, *, model: Model | None = None,
         discretisation: Discretisation | None = None, constraints: str | None = None, stationary: bool = False,
         penalty=None, ipopt_options=None, tol=None, estimate: bool = True) -> Plan:
    """The plan of one solve (see the module docstring); raises InvalidSceneError with a one-line
    reason for options that do not combine.  ``estimate``: the solve ends with the a-posteriori
    error estimate (``_resolution.py``; ``solve(..., accuracy=None)`` leaves it out)."""
    constraints = check_method(method, constraints, stationary, penalty, ipopt_options)
    traced = is_traced(scene, init, tol)
    if traced and method != "ipopt":
        values = concrete_values((scene, init, tol))
        if values is not None:  # (an eager jax.grad or jvp: the plan of the values, derivatives attached)
            p = plan(values[0], method, values[1], model=model, discretisation=discretisation, constraints=constraints,
                     stationary=stationary, penalty=penalty, ipopt_options=ipopt_options, tol=values[2],
                     estimate=estimate)
            full = None
            if (model is None and p.problem.formulation == "planar" and not p.problem.loads.moments
                    and _may_leave_the_plane(scene)):
                full = make_formulation(p.problem.disc, Model(width_term=p.problem.model.width_term,
                                                              clamp_ruling="free"), p.problem.loaded, p.problem.loads)
            return dataclasses.replace(p, attach=True, attach_full=full)
    planar = not traced and is_planar(scene)  # host-side: decides the model before any dispatch
    # (A warm start keeps init's discretisation unless another is given: then init's fields are
    # interpolated onto it.)
    disc = discretisation or (init.meta.problem.disc if init is not None else Discretisation())
    loaded = scene.end_force is not None  # load control: static, like the model
    loads = loads_of(scene)
    if loads.points:  # (a knot of multiplicity p at every interior point force, p + 1 at a moment)
        jumps = tuple(a for a in loads.moments if a in loads.points)
        disc = with_kinks(disc, tuple(a for a in loads.points if a not in jumps), jumps)
    if loaded and method == "ipopt":
        raise InvalidSceneError("end_force (load control) is solved with method='newton' or 'lbfgs'; "
                                "method='ipopt' supports clamped ends only")
    model, why = choose_model(scene, method, constraints, stationary, init, model, planar)
    if loads.moments and (model.formulation != "planar" or not (traced or planar)):
        raise InvalidSceneError("point moments are solved in the planar reduction: they need a planar scene with each "
                                "moment along the start clamp's width direction (a dead moment in 3D has no potential)"
                                + ("" if model.formulation == "planar" else "; leave model= unset or give "
                                   "Model(formulation='planar')"))
    if model.formulation == "planar" and not traced and not planar:
        raise InvalidSceneError(
            "the planar reduction needs a planar scene (both clamps in the start clamp's bending plane, "
            "equal width directions, reference_curvature 0); use model=jaxstrip.Model() for this scene"
            + (" and a Solution of the full model as init" if init is not None else ""))
    problem = make_formulation(disc, model, loaded, loads)
    if init is not None and not _compatible(init.meta.problem, problem):
        raise InvalidSceneError("init was solved with another model (or a discretisation of another degree); pass "
                                "the same model= (and degree) as for init")
    if method == "ipopt":
        if traced or is_traced(penalty):
            raise InvalidSceneError(
                "method='ipopt' runs on the host through cyipopt and cannot be jit-compiled, vmapped "
                "or differentiated; use method='newton' inside jax transformations")
        return Plan(problem, method, constraints, "ipopt", None, "default" if init is None else "warm", False, False,
                    model_reason=why)
    default = _default_method(method, constraints, stationary)
    structured = default and problem.supports_structured and disc.n_control >= STRUCTURED_MIN_CONTROL
    opts = _options(method, constraints, bool(stationary), structured,
                    problem.supports_pose_predictor and not loaded and not curvature_changes(scene, init),
                    problem.evaluates_from_constraints and not loaded, bool(estimate))
    # (The planar reduction's own solver is for clamped ends without loads.)
    driver = ("planar" if (problem.formulation == "planar" and not loaded and not loads.any and default and not traced)
              else "general")
    may_start_exactly = default and problem.supports_exact_start
    exact = (init is not None and may_start_exactly
             and init.meta.problem.settings == problem.settings
             and (init.meta.method, init.meta.constraints) == (method, constraints)
             and init.hessian is not None and init.constraint_jacobian is not None
             and (init.span_hessian if structured else init.hessian) is not None)
    return Plan(problem, method, constraints, driver, opts, "default" if init is None else "warm", bool(exact), traced,
                may_start_exactly, why)
