r"""Load control (a dead force on the end clamp) and the clamped Euler column, against closed forms.

The column: start clamp at the origin (tangent +x, width +y), end clamp at (L, 0, 0) with the same
frame, sliding along x under the dead force F = (-P, 0, 0).  B = D b.  Independently of jaxstrip:

* Before buckling the straight strip is the equilibrium, with zero bending energy.  Its second
  variation on the remaining end conditions is K - P M (K from the bending energy, M from the
  load's work, both fixed at the straight state), singular first at the clamped-clamped Euler
  load P_cr = 4 pi^2 B / L^2.
* After buckling the first (symmetric) mode is the inflectional elastica theta'' + (P/B) sin theta
  = 0 with theta(0) = theta(L) = 0: with k = sin(alpha / 2) (alpha the largest tangent angle) and
  m = k^2, sqrt(P / B) L = 4 K(m) (four quarter waves), and from theta' = 2 sqrt(P/B) k cos(phi),
  sin(theta / 2) = k sin(phi), ds = dphi / (sqrt(P/B) sqrt(1 - m sin^2 phi)):

      chord  = L (2 E(m) / K(m) - 1),      height (at s = L/2) = k L / K(m),
      energy = (B / 2) int theta'^2 ds = 32 B K(m) (E(m) - (1 - m) K(m)) / L.

  ``test_closed_form`` checks these by integrating the ODE (DOP853), not from the formulas.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

import jaxstrip as js
from jaxstrip import examples



STRIP = examples.planar().strip  # L = 1, b = 0.1
L = float(STRIP.length)
B = float(STRIP.bending_stiffness)
P_CR = 4 * math.pi**2 * B / L**2
START = js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
END = js.Clamp([L, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def column(ratio):
    return js.Scene(STRIP, START, END, end_force=[-ratio * P_CR, 0.0, 0.0])


def closed_form(P):
    """The first clamped-clamped buckling mode under the end load P (elliptic integrals)."""
    lam = math.sqrt(P / B)
    m = brentq(lambda m: 4.0 * ellipk(m) - lam * L, 1e-16, 1.0 - 1e-16, xtol=1e-15, rtol=1e-15)
    K, E = ellipk(m), ellipe(m)
    return dict(m=m, chord=L * (2.0 * E / K - 1.0), height=math.sqrt(m) * L / K,
                energy=32.0 * B * K * (E - (1.0 - m) * K) / L)


def test_closed_form():
    """The closed form against the elastica ODE integrated from the start clamp: it returns to
    theta = 0 at s = L with the chord, mid-height and bending energy of the formulas."""
    for ratio in (1.2, 1.5):
        P = ratio * P_CR
        ref = closed_form(P)
        lam = math.sqrt(P / B)

        def rhs(s, y):  # theta, theta', x, z, energy
            return [y[1], -lam**2 * math.sin(y[0]), math.cos(y[0]), math.sin(y[0]), 0.5 * B * y[1] ** 2]

        ode = solve_ivp(rhs, (0.0, L), [0.0, 2.0 * lam * math.sqrt(ref["m"]), 0.0, 0.0, 0.0],
                        method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True)
        theta, _, x, z, energy = ode.y[:, -1]
        assert abs(theta) < 1e-11 and abs(z) < 1e-11
        assert abs(x / ref["chord"] - 1) < 1e-11
        assert abs(energy / ref["energy"] - 1) < 1e-11
        assert abs(ode.sol(0.5 * L)[3] / ref["height"] - 1) < 1e-11


# ------------------------------------------------------------------ the planar reduction


@pytest.fixture(scope="module")
def planar():
    """Default solves (the planar reduction) before and after the buckling load."""
    return {r: js.solve(column(r)) for r in (0.5, 0.9, 1.2, 1.5)}


def _restricted(H, C, tol=1e-9):
    """Orthonormal basis Z of the null space of C (rank-revealing: a flat strip's end conditions
    in the full model lose rank) and Z^T H Z."""
    u, sv, vt = np.linalg.svd(C, full_matrices=True)
    rank = int(np.sum(sv > tol * sv[0]))
    Z = vt[rank:].T
    return Z, Z.T @ H @ Z


def critical_load(sol_a, sol_b, ratio_a, ratio_b):
    """P_cr from the Hessians of two straight solves: H = K - P M (+ the penalty mu C^T C, the same
    for both and zero on the null space of C), so K and M follow from the two; P_cr is the smallest
    load at which Z^T (K - P M) Z is singular, the smallest eigenvalue of the pencil (Z^T K Z, Z^T M Z)."""
    Ha, Hb = np.asarray(sol_a.hessian), np.asarray(sol_b.hessian)
    C = np.asarray(sol_a.constraint_jacobian)
    assert np.allclose(C, np.asarray(sol_b.constraint_jacobian), atol=1e-12)  # the same straight state
    Pa, Pb = ratio_a * P_CR * L**2 / B, ratio_b * P_CR * L**2 / B  # dimensionless loads
    M = (Ha - Hb) / (Pb - Pa)
    K = Ha + Pa * M
    Z, Kr = _restricted(K, C)
    Mr = Z.T @ M @ Z
    # Generalised eigenvalues det(Kr - p Mr) = 0; directions the load does not load (the full
    # model's ruling angle on a flat strip) have Mr = 0 there and p = inf.
    p = scipy.linalg.eigvals(Kr, Mr)
    p = p.real[np.isfinite(p) & (np.abs(p.imag) <= 1e-9 * np.abs(p.real)) & (p.real > 0)]
    return float(np.min(p)) * B / L**2


def test_straight_before_buckling(planar):
    for r in (0.5, 0.9):
        sol = planar[r]
        assert sol.converged and sol.stats["formulation"] == "planar"
        assert bool(sol.stats["stable"]) and float(sol.stats["stability_eigenvalue"]) > 0
        assert abs(float(sol.energy)) < 1e-14 * B / L
        _, x, _ = sol.sample(11)
        assert np.max(np.abs(np.asarray(x) - np.linspace(0, L, 11)[:, None] * np.array([1.0, 0, 0]))) < 1e-12 * L
        F = np.array([-r * P_CR, 0.0, 0.0])
        # The end clamp's force on the strip is the applied force; the start clamp balances it.
        assert np.max(np.abs(np.asarray(sol.reactions.end.force) - F)) < 1e-10 * P_CR
        assert np.max(np.abs(np.asarray(sol.reactions.start.force) + F)) < 1e-10 * P_CR
        # The potential: Pi = E - F . (gamma(L) - start) = P L on the straight strip.
        assert abs(float(sol.stats["potential"]) - r * P_CR * L) < 1e-12 * P_CR * L


def test_critical_load_planar(planar):
    """The Hessian on the straight state is affine in P, and its restricted zero is P_cr."""
    p_cr = critical_load(planar[0.5], planar[0.9], 0.5, 0.9)
    assert abs(p_cr / P_CR - 1) < 1e-6, p_cr / P_CR
    # Affine: the Hessian at a third load is the one K - P M predicts.
    sol = js.solve(column(0.7), init=planar[0.5])
    Ha, Hb = np.asarray(planar[0.5].hessian), np.asarray(planar[0.9].hessian)
    assert np.max(np.abs(np.asarray(sol.hessian) - (0.5 * Ha + 0.5 * Hb))) < 1e-9 * np.max(np.abs(Ha))


def test_buckled_planar(planar):
    """After buckling the default solve (from the unstressed strip) reaches the first mode, stable,
    with the closed form's chord, mid-height and energy."""
    for r in (1.2, 1.5):
        sol = planar[r]
        ref = closed_form(r * P_CR)
        assert sol.converged and bool(sol.stats["stable"])
        _, x, _ = sol.sample(201)
        x = np.asarray(x)
        assert abs(x[-1, 0] / ref["chord"] - 1) < 1e-6
        assert np.max(np.abs(x[-1, 1:])) < 1e-10 * L
        # The mid-height is a pointwise value of the default 20-value splines: measured errors
        # 1.4e-7 (1.2 P_cr) and 1.6e-6 (1.5 P_cr, alpha = 99 degrees); the chord and the energy,
        # integrals, are within 1e-7.
        assert abs(abs(x[100, 2]) / ref["height"] - 1) < (1e-6 if r < 1.4 else 3e-6)
        assert abs(float(sol.energy) / ref["energy"] - 1) < 1e-6
        # Symmetric mode: the shape is mirror-symmetric about s = L / 2.
        assert np.max(np.abs(x[::-1, 2] - x[:, 2])) < 1e-8 * L
        F = np.array([-r * P_CR, 0.0, 0.0])
        assert np.max(np.abs(np.asarray(sol.reactions.end.force) - F)) < 1e-8 * P_CR
        assert np.max(np.abs(np.asarray(sol.reactions.start.force) + F)) < 1e-8 * P_CR
        # Pi = E - F . (gamma(L) - start) = E + P chord
        assert abs(float(sol.stats["potential"]) / (ref["energy"] + r * P_CR * ref["chord"]) - 1) < 1e-6


