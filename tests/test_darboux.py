"""The Darboux formulation: the frame integrator, exact 3D equilibria, and the isometry of the
returned surfaces of the paper's examples 2 and 3."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import BSpline

import jaxstrip as js
from jaxstrip import _plan, _solve, examples
from jaxstrip._darboux import make_darboux_problem
from jaxstrip._solution import scene_data
from jaxstrip._solver import SolverOptions, grad_and_constraints, interpolate_data

from conftest import jit

# Points along the strip where the tests compare shapes: one number throughout, so one compiled
# sampling program per problem (each count is a program of its own).
SAMPLES = 101


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _uniform_pose(w, s):
    """Closed-form pose after arc length s of the constant body twist (w, e1): R = exp(s w^),
    x = s V(s w) e1 (independent of the solver's Magnus integrator)."""
    th = np.linalg.norm(w) * s
    K = _hat(w * s)
    R = np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
    V = np.eye(3) + (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K
    return R, s * V[:, 0]


def test_magnus_integrator_order_six():
    """End pose of a non-uniform field against SciPy's DOP853 at rtol 1e-13: the error falls by
    2^6 per halving of the step."""
    scene = examples.planar()
    data = scene_data(scene)
    data = data.__class__(data.wbar, jnp.asarray(0.3), data.p0, data.t0, data.e0, data.p1, data.t1, data.e1)
    disc = js.Discretisation()
    n = disc.n_control
    s = np.linspace(0.0, 1.0, n)
    k = 3.0 * np.sin(4.0 * s) + 1.0
    a = 0.5 * np.cos(3.0 * s)
    P = make_darboux_problem(disc, js.Model(), 1)
    kn = BSpline(P.basis.knots, k, disc.degree)
    d0 = BSpline(P.basis.knots, a, disc.degree)

    def rhs(t, y):
        F = y[:9].reshape(3, 3)
        w = np.array([-d0(t) * kn(t), -kn(t), 0.3])
        return np.concatenate([(F @ _hat(w)).ravel(), F[:, 0]])

    ref = solve_ivp(rhs, (0.0, 1.0), np.concatenate([np.eye(3).ravel(), np.zeros(3)]),
                    method="DOP853", rtol=1e-13, atol=1e-14)
    F_ref, x_ref = ref.y[:9, -1].reshape(3, 3), ref.y[9:, -1]
    errs = []
    for sub in (1, 2, 4):
        P = make_darboux_problem(disc, js.Model(), sub)
        F, x = jit(P.end_pose)((jnp.asarray(k), jnp.asarray(a)), data)  # (op by op: 180 small compiles)
        errs.append(max(np.abs(np.asarray(F) - F_ref).max(), np.abs(np.asarray(x) - x_ref).max()))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 5.5), (errs, orders)
    assert errs[-1] < 1e-9  # the default (4 steps per span)


def _helix_scene(kn, eta, kg=0.0):
    strip = js.Strip(1.0, 0.1, 1e-4, 4e9, 0.38, reference_curvature=kg)
    w = np.array([-eta * kn, -kn, kg])
    R, x = _uniform_pose(w, 1.0)
    start = js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    return js.Scene(strip, start, js.Clamp(x, R[:, 0], R[:, 1])), w


@pytest.mark.parametrize("kn, eta, kg, width_term", [
    (2.0, 0.5, 0.0, "wunderlich"),   # a helix on its rectifying developable
    (4.0, -0.8, 0.0, "wunderlich"),  # close to a full turn
    pytest.param(1.0, 0.3, 1.5, "sadowsky", marks=pytest.mark.slow),  # a curved band: a conical helix
])
def test_uniform_states_are_exact_3d_equilibria(kn, eta, kg, width_term):
    """A state of constant Darboux vector is an equilibrium under a constant end wrench (for
    kg0 = 0, or any kg0 in the Sadowsky limit, with free rulings).  Its energy is
    (1/2) kn^2 (1 + eta^2)^2 B/L and its shape is the closed-form helix."""
    scene, w = _helix_scene(kn, eta, kg)
    sol = js.solve(scene, model=js.Model(width_term=width_term))
    B = float(scene.strip.bending_stiffness)
    exact = 0.5 * kn**2 * (1 + eta**2) ** 2
    assert abs(float(sol.energy) / B - exact) <= 1e-10 * exact
    s, x, d = sol.sample(SAMPLES)
    for si, xi, di in zip(np.asarray(s), np.asarray(x), np.asarray(d)):
        if si == 0:
            continue
        R, xr = _uniform_pose(w, si)
        assert np.allclose(xi, xr, atol=1e-9)
        assert np.allclose(di, eta * R[:, 0] + R[:, 1], atol=1e-8)
    # The Bishop angle of the width direction grows linearly, sigma' = tau_g = -eta kn.
    f = sol.fields(SAMPLES)
    np.testing.assert_allclose(np.asarray(f["sigma"]), -eta * kn * np.asarray(f["s"]), rtol=0, atol=1e-9)
    # The end force is parallel to the helix axis, which is w in the (fixed) body axes at s = 0.
    F = np.asarray(sol.reactions.end.force)
    axis = w / np.linalg.norm(w)
    if np.linalg.norm(F) > 1e-8 * B:
        assert np.linalg.norm(np.cross(F / np.linalg.norm(F), axis)) < 1e-7


@pytest.fixture(scope="module", params=["spatial", "curved"])
def example_solution(request):
    scene = examples.EXAMPLES[request.param]()
    return request.param, scene, js.solve(scene, discretisation=examples.EXAMPLE_DISCRETISATION[request.param])


def _with_end_moved(scene, dx):
    end = scene.end
    return js.Scene(scene.strip, scene.start, js.Clamp(np.asarray(end.position) + dx, end.tangent,
                                                       end.width_direction))


def test_warm_start_from_an_equilibrium_skips_the_re_solve(example_solution):
    """A warm start from a converged Solution of the same problem predicts from it at once (its
    Hessian and Jacobian are the first stage's): for a 1% move of the end clamp, one stage fewer
    than the re-solve at h = 0 and then the same stages (one for the spatial example).  The
    equilibrium is the one the re-solving path reaches (init marked not converged, so its Hessian
    is not trusted) and the one the default start reaches (an independent path)."""
    name, scene, sol = example_solution
    # The curved band moved by 1% of L comes within 3% of its edge of regression, where its
    # n_control = 28 does not resolve it (reaction error estimate 1.4e-5): there the solves skip the
    # error estimate (accuracy=None).  The test is about the warm start's path to the discrete
    # equilibrium, not about that equilibrium's accuracy.
    kw = dict(discretisation=examples.EXAMPLE_DISCRETISATION[name])
    if name == "curved":
        kw["accuracy"] = None
    L = float(scene.strip.length)
    moved = _with_end_moved(scene, np.array([0.01 * L, 0.0, 0.0]))
    compiled = _solve._compiled(sol.meta.problem, SolverOptions(estimate="accuracy" not in kw))
    # (The default start first: without the estimate it is the first solve of these options.)
    cold = js.solve(moved, **kw)
    programs = compiled._cache_size()
    fast = js.solve(moved, init=sol, **kw)
    untrusted = dataclasses.replace(sol, result=jnp.asarray(int(js.RESULTS.max_steps_reached)))
    slow = js.solve(moved, init=untrusted, **kw)
    assert fast.converged and slow.converged
    # The default start and both warm starts run one compiled program (``_inexact_start``).
    assert compiled._cache_size() == programs
    # The same path after the skipped stage (the curved band's in-plane move takes several).
    stages = int(fast.stats["continuation_stages"])
    assert int(slow.stats["continuation_stages"]) == stages + 1
    assert int(slow.stats["iterations"]) == int(fast.stats["iterations"])
    if name == "spatial":
        assert stages == 1
    for other in (slow, cold):
        assert abs(float(fast.energy) - float(other.energy)) <= 1e-10 * abs(float(other.energy))
        _, xa, da = fast.sample(SAMPLES)
        _, xb, db = other.sample(SAMPLES)
        assert np.max(np.abs(xa - xb)) < 1e-7 * L and np.max(np.abs(da - db)) < 1e-6


@pytest.mark.slow  # (the structured program at the default n: a compilation of its own; test_structured checks its pieces)
def test_structured_iteration_takes_the_dense_iterations(monkeypatch):
    """The Newton iteration with the Hessian kept in structure (``_structured.py``; forced here at
    the default n, where solve uses the dense one) takes the dense iteration's path: the same
    iterations and stages to the same equilibrium (energy 1e-12, shape 1e-9 L).  Its Solution
    carries the structured Hessian, and an exact warm start from it (a 1% move of the end clamp)
    takes one stage, like the dense one, to the same equilibrium."""
    scene = examples.spatial()
    L = float(scene.strip.length)
    moved = _with_end_moved(scene, np.array([0.01 * L, 0.0, 0.0]))
    dense = js.solve(scene)
    dense_moved = js.solve(moved, init=dense)
    assert dense.span_hessian is None
    monkeypatch.setattr(_plan, "STRUCTURED_MIN_CONTROL", 1)
    sol = js.solve(scene)
    assert sol.span_hessian is not None
    np.testing.assert_allclose(np.asarray(jit(lambda H: H.dense())(sol.span_hessian)), np.asarray(sol.hessian),
                               atol=1e-13 * float(np.max(np.abs(np.asarray(sol.hessian)))))
    moved_sol = js.solve(moved, init=sol)
    for a, b in ((sol, dense), (moved_sol, dense_moved)):
        assert a.converged and b.converged
        for k in ("iterations", "continuation_stages"):
            assert int(a.stats[k]) == int(b.stats[k])
        assert abs(float(a.energy) - float(b.energy)) <= 1e-12 * abs(float(b.energy))
        _, xa, da = a.sample(SAMPLES)
        _, xb, db = b.sample(SAMPLES)
        assert np.max(np.abs(xa - xb)) < 1e-9 * L and np.max(np.abs(da - db)) < 1e-8
    assert int(moved_sol.stats["continuation_stages"]) == 1


def test_warm_start_from_another_width_continues_in_the_width(example_solution):
    """init= a Solution of another width: the continuation starts at init's width (where init is
    an equilibrium) and ramps it with the poses, to the equilibrium the default start reaches."""
    name, scene, sol = example_solution
    # The wider curved band is not resolved at its n_control = 28 (reaction error estimate 2.3e-6):
    # there the solves skip the error estimate (accuracy=None); the test is about the continuation
    # in the width, not about the accuracy of its equilibrium.
    kw = dict(discretisation=examples.EXAMPLE_DISCRETISATION[name])
    if name == "curved":
        kw["accuracy"] = None
    st = scene.strip
    wider = js.Scene(js.Strip(st.length, 1.2 * st.width, st.thickness, st.youngs_modulus, st.poisson_ratio,
                              st.reference_curvature), scene.start, scene.end)
    warm = js.solve(wider, init=sol, **kw)
    cold = js.solve(wider, **kw)
    assert warm.converged and cold.converged
    assert abs(float(warm.energy) - float(cold.energy)) <= 1e-10 * abs(float(cold.energy))
    assert abs(float(warm.energy) - float(sol.energy)) > 1e-6 * abs(float(sol.energy))  # the width mattered
    _, xa, _ = warm.sample(SAMPLES)
    _, xb, _ = cold.sample(SAMPLES)
    assert np.max(np.abs(xa - xb)) < 1e-7 * float(st.length)


# (Jitted, the problem static: op by op the vmapped gradient through the integrator took most of
# the test's time; both examples share the problem and so the programs.)
_integrated_gradients = jit(jax.vmap(grad_and_constraints, in_axes=(None, None, 0, None, None)), static_argnums=0)
_pose_gradients = jit(lambda P, *args: P.pose_gradients(*args), static_argnums=0)


def test_predictor_gradients_without_integrating_equal_the_integrated_ones(example_solution):
    """The continuation's predictor differentiates grad Phi and c in the homotopy parameter at
    fixed unknowns.  ``pose_gradients`` does it through the end conditions in the end pose only
    (no integration); its difference quotient for a move of both clamps and a change of width
    equals that of the gradients through the integrator (``grad_and_constraints``) to the
    quotient's own accuracy."""
    name, scene, sol = example_solution
    P = sol.meta.problem
    data = scene_data(scene)
    z = P.compress(sol.control, data)
    L = float(scene.strip.length)
    st = scene.strip
    moved = js.Scene(js.Strip(st.length, 1.1 * st.width, st.thickness, st.youngs_modulus, st.poisson_ratio,
                              st.reference_curvature),
                     js.Clamp(np.asarray(scene.start.position) + np.array([0.01, 0.0, -0.02]) * L,
                              scene.start.tangent, scene.start.width_direction),
                     js.Clamp(np.asarray(scene.end.position) + np.array([0.02, -0.01, 0.03]) * L,
                              scene.end.tangent, scene.end.width_direction))
    eps = 1e-7
    pair = jit(jax.vmap(lambda h: interpolate_data(data, scene_data(moved), h)))(jnp.array([eps, 0.0]))
    g_ref, c_ref = _integrated_gradients(P, z, pair, sol.multipliers, sol.penalty)
    g, c = _pose_gradients(P, z, sol.multipliers, sol.penalty, sol.constraint_jacobian, pair)
    dg_ref, dg = (g_ref[0] - g_ref[1]) / eps, (g[0] - g[1]) / eps
    assert np.max(np.abs(dg - dg_ref)) <= 1e-7 * np.max(np.abs(dg_ref))
    dc_ref, dc = (c_ref[0] - c_ref[1]) / eps, (c[0] - c[1]) / eps
    assert np.max(np.abs(dc - dc_ref)) <= 1e-9 * np.max(np.abs(dc_ref))


@pytest.mark.slow  # (its own derivative program; test_implicit differentiates in the reference curvature)
def test_warm_start_across_reference_curvature_differentiates_through_the_integrator():
    """A warm start from a Solution of another dimensionless reference curvature kappa_g0 L
    changes the end transform along the homotopy, which ``pose_gradients`` does not see: solve
    then takes the integrating predictor (``SolverOptions.pose_predictor`` off) and reaches the equilibrium of the
    default start."""
    scene = examples.curved()
    disc = examples.EXAMPLE_DISCRETISATION["curved"]
    st = scene.strip
    sol = js.solve(scene, discretisation=disc)
    assert not _plan.curvature_changes(scene, None) and not _plan.curvature_changes(scene, sol)
    bent = js.Scene(js.Strip(st.length, st.width, st.thickness, st.youngs_modulus, st.poisson_ratio,
                             1.05 * st.reference_curvature), scene.start, scene.end)
    assert _plan.curvature_changes(bent, sol)
    # The band with 5% more reference curvature lies within 5% of its edge of regression (margin
    # 0.048) and is not resolved at n_control = 28 (reaction error estimate 3.8e-5): its solves skip
    # the error estimate (accuracy=None); the test is about the warm start's predictor, not about
    # the accuracy of the equilibrium.
    longer = js.Scene(js.Strip(1.01 * st.length, st.width, st.thickness, st.youngs_modulus, st.poisson_ratio,
                               st.reference_curvature), scene.start, scene.end)
    assert _plan.curvature_changes(longer, sol)  # (kappa_g0 L, dimensionless)
    seen = []  # traced: a curvature without a value may change
    jax.eval_shape(lambda k: seen.append(_plan.curvature_changes(dataclasses.replace(
        scene, strip=dataclasses.replace(st, reference_curvature=k)), sol)) or k, 1.0)
    assert seen == [True]
    warm = js.solve(bent, init=sol, discretisation=disc, accuracy=None)
    cold = js.solve(bent, discretisation=disc, accuracy=None)
    assert warm.converged and cold.converged
    assert abs(float(warm.energy) - float(cold.energy)) <= 1e-10 * abs(float(cold.energy))
    _, xa, _ = warm.sample(SAMPLES)
    _, xb, _ = cold.sample(SAMPLES)
    assert np.max(np.abs(xa - xb)) < 1e-7 * float(st.length)


def test_3d_examples_meet_the_constraints(example_solution):
    name, scene, sol = example_solution
    st = sol.stats
    assert st["max_constraint_violation"] < 1e-6, (name, st)
    assert st["clamp_closure"] < 1e-9
    assert st["regularity_margin"] > 0.05
    assert st["hessian_min_eigenvalue"] > 0  # a strict local minimum of the augmented Lagrangian
    # the end of the sampled strip is the end clamp
    s, x, d = sol.sample(SAMPLES)
    assert np.allclose(np.asarray(x)[-1], np.asarray(scene.end.position), atol=1e-9 * float(scene.strip.length))
    # reactions balance: forces opposite, moments about the origin opposite
    r = sol.reactions
    f0, f1 = np.asarray(r.start.force), np.asarray(r.end.force)
    m0 = np.asarray(r.start.moment) + np.cross(np.asarray(scene.start.position), f0)
    m1 = np.asarray(r.end.moment) + np.cross(np.asarray(scene.end.position), f1)
    scale_f = np.linalg.norm(f1) + 1e-300
    assert np.linalg.norm(f0 + f1) < 1e-8 * scale_f
    assert np.linalg.norm(m0 + m1) < 1e-8 * (np.linalg.norm(m1) + scale_f * float(scene.strip.length))


def test_3d_examples_are_isometric_to_the_flat_strip(example_solution):
    """Mesh the returned surface at (s_i, v_j) and the flat strip (centre line of curvature kg0,
    the same ruling field d0(s)) at the same parameters: every edge and diagonal has the same
    length to 1e-5 relative (the chords differ from the geodesic lengths only at O(h^2))."""
    name, scene, sol = example_solution
    n_len, n_w = 2001, 5
    s, v, X = sol.surface(n_len, n_w)
    s, v, X = np.asarray(s), np.asarray(v), np.asarray(X)
    d0 = np.asarray(sol.fields(n_len)["d0"])
    k = float(scene.strip.reference_curvature)
    if abs(k) > 0:
        gf = np.stack([np.sin(k * s) / k, (1 - np.cos(k * s)) / k, 0 * s], 1)
    else:
        gf = np.stack([s, 0 * s, 0 * s], 1)
    tf = np.stack([np.cos(k * s), np.sin(k * s), 0 * s], 1)
    ef = np.stack([-np.sin(k * s), np.cos(k * s), 0 * s], 1)
    df = d0[:, None] * tf + ef
    Y = gf[:, None, :] + v[None, :, None] * df[:, None, :]

    def edges(Z):
        return [np.linalg.norm(Z[1:, :] - Z[:-1, :], axis=-1), np.linalg.norm(Z[:, 1:] - Z[:, :-1], axis=-1),
                np.linalg.norm(Z[1:, 1:] - Z[:-1, :-1], axis=-1), np.linalg.norm(Z[1:, :-1] - Z[:-1, 1:], axis=-1)]

    worst = max(np.max(np.abs(a - b) / b) for a, b in zip(edges(X), edges(Y)))
    assert worst < 1e-5, (name, worst)


def test_sampling_and_a_solve_without_the_estimate_compile_no_new_solve(example_solution):
    """sample(n) and fields(n) for every n up to 128 run one compiled evaluation program, and
    their values at the n points are the formulation's evaluation at exactly those points (not
    padded); a solve with accuracy=None after the default solve runs the continuation loop that
    solve compiled (only the end of the solve differs) and reaches the same equilibrium."""
    from jaxstrip import _solution

    name, scene, sol = example_solution
    sol.sample(2)
    programs = _solution._along._cache_size()
    got = {n: sol.sample(n) for n in (3, 11, 101, 128)}
    fields = sol.fields(57)
    assert _solution._along._cache_size() == programs
    problem, data, L = sol.meta.problem, scene_data(scene), float(scene.strip.length)
    # (The reference: the formulation's evaluation at exactly the n points, jitted.)
    reference = jax.jit(lambda c, d, t: problem.evaluate_along(c, d, t)[1])
    for n, (s, x, d) in got.items():
        assert s.shape == (n,) and x.shape == (n, 3) and d.shape == (n, 3)
    ev = reference(sol.control, data, jnp.linspace(0.0, 1.0, 11))
    np.testing.assert_allclose(np.asarray(got[11][1]), np.asarray(scene.start.position) + L * np.asarray(ev["position"]),
                               rtol=0, atol=1e-14 * L)
    np.testing.assert_allclose(np.asarray(got[11][2]), np.asarray(ev["director"]), rtol=0, atol=1e-13)
    ev = reference(sol.control, data, jnp.linspace(0.0, 1.0, 57))
    for key in ("kappa_n", "tau_g", "d0", "sigma"):
        np.testing.assert_allclose(np.asarray(fields[key]), np.asarray(ev[key]), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="positive integer"):
        sol.sample(0)
    # The solve without the estimate: the default solve's loop executables, a program of its own
    # only for the end of the solve.
    p = _plan.plan(scene, discretisation=examples.EXAMPLE_DISCRETISATION[name])
    start = _solve._compiled(p.problem, p.opts)._start
    loops = len(start.programs)
    assert loops >= 1
    bare = js.solve(scene, discretisation=examples.EXAMPLE_DISCRETISATION[name], accuracy=None)
    assert _solve._compiled(p.problem, dataclasses.replace(p.opts, estimate=False))._start is start
    assert len(start.programs) == loops
    assert bare.converged and math.isnan(float(bare.stats["energy_error_estimate"]))
    assert float(bare.energy) == float(sol.energy)


@pytest.mark.slow
def test_3d_energy_converges_under_refinement():
    """Example 2's energy at n = 16, 24 against n = 32: the error falls at least 4-fold
    (docs/convergence.md has the full table and the observed order)."""
    scene = examples.spatial()
    E = {n: float(js.solve(scene, discretisation=js.Discretisation(n)).energy) for n in (16, 24, 32)}
    e16 = abs(E[16] - E[32]) / E[32]
    e24 = abs(E[24] - E[32]) / E[32]
    assert e24 < e16 / 4, E
    assert e24 < 1e-4, E


def test_darboux_derivatives_match_finite_differences():
    """Gradient, Hessian (of the Lagrangian, as the solver uses it) and constraint Jacobian of
    the Darboux functional against central differences at a generic 3D state."""
    scene = examples.curved()
    data = scene_data(scene)
    P = make_darboux_problem(js.Discretisation(12), js.Model())
    rng = np.random.default_rng(3)
    z = jnp.asarray(np.concatenate([0.6 + 0.2 * rng.standard_normal(P.n), 0.2 * rng.standard_normal(P.n_free - P.n)]))
    lam = jnp.asarray(rng.standard_normal(6))
    # Jitted once each (op-by-op evaluation of the second derivatives takes a minute).
    L = jit(lambda zz: P.lagrangian(zz, data, lam))
    grad = jit(jax.grad(lambda zz: P.lagrangian(zz, data, lam)))
    cons = jit(lambda zz: P.constraints(zz, data))
    H, C = (np.asarray(a) for a in jit(P.hessian_and_jacobian)(z, data, lam, 0.0))
    g = np.asarray(grad(z))
    eps = 1e-5
    for j in range(0, P.n_free, 3):
        e = np.zeros(P.n_free)
        e[j] = eps
        fd_g = (float(L(z + e)) - float(L(z - e))) / (2 * eps)
        assert abs(fd_g - g[j]) < 1e-6 * max(1.0, abs(g[j]))
        fd_H = (np.asarray(grad(z + e)) - np.asarray(grad(z - e))) / (2 * eps)
        assert np.max(np.abs(fd_H - H[:, j])) < 1e-5 * max(1.0, np.max(np.abs(H[:, j])))
        fd_C = (np.asarray(cons(z + e)) - np.asarray(cons(z - e))) / (2 * eps)
        assert np.max(np.abs(fd_C - C[:, j])) < 1e-7 * max(1.0, np.max(np.abs(C[:, j])))


# (Fixed rulings and load control, a compilation of the autodiff reference each, in the slow set:
# the default run keeps the free clamped case, which has every term but the load potential's.)
# (Graded knots with a kink and an extra knot: spans of unequal length whose control values do
# not follow one another at the kink, where the per-span assembly must still find each span's.)
_NONUNIFORM = js.Discretisation(12, grading=0.4, kinks=(0.5,), extra_knots=(0.3,))


@pytest.mark.parametrize("clamp_ruling,loaded,disc", [
    ("free", False, js.Discretisation(9)), pytest.param("fixed", False, js.Discretisation(9), marks=pytest.mark.slow),
    pytest.param("free", True, js.Discretisation(9), marks=pytest.mark.slow),
    pytest.param("free", False, _NONUNIFORM, marks=pytest.mark.slow)])
def test_structured_end_hessian_equals_autodiff(clamp_ruling, loaded, disc):
    """The solver's Hessian of the Lagrangian (end conditions and energy assembled from per-span
    blocks and prefix sums, ``DarbouxProblem.end_derivatives``) equals plain autodiff through the
    whole integrator to round-off, with the end Jacobian and conditions; on a curved band
    (kg0 != 0), with fixed clamp rulings, under load control (the load potential's curvature) and
    on graded knots with a kink and an extra knot."""
    scene = examples.curved()
    if loaded:
        scene = dataclasses.replace(scene, end_force=np.array([0.4, -0.3, 0.2]))
    data = scene_data(scene)
    # 9 control values (4 knot spans, 16 steps): the prefix sums span several steps, and the
    # autodiff reference through the integrator compiles in half the time of 12.
    P = make_darboux_problem(disc, js.Model(clamp_ruling=clamp_ruling), loaded=loaded)
    rng = np.random.default_rng(5)
    z = jnp.asarray(np.concatenate([0.6 + 0.3 * rng.standard_normal(P.n), 0.1 * rng.standard_normal(P.n_free - P.n)]))
    lam = jnp.asarray(rng.standard_normal(P.n_constraints))
    # The package's terms in one program, the autodiff references in another (conftest.jit; op by
    # op, end_derivatives alone took 20 s).
    def package(z):
        return (P.hessian_and_jacobian(z, data, lam, 2.0), P.end_derivatives(z, data, lam)[0], P.constraints(z, data),
                P.derivatives(z, data, lam, 2.0), P.objective(z, data, lam, 2.0))

    def autodiff(z):
        return P.autodiff_hessian_and_jacobian(z, data, lam, 2.0), jax.grad(P.objective)(z, data, lam, 2.0)

    (H, C), c, constraints, (g, c2, H2, C2), objective = jit(package)(z)
    (Ha, Ca), ga = jit(autodiff)(z)
    assert np.all(np.isfinite(np.asarray(Ha)))
    assert np.max(np.abs(H - Ha)) < 1e-12 * np.max(np.abs(Ha))
    assert np.max(np.abs(C - Ca)) < 1e-13
    assert np.max(np.abs(c - constraints)) < 1e-14
    # The Newton loop's one-pass derivatives: the gradient of the augmented Lagrangian from the
    # end Jacobian, against reverse mode through the integrator.
    assert np.isfinite(float(objective))
    assert np.max(np.abs(g - ga)) < 1e-13 * np.max(np.abs(ga))
    assert np.max(np.abs(H2 - H)) < 1e-14 * np.max(np.abs(H)) and np.max(np.abs(C2 - C)) < 1e-14
    assert np.max(np.abs(c2 - c)) < 1e-14


@pytest.mark.slow  # two compilations of the full model with fixed rulings (about a minute)
def test_fixed_clamp_rulings():
    """clamp_ruling="fixed" (d0 = 0 at the clamps): the planar example is unchanged (planar
    states have d0 = 0), and on a helix, pinning the rulings can only stiffen the strip: its
    energy is at least the free one (3.125 B/L), and close to it (a boundary layer at each end)."""
    fixed = js.Model(clamp_ruling="fixed")
    scene = examples.planar()
    B = float(scene.strip.bending_stiffness)
    free_sol = js.solve(scene, model=js.Model())  # the full model both times (not the planar reduction)
    fixed_sol = js.solve(scene, model=fixed)
    assert abs(float(fixed_sol.energy) - float(free_sol.energy)) < 1e-10 * float(free_sol.energy)
    helix, _ = _helix_scene(2.0, 0.5)
    sol = js.solve(helix, model=fixed)
    E = float(sol.energy) / B
    assert 3.125 < E < 3.125 * 1.1, E
    f = sol.fields(11)
    assert abs(float(f["d0"][0])) < 1e-12 and abs(float(f["d0"][-1])) < 1e-12


@pytest.mark.slow  # (a path of its own and the default solve: several compilations)
def test_three_quarter_twist_from_the_default_start_is_the_path_equilibrium():
    """A twist by 3 pi / 4 (end pulled in by 0.3 L; a cell of the stability map): from the default
    start the solve converges on the end clamp (end frame within 1e-9 rad), on the equilibrium
    that a quasi-static path reaches by twisting the end in steps of pi / 8 from an untwisted
    strip.  With the end condition vee(skew(R)), which is 0 for a half turn, it converges on a
    strip whose end frame is turned by pi against the clamp, caught only by the independent end
    check; the quaternion end condition vanishes only at the identity."""
    strip = examples.spatial().strip
    L = float(strip.length)
    start = js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])

    def end(a):
        return js.Clamp([0.7 * L, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, math.cos(a), math.sin(a)])

    # The smallest n_control (from the default 24 up) at which the solve and every pose of the
    # path are resolved at the default accuracy: at 24 the reactions' error estimate of this solve
    # is 2.5e-6, at 25 the largest over the solve and the path 4.7e-7 (even numbers of control
    # values resolve these shapes less well: 6.3e-6 at the path's first pose at 28).
    disc = js.Discretisation(n_control=25)
    sol = js.solve(js.Scene(strip, start, end(0.75 * math.pi)), model=js.Model(), discretisation=disc)
    assert sol.converged and float(sol.stats["end_pose_error"]) < 1e-9
    p = js.path(js.Scene(strip, start, end(0.0)), [end(k * math.pi / 8) for k in range(1, 7)], model=js.Model(),
                discretisation=disc)
    assert p.completed
    ref = p.solutions[-1]
    B = float(np.asarray(strip.bending_stiffness))
    assert abs(float(sol.energy) - float(ref.energy)) <= 1e-9 * float(ref.energy)
    assert float(sol.energy) > 0.5 * B / L  # twisted, not the untwisted arc it starts from
    _, xa, da = sol.sample(SAMPLES)
    _, xb, db = ref.sample(SAMPLES)
    assert np.max(np.abs(xa - xb)) < 1e-6 * L and np.max(np.abs(da - db)) < 1e-6
    assert bool(sol.stats["stable"]) and bool(ref.stats["stable"])


