"""Point forces and moments inside the strip: a knot of multiplicity p at a force (the curvature's
slope jumps there), p + 1 at a moment (the curvature jumps).  Checked against the linear
cantilever's closed form, a shooting solution of the large-deflection cantilever with the force's
jump integrated piecewise (``reference``), the exact circular arc under a point moment, the
balance of the clamps' reactions with the loads, the envelope theorem (dPi/dF = -(gamma(a) - p0)),
central differences of the energy in the force, a vmap against a loop, files and bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip._scene import InvalidSceneError
from jaxstrip.reference import loaded_cantilever

STRIP = js.Strip(length=1.0, width=0.01, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.0)
B = float(STRIP.bending_stiffness)
START = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
MODELS = {"planar": None, "darboux": js.Model()}


def cantilever(P, a, q=0.0):
    """The cantilever along +x with a downward force P B / L^2 at arc length a L (and a uniform
    load q B / L^3)."""
    return js.Scene(STRIP, START, None, distributed_load=[0, 0, -q * B] if q else None,
                    point_loads=[js.PointLoad(a, jnp.array([0.0, 0.0, -B]) * P)])


@pytest.mark.parametrize("model", list(MODELS))
def test_small_interior_force_gives_the_linear_cantilever(model):
    """P = 1e-6 B / L^2 at a = 0.37 L with a uniform q = 1e-6 B / L^3 (the loads of the large
    deflection test below, so that both share their compiled programs): by superposition of linear
    beam theory, tip deflection q L^4 / (8 B) + P a^2 (3 L - a) / (6 B) and tip rotation
    q L^3 / (6 B) + P a^2 / (2 B) to 1e-8 relative; the clamp carries the force P + q L and the
    moment P a + q L^2 / 2; the discretisation has its kink at the load."""
    P, q, a = 1e-6, 1e-6, 0.37
    sol = js.solve(cantilever(P, a, q=q), model=MODELS[model])
    assert sol.converged and sol.stats["formulation"] == model
    assert sol.meta.problem.disc.kinks == (a,)
    _, x, _ = sol.sample(3)
    np.testing.assert_allclose(-float(x[-1][2]), q / 8 + P * a**2 * (3 - a) / 6, rtol=1e-8)
    t = np.asarray(sol.fields(3)["tangent"][-1])
    np.testing.assert_allclose(-math.atan2(t[2], t[0]), q / 6 + P * a**2 / 2, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(sol.reactions.start.force), [0, 0, (P + q) * B], rtol=0,
                               atol=1e-12 * (P + q) * B)
    np.testing.assert_allclose(float(sol.reactions.start.moment[1]), -(P * a + q / 2) * B, rtol=1e-6)


@pytest.mark.parametrize("model", list(MODELS))
def test_large_interior_force_against_shooting(model):
    """q L^3 / B = 10 and P L^2 / B = 5 at a = 0.37 L: tip position and total potential against
    the shooting solution (``reference.loaded_cantilever(q, P, at=a)``) to 1e-8, resolved at the
    default discretisation (the kink at the load: the curvature is smooth on either side)."""
    ref = loaded_cantilever(10.0, 5.0, at=0.37)
    sol = js.solve(cantilever(5.0, 0.37, q=10.0), model=MODELS[model])
    assert sol.converged
    _, x, _ = sol.sample(3)
    np.testing.assert_allclose(np.asarray(x[-1])[[0, 2]], ref.tip, rtol=0, atol=1e-8)
    np.testing.assert_allclose(float(sol.stats["potential"]) / B, ref.potential, rtol=1e-8)
    assert float(sol.stats["energy_error_estimate"]) < 1e-8


def _sideways(F):
    """A clamped strip in 3D (the spatial example's clamps) pushed sideways at mid-length."""
    from jaxstrip import examples

    sc = examples.spatial()
    return js.Scene(sc.strip, sc.start, sc.end, point_loads=[js.PointLoad(0.5 * float(sc.strip.length), F)])


def test_interior_force_envelope_theorem_by_differences():
    """A planar strip between two clamps with a force at 0.3 L: central differences of converged
    solves' total potential in the force equal minus the load point's displacement from the start
    clamp (envelope theorem, 1e-7); the clamps' forces balance the load.  (Derivatives by
    jax.grad through the solve: the slow 3D test below, whose first jax.grad costs a minute.)"""
    end = js.Clamp([0.8, 0, 0.1], [1, 0, 0], [0, 1, 0])
    F = np.array([0.3, 0.0, -2.0]) * B

    def potential(f):
        return float(js.solve(js.Scene(STRIP, START, end, point_loads=[js.PointLoad(0.3, f)]), init=sol, tol=1e-13,
                              accuracy=None).stats["potential"])

    sol = js.solve(js.Scene(STRIP, START, end, point_loads=[js.PointLoad(0.3, F)]))
    _, x, _ = sol.sample(11)  # (sample 3 is at s = 0.3 L)
    h = 1e-4 * B
    for i in (0, 2):
        e = np.zeros(3)
        e[i] = h
        fd = (potential(F + e) - potential(F - e)) / (2 * h)
        np.testing.assert_allclose(fd, -float(x[3][i]), rtol=0, atol=1e-7)
    r = sol.reactions
    assert np.abs(np.asarray(r.start.force) + np.asarray(r.end.force) + F).max() < 1e-12 * B


@pytest.mark.slow
def test_interior_force_in_3d_balance_envelope_and_differences():
    """The spatial example pushed sideways at mid-length (full model): the clamps' forces balance
    the load; the potential's derivative in the force (jax.grad through the solve) is minus the
    load point's displacement from the start clamp (envelope theorem), and the energy's
    derivative equals central differences of converged solves (1e-6)."""
    from jaxstrip import examples

    sc0 = examples.spatial()
    scale = float(sc0.strip.bending_stiffness) / float(sc0.strip.length) ** 2
    F = jnp.array([0.0, 0.3, 0.1]) * scale
    sol = js.solve(_sideways(F))
    assert sol.converged and sol.stats["formulation"] == "darboux"
    r = sol.reactions
    total = np.asarray(r.start.force) + np.asarray(r.end.force) + np.asarray(F)
    assert np.linalg.norm(total) < 1e-9 * np.linalg.norm(np.asarray(F))
    # Envelope theorem: dPi/dF = -(gamma(a) - start.position).
    g = jax.grad(lambda f: js.solve(_sideways(f), init=sol).stats["potential"])(F)
    _, x, _ = sol.sample(101)  # (sample 50 is at s = L / 2)
    np.testing.assert_allclose(np.asarray(g), -(np.asarray(x[50]) - np.asarray(sc0.start.position)), rtol=0,
                               atol=1e-8 * float(sc0.strip.length))
    # The energy's derivative along the force against central differences.
    dE = jax.grad(lambda t: js.solve(_sideways(F * (1 + t)), init=sol).energy)(0.0)
    h = 1e-4
    fd = (float(js.solve(_sideways(F * (1 + h)), init=sol, tol=1e-13).energy)
          - float(js.solve(_sideways(F * (1 - h)), init=sol, tol=1e-13).energy)) / (2 * h)
    np.testing.assert_allclose(float(dE), fd, rtol=1e-6)


def test_loads_at_one_arc_length_add_and_vmap_equals_a_loop():
    """Two forces at one arc length are their sum; jax.vmap of the planar formulation over the
    force magnitude equals a loop of solves (the arc length is static, the force an array)."""
    one = js.solve(cantilever(3.0, 0.5))
    two = js.solve(js.Scene(STRIP, START, None, point_loads=[js.PointLoad(0.5, [0, 0, -1.0 * B]),
                                                               js.PointLoad(0.5, [0, 0, -2.0 * B])]))
    np.testing.assert_allclose(float(two.energy), float(one.energy), rtol=1e-13)
    Ps = jnp.array([1.0, 3.0])
    planar = js.Model(formulation="planar")
    batched = jax.vmap(lambda P: js.solve(cantilever(P, 0.5), model=planar).energy)(Ps)
    loop = [float(js.solve(cantilever(float(P), 0.5), model=planar).energy) for P in Ps]
    np.testing.assert_allclose(np.asarray(batched), loop, rtol=1e-10)


@pytest.mark.parametrize("loads, clips, fragment", [
    ([js.PointLoad(1.0, [0, 0, -1.0])], (), "clamped end"),
    ([js.PointLoad(1.2, [0, 0, -1.0])], (), "inside the strip"),
    ([js.PointLoad(-0.1, [0, 0, -1.0])], (), "inside the strip"),
    ([js.PointLoad(0.4, [0, 0, -1.0]), js.PointLoad(0.4001, [0, 0, -1.0])], (), "same arc length"),
    ([js.PointLoad(0.5, [0, 0, -1.0])], (js.Clip(0.5, js.Clamp([0.5, 0, 0], [1, 0, 0], [0, 1, 0])),), "clip carries it"),
])
def test_bad_interior_point_loads_are_one_line_errors(loads, clips, fragment):
    end = js.Clamp([0.8, 0, 0], [1, 0, 0], [0, 1, 0])
    with pytest.raises(InvalidSceneError, match=fragment) as info:
        js.Scene(STRIP, START, end, point_loads=loads, clips=clips)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("m, a", [(2.0, 0.6), (1.5, 0.37), (3.0, 1.0)])
def test_point_moment_bends_a_circular_arc(m, a):
    """A dead moment m B / L about the width direction at arc length a (inside, or at the free end)
    bends the cantilever into a circular arc of curvature m / L up to a and leaves it straight
    beyond: exact in closed form (positions, energy m^2 a B / (2 L)); the clamp's moment is -M; the
    knot at the moment has multiplicity p + 1 (the curvature jumps)."""
    sc = js.Scene(STRIP, START, None, point_loads=[js.PointLoad(a, [0.0, 0.0, 0.0], moment=[0.0, m * B, 0.0])])
    sol = js.solve(sc)
    assert sol.converged and sol.stats["formulation"] == "planar"
    assert sol.meta.problem.disc.jumps == ((a,) if a < 1 else ())
    th = -m * a
    at_a = np.array([math.sin(m * a) / m, 0.0, -2.0 * math.sin(0.5 * m * a) ** 2 / m])
    tip = at_a + (1.0 - a) * np.array([math.cos(th), 0.0, math.sin(th)])
    _, x, _ = sol.sample(3)
    np.testing.assert_allclose(np.asarray(x[-1]), tip, rtol=0, atol=1e-9)
    np.testing.assert_allclose(float(sol.energy) / B, 0.5 * m * m * a, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(sol.reactions.start.moment), [0.0, -m * B, 0.0], rtol=0, atol=1e-9 * m * B)


def test_force_and_moment_between_two_clamps_balance():
    """A planar strip between two clamps with a force and a moment at 0.4 L: the clamps' forces
    and moments (about the origin) balance the loads."""
    end = js.Clamp([0.8, 0.0, 0.1], [1, 0, 0], [0, 1, 0])
    F, M = np.array([0.0, 0.0, -1.0 * B]), np.array([0.0, 2.0 * B, 0.0])
    sol = js.solve(js.Scene(STRIP, START, end, point_loads=[js.PointLoad(0.4, F, moment=M)]))
    assert sol.converged and sol.meta.problem.disc.jumps == (0.4,)
    r = sol.reactions
    _, x, _ = sol.sample(11)  # (sample 4 is at s = 0.4 L)
    forces = np.asarray(r.start.force) + np.asarray(r.end.force) + F
    moments = (np.asarray(r.start.moment) + np.asarray(r.end.moment) + np.cross(np.asarray(end.position), np.asarray(r.end.force))
               + M + np.cross(np.asarray(x[4]), F))
    assert np.abs(forces).max() < 1e-12 * B and np.abs(moments).max() < 1e-10 * B


def test_3d_point_moments_and_traced_arc_lengths_are_refused():
    """A dead moment in 3D has no potential: refused with the moment off the width direction or
    with the full model forced; a traced arc length is refused where the load is built."""
    tilted = js.Scene(STRIP, START, None, point_loads=[js.PointLoad(0.5, [0, 0, 0.0], moment=[0, 1.0, 1.0])])
    with pytest.raises(InvalidSceneError, match="point moments are solved in the planar reduction") as info:
        js.solve(tilted)
    assert "\n" not in str(info.value)
    planar = js.Scene(STRIP, START, None, point_loads=[js.PointLoad(0.5, [0, 0, 0.0], moment=[0, 1.0, 0.0])])
    with pytest.raises(InvalidSceneError, match="Model\\(formulation='planar'\\)"):
        js.solve(planar, model=js.Model())
    with pytest.raises(InvalidSceneError, match="must be a concrete number"):
        jax.jit(lambda a: js.PointLoad(a, [0, 0, 1.0]).force)(0.5)


def test_interior_point_load_in_a_scene_file_and_the_command_line(tmp_path):
    """Interior [[loads.point]] tables (a force, a moment) round-trip through TOML, and the command
    line solves the scene."""
    from jaxstrip.cli import main as cli

    sc = js.Scene(STRIP, START, js.Clamp([0.8, 0, 0.1], [1, 0, 0], [0, 1, 0]),
                  point_loads=[js.PointLoad(0.3, [0, 0, -2.0 * B]), js.PointLoad(0.7, [0, 0, 0], moment=[0, 0.5 * B, 0])])
    path = tmp_path / "scene.toml"
    js.save_scene(sc, path)
    back, _ = js.load_scene(path)
    assert [pl.arc_length for pl in back.point_loads] == [0.3, 0.7]
    assert back.point_loads[0].moment is None
    np.testing.assert_array_equal(np.asarray(back.point_loads[1].moment), [0, 0.5 * B, 0])
    out = tmp_path / "result.json"
    assert cli(["solve", str(path), "--out", str(out)]) == 0
    import json
    doc = json.loads(out.read_text())
    np.testing.assert_allclose(doc["energy"], float(js.solve(sc).energy), rtol=1e-10)


def test_a_clip_at_the_equilibriums_own_pose_keeps_the_potential_with_point_loads():
    """A planar strip between two clamps under its load, a point force and a point moment at 0.7 L,
    clipped at 0.4 L in its own equilibrium pose: the same energy and total potential (the spans'
    loads, and the moment's angle, measured from the strip's start)."""
    start, end = START, js.Clamp([0.8, 0, 0.1], [1, 0, 0], [0, 1, 0])
    pls = [js.PointLoad(0.7, [0, 0, -1.0 * B], moment=[0, 0.5 * B, 0])]
    sol = js.solve(js.Scene(STRIP, start, end, point_loads=pls, distributed_load=[0, 0, -2 * B]))
    f = sol.fields(1001)
    _, x, _ = sol.sample(1001)
    clip = js.Clip(0.4, js.Clamp(np.asarray(x[400]), np.asarray(f["tangent"][400]), np.asarray(f["width_direction"][400])))
    cs = js.solve(js.Scene(STRIP, start, end, point_loads=pls, distributed_load=[0, 0, -2 * B], clips=[clip]))
    assert cs.converged and cs.spans[1].meta.problem.disc.jumps == pytest.approx((0.5,), abs=1e-15)
    np.testing.assert_allclose(float(cs.energy), float(sol.energy), rtol=1e-8)
    np.testing.assert_allclose(float(cs.stats["potential"]), float(sol.stats["potential"]), rtol=1e-9)


def test_sweep_with_an_interior_force_equals_a_loop_and_refuses_the_length():
    """js.sweep over the width of a planar strip between two clamps with a force at 0.3 L equals a
    loop of solves (the knot's position is the load's, read when the scene was built); sweeping the
    length, which would move the knot, is refused in one line."""
    sc = js.Scene(STRIP, START, js.Clamp([0.8, 0, 0.1], [1, 0, 0], [0, 1, 0]), point_loads=[js.PointLoad(0.3, [0, 0, -2 * B])])
    widths = jnp.array([0.01, 0.02, 0.03])
    sw = js.sweep(sc, width=widths)
    loop = [float(js.solve(js.Scene(js.Strip(1.0, float(w), 1e-3, 1e9, 0.0), sc.start, sc.end,
                                    point_loads=sc.point_loads)).energy) for w in widths]
    np.testing.assert_allclose(np.asarray(sw.energy), loop, rtol=1e-12)
    with pytest.raises(InvalidSceneError, match="sweep over length with point loads") as info:
        js.sweep(sc, length=jnp.array([1.0, 1.1]))
    assert "\n" not in str(info.value)


def test_a_free_ended_scene_of_traced_length_with_point_loads_is_refused():
    """Built on a traced length, a free-ended scene cannot tell a load at its end from one inside
    it: refused in one line instead of guessing."""
    def energy(L):
        strip = js.Strip(L, 0.01, 1e-3, 1e9, 0.0)
        return js.solve(js.Scene(strip, START, None, point_loads=[js.PointLoad(0.5, [0, 0, -B])])).energy

    with pytest.raises(InvalidSceneError, match="need a concrete strip length when the Scene is built") as info:
        jax.jit(energy)(1.0)
    assert "\n" not in str(info.value)
