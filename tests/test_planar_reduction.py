"""The planar reduction (``Model(formulation="planar")``): exactly the elastica, the same
equilibria as the full model, picked automatically only where it is valid."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples

from conftest import bending_stiffness, jit, planar_end, reference_elastica


def test_planar_example_is_solved_by_the_reduction_to_1e_10(planar_scene, planar_solution):
    ref = reference_elastica(0.7, 0.0, math.pi / 4, (-0.7, -4 * math.pi**2, 0.0), 20)
    assert planar_solution.stats["formulation"] == "planar"
    B = bending_stiffness(planar_scene)
    assert abs(float(planar_solution.energy) / B / ref.energy - 1.0) <= 1e-10
    F = np.asarray(planar_solution.reactions.end.force) / B
    assert np.max(np.abs(F - np.array([ref.force[0], 0.0, ref.force[1]]))) <= 1e-8 * np.linalg.norm(ref.force)
    _, x, d = planar_solution.sample(101)
    assert np.max(np.abs(x[:, 1])) == 0.0 and np.max(np.abs(d - np.array([0.0, 1.0, 0.0]))) < 1e-12


def test_reduction_and_full_model_give_the_same_equilibrium(planar_solution, planar_scene):
    full = js.solve(planar_scene, model=js.Model())
    assert full.stats["formulation"] == "darboux"
    # The same spline space of kappa_n; they differ by the full model's Magnus integration error.
    assert abs(float(full.energy) / float(planar_solution.energy) - 1.0) < 1e-9
    _, xa, _ = full.sample(101)
    _, xb, _ = planar_solution.sample(101)
    assert np.max(np.abs(xa - xb)) < 1e-9


def test_reduction_is_chosen_only_where_valid(planar_solution):
    spatial = examples.spatial()
    with pytest.raises(js.InvalidSceneError, match="planar reduction needs a planar scene"):
        js.solve(spatial, model=js.Model(formulation="planar"))
    # A planar equilibrium warm-starts the full model when the scene leaves the plane (d0 = 0 is
    # a state of the full model), and the result is the full model's equilibrium.
    moved = js.Scene(planar_solution.scene.strip, planar_solution.scene.start,
                     planar_solution.scene.end.moved(translation=[0.0, 0.02, 0.0]))
    # (The moved example twists at its inflection points, where the developable model has no
    # regular solution: its discretisation error estimate stays near 1e-2 under refinement, so both
    # solves skip the estimate, accuracy=None; the test is about the formulation chosen and the
    # equilibrium of the discrete problem, not about its accuracy.)
    warm = js.solve(moved, init=planar_solution, accuracy=None)
    cold = js.solve(moved, accuracy=None)
    assert warm.stats["formulation"] == "darboux" == cold.stats["formulation"]
    assert abs(float(warm.energy) / float(cold.energy) - 1.0) < 1e-10
    # A curved band (reference curvature) is never planar, even with all clamps in one plane.
    from jaxstrip._planar import is_planar

    band = examples.planar()
    band = js.Scene(js.Strip(1.0, 0.1, 1e-4, 4e9, 0.38, reference_curvature=0.1), band.start, band.end)
    assert is_planar(examples.planar()) and not is_planar(band)
    assert not is_planar(spatial)


def test_traced_planar_scene_uses_the_full_model():
    """Under jit the scene is not concrete: the full model (whose derivatives cover out-of-plane
    directions) is used.  Traced without compiling (jax.eval_shape): the formulation is static."""
    scene = planar_end((0.8, 0.1), 0.5)

    def solve_at(x):
        end = js.Clamp(jnp.array([0.0, 0.0, 0.1]) + x * jnp.array([1.0, 0.0, 0.0]), scene.end.tangent,
                       scene.end.width_direction)
        return js.solve(js.Scene(scene.strip, scene.start, end), throw=False)

    traced = jax.eval_shape(solve_at, 0.8)
    assert traced.meta.problem.formulation == "darboux"
    assert js.solve(scene).stats["formulation"] == "planar"


def test_closed_form_kkt_terms_agree_with_autodiff():
    """The planar solver's closed forms (mass matrix, end conditions, Jacobian, Hessian of the
    Lagrangian) against JAX autodiff of the reduction's generic energy and constraints."""
    from jaxstrip._planar import make_planar_problem
    from jaxstrip._solution import scene_data

    problem = make_planar_problem(js.Discretisation(), js.Model(formulation="planar"))
    data = scene_data(planar_end((0.55, 0.2), 2.0))
    rng = np.random.default_rng(3)
    z = jnp.asarray(rng.normal(scale=3.0, size=problem.n))
    lam = jnp.asarray(rng.normal(size=3))
    # The closed forms and the autodiff references each in one jitted program (op by op, the
    # autodiff Hessian and Jacobian took most of this test's time).
    kkt_terms = jit(lambda z: problem.kkt_terms(z, lam, data))
    lagrangian = lambda z: problem.energy(z, data) + jnp.dot(lam, problem.constraints(z, data))
    energy, constraints, C_ad, g_ad, H_ad = jit(lambda z: (
        problem.energy(z, data), problem.constraints(z, data), jax.jacfwd(problem.constraints)(z, data),
        jax.grad(lagrangian)(z), jax.hessian(lagrangian)(z)))(z)
    g, c, C, H = kkt_terms(z)
    assert abs(0.5 * float(z @ jnp.asarray(problem.mass) @ z) / float(energy) - 1.0) < 1e-14
    assert np.max(np.abs(c - constraints)) < 1e-15
    assert np.max(np.abs(C - C_ad)) < 1e-13
    assert np.max(np.abs(g - g_ad)) < 1e-12 * np.max(np.abs(g))
    assert np.max(np.abs(H - H_ad)) < 1e-12 * np.max(np.abs(H))
    # and the Hessian against central differences of the closed-form gradient
    v = jnp.asarray(rng.normal(size=problem.n))
    eps = 1e-6
    fd = (kkt_terms(z + eps * v)[0] - kkt_terms(z - eps * v)[0]) / (2 * eps)
    assert np.max(np.abs(fd - H @ v)) < 1e-7 * np.max(np.abs(H @ v))


