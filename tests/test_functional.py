"""The discrete functional: the B-spline tables against SciPy, its derivatives against finite
differences, the assembled Hessian and constraint Jacobian against automatic differentiation, the
width term, and the exact helix."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip._energy import point_quantities_batched, local_values, wunderlich_V
from jaxstrip._problem import SceneData, make_problem
from jaxstrip._basis import _design, clamped_uniform_knots, make_basis

from conftest import jit


def _planar_data():
    c = math.sqrt(0.5)
    return SceneData(jnp.array(0.05), jnp.array(0.0), jnp.zeros(3), jnp.array([1.0, 0, 0]),
                     jnp.array([0, 1.0, 0]), jnp.array([0.7, 0, 0.05]), jnp.array([c, 0, c]),
                     jnp.array([0, 1.0, 0]))


@pytest.fixture(scope="module")
def setup():
    problem = make_problem(js.Discretisation(12, 5, 6), js.Model(formulation="local"))
    data = _planar_data()
    (G, E, d0), _ = problem.stress_free(data)
    rng = np.random.default_rng(1)
    z = problem.compress((G, E, d0), data) + 0.003 * rng.standard_normal(problem.n_free)
    lam = jnp.asarray(rng.standard_normal(problem.n_constraints))
    return problem, data, z, lam, 30.0


@pytest.fixture(scope="module")
def assembled(setup):
    """The assembled Hessian and constraint Jacobian at the test state, and ``problem.hessian``
    there (one program, shared by the tests below)."""
    problem, data, z, lam, mu = setup
    return jit(lambda z: (*problem.hessian_and_jacobian(z, data, lam, mu), problem.hessian(z, data, lam, mu)))(z)


@pytest.fixture(scope="module")
def gradient(setup):
    """The objective's gradient, jitted once (conftest.jit) for the tests below."""
    return jit(jax.grad(setup[0].objective))


@pytest.mark.parametrize("n,p,grading,kinks,jumps,extra", [
    (20, 5, 0.0, (), (), ()), (24, 5, 0.0, (0.37,), (), ()), (16, 3, 0.4, (), (), ()),
    (30, 5, 0.0, (0.3, 0.6), (0.45,), ()), (12, 7, 0.0, (), (), ()),
    (28, 5, 0.0, (), (), (0.14, 0.141, 0.145, 0.16)), (30, 5, 0.3, (0.6,), (), (0.2, 0.21))])