def test_straight_is_unstable_after_buckling(planar):
    """Above P_cr the straight strip is still an equilibrium, now unstable: Newton on the KKT
    conditions (stationary=True) started on it stays there and says so.  By symmetry the gradient
    there is exactly zero, so the default minimiser started on it stops at once too (its
    convergence test passes on the first iteration, before its saddle escape is tried), and says so
    as well: it is never reported stable."""
    straight = planar[0.9]
    for r in (1.2, 1.5):
        for stationary in (True, False):
            sol = js.solve(column(r), init=straight, stationary=stationary)
            assert sol.converged
            _, x, _ = sol.sample(11)
            assert np.max(np.abs(np.asarray(x)[:, 2])) < 1e-12 * L
            assert not bool(sol.stats["stable"]) and float(sol.stats["stability_eigenvalue"]) < 0
    # An imperfection lets it leave: the end clamp tilted by 1e-3 rad (1e-4 rad is not enough: the
    # continuation then fails at the sharp imperfect bifurcation), then the tilt removed again.
    tilt = 1e-3
    end = js.Clamp([L, 0.0, 0.0], [math.cos(tilt), 0.0, math.sin(tilt)], [0.0, 1.0, 0.0])
    bent = js.solve(js.Scene(STRIP, START, end, end_force=[-1.2 * P_CR, 0.0, 0.0]), init=straight)
    assert bent.converged and bool(bent.stats["stable"])
    sol = js.solve(column(1.2), init=bent)
    assert sol.converged and bool(sol.stats["stable"])
    assert abs(float(sol.energy) / closed_form(1.2 * P_CR)["energy"] - 1) < 1e-6


