"""Derivatives of equilibria with respect to the scene (implicit function theorem), against
central differences of converged solves, which know nothing of the implicit rule."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._geometry import rotation_matrix

from conftest import jit

# theta: end position (3), end rotation vector (3), start position (3), start rotation (3),
# relative changes of width, thickness, Young's modulus and Poisson ratio (4), and a change of the
# reference curvature (times L; from 0 it makes a straight strip a curved band).
N_THETA = 17
NAMES = ["end x", "end y", "end z", "end rot x", "end rot y", "end rot z",
         "start x", "start y", "start z", "start rot x", "start rot y", "start rot z",
         "width", "thickness", "modulus", "poisson", "reference curvature"]


def scene_of(base: js.Scene, theta):
    Re, Rs = rotation_matrix(theta[3:6]), rotation_matrix(theta[9:12])
    end = js.Clamp(base.end.position + theta[0:3], Re @ base.end.tangent, Re @ base.end.width_direction)
    start = js.Clamp(base.start.position + theta[6:9], Rs @ base.start.tangent, Rs @ base.start.width_direction)
    st = base.strip
    strip = js.Strip(st.length, st.width * (1 + theta[12]), st.thickness * (1 + theta[13]),
                     st.youngs_modulus * (1 + theta[14]), st.poisson_ratio * (1 + theta[15]),
                     st.reference_curvature + theta[16] / st.length)
    return js.Scene(strip, start, end)


def observables(sol: js.Solution):
    """Energy, end force, start moment and the midpoint: what a design objective would use."""
    _, x, _ = sol.sample(5)
    return jnp.concatenate([sol.energy[None], sol.reactions.end.force, sol.reactions.start.moment, x[2]])


def outputs(theta, base, init):
    return observables(js.solve(scene_of(base, theta), init=init, discretisation=init.meta.problem.disc))


# Forward mode outside jit: the solve runs on the values with its own compiled programs and the
# implicit derivatives are attached as matrices (``_solve.attach_derivatives``).
jacobian = jax.jacfwd(outputs)
# Reverse mode, batched and jitted (the traced solve, differentiated by the custom_jvp rule inside
# it; jitted with the package's compiler options, conftest.jit: this program holds a whole solve).
energy_gradients = jit(jax.vmap(jax.grad(lambda th, b, i: js.solve(scene_of(b, th), init=i,
                                                                   discretisation=i.meta.problem.disc).energy),
                                in_axes=(0, None, None)))


def _as_arrays(scene):
    return jax.tree_util.tree_map(jnp.asarray, scene)


# The planar example (its differences across the plane are full-model solves: their own
# compilations) and the curved band (the same derivative rules as the spatial example, with the
# reference curvature) in the slow set.
@pytest.fixture(scope="module", params=[pytest.param("planar", marks=pytest.mark.slow), "spatial",
                                                pytest.param("curved", marks=pytest.mark.slow)])
def solved(request):
    base = _as_arrays(examples.EXAMPLES[request.param]())
    return request.param, base, js.solve(base, discretisation=examples.EXAMPLE_DISCRETISATION[request.param])


def _programs(sol):
    """How many programs the solves of ``sol``'s problem have compiled: the general driver's for
    the options of a default and of a warm start (``_plan.plan``), and the planar driver's."""
    from jaxstrip import _solve
    from jaxstrip._plan import plan
    from jaxstrip._solver import SolverOptions

    problem = sol.meta.problem
    opts = {plan(sol.scene, discretisation=problem.disc, model=problem.model).opts,
            plan(sol.scene, init=sol).opts}
    return (sum(_solve._compiled(problem, o)._cache_size() for o in opts)
            + _solve._compiled_planar(problem, SolverOptions())._cache_size())


def _central_differences(base, sol, h, **kw):
    """Richardson-extrapolated central differences (steps 2h and h: error O(h^4)); plain central
    differences at h = 1e-5 carry a truncation error of 1e-6 on the curved band, which is stiff
    in its own plane."""
    return (4.0 * _plain_central_differences(base, sol, h, **kw) - _plain_central_differences(base, sol, 2 * h, **kw)) / 3.0


def _plain_central_differences(base, sol, h, **kw):
    cols = []
    for i in range(N_THETA):
        e = np.zeros(N_THETA)
        e[i] = h
        # (Across a change of the reference curvature a warm start's predictor integrates: a
        # program of its own, which test_darboux's slow test checks.  The default start's
        # homotopy keeps the scene's curvature and reaches the equilibrium ``sol`` is on, the
        # branch of the default start.)
        init = None if NAMES[i] == "reference curvature" else sol
        plus = js.solve(scene_of(base, jnp.asarray(e)), init=init, discretisation=sol.meta.problem.disc, tol=1e-13,
                        **kw)
        minus = js.solve(scene_of(base, jnp.asarray(-e)), init=init, discretisation=sol.meta.problem.disc, tol=1e-13,
                         **kw)
        cols.append((np.asarray(observables(plus)) - np.asarray(observables(minus))) / (2 * h))
    return np.stack(cols, axis=1)