def test_bspline_tables_equal_scipy(n, p, grading, kinks, jumps, extra):
    """The basis tables (values and derivatives 1 to 4, Cox-de Boor) equal
    scipy.interpolate.BSpline's to round-off: on uniform and graded knots, at kinks (multiplicity
    p), jumps (p + 1, right-continuous) and extra simple knots, at the knots themselves and
    beyond both ends (the end pieces extrapolated).  The extra knots are in the knot vector once
    each, with the other spans uniform (or graded) between them."""
    from scipy.interpolate import BSpline

    t = clamped_uniform_knots(n, p, grading, kinks, jumps, extra)
    for k in extra:
        assert np.count_nonzero(t == k) == 1
    u = np.concatenate([np.linspace(-0.1, 1.1, 241), t, [0.0, 1.0]])
    for nu in range(5):
        ref = BSpline(t, np.eye(len(t) - p - 1), p, extrapolate=True)(u, nu=nu)
        np.testing.assert_allclose(_design(t, p, u, nu), ref, rtol=0, atol=1e-14 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("disc", [js.Discretisation(n_control=20), js.Discretisation(n_control=24, kinks=(0.37,)),
                                  js.Discretisation(n_control=20, grading=0.4),
                                  js.Discretisation(n_control=28, extra_knots=(0.14, 0.141, 0.145, 0.16)),
                                  js.Discretisation(n_control=30, grading=0.3, kinks=(0.6,), extra_knots=(0.2, 0.21))])
def test_refinement_halves_every_span_and_its_prolongation_is_exact(disc):
    """``refined`` (the error estimate's and the twist map's finer discretisation) halves every
    knot span: its breakpoints are the coarse ones and their midpoints (the grading's smooth map
    keeps the coarse breaks), kinks, jumps and extra knots with their multiplicities; and the
    prolongation P reproduces every coarse spline exactly (knot insertion), checked with
    scipy's B-splines at 2001 points."""
    from scipy.interpolate import BSpline

    from jaxstrip._basis import knot_layout
    from jaxstrip._resolution import prolongation, refined

    fine = refined(disc)
    p = disc.degree
    knots, bounds, _ = knot_layout(disc.n_control, p, disc.grading, disc.kinks, disc.jumps, disc.extra_knots)
    fknots, fbounds, _ = knot_layout(fine.n_control, p, fine.grading, fine.kinks, fine.jumps, fine.extra_knots)
    assert len(fbounds) == 2 * len(bounds) - 1
    np.testing.assert_allclose(fbounds[::2], bounds, rtol=0, atol=1e-15)
    for k in set(knots[p + 1:-p - 1]):
        assert np.count_nonzero(fknots == k) == np.count_nonzero(knots == k)
    c = np.sin(3.0 * np.arange(disc.n_control)) + np.arange(disc.n_control) / disc.n_control
    u = np.linspace(0.0, 1.0, 2001)
    coarse = BSpline(knots, c, p)(u)
    refined_values = BSpline(fknots, prolongation(disc) @ c, p)(u)
    np.testing.assert_allclose(refined_values, coarse, rtol=0, atol=1e-13)


def test_wunderlich_width_term():
    x = jnp.array([0.0, 1e-3, 9.9e-3, 1.01e-2, 0.3, -0.7, 0.999])
    exact = np.array([1.0] + [math.atanh(v) / v for v in np.asarray(x)[1:]])
    assert np.allclose(np.asarray(wunderlich_V(x)), exact, rtol=1e-14, atol=0)
    dV = jax.vmap(jax.grad(wunderlich_V))(x)
    # V'(x) = (x/(1-x^2) - artanh x) / x^2, with V'(0) = 0 and V'' (0) = 2/3.
    ref = [0.0] + [(v / (1 - v * v) - math.atanh(v)) / v**2 for v in np.asarray(x)[1:]]
    assert np.allclose(np.asarray(dV), ref, rtol=1e-8, atol=1e-12)
    assert abs(float(jax.grad(jax.grad(wunderlich_V))(0.0)) - 2.0 / 3.0) < 1e-14
    assert np.all(np.isinf(np.asarray(wunderlich_V(jnp.array([1.0, -1.0, 1.5])))))


def test_gradient_matches_central_differences(setup, gradient):
    """(The objective and its gradient jitted: op by op each evaluation took seconds.)"""
    problem, data, z, lam, mu = setup
    f = jit(lambda z: problem.objective(z, data, lam, mu))
    g = np.asarray(gradient(z, data, lam, mu))
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = rng.standard_normal(z.shape)
        h = 1e-6
        fd = (float(f(z + h * v)) - float(f(z - h * v))) / (2 * h)
        assert abs(fd - g @ v) <= 1e-6 * max(abs(fd), 1.0)


def test_assembled_hessian_matches_autodiff_and_differences(setup, assembled, gradient):
    problem, data, z, lam, mu = setup
    H, C, _ = assembled
    H_ad = jit(jax.hessian(problem.objective))(z, data, lam, mu)
    assert np.max(np.abs(H - H_ad)) <= 1e-11 * np.max(np.abs(H_ad))
    C_ad = jit(jax.jacfwd(problem.constraints))(z, data)
    assert np.max(np.abs(C - C_ad)) <= 1e-12 * np.max(np.abs(C_ad))
    grad = gradient
    v = np.random.default_rng(3).standard_normal(z.shape)
    h = 1e-6
    fd = (grad(z + h * v, data, lam, mu) - grad(z - h * v, data, lam, mu)) / (2 * h)
    assert np.max(np.abs(fd - H @ v)) <= 1e-5 * np.max(np.abs(H @ v))


def test_hessian_is_banded(setup, assembled):
    """Every density depends only on its own point: in the interleaved layout the Hessian of the
    free unknowns couples control values at most p indices apart (plus the two tangent lengths)."""
    problem, data, z, lam, mu = setup
    H = np.asarray(assembled[2])
    assert H.shape == (problem.n_free, problem.n_free)
    # Map each free unknown to its control index.
    ctrl = problem.gather_idx[:, 0] // 7
    p = problem.disc.degree
    far = np.abs(ctrl[:, None] - ctrl[None, :]) > 2 * p  # constraint rows span 2p
    assert np.all(H[far] == 0.0)


def test_helix_energy_converges_at_the_predicted_rate():
    """A circular helix with its rectifying developable (e = binormal, d0 = tau/kappa constant,
    kappa_g = 0, d0' = 0, so V = 1) has energy (kappa^2 + tau^2)^2 / kappa^2 / 2 in units of B / L
    (D (b/2) L (kappa^2 + tau^2)^2 / kappa^2 in dimensional form).  Fitting gamma and E by least
    squares with degree p, the energy error is dominated by kappa_n = t'.eta, whose fit error is
    O(h^(p-1)); it enters the energy linearly, but its projection is orthogonal to the spline
    space, so we claim (and observe) at least order p - 1."""
    kappa, tau = 2.0, 1.0
    c = math.sqrt(kappa**2 + tau**2)
    a, bpitch = kappa / c**2, tau / c**2  # radius and pitch/(2 pi) of the helix
    exact = 0.5 * (kappa**2 + tau**2) ** 2 / kappa**2
    p = 5
    errors, hs = [], []
    # (Jitted, one compile per n: op by op the point quantities took 1.8 s per n, jitted 0.4 s.)
    quantities = jit(lambda values, G, E, d0: point_quantities_batched(local_values(values, G, E, d0), 0.05, 0.0,
                                                                       "wunderlich"))
    for n in (10, 14, 20, 28):
        basis = make_basis(n, p, p + 1)
        u = basis.u
        s = u  # unit speed in u
        th = c * s
        pts = np.stack([a * np.cos(th), a * np.sin(th), bpitch * th], 1)
        T = np.stack([-a * c * np.sin(th), a * c * np.cos(th), bpitch * c * np.ones_like(th)], 1)
        N = np.stack([-np.cos(th), -np.sin(th), 0 * th], 1)
        Bn = np.cross(T, N)
        B0 = basis.values[0]
        G = np.linalg.lstsq(B0, pts, rcond=None)[0]
        E = np.linalg.lstsq(B0, Bn, rcond=None)[0]
        d0 = np.full(n, tau / kappa)
        pq = quantities(basis.values, jnp.asarray(G), jnp.asarray(E), jnp.asarray(d0))
        energy = float(np.dot(basis.weight, pq["energy"]))
        errors.append(abs(energy - exact) / exact)
        hs.append(1.0 / (n - p))
        dev = np.max(np.abs(np.asarray(pq["dev"])))
    rates = np.diff(np.log(errors)) / np.diff(np.log(hs))
    assert errors[-1] < 1e-5
    assert np.min(rates) >= p - 1 - 0.3, (errors, rates)
    assert dev < 1e-4  # the developability residual of the fitted helix vanishes with h too
