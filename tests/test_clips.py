"""Clips (interior clamps): a clip at an equilibrium's own pose leaves the equilibrium unchanged
and carries no load; a clipped strip is its spans solved separately; a cantilever beyond a clip
against the shooting solution; derivatives in the clip's pose and arc length against central
differences; vmap against a loop; files, the command line, the plot and bad input."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.cli import main as cli
from jaxstrip.reference import loaded_cantilever


def own_pose_clip(sol, i, n=1001):
    """A clip at sample i of n (arc length i / (n - 1) L) holding the solution's own pose there."""
    f = sol.fields(n)
    _, x, _ = sol.sample(n)
    return js.Clip(float(np.asarray(f["s"])[i]),
                   js.Clamp(np.asarray(x[i]), np.asarray(f["tangent"][i]), np.asarray(f["width_direction"][i])))


@pytest.fixture(scope="module")
def planar():
    scene = examples.planar()
    return scene, js.solve(scene)


def test_clip_at_the_equilibriums_own_pose_changes_nothing(planar):
    """The planar example clipped at s = 0.4 L in its own equilibrium pose: the same energy (1e-10),
    the same clamp reactions, and a clip reaction of zero (both spans' reactions cancel)."""
    scene, sol = planar
    clipped = js.Scene(scene.strip, scene.start, scene.end, clips=[own_pose_clip(sol, 400)])
    cs = js.solve(clipped)
    assert isinstance(cs, js.ClippedSolution) and cs.converged and len(cs.spans) == 2
    np.testing.assert_allclose(float(cs.energy), float(sol.energy), rtol=1e-10)
    F = np.linalg.norm(np.asarray(sol.reactions.end.force))
    M = np.linalg.norm(np.asarray(sol.reactions.end.moment))
    assert np.linalg.norm(np.asarray(cs.reactions.clips[0].force)) < 1e-6 * F
    assert np.linalg.norm(np.asarray(cs.reactions.clips[0].moment)) < 1e-6 * M
    for end in ("start", "end"):
        np.testing.assert_allclose(np.asarray(getattr(cs.reactions, end).force),
                                   np.asarray(getattr(sol.reactions, end).force), rtol=0, atol=1e-6 * F)
    # Sampling: n points along the whole strip, the clip's point on it, continuous positions.
    s, x, _ = cs.sample(101)
    assert s.shape == (101,) and x.shape == (101, 3)
    assert np.any(np.isclose(np.asarray(s), float(clipped.clips[0].arc_length), rtol=0, atol=1e-14))
    np.testing.assert_allclose(np.asarray(x), np.asarray(sol.sample(101)[1]), rtol=0, atol=1e-3)
    assert bool(cs.stats["stable"]) and cs.stats["formulation"] == "planar"


def test_a_clipped_strip_is_its_spans(planar):
    """A clip at mid-length in another pose: the energy, the potential and the reactions are those
    of the two spans solved as scenes of their own (built here by hand), and the clip's reaction
    is the sum of the two spans' reactions at it."""
    scene, _ = planar
    clip = js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    cs = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[clip]))
    half = js.Strip(length=0.5, width=scene.strip.width, thickness=scene.strip.thickness,
                    youngs_modulus=scene.strip.youngs_modulus, poisson_ratio=scene.strip.poisson_ratio)
    a = js.solve(js.Scene(half, scene.start, clip.clamp))
    b = js.solve(js.Scene(half, clip.clamp, scene.end))
    np.testing.assert_allclose(float(cs.energy), float(a.energy) + float(b.energy), rtol=1e-13)
    np.testing.assert_allclose(float(cs.stats["potential"]), float(a.stats["potential"]) + float(b.stats["potential"]),
                               rtol=1e-13)
    np.testing.assert_allclose(np.asarray(cs.reactions.start.force), np.asarray(a.reactions.start.force), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(cs.reactions.end.moment), np.asarray(b.reactions.end.moment), rtol=1e-12)
    r = cs.reactions.clips[0]
    np.testing.assert_allclose(np.asarray(r.force), np.asarray(a.reactions.end.force + b.reactions.start.force),
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(r.moment), np.asarray(a.reactions.end.moment + b.reactions.start.moment),
                               rtol=1e-12)
    # The strip is in equilibrium as a whole: the holds' forces sum to zero (no load).
    total = sum(np.asarray(x.force) for x in (cs.reactions.start, cs.reactions.end, r))
    assert np.linalg.norm(total) < 1e-9 * np.linalg.norm(np.asarray(r.force))