# ------------------------------------------------------------------ the full (Darboux) model


@pytest.fixture(scope="module")
def full():
    model = js.Model()
    return {r: js.solve(column(r), model=model) for r in (0.5, 0.9, 1.2)}


@pytest.mark.slow  # the full model under load control: its own compilation (about a minute on 2 cores)
def test_full_model_column(full):
    """The full model (3D: twist and every out-of-plane motion free) buckles at the same P_cr, in the
    strip's soft direction (bending about the width axis, out of the strip's plane), to the same
    elastica.

    On the straight strip the full model's end conditions lose rank (a flat strip can only bend
    about its width axis to first order: twist and in-plane bending enter them quadratically) and
    its ruling angle is undetermined (only the 1e-10 regularisation fixes it), so the solve flags
    the straight state ``singular`` and does not call it stable; the restricted Hessian on the
    null space of the end conditions' Jacobian still gives P_cr (``critical_load``)."""
    for r in (0.5, 0.9):
        sol = full[r]
        assert sol.converged and sol.stats["formulation"] == "darboux"
        assert bool(sol.stats["singular"]) and not bool(sol.stats["stable"])
        assert abs(float(sol.energy)) < 1e-12 * B / L  # zero, to the ruling regularisation
        _, x, _ = sol.sample(11)
        assert np.max(np.abs(np.asarray(x) - np.linspace(0, L, 11)[:, None] * np.array([1.0, 0, 0]))) < 1e-10 * L
    p_cr = critical_load(full[0.5], full[0.9], 0.5, 0.9)
    assert abs(p_cr / P_CR - 1) < 1e-6, p_cr / P_CR
    sol = full[1.2]
    ref = closed_form(1.2 * P_CR)
    assert sol.converged and bool(sol.stats["stable"])
    _, x, _ = sol.sample(201)
    x = np.asarray(x)
    assert np.max(np.abs(x[:, 1])) < 1e-10 * L  # no sideways motion (the strip is stiff in its plane)
    assert abs(x[-1, 0] / ref["chord"] - 1) < 1e-6
    assert abs(abs(x[100, 2]) / ref["height"] - 1) < 1e-6
    assert abs(float(sol.energy) / ref["energy"] - 1) < 1e-6
    F = np.array([-1.2 * P_CR, 0.0, 0.0])
    assert np.max(np.abs(np.asarray(sol.reactions.end.force) - F)) < 1e-8 * P_CR
    assert not bool(sol.stats["singular"])


