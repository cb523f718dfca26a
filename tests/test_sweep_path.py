"""Batched sweeps (vmap, sharding) and quasi-static paths."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import _sweep, examples


def _with_width(scene, w):
    st = scene.strip
    return js.Scene(js.Strip(st.length, w, st.thickness, st.youngs_modulus, st.poisson_ratio,
                             st.reference_curvature), scene.start, scene.end)


def _compilations():
    return sum(f._cache_size() for f in _sweep._BUILT)


def test_sweep_equals_a_loop_of_solves_and_does_not_recompile():
    """A vmapped sweep over widths gives, member by member, the loop's energies, reactions and
    shapes; a second batch of the same size reuses the compiled program."""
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
    before = _compilations()
    again = js.sweep(scene, width=widths + 0.01)
    assert np.all(np.asarray(again.converged))
    assert _compilations() == before, "a new batch of the same shape recompiled"


def test_failed_member_does_not_poison_the_others():
    """On the curved band, a width of 0.3 L is past what the scene allows (the equilibrium would
    reach an edge of regression; docs/width_sweep.md): that member fails with a reason, the others
    converge to the loop's values, and no NaN reaches them."""
    scene = examples.curved()
    L = float(scene.strip.length)
    widths = np.array([0.1, 0.2, 0.3, 0.15]) * L
    sol = js.sweep(scene, width=widths)
    conv = np.asarray(sol.converged)
    assert conv.tolist() == [True, True, False, True], sol.reason
    assert sol.reason[2] != js.MESSAGES[js.RESULTS.successful]
    for i in (0, 1, 3):
        one = js.solve(_with_width(scene, widths[i]))
        np.testing.assert_allclose(float(sol[i].energy), float(one.energy), rtol=1e-10)
        assert np.all(np.isfinite(np.asarray(sol[i].control[0])))
    with pytest.raises(js.SolveError):
        sol[2].sample(5)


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
                                         scene.strip.poisson_ratio), scene.start, scene.end), model=js.Model())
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