def test_a_cantilever_beyond_a_clip_matches_the_shooting_solution():
    """A strip of length 1 under its weight, clamped at the origin and held by a clip at s = 0.4
    along +x: the free 0.6 beyond the clip is a cantilever of length 0.6 (q l^3 / B = 10 l^3 with
    q L^3 / B = 10), whose tip agrees with the shooting solution to 1e-8 l."""
    strip = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
    B = float(strip.bending_stiffness)
    q = 10.0 * B
    start = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
    clip = js.Clip(0.4, js.Clamp([0.3, 0, 0.05], [1, 0, 0], [0, 1, 0]))
    cs = js.solve(js.Scene(strip, start, None, distributed_load=[0, 0, -q], clips=[clip]))
    assert cs.converged
    ell = 0.6
    ref = loaded_cantilever(10.0 * ell**3)
    _, x, _ = cs.spans[1].sample(3)
    tip = (np.asarray(x[-1]) - np.array([0.3, 0, 0.05])) / ell
    np.testing.assert_allclose([tip[0], tip[2]], ref.tip, rtol=0, atol=1e-8)
    # The clip and the start clamp carry the whole weight; the free end carries nothing.
    lift = float(cs.reactions.start.force[2] + cs.reactions.clips[0].force[2])
    np.testing.assert_allclose(lift, q * 1.0, rtol=1e-9)
    np.testing.assert_allclose(float(cs.reactions.clips[0].force[2]) - float(cs.spans[0].reactions.end.force[2]),
                               q * ell, rtol=1e-9)
    # The total potential is the strip's, E - int q . (gamma - start.position) ds with the work
    # measured from the strip's start (not from each span's): the work by Simpson's rule on
    # 1001 samples of each span.
    work = 0.0
    for sp in cs.spans:
        s, x, _ = sp.sample(1001)
        f = (np.asarray(x) - np.asarray(start.position)) @ np.array([0.0, 0.0, -q])
        hs = float(s[1] - s[0])
        work += hs / 3.0 * (f[0] + f[-1] + 4.0 * f[1:-1:2].sum() + 2.0 * f[2:-1:2].sum())
    np.testing.assert_allclose(float(cs.stats["potential"]), float(cs.energy) - work, rtol=1e-10)


def test_derivatives_in_the_clip_pose_and_arc_length(planar):
    """jax.grad of the energy in the clip's position is the clip's reaction force and agrees with
    central differences, as does the derivative in its arc length (the spans' lengths)."""
    scene, sol = planar
    c0 = own_pose_clip(sol, 40, 101).clamp
    c0 = js.Clamp(np.asarray(c0.position) + np.array([0.01, 0.0, 0.02]), c0.tangent, c0.width_direction)

    def energy(p, a):
        clip = js.Clip(0.4 + a, js.Clamp(c0.position + p, c0.tangent, c0.width_direction))
        return js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[clip])).energy

    p0 = jnp.zeros(3)
    gp, ga = jax.grad(energy, argnums=(0, 1))(p0, 0.0)
    h = 1e-5
    fd = np.array([(energy(p0.at[k].set(h), 0.0) - energy(p0.at[k].set(-h), 0.0)) / (2 * h) for k in (0, 2)])
    np.testing.assert_allclose(np.asarray(gp)[[0, 2]], fd, rtol=1e-6)
    cs = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[js.Clip(0.4, c0)]))
    np.testing.assert_allclose(np.asarray(gp), np.asarray(cs.reactions.clips[0].force), rtol=1e-9, atol=1e-15)
    fda = (energy(p0, h) - energy(p0, -h)) / (2 * h)
    np.testing.assert_allclose(float(ga), float(fda), rtol=1e-6)


@pytest.mark.slow  # (two compilations of the traced general driver: vmapped and jitted; loads' vmap test runs by default)
def test_vmap_over_the_clip_height_equals_a_loop(planar):
    scene, _ = planar

    def clipped(z):
        pose = js.Clamp(jnp.array([0.35, 0.0, 0.0]) + jnp.array([0.0, 0.0, 1.0]) * z, [1.0, 0, 0], [0, 1.0, 0])
        return js.Scene(scene.strip, scene.start, scene.end, clips=[js.Clip(0.5, pose)])

    zs = jnp.linspace(0.05, 0.15, 3)
    energy = lambda z: js.solve(clipped(z)).energy  # noqa: E731
    batched = jax.vmap(energy)(zs)
    # (The same route member by member: a traced solve, jitted.)
    one = jax.jit(energy)
    loop = np.array([float(one(z)) for z in zs])
    np.testing.assert_allclose(np.asarray(batched), loop, rtol=1e-12)
    # And the concrete solves (the planar reduction's own driver) to their tolerance.
    np.testing.assert_allclose(loop, [float(js.solve(clipped(z)).energy) for z in zs], rtol=1e-9)