@pytest.mark.parametrize("end_xz, angle", [((0.7, 0.0), math.pi / 4), ((0.0, 0.6), math.pi / 2),
                                           ((0.5, 0.1), -1.2),
                                           pytest.param((0.9, 0.0), math.pi, marks=pytest.mark.slow)])
def test_planar_solver_and_general_driver_agree(end_xz, angle, monkeypatch):
    """The reduction's own solver (``stats["driver"] == "planar"``) finds the equilibrium the
    general continuation driver finds on the same functional, on the same branch."""
    import jaxstrip._solve as solve_module

    scene = planar_end(end_xz, angle)
    fast = js.solve(scene)
    assert fast.stats["driver"] == "planar" and fast.stats["formulation"] == "planar"
    monkeypatch.setattr(solve_module, "_solve_planar", lambda *a, **k: None)  # force the general driver
    general = js.solve(scene)
    assert general.stats["driver"] == "general" and general.stats["formulation"] == "planar"
    assert abs(float(fast.energy) / float(general.energy) - 1.0) < 1e-10
    _, xa, _ = fast.sample(101)
    _, xb, _ = general.sample(101)
    assert np.max(np.abs(xa - xb)) < 1e-8
    for a, b in [(fast.reactions.end.force, general.reactions.end.force),
                 (fast.reactions.start.moment, general.reactions.start.moment)]:
        assert np.max(np.abs(np.asarray(a) - np.asarray(b))) < 1e-7 * max(1e-300, np.max(np.abs(np.asarray(b))))
    assert bool(fast.stats["stable"]) and bool(general.stats["stable"])


def test_end_pose_error_is_independent_of_the_end_conditions():
    """The independent end check (finer quadrature, angle instead of sine) against closed forms:
    uniform arcs kappa = c end at (sin c / c, (1 - cos c) / c) with tangent angle c."""
    from jaxstrip._planar import make_planar_problem
    from jaxstrip._solution import scene_data
    from jaxstrip._plan import make_formulation as make_any_problem

    problem = make_planar_problem(js.Discretisation(n_control=12), js.Model(formulation="planar"))
    for c in (1.0, 4.0 * math.pi, 9.0 * math.pi):
        scene = planar_end((math.sin(c) / c, (1.0 - math.cos(c)) / c), c)
        data = scene_data(scene)
        z = jnp.full(problem.n, c)
        assert float(problem.end_pose_error(z, data)) < 1e-13
    # An end tangent turned by pi meets the end conditions (sin(pi) = 0) but not the check.
    scene = planar_end((math.sin(1.0), 1.0 - math.cos(1.0)), 1.0 - math.pi)
    z = jnp.full(problem.n, 1.0)
    assert abs(float(problem.constraints(z, scene_data(scene))[2])) < 1e-15
    assert abs(float(problem.end_pose_error(z, scene_data(scene))) - math.pi) < 1e-12
    # The same for the full model's frames: a clamp frame turned by pi about the normal.
    full = make_any_problem(js.Discretisation(), js.Model())
    data = scene_data(planar_end((0.7, 0.0), 0.0))
    R = jnp.diag(jnp.array([-1.0, -1.0, 1.0]))
    assert abs(float(full.sampled_end_pose_error(R, data.p1, data)) - math.pi) < 1e-7
    assert float(full.sampled_end_pose_error(jnp.eye(3), data.p1, data)) == 0.0