def test_jacobian_matches_central_differences(solved):
    """Forward-mode derivatives of energy, reactions and a sampled position with respect to
    both clamp poses, width, thickness, modulus, Poisson ratio and reference curvature agree with central differences of converged
    solves (Richardson-extrapolated, h = 1e-5) to 1e-6 relative to each output's largest
    derivative."""
    name, base, sol = solved
    before = _programs(sol)
    J = np.asarray(jacobian(jnp.zeros(N_THETA), base, sol))
    assert np.all(np.isfinite(J))
    if name != "planar":  # (the solve's own programs serve the derivative; the planar warm start has its own)
        assert before > 0 and _programs(sol) == before
    # (The planar example's differences across the plane: see the planar test below.)
    fd = _central_differences(base, sol, 1e-5, **(dict(accuracy=None) if name == "planar" else {}))
    scale = np.abs(fd).max(axis=1, keepdims=True)
    err = np.abs(J - fd) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < 1e-6, f"{name}: d(output {worst[0]})/d({NAMES[worst[1]]}) off by {err.max():.2e}"


def test_energy_derivative_is_the_reaction(solved):
    """dE/d(clamp position) is the clamp's reaction force and dE/d(clamp rotation) its moment,
    for both clamps (the reactions are defined that way; here the derivative comes from the
    implicit function theorem, the reactions from the envelope theorem with an adjoint
    correction)."""
    name, base, sol = solved
    g = np.asarray(jacobian(jnp.zeros(N_THETA), base, sol))[0]
    r = sol.reactions
    scale = max(np.abs(np.asarray(r.end.force)).max(), np.abs(np.asarray(r.end.moment)).max())
    for got, want in [(g[0:3], r.end.force), (g[3:6], r.end.moment), (g[6:9], r.start.force), (g[9:12], r.start.moment)]:
        np.testing.assert_allclose(got, np.asarray(want), rtol=0, atol=1e-9 * scale)
    # Thickness, modulus and Poisson ratio enter only B = E h^3 b / (12 (1 - nu^2)), not the
    # shape: d/dtheta of E (1 + theta)^3, E (1 + theta) and E / (1 - nu^2 (1 + theta)^2).
    E, nu = float(sol.energy), float(base.strip.poisson_ratio)
    np.testing.assert_allclose(g[13], 3.0 * E, rtol=1e-9)
    np.testing.assert_allclose(g[14], E, rtol=1e-9)
    np.testing.assert_allclose(g[15], E * 2 * nu**2 / (1 - nu**2), rtol=1e-9)


def test_reverse_mode_batched_equals_forward():
    """jax.grad under jax.vmap and jax.jit (the traced solve and the implicit rule inside it)
    equals the forward-mode row outside jit (the solve's values with attached derivatives, which
    the central differences check), member by member.  (One example: each costs a compilation
    of about a minute.)"""
    base = _as_arrays(examples.spatial())
    sol = js.solve(base)
    thetas = jnp.zeros((2, N_THETA)).at[1, 12].set(-0.05).at[1, 0].set(-0.002)
    G = np.asarray(energy_gradients(thetas, base, sol))
    for i in range(2):
        row = np.asarray(jacobian(thetas[i], base, sol))[0]
        np.testing.assert_allclose(G[i], row, rtol=1e-8, atol=1e-10 * np.abs(row).max())


def test_warm_start_does_not_change_the_derivative():
    """The derivative is that of the equilibrium: starting the same solve from another nearby
    equilibrium (more continuation stages, other iterates) gives the same Jacobian."""
    base = _as_arrays(examples.spatial())
    sol = js.solve(base)
    other = js.solve(scene_of(base, jnp.zeros(N_THETA).at[0].set(-0.02).at[4].set(0.05)))
    J1 = np.asarray(jacobian(jnp.zeros(N_THETA), base, sol))
    J2 = np.asarray(jacobian(jnp.zeros(N_THETA), base, other))
    np.testing.assert_allclose(J2, J1, rtol=0, atol=1e-8 * np.abs(J1).max())


