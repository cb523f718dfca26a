"""Batched sweeps (vmap, sharding) and quasi-static paths."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import _sweep, examples

from conftest import jit, reference_elastica


def _with_width(scene, w):
    st = scene.strip
    return js.Scene(js.Strip(st.length, w, st.thickness, st.youngs_modulus, st.poisson_ratio,
                             st.reference_curvature), scene.start, scene.end)


def _compilations():
    return sum(f._cache_size() for f in _sweep._BUILT)


def test_sweep_equals_a_loop_of_solves_and_does_not_recompile():
    """A sweep over widths gives, member by member, the loop's energies, reactions and shapes; a
    second batch of the same size reuses the compiled program."""
    scene = examples.spatial()
    widths = np.array([0.04, 0.1, 0.16, 0.22])
    sol = js.sweep(scene, width=widths)
    assert np.all(np.asarray(sol.converged)) and len(sol) == 4
    for i, w in enumerate(widths):
        one = js.solve(_with_width(scene, w))
        m = sol[i]
        np.testing.assert_allclose(float(m.energy), float(one.energy), rtol=1e-12)
        F = np.asarray(one.reactions.end.force)
        np.testing.assert_allclose(np.asarray(m.reactions.end.force), F, rtol=0, atol=1e-9 * np.abs(F).max())
        np.testing.assert_allclose(np.asarray(m.sample(11)[1]), np.asarray(one.sample(11)[1]), rtol=0, atol=1e-12)
        # (The Hessian diagnostics, evaluated on access: of the batch, vmapped, and of the member.)
        for k in ("hessian_condition", "stability_eigenvalue"):
            np.testing.assert_allclose(float(sol.stats[k][i]), float(one.stats[k]), rtol=1e-6)
            np.testing.assert_allclose(float(m.stats[k]), float(one.stats[k]), rtol=1e-6)
        assert bool(sol.stats["stable"][i]) == bool(one.stats["stable"])
    before = _compilations()
    again = js.sweep(scene, width=widths + 0.01)
    assert np.all(np.asarray(again.converged))
    assert _compilations() == before, "a new batch of the same shape recompiled"


def _member(scene, width, end_position):
    return js.Scene(_with_width(scene, width).strip, scene.start,
                    js.Clamp(end_position, scene.end.tangent, scene.end.width_direction))


def test_planar_sweep_uses_the_planar_reduction_and_equals_a_loop():
    """A sweep of planar members with the default model runs the planar reduction's own solver,
    vmapped, as js.solve does for each member alone: member by member the loop's energies,
    reactions and shapes, its formulation and driver; the energy agrees with the elastica shot
    independently (SciPy); a new batch of the same size does not recompile."""
    scene = examples.planar()
    widths = np.array([0.02, 0.08, 0.2])
    ends = np.array([[0.7, 0.0, 0.0], [0.7, 0.0, 0.0], [0.75, 0.0, -0.05]])
    sol = js.sweep(scene, width=widths, end_position=ends)
    assert np.all(np.asarray(sol.converged))
    assert sol.stats["formulation"] == "planar" and sol.stats["driver"] == ["planar"] * 3
    for i in range(3):
        one = js.solve(_member(scene, widths[i], ends[i]))
        m = sol[i]
        assert m.stats["driver"] == one.stats["driver"] == "planar" and m.stats["formulation"] == "planar"
        np.testing.assert_allclose(float(m.energy), float(one.energy), rtol=1e-12)
        F = np.asarray(one.reactions.end.force)
        np.testing.assert_allclose(np.asarray(m.reactions.end.force), F, rtol=0, atol=1e-10 * np.abs(F).max())
        np.testing.assert_allclose(np.asarray(m.sample(11)[1]), np.asarray(one.sample(11)[1]), rtol=0, atol=1e-12)
        assert int(np.asarray(sol.stats["iterations"])[i]) == int(one.stats["iterations"])
    ref = reference_elastica(0.7, 0.0, math.pi / 4, (-0.7, -4 * math.pi**2, 0.0), 20)
    for i in (0, 1):  # E = B / L * (1/2) int theta'^2, B proportional to the width
        B = float(np.asarray(scene.strip.bending_stiffness)) * widths[i] / float(scene.strip.width)
        assert abs(float(sol.energy[i]) / B - ref.energy) < 1e-9 * ref.energy
    before = _compilations()
    again = js.sweep(scene, width=widths + 0.01, end_position=ends)
    assert np.all(np.asarray(again.converged))
    assert _compilations() == before, "a new batch of the same shape recompiled"


def test_planar_sweep_solves_refused_members_as_solve_does(monkeypatch):
    """Members the batched planar solver does not accept are solved again on the host by js.solve
    (here the general driver, as js.solve uses when the planar solver refuses a scene); their rows
    replace the batch's, the others keep the batched solver's, and stats["driver"] says which.
    (The planar solver accepts every cold planar scene we tried, so the refusal is forced: on the
    batched program's output, the program the test above compiled for the same fields and batch
    size.)"""
    from jaxstrip import _solve as solve_module

    scene = examples.planar()
    widths = np.array([0.05, 0.15, 0.08])
    ends = np.tile(np.asarray(scene.end.position, float), (3, 1))
    fast = [js.solve(_member(scene, w, e)) for w, e in zip(widths, ends)]
    real = _sweep._vmapped_planar

    def refusing(in_axes, disc, sequential=False):
        problem, run = real(in_axes, disc, sequential)

        def refuse_wide(batched, tol):
            scenes, (*out, accept) = run(batched, tol)
            return scenes, (*out, accept & (batched.strip.width < 0.1))

        return problem, refuse_wide

    monkeypatch.setattr(_sweep, "_vmapped_planar", refusing)
    monkeypatch.setattr(solve_module, "_solve_planar", lambda *a, **k: None)  # js.solve: general driver
    sol = js.sweep(scene, width=widths, end_position=ends)
    general = js.solve(_member(scene, widths[1], ends[1]))
    assert general.stats["driver"] == "general"
    assert np.all(np.asarray(sol.converged)) and sol.stats["driver"] == ["planar", "general", "planar"]
    assert sol[1].stats["driver"] == "general" and sol[1].stats["formulation"] == "planar"
    for i, expect in ((0, fast[0]), (1, general), (2, fast[2])):
        np.testing.assert_allclose(float(sol.energy[i]), float(expect.energy), rtol=1e-12)
        assert int(np.asarray(sol.stats["iterations"])[i]) == int(expect.stats["iterations"])
        np.testing.assert_allclose(np.asarray(sol[i].control[0]), np.asarray(expect.control[0]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(sol[i].hessian), np.asarray(expect.hessian), rtol=0,
                                   atol=1e-12 * np.abs(np.asarray(expect.hessian)).max())
    # The general driver finds the planar solver's equilibrium (same functional, same branch).
    np.testing.assert_allclose(float(sol.energy[1]), float(fast[1].energy), rtol=1e-10)


def test_saddle_direction_batches_member_by_member():
    """The saddle step's eigenvector under vmap (a custom batching rule that decomposes only when
    some member is at a saddle) is, member by member, the unbatched one: the eigenvector of the
    smallest eigenvalue (checked against NumPy) where the member is at a saddle, zero elsewhere."""
    import jax
    import jax.numpy as jnp

    from jaxstrip._solver import saddle_direction

    rng = np.random.default_rng(1)
    A = rng.standard_normal((5, 7, 7))
    H = A + A.transpose(0, 2, 1)
    at = np.array([False, True, False, True, True])
    batched = jax.jit(jax.vmap(saddle_direction))
    v = np.asarray(batched(jnp.asarray(at), jnp.asarray(H)))
    for i in range(5):
        alone = np.asarray(saddle_direction(jnp.asarray(at[i]), jnp.asarray(H[i])))
        np.testing.assert_array_equal(v[i], alone)
        if at[i]:
            w, V = np.linalg.eigh(H[i])
            assert abs(abs(v[i] @ V[:, 0]) - 1.0) < 1e-12 and np.linalg.norm(H[i] @ v[i] - w[0] * v[i]) < 1e-12
        else:
            assert not v[i].any()
    assert not np.asarray(batched(jnp.zeros(5, bool), jnp.asarray(H))).any()
    # Unbatched arguments are broadcast.
    one = np.asarray(jax.vmap(saddle_direction, in_axes=(None, 0))(True, jnp.asarray(H)))
    np.testing.assert_array_equal(one[at], v[at])


# The curved band's sweeps below: the smallest n_control that resolves every member that converges
# (widths 0.1 L to 0.2 L) at the default accuracy.  The example's own n_control = 28 resolves its
# width (0.16 L) but not the narrower members (reaction error estimate 1.4e-5 at 0.1 L) nor 0.2 L
# (7.9e-6, within 6% of its edge of regression); at 33 the worst is 1.4e-6, at 34 6.9e-7.
CURVED_SWEEP = js.Discretisation(n_control=34)


@pytest.mark.slow  # (the curved band at its sweep discretisation; a refused planar member is checked by default)
def test_failed_member_does_not_poison_the_others():
    """On the curved band, a width of 0.3 L is past what the scene allows (the equilibrium would
    reach an edge of regression; docs/width_sweep.md): that member fails with a reason, the others
    converge to the loop's values, and no NaN reaches them."""
    scene = examples.curved()
    disc = CURVED_SWEEP
    L = float(scene.strip.length)
    widths = np.array([0.1, 0.2, 0.3, 0.15]) * L
    sol = js.sweep(scene, width=widths, discretisation=disc)
    conv = np.asarray(sol.converged)
    assert conv.tolist() == [True, True, False, True], sol.reason
    assert sol.reason[2] != js.MESSAGES[js.RESULTS.successful]
    for i in (0, 1, 3):
        one = js.solve(_with_width(scene, widths[i]), discretisation=disc)
        np.testing.assert_allclose(float(sol[i].energy), float(one.energy), rtol=1e-10)
        assert np.all(np.isfinite(np.asarray(sol[i].control[0])))
    with pytest.raises(js.SolveError):
        sol[2].sample(5)