def test_warm_start_from_a_clipped_solution(planar):
    scene, _ = planar
    clip = js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    first = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[clip]))
    moved = js.Clip(0.5, js.Clamp([0.36, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    warm = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[moved]), init=first)
    cold = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[moved]))
    np.testing.assert_allclose(float(warm.energy), float(cold.energy), rtol=1e-11)
    with pytest.raises(ValueError, match="same clips"):
        js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[moved]), init=first.spans[0])


def test_scene_file_command_line_and_plot(planar, tmp_path):
    scene, _ = planar
    clip = js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    clipped = js.Scene(scene.strip, scene.start, scene.end, clips=[clip])
    path = tmp_path / "clip.toml"
    js.save_scene(clipped, path)
    back, _ = js.load_scene(path)
    assert len(back.clips) == 1 and float(back.clips[0].arc_length) == 0.5
    np.testing.assert_array_equal(np.asarray(back.clips[0].clamp.position), [0.35, 0.0, 0.12])
    out, fig = tmp_path / "r.json", tmp_path / "f.png"
    assert cli(["solve", str(path), "--out", str(out), "--plot", str(fig)]) == 0
    doc = json.loads(out.read_text())
    sol = js.solve(clipped)
    np.testing.assert_allclose(doc["reactions"]["clips"][0]["force"], np.asarray(sol.reactions.clips[0].force),
                               rtol=1e-12)
    np.testing.assert_allclose(doc["energy"], float(sol.energy), rtol=1e-12)
    assert doc["scene"]["clips"][0]["arc_length"] == 0.5 and fig.stat().st_size > 0
    for ext in ("vtk", "obj", "csv", "json"):
        js.export(sol, tmp_path / f"strip.{ext}")
        assert (tmp_path / f"strip.{ext}").stat().st_size > 0
    js.plot_fields(sol, tmp_path / "fields.png")


@pytest.mark.parametrize("clips, fragment", [
    ([js.Clip(1.2, js.Clamp([0.3, 0, 0], [1, 0, 0], [0, 1, 0]))], "must lie inside the strip"),
    ([js.Clip(0.6, js.Clamp([0.4, 0, 0], [1, 0, 0], [0, 1, 0])),
      js.Clip(0.3, js.Clamp([0.2, 0, 0], [1, 0, 0], [0, 1, 0]))], "increasing order"),
    ([js.Clip(0.3, js.Clamp([0.2, 0, 0], [1, 0, 0], [0, 1, 0])),
      js.Clip(0.3, js.Clamp([0.2, 0, 0.01], [1, 0, 0], [0, 1, 0]))], "same arc length"),
    ([js.Clip(-0.1, js.Clamp([0.3, 0, 0], [1, 0, 0], [0, 1, 0]))], "must lie inside the strip"),
    ([js.Clip(0.3, js.Clamp([0.5, 0, 0], [1, 0, 0], [0, 1, 0]))], "span 0 between arc lengths 0 and 0.3"),
    ([js.Clip(0.3, js.Clamp([-0.1, 0, 0], [1, 0, 0], [0, 1, 0]))], "span 1 between arc lengths 0.3 and 1"),
    (["not a clip"], "must be a jaxstrip.Clip"),
])
def test_bad_clips_are_one_line_errors(planar, clips, fragment):
    scene, _ = planar
    with pytest.raises(js.InvalidSceneError, match=fragment) as e:
        js.Scene(scene.strip, scene.start, scene.end, clips=clips)
    assert "\n" not in str(e.value)


def test_point_loads_with_clips_land_on_their_spans():
    """With clips, a point load inside the strip goes to the span that contains it (at its arc
    length within the span), the one at the free end to the last span's end, and one at a clip is
    refused (the clip carries it)."""
    strip = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
    start = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
    clip = js.Clip(0.4, js.Clamp([0.35, 0, 0], [1, 0, 0], [0, 1, 0]))
    first, last = js.Scene(strip, start, None, point_loads=[js.PointLoad(0.25, [0, 0, -2.0]),
                                                             js.PointLoad(1.0, [0, 0, -1.0])], clips=[clip]).spans()
    assert [(pl.arc_length, pl.at_end) for pl in first.point_loads] == [(0.25, False)]
    assert len(last.point_loads) == 1 and last.point_loads[0].at_end
    assert last.point_loads[0].arc_length == pytest.approx(0.6) == float(last.strip.length)
    with pytest.raises(js.InvalidSceneError, match="the clip carries it"):
        js.Scene(strip, start, None, point_loads=[js.PointLoad(0.4, [0, 0, -1.0])], clips=[clip])