def test_singular_kkt_point_is_flagged_and_gives_nan(planar_solution):
    """At an equilibrium whose Hessian restricted to the constraint manifold has a zero
    eigenvalue (a fold or bifurcation point), the stats say singular and the tangent is NaN.
    Built from the planar equilibrium by removing the smallest restricted eigenvalue from its
    Hessian (a converged solve cannot be steered onto such a point to float64 precision: the
    restricted eigenvalue vanishes only like the square root of the distance to a fold)."""
    from jaxstrip._implicit import constrained_spectrum, is_singular, kkt_tangent
    from jaxstrip._solution import scene_data
    from jaxstrip._diagnostics import _hessian_diagnostics
    from jaxstrip._solver import Stage

    sol = planar_solution
    problem = sol.meta.problem
    data = scene_data(sol.scene)
    z = problem.compress(sol.control, data)
    H, C = sol.hessian, sol.constraint_jacobian
    eig, c_cond = constrained_spectrum(H, C)
    assert not bool(is_singular(eig, c_cond)) and float(eig[0]) > 0  # regular and stable
    _, _, Vt = np.linalg.svd(np.asarray(C), full_matrices=True)
    Z = Vt[C.shape[0]:].T
    w, U = np.linalg.eigh(Z.T @ np.asarray(H) @ Z)
    v = Z @ U[:, 0]
    H0 = jnp.asarray(np.asarray(H) - w[0] * np.outer(v, v))  # restricted eigenvalue 0, rest unchanged
    diag = jit(_hessian_diagnostics)(H0, C)
    assert bool(diag["singular"]) and not bool(diag["stable"])
    stage = Stage(z, sol.multipliers, sol.penalty, jnp.asarray(0), jnp.asarray(1), H0, (H0, jnp.ones(H0.shape[0])), C)
    ddata = jax.tree_util.tree_map(jnp.zeros_like, data)
    ddata = dataclasses.replace(ddata, p1=jnp.array([0.01, 0.0, 0.0]))
    tangent = jit(kkt_tangent, static_argnums=0)
    dz, dlam = tangent(problem, stage, data, ddata)
    assert np.all(np.isnan(np.asarray(dz))) and np.all(np.isnan(np.asarray(dlam)))
    # The unmodified Hessian gives a finite tangent ...
    dz, _ = tangent(problem, stage._replace(hessian=H), data, ddata)
    assert np.all(np.isfinite(np.asarray(dz)))
    # ... unless the solve failed: the last iterate of a failed solve is not an equilibrium and
    # the implicit function theorem does not apply to it.
    dz, _ = tangent(problem, stage._replace(hessian=H, result=jnp.asarray(3)), data, ddata)
    assert np.all(np.isnan(np.asarray(dz)))


def test_eager_derivatives_of_a_planar_scene(planar_solution):
    """A planar scene under an eager derivative is solved by the planar reduction's own program
    (none compiled anew; the value is the concrete solve's).  With a clamp traced, its derivatives
    come from the full model's KKT system at that equilibrium: in the plane they equal central
    differences of planar solves (1e-6 of each output's largest derivative); across it the
    energy and the in-plane reactions do not change at first order (the mirror symmetry) while
    the midpoint moves with the end.  (Central differences across the plane, full-model solves:
    the slow planar case of the Jacobian test above.)  With only a strip parameter traced the
    scene stays planar and the reduction's own KKT system gives the derivative, equal to the full
    model's to 1e-8."""
    from jaxstrip._plan import plan

    base = _as_arrays(planar_solution.scene)
    sol = planar_solution
    assert sol.stats["formulation"] == "planar"
    plans = []

    def scene_at(a, clamp_traced=True):
        """a = (end x, end y, end z, relative width change)."""
        st = base.strip
        strip = js.Strip(st.length, st.width * (1 + a[3]), st.thickness, st.youngs_modulus, st.poisson_ratio)
        end = base.end
        if clamp_traced:
            end = js.Clamp(end.position + a[:3], end.tangent, end.width_direction)
        return js.Scene(strip, base.start, end)

    def f(a, clamp_traced=True):
        scene = scene_at(a, clamp_traced)
        plans.append(plan(scene, init=sol))
        return observables(js.solve(scene, init=sol))

    zero = jnp.zeros(4)
    value = np.asarray(f(zero))  # (the warm start's program, as in any warm solve)
    before = _programs(sol)
    J = np.asarray(jax.jacfwd(f)(zero))
    assert plans[-1].attach and plans[-1].attach_full is not None
    assert before > 0 and _programs(sol) == before
    np.testing.assert_array_equal(np.asarray(jax.jvp(f, (zero,), (jnp.ones(4),))[0]), value)
    h = 1e-5
    in_plane = [0, 2, 3]
    fd = np.stack([(np.asarray(f(h * e)) - np.asarray(f(-h * e))) / (2 * h) for e in np.eye(4)[in_plane]], axis=1)
    scale = np.abs(fd).max(axis=1, keepdims=True)
    # (Outputs that are zero by the mirror symmetry, the out-of-plane ones, have fd = 0 exactly
    # and derivatives of round-off size: they are compared against 1e-9 of the largest.)
    assert np.max(np.abs(J[:, in_plane] - fd) / np.maximum(scale, 1e-9 * scale.max())) < 1e-6
    # Across the plane: outputs 0 (energy), 1 and 3 (end force x, z), 5 (start moment y), 7 and 9
    # (midpoint x, z) are even in y; the midpoint's y (output 8) is odd and moves with the end.
    even = [0, 1, 3, 5, 7, 9]
    assert np.max(np.abs(J[even, 1]) / np.maximum(np.abs(J[even]).max(axis=1), 1e-300)) < 1e-8
    assert abs(J[8, 1]) > 0.1
    # The width alone: the reduction's derivative.
    g = float(jax.grad(lambda t: f(jnp.zeros(4).at[3].set(t), clamp_traced=False)[0])(0.0))
    assert plans[-1].attach and plans[-1].attach_full is None
    assert abs(g - J[0, 3]) <= 1e-8 * abs(J[0, 3])