@pytest.mark.slow  # (the curved band at its sweep discretisation, scanned: a compilation of its own)
def test_sweep_by_continuation_equals_a_loop_of_warm_started_solves():
    """continuation=True: member i starts from the last converged member's equilibrium, as a loop
    of js.solve(member, init=previous) does; member by member the same energies, reactions and
    iterations.  On the curved band 0.3 L fails (as from the default start, above); the member
    after it starts from the member before it.  A second batch of the same size reuses the
    compiled scan."""
    scene = examples.curved()
    disc = CURVED_SWEEP
    L = float(scene.strip.length)
    widths = np.array([0.1, 0.12, 0.3, 0.14]) * L
    sol = js.sweep(scene, width=widths, continuation=True, discretisation=disc)
    assert np.asarray(sol.converged).tolist() == [True, True, False, True], sol.reason
    prev = None
    for i, w in enumerate(widths):
        one = js.solve(_with_width(scene, w), init=prev, model=js.Model(), discretisation=disc, throw=False)
        assert one.converged == bool(sol.converged[i])
        if not one.converged:
            continue  # the loop keeps its start too
        prev, m = one, sol[i]
        np.testing.assert_allclose(float(m.energy), float(one.energy), rtol=1e-12)
        F = np.asarray(one.reactions.end.force)
        np.testing.assert_allclose(np.asarray(m.reactions.end.force), F, rtol=0, atol=1e-9 * np.abs(F).max())
        assert int(m.stats["iterations"]) == int(one.stats["iterations"])
        if i:  # a continued member travels only the step from its neighbour
            assert int(m.stats["iterations"]) < int(sol[0].stats["iterations"])
    assert np.all(np.isfinite(np.asarray(sol[3].control[0])))
    before = _compilations()
    again = js.sweep(scene, width=widths * 1.01, continuation=True, discretisation=disc)
    assert np.asarray(again.converged).tolist() == [True, True, False, True]
    assert _compilations() == before, "a new batch of the same shape recompiled"