def test_hessian_diagnostics_on_access_equal_an_independent_dense_evaluation(example_solution):
    """The Newton solve leaves the Hessian diagnostics out of its compiled program and
    ``Solution.stats`` evaluates them on first access, from the returned Hessian and Jacobian.
    Reference: NumPy / SciPy on the same matrices (Jacobi-scaled spectrum, null space of C by
    SVD, the generalised eigenproblem against the fields' metric).  A second access reuses the
    first; a batch of Solutions (``sweep``) evaluates them per member."""
    import scipy.linalg

    name, scene, sol = example_solution
    assert not any(k in sol.diagnostics for k in js.Solution.HESSIAN_STATS)
    stats = sol.stats
    H, C = np.asarray(sol.hessian), np.asarray(sol.constraint_jacobian)
    D = np.sqrt(np.abs(np.diag(H)))
    eig = np.linalg.eigvalsh(H / np.outer(D, D))
    cond = np.max(np.abs(eig)) / np.min(np.abs(eig))
    _, sv, Vt = np.linalg.svd(C)
    Z = Vt[C.shape[0]:].T
    red = np.linalg.eigvalsh(Z.T @ H @ Z)
    M = sol.meta.problem.metric()
    lam = scipy.linalg.eigh(Z.T @ H @ Z, Z.T @ M @ Z, eigvals_only=True)[0]
    assert abs(float(stats["hessian_condition"]) / cond - 1) < 1e-8
    assert abs(float(stats["hessian_min_eigenvalue"]) - eig[0]) < 1e-9 * np.max(np.abs(eig))
    assert abs(float(stats["reduced_condition"]) / (np.max(np.abs(red)) / np.min(np.abs(red))) - 1) < 1e-8
    assert abs(float(stats["clamp_jacobian_condition"]) / (sv[0] / sv[-1]) - 1) < 1e-10
    assert abs(float(stats["stability_eigenvalue"]) / lam - 1) < 1e-8
    assert bool(stats["stable"]) == (lam > 0) and not bool(stats["singular"])
    # (Evaluated once per Solution.)
    assert sol.stats["hessian_condition"] is stats["hessian_condition"]
    # A batch (as ``sweep`` and ``jax.vmap`` return them): per member, as for its own Solution.
    L = float(scene.strip.length)
    # (The curved band's moved members are not resolved at its n_control = 28, reaction error
    # estimates 1.7e-6 and 2.7e-6: there they skip the error estimate, accuracy=None; the batch's
    # diagnostics are the question here, not the members' accuracy.)
    kw = dict(discretisation=examples.EXAMPLE_DISCRETISATION[name])
    if name == "curved":
        kw["accuracy"] = None
    members = [js.solve(_with_end_moved(scene, np.array([0.0, 0.0, f * L])), init=sol, **kw) for f in (0.002, 0.004)]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *members)
    for k in ("hessian_condition", "stability_eigenvalue", "stable"):
        assert np.shape(batch.stats[k]) == (2,)
        for i, one in enumerate(members):
            assert abs(float(batch.stats[k][i]) - float(one.stats[k])) <= 1e-10 * abs(float(one.stats[k]))