def test_bad_clip_in_a_scene_file_writes_nothing(tmp_path, capsys):
    """A scene file whose clip is farther from the start clamp than the strip between them: exit
    code 2, one error line naming the span, no result file."""
    scene = examples.planar()
    good = js.Scene(scene.strip, scene.start, scene.end,
                    clips=[js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))])
    path = tmp_path / "clip.toml"
    js.save_scene(good, path)
    path.write_text(path.read_text().replace("position = [0.35, 0.0, 0.12]", "position = [0.6, 0.0, 0.0]"))
    out = tmp_path / "r.json"
    assert cli(["solve", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "span 0 between arc lengths 0 and 0.5" in err and "move them closer" in err
    assert not out.exists()


def test_path_with_clips_follows_the_last_span(planar):
    """``js.path`` of a clipped scene moves the last span's end clamp: every step equals the
    solve of that step's scene; the paths's solutions are ClippedSolutions."""
    scene, _ = planar
    clipped = js.Scene(scene.strip, scene.start, scene.end,
                       clips=[js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))])
    poses = js.interpolate_poses(clipped.end, clipped.end.moved([-0.05, 0, 0]), 3)
    p = js.path(clipped, poses)
    assert p.completed and not p.events
    for i, pose in enumerate(poses):
        one = js.solve(js.Scene(scene.strip, scene.start, pose, clips=clipped.clips))
        assert isinstance(p.solutions[i], js.ClippedSolution)
        np.testing.assert_allclose(p.energy[i], float(one.energy), rtol=1e-10)
        np.testing.assert_array_equal(np.asarray(p.solutions[i].scene.end.position), np.asarray(pose.position))
    with pytest.raises(js.InvalidSceneError, match="same clips"):
        js.path(clipped, poses, init=js.solve(scene))


@pytest.mark.slow  # (compiles the vmapped planar sweep)
def test_sweep_with_clips_equals_a_loop(planar):
    """``js.sweep`` of a clipped scene over the width and over the end position: member i equals
    the solve of member i's scene (the strip's fields on every span, the end clamp's on the last)."""
    scene, _ = planar
    clipped = js.Scene(scene.strip, scene.start, scene.end,
                       clips=[js.Clip(0.5, js.Clamp([0.35, 0.0, 0.12], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))])
    widths = np.array([0.05, 0.2])
    batch = js.sweep(clipped, width=widths)
    assert isinstance(batch, js.ClippedSolution) and len(batch) == 2
    for i, w in enumerate(widths):
        strip = js.Strip(length=1.0, width=w, thickness=scene.strip.thickness,
                         youngs_modulus=scene.strip.youngs_modulus, poisson_ratio=scene.strip.poisson_ratio)
        one = js.solve(js.Scene(strip, scene.start, scene.end, clips=clipped.clips))
        np.testing.assert_allclose(float(batch[i].energy), float(one.energy), rtol=1e-12)
        assert float(batch[i].scene.strip.width) == w
    ends = np.array([[0.7, 0.0, 0.0], [0.68, 0.0, 0.0]])
    batch = js.sweep(clipped, end_position=ends)
    for i in range(2):
        one = js.solve(js.Scene(scene.strip, scene.start, js.Clamp(ends[i], scene.end.tangent, scene.end.width_direction),
                                clips=clipped.clips))
        np.testing.assert_allclose(float(batch[i].energy), float(one.energy), rtol=1e-12)
    with pytest.raises(js.InvalidSceneError, match="sweep over length with clips"):
        js.sweep(clipped, length=np.array([1.0, 1.1]))


@pytest.mark.slow  # (compiles the full model with the Sadowsky term)
def test_clip_at_own_pose_in_3d_sadowsky():
    """The spatial example (Sadowsky width term, whose energy has no derivative of the ruling
    angle, so a clip that holds the frame leaves the equilibrium unchanged) clipped at s = L/2 in
    its own pose: the same energy to 1e-8 and a clip reaction below 1e-4 of the end force."""
    scene = examples.spatial()
    model = js.Model(width_term="sadowsky")
    sol = js.solve(scene, model=model)
    cs = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[own_pose_clip(sol, 500)]), model=model)
    np.testing.assert_allclose(float(cs.energy), float(sol.energy), rtol=1e-8)
    F = np.linalg.norm(np.asarray(sol.reactions.end.force))
    assert np.linalg.norm(np.asarray(cs.reactions.clips[0].force)) < 1e-4 * F