def test_sweep_rejects_bad_input():
    scene = examples.planar()
    with pytest.raises(js.InvalidSceneError, match="cannot sweep colour"):
        js.sweep(scene, colour=[1, 2])
    with pytest.raises(js.InvalidSceneError, match="sweep member 1: strip width must be positive"):
        js.sweep(scene, width=[0.1, -0.1])
    with pytest.raises(js.InvalidSceneError, match="same length"):
        js.sweep(scene, width=[0.1, 0.2], thickness=[1e-4])
    with pytest.raises(js.InvalidSceneError, match=r"end_position must have shape \(m, 3\)"):
        js.sweep(scene, end_position=[0.1, 0.2, 0.3])
    with pytest.raises(js.InvalidSceneError, match="continuation=True solves the members with the full model"):
        js.sweep(scene, width=[0.1, 0.2], continuation=True, model=js.Model(formulation="planar"))


@pytest.mark.slow
def test_sweep_shards_over_four_cpu_devices():
    """With 4 (virtual) CPU devices the batch is split across them and gives the same numbers."""
    code = textwrap.dedent("""
        import numpy as np, jax
        import jaxstrip as js
        from jaxstrip import examples
        assert len(jax.devices()) == 4, jax.devices()
        scene = examples.planar()
        widths = np.linspace(0.05, 0.2, 8)
        sol = js.sweep(scene, width=widths)
        assert len(sol.energy.sharding.device_set) == 4, sol.energy.sharding
        one = js.solve(js.Scene(js.Strip(1.0, widths[5], scene.strip.thickness, scene.strip.youngs_modulus,
                                         scene.strip.poisson_ratio), scene.start, scene.end))
        assert sol.stats["driver"][5] == one.stats["driver"] == "planar"
        assert abs(float(sol.energy[5]) / float(one.energy) - 1) < 1e-12
        print("ok", np.asarray(sol.converged).all())
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ok True" in out.stdout


def test_path_follows_poses_with_warm_starts(planar_solution):
    """A path of end poses: every pose solved, energies equal independent solves."""
    scene = planar_solution.scene
    poses = js.interpolate_poses(scene.end, scene.end.moved([-0.1, 0.0, 0.05], [0.0, -0.1, 0.0]), 4)
    seen = []
    p = js.path(scene, poses, init=planar_solution, progress=lambda i, n: seen.append((i, n)))
    assert p.completed and seen[-1] == (4, 4) and len(p.solutions) == 4
    assert [e.kind for e in p.events] == []
    last = js.solve(js.Scene(scene.strip, scene.start, poses[-1]))
    np.testing.assert_allclose(p.energy[-1], float(last.energy), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(poses[-1].position), np.asarray(scene.end.moved([-0.1, 0.0, 0.05]).position))


def test_stats_inside_jit_equal_the_concrete_ones():
    """``Solution.stats`` inside a jitted function (the general driver's Hessian diagnostics are
    evaluated where read, here on tracers; no message for the traced result code) equals the
    concrete solve's.  The planar reduction on the general driver: a small program."""
    scene = examples.planar()
    model = js.Model(formulation="planar")

    def stats_at(width):
        sol = js.solve(_with_width(scene, width), model=model, throw=False)
        st = sol.stats
        return st["hessian_condition"], st["stability_eigenvalue"], st["converged"], jnp.asarray(st["reason"] is None)

    w = float(scene.strip.width)
    cond, lam, converged, no_reason = jit(stats_at)(jnp.asarray(w))
    ref = js.solve(scene, model=model).stats
    assert bool(converged) and bool(no_reason)
    np.testing.assert_allclose(float(cond), float(ref["hessian_condition"]), rtol=1e-6)
    np.testing.assert_allclose(float(lam), float(ref["stability_eigenvalue"]), rtol=1e-6)