def test_warm_start_after_a_small_move_along_the_end_tangent_of_the_curved_band():
    """A move of 1e-5 L along y (the curved band's end tangent is mostly +y) is a small change
    of the equilibrium, and the warm start must take it in a Newton step or two.  It needs the
    KKT iteration's merit penalty chosen per step: without that the KKT step ascends the soft
    merit function, and the primal fallback keeps the gradient at 4e-4 for 60 steps in every
    continuation stage (continuation failed).  References: the default start's solve of the
    moved scene (another path), and the end reaction, whose y component is the derivative of the
    equilibrium energy in the end clamp's y position (central difference of the two moves)."""
    scene = examples.curved()
    disc = examples.EXAMPLE_DISCRETISATION["curved"]
    sol = js.solve(scene, discretisation=disc)
    L = float(scene.strip.length)
    delta = 1e-5 * L
    moved = {}
    for sign in (1.0, -1.0):
        target = _with_end_moved(scene, np.array([0.0, sign * delta, 0.0]))
        warm = js.solve(target, init=sol, discretisation=disc)
        assert int(warm.stats["iterations"]) <= 2 and int(warm.stats["continuation_stages"]) == 1
        cold = js.solve(target, discretisation=disc)
        assert abs(float(warm.energy) / float(cold.energy) - 1.0) < 1e-10
        moved[sign] = float(warm.energy)
    force_y = (moved[1.0] - moved[-1.0]) / (2 * delta)
    assert abs(force_y / float(sol.reactions.end.force[1]) - 1.0) < 1e-5