# ------------------------------------------------------------------ input and files


@pytest.mark.parametrize("force,words", [
    ([float("nan"), 0.0, 0.0], "end_force must be finite"),
    ([-float("inf"), 0.0, 0.0], "end_force must be finite"),
    ([0.0, 0.0, 0.0], "end_force is zero"),
    ([1.0, 0.0], "end_force must have shape"),
    ("push", "end_force must be a number"),
])
def test_bad_force(force, words):
    with pytest.raises(js.InvalidSceneError) as info:
        js.Scene(STRIP, START, END, end_force=force)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_force_line_out_of_reach():
    """Only the distance across the force is prescribed: (L, 0, 0) is fine along x, and a line
    farther than L from the start is refused."""
    far = js.Clamp([0.0, 0.0, 1.2 * L], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    with pytest.raises(js.InvalidSceneError, match="apart across the end force but"):
        js.Scene(STRIP, START, far, end_force=[-1.0, 0.0, 0.0])
    js.Scene(STRIP, START, far, end_force=[0.0, 0.0, -1.0])  # along z: reachable


def test_scene_file_round_trip(tmp_path):
    scene = column(0.9)
    path = tmp_path / "column.toml"
    js.save_scene(scene, path)
    assert "force = [" in path.read_text()
    back, _ = js.load_scene(path)
    assert np.array_equal(np.asarray(back.end_force), np.asarray(scene.end_force))
    bad = path.read_text().replace("force = [", "force = [0.0, ")
    path.write_text(bad)
    with pytest.raises(js.InvalidSceneError, match=r"\[end\] force"):
        js.load_scene(path)


def test_derivative_in_the_force():
    """The force is scene data: forward mode through the solve gives dPi/dP, by the envelope
    theorem the chord x(L) (Pi = E + P x(L) for F = (-P, 0, 0)), here against the closed form."""
    ratio = 1.2

    def potential(P):
        scene = js.Scene(STRIP, START, END, end_force=jnp.stack([-P, 0.0, 0.0]))
        return js.solve(scene, model=js.Model(formulation="planar")).diagnostics["potential"]

    # (Outside jit: the solve runs on the force's value and its derivative is attached.)
    value, slope = jax.jvp(potential, (jnp.asarray(ratio * P_CR),), (jnp.asarray(1.0),))
    ref = closed_form(ratio * P_CR)
    assert abs(float(value) / (ref["energy"] + ratio * P_CR * ref["chord"]) - 1) < 1e-6
    assert abs(float(slope) / ref["chord"] - 1) < 1e-6


@pytest.mark.slow  # an eager vmap compiles the planar solve's batched program (about a minute)
def test_vmap_over_the_force():
    """One vmapped solve over two loads (the force is an array leaf: no recompilation per value)."""
    ratios = (1.2, 1.5)

    def energy(P):
        scene = js.Scene(STRIP, START, END, end_force=jnp.stack([-P, 0.0 * P, 0.0 * P]))
        return js.solve(scene, model=js.Model(formulation="planar")).energy

    E = jax.vmap(energy)(jnp.asarray(ratios) * P_CR)
    for e, r in zip(np.asarray(E), ratios):
        assert abs(float(e) / closed_form(r * P_CR)["energy"] - 1) < 1e-6


def test_path_keeps_the_load_and_sweep_refuses_it(planar):
    """js.path follows poses of a load-controlled end (the force stays on); js.sweep refuses a
    loaded scene with a message that says what to do instead."""
    scene = column(1.2)
    poses = js.interpolate_poses(END, END.moved([0.0, 0.0, 0.0], [0.0, -0.05, 0.0]), 2)
    p = js.path(scene, poses, init=planar[1.2])
    assert p.completed and all(s.scene.end_force is not None for s in p.solutions)
    assert all(bool(s.stats["load_control"]) for s in p.solutions)
    assert np.allclose(np.asarray(p.solutions[-1].reactions.end.force)[0], -1.2 * P_CR, rtol=1e-8)
    with pytest.raises(js.InvalidSceneError, match="sweep does not take a scene under load control"):
        js.sweep(scene, width=[0.05, 0.1])