@pytest.mark.parametrize("shortening", [0.5, 0.7])
def test_full_model_follows_pure_end_shortening_to_the_elastica(shortening):
    """Pure end shortening by half the length and more, solved by the full model (not the planar
    reduction that js.solve picks for planar scenes): the first clamped buckling mode of the
    elastica (SciPy shooting, ``jaxstrip.reference``), planar.  Without the KKT iteration's merit
    penalty chosen per step these solves fail (continuation failed: the stall described in
    ``test_warm_start_after_a_small_move_along_the_end_tangent_of_the_curved_band``)."""
    from jaxstrip.reference import clamped_elastica

    strip = examples.planar().strip
    B = float(strip.bending_stiffness)
    scene = js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]),
                     js.Clamp([1.0 - shortening, 0, 0], [1, 0, 0], [0, 1, 0]))
    sol = js.solve(scene, model=js.Model())
    assert sol.stats["formulation"] == "darboux" and bool(sol.stats["stable"])
    ref = clamped_elastica(1.0 - shortening, 0.0, 0.0, guess=(-0.5, -4 * math.pi**2, 0.0), steps=20)
    assert abs(float(sol.energy) / B / ref.energy - 1.0) < 1e-8
    F = np.asarray(sol.reactions.end.force)[[0, 2]] / B
    assert np.max(np.abs(F - ref.force)) < 1e-6 * np.linalg.norm(ref.force)
    _, x, _ = sol.sample(SAMPLES)
    assert np.max(np.abs(np.asarray(x)[:, 1])) < 1e-9 and np.max(np.abs(np.asarray(x)[:, 2])) > 0.2


def test_a_continuation_stopped_at_the_edge_of_regression_says_so():
    """The curved band's end clamp moved by 1% of L along -y: on the way the band's regularity
    variable approaches 1 (its edge of regression), the Newton corrector slows down and the
    continuation gives up.  The result says where it stopped (RESULTS.edge_of_regression, not a
    fold), from the warm start and from the default start, and nothing is presented as an
    equilibrium."""
    scene = examples.curved()
    disc = examples.EXAMPLE_DISCRETISATION["curved"]
    L = float(scene.strip.length)
    moved = _with_end_moved(scene, np.array([0.0, -0.01 * L, 0.0]))
    for sol in (js.solve(moved, init=js.solve(scene, discretisation=disc), discretisation=disc, throw=False),
                js.solve(moved, discretisation=disc, throw=False)):
        assert not sol.converged and int(sol.result) == int(js.RESULTS.edge_of_regression)
        assert "edge of regression" in sol.reason
        assert float(sol.stats["regularity_margin"]) < _solve.EDGE_MARGIN
        with pytest.raises(js.SolveError, match="edge of regression"):
            sol.sample(11)
    with pytest.raises(js.SolveError, match="edge of regression"):
        js.solve(moved, discretisation=disc)
