"""Loads along the strip and free ends: a cantilever under a uniform dead load against its closed
forms (small loads) and a shooting solution of its large deflection (``reference.loaded_cantilever``),
the reactions' balance, the Darboux formulation against the planar reduction, derivatives in the
load against central differences, vmap against a loop, and bad input."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip.reference import lateral_buckling_load, loaded_cantilever
from conftest import jit

STRIP = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
B = float(STRIP.bending_stiffness)
START = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
PLANAR = js.Model(formulation="planar")


def cantilever(qbar, strip=STRIP):
    """The strip clamped at the origin along +x (width along +y), free at s = L, under the dead
    load q = qbar B / L^3 per unit length along -z (in the bending plane)."""
    L = float(strip.length)
    q = qbar * float(strip.bending_stiffness) / L**3
    return js.Scene(strip, START, None, distributed_load=[0.0, 0.0, -q])


def tip(sol):
    _, x, _ = sol.sample(3)
    return np.asarray(x)[-1]


def tip_angle(sol):
    f = sol.fields(3)
    t = np.asarray(f["tangent"])[-1]
    return math.atan2(t[2], t[0])


def test_small_load_gives_the_linear_cantilever():
    """q L^3 / B = 1e-4: tip deflection q L^4 / (8 B) and tip rotation q L^3 / (6 B) to 1e-8
    relative (the geometric nonlinearity is of relative order (q L^3 / B)^2 = 1e-8 smaller), the
    start clamp's reactions balance the load: force q L up, moment q L^2 / 2 about the width
    axis, and the total potential is minus the bending energy (Clapeyron)."""
    qbar = 1e-4
    sol = js.solve(cantilever(qbar))
    assert sol.converged and sol.stats["formulation"] == "planar"
    x = tip(sol)
    np.testing.assert_allclose(x[2], -qbar / 8, rtol=1e-8)
    np.testing.assert_allclose(tip_angle(sol), -qbar / 6, rtol=1e-8)
    q = qbar * B
    r = sol.reactions
    np.testing.assert_allclose(np.asarray(r.start.force), [0, 0, q], rtol=0, atol=1e-8 * q)
    np.testing.assert_allclose(np.asarray(r.start.moment), [0, -q / 2, 0], rtol=0, atol=1e-8 * q)
    assert np.all(np.asarray(r.end.force) == 0) and np.all(np.asarray(r.end.moment) == 0)
    np.testing.assert_allclose(float(sol.stats["potential"]), -float(sol.energy), rtol=1e-8)


@pytest.mark.parametrize("qbar", [1.0, 10.0, 30.0])
def test_large_deflection_matches_the_shooting_solution(qbar):
    """Up to q L^3 / B = 30 (the tip hangs down by 0.87 L): tip position and total potential
    agree with the shooting solution of B theta'' = q (L - s) cos theta to 1e-8, and the solve's
    own error estimate says so."""
    ref = loaded_cantilever(qbar)
    sol = js.solve(cantilever(qbar))
    assert sol.converged
    x = tip(sol)
    np.testing.assert_allclose([x[0], x[2]], ref.tip, rtol=0, atol=1e-8)
    np.testing.assert_allclose(tip_angle(sol), ref.tip_angle, rtol=1e-8)
    np.testing.assert_allclose(float(sol.stats["potential"]) / B, ref.potential, rtol=1e-8)
    assert float(sol.stats["energy_error_estimate"]) < 1e-8


@pytest.mark.slow  # (the Darboux formulation with a free end: its own compilation; the clamped case below runs by default)
def test_the_full_model_gives_the_planar_cantilever():
    """The Darboux formulation (unknowns kappa_n and d0, its load integrated along the frame)
    finds the planar reduction's equilibrium at q L^3 / B = 30, and its reactions balance the load."""
    qbar = 30.0
    ref = loaded_cantilever(qbar)
    sol = js.solve(cantilever(qbar), model=js.Model())
    assert sol.converged and sol.stats["formulation"] == "darboux"
    x = tip(sol)
    np.testing.assert_allclose([x[0], x[2]], ref.tip, rtol=0, atol=1e-8)
    np.testing.assert_allclose(float(sol.stats["potential"]) / B, ref.potential, rtol=1e-8)
    q = qbar * B
    np.testing.assert_allclose(np.asarray(sol.reactions.start.force), [0, 0, q], rtol=0, atol=1e-8 * q)


def _hanging(qbar):
    """A strip hanging between two clamps 0.7 L apart at the same height, the start clamp's
    tangent 45 degrees down and the end clamp's 45 degrees up (a U), under its load."""
    q = qbar * B
    c = 1 / math.sqrt(2)
    return js.Scene(STRIP, js.Clamp([0, 0, 0], [c, 0, -c], [0, 1, 0]), js.Clamp([0.7, 0, 0], [c, 0, c], [0, 1, 0]),
                    distributed_load=[0, 0, -q])


def test_clamped_strip_under_load_balances_the_load():
    """Between two clamps: the two clamps' forces carry the whole load q L (by symmetry half
    each, vertically), the moments are opposite, and the load lowers the strip."""
    qbar = 20.0
    sol = js.solve(_hanging(qbar))
    assert sol.converged and sol.stats["formulation"] == "planar"
    q = qbar * B
    f0, f1 = np.asarray(sol.reactions.start.force), np.asarray(sol.reactions.end.force)
    # (The reactions are the forces the clamps exert on the strip.)
    np.testing.assert_allclose(f0 + f1, [0, 0, q], rtol=0, atol=1e-9 * q)
    np.testing.assert_allclose(f0[2], q / 2, rtol=1e-8)
    m0, m1 = np.asarray(sol.reactions.start.moment), np.asarray(sol.reactions.end.moment)
    np.testing.assert_allclose(m0[1], -m1[1], rtol=1e-8)
    # The load lowers the strip's centre of mass (Simpson's rule on 201 samples); the work is the
    # difference of the potential and the bending energy.
    unloaded = js.solve(_hanging(0.0))
    height = lambda sol: _simpson(np.asarray(sol.sample(201)[1])[:, 2])  # noqa: E731
    assert height(sol) < height(unloaded) < 0
    work = float(sol.energy) - float(sol.stats["potential"])
    np.testing.assert_allclose(work, -q * height(sol), rtol=1e-8)


def _simpson(y):
    h = 1.0 / (len(y) - 1)
    return h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())


@pytest.mark.slow  # (the Darboux formulation's loaded program: a compilation of about a minute; the ribbon model's
# buckling test below runs the same load code by default)
def test_the_full_model_gives_the_planar_strip_between_clamps():
    """The Darboux formulation's load (integrated along its frame) against the planar
    reduction's (a closed form in theta) between two clamps: the same potential and reactions."""
    planar = js.solve(_hanging(20.0))
    full = js.solve(_hanging(20.0), model=js.Model())
    assert full.stats["formulation"] == "darboux"
    np.testing.assert_allclose(float(full.stats["potential"]), float(planar.stats["potential"]), rtol=1e-9)
    F = np.asarray(planar.reactions.start.force)
    np.testing.assert_allclose(np.asarray(full.reactions.start.force), F, rtol=0, atol=1e-8 * np.abs(F).max())


def test_derivative_in_the_load_matches_central_differences():
    """d(tip deflection)/dq and d(potential)/dq through the equilibrium (implicit function
    theorem) against central differences of converged solves, to 1e-6."""
    qbar = 5.0

    def outputs(q):
        sc = js.Scene(STRIP, START, None, distributed_load=jnp.stack([0.0, 0.0, -q]))
        sol = js.solve(sc, model=PLANAR)
        _, x, _ = sol.sample(3)
        return jnp.stack([x[-1, 2], sol.stats["potential"], sol.reactions.start.moment[1]])

    q = qbar * B
    J = np.asarray(jax.jacfwd(outputs)(jnp.asarray(q)))
    h = 1e-4 * q
    fd = (np.asarray(outputs(jnp.asarray(q + h))) - np.asarray(outputs(jnp.asarray(q - h)))) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-6)


def test_vmap_over_load_equals_a_loop():
    """jax.vmap of js.solve over load magnitudes equals a loop of solves."""
    qs = jnp.asarray([1.0, 4.0, 9.0]) * B

    def energy(q):
        sc = js.Scene(STRIP, START, None, distributed_load=jnp.stack([0.0, 0.0, -q]))
        return js.solve(sc, model=PLANAR).energy

    batch = np.asarray(jax.vmap(energy)(qs))
    loop = np.array([float(energy(q)) for q in qs])
    np.testing.assert_allclose(batch, loop, rtol=1e-12)


@pytest.mark.parametrize("build, message", [
    (lambda: js.Scene(STRIP, START, None, distributed_load=[0.0, float("nan"), 0.0]), "distributed_load must be finite"),
    (lambda: js.Scene(STRIP, START, None, distributed_load=[0.0, 0.0]), "distributed_load must have shape (3,)"),
    (lambda: js.Scene(STRIP, START, None, end_force=[1.0, 0.0, 0.0]), "a free end (end=None) takes no end_force"),
])
def test_bad_load_input_is_refused_in_one_line(build, message):
    with pytest.raises(js.InvalidSceneError) as info:
        build()
    assert message in str(info.value) and "\n" not in str(info.value)


def test_sweep_over_the_load_equals_a_loop():
    """js.sweep over distributed_load (planar members with a free end: the planar reduction, one
    compiled batch) equals a loop of js.solve."""
    qs = np.array([[0, 0, -1.0], [0, 0, -5.0], [0, 0, -30.0]]) * B
    sol = js.sweep(cantilever(1.0), distributed_load=qs)
    assert np.all(np.asarray(sol.converged)) and sol.stats["formulation"] == "planar"
    for i, q in enumerate(qs):
        one = js.solve(js.Scene(STRIP, START, None, distributed_load=q))
        np.testing.assert_allclose(float(sol[i].energy), float(one.energy), rtol=1e-12)
        np.testing.assert_allclose(float(sol[i].stats["potential"]), float(one.stats["potential"]), rtol=1e-12)


def test_scene_file_round_trip_with_a_free_end_and_a_load(tmp_path):
    """[end] free = true and [loads] distributed = [...] are read and written back; the clamp's
    keys beside free = true are refused in one line."""
    scene = dataclasses.replace(cantilever(3.0), point_loads=(js.PointLoad(1.0, [0.0, 0.0, -0.5]),))
    path = tmp_path / "cantilever.toml"
    js.save_scene(scene, path)
    back, _ = js.load_scene(path)
    assert back.end is None and len(back.point_loads) == 1
    np.testing.assert_array_equal(np.asarray(back.distributed_load), np.asarray(scene.distributed_load))
    np.testing.assert_array_equal(np.asarray(back.point_loads[0].force), [0.0, 0.0, -0.5])
    text = path.read_text().replace("free = true", "free = true\nposition = [1.0, 0.0, 0.0]")
    path.write_text(text)
    with pytest.raises(js.InvalidSceneError, match="free = true is a free end") as info:
        js.load_scene(path)
    assert "\n" not in str(info.value)


def test_lateral_torsional_buckling_of_the_ribbon_model_at_the_rod_load():
    """The cantilever ribbon standing on its edge (width direction vertical, the load along it)
    stays exactly straight (it cannot bend in its own plane) and loses stability sideways where
    the stability eigenvalue of the straight state crosses zero.  The regularised ribbon model's
    second variation at k = t = 0 is the Kirchhoff rod's for any stretching parameter
    (``_ribbon_energy``: EI = (1 - nu^2) B, GJ = 2 (1 - nu) B), so it buckles at the rod's load
    q_c L^3 = 12.8538 sqrt(EI GJ) (``reference.lateral_buckling_load``, shooting on the
    linearised Kirchhoff equations): found within 0.2 % by interpolating the eigenvalue between
    0.99 q_c and 1.01 q_c, with the straight state stable below and unstable above."""
    nu = float(STRIP.poisson_ratio)
    qc = lateral_buckling_load() * math.sqrt((1 - nu**2) * 2 * (1 - nu))  # in units B / L^3
    on_edge = js.Scene(STRIP, js.Clamp([0, 0, 0], [1, 0, 0], [0, 0, 1]), None, distributed_load=[0, 0, -0.5 * qc * B])
    loads = [[0, 0, -f * qc * B] for f in (0.99, 1.01)]
    p = js.path(on_edge, distributed_loads=loads, model=js.Model(formulation="ribbon"))
    assert p.completed
    for sol, f in zip(p.solutions, (0.99, 1.01)):
        x = np.asarray(sol.sample(11)[1])
        assert np.max(np.abs(x[:, 1:])) < 1e-12  # straight
        assert bool(sol.stats["stable"]) == (f < 1)
    assert [(e.index, e.kind) for e in p.events] == [(1, "stability change")], p.events
    a, b = p.stability
    crossing = 0.99 + 0.02 * a / (a - b)
    assert abs(crossing - 1.0) < 2e-3, crossing
    assert "crosses zero near step" in p.events[0].message
    # Past the bifurcation, branch_switch=True leaves the unstable straight state along its
    # critical mode for the stable buckled branch: sideways (y) and twisted, its amplitude growing
    # like sqrt(q - q_c) (a supercritical pitchfork).
    fs = (0.99, 1.01, 1.04)
    p = js.path(on_edge, distributed_loads=[[0, 0, -f * qc * B] for f in fs], model=js.Model(formulation="ribbon"),
                branch_switch=True)
    assert p.completed and [(e.index, e.kind) for e in p.events] == [(1, "branch switch")], p.events
    side = [np.max(np.abs(np.asarray(sol.sample(21)[1])[:, 1])) for sol in p.solutions]
    assert side[0] < 1e-12 < 0.05 < side[1] < side[2]
    np.testing.assert_allclose(side[2] / side[1], 2.0, rtol=0.15)  # sqrt(0.04 / 0.01)
    assert all(bool(sol.stats["stable"]) for sol in p.solutions)
    assert "crossing zero near step 0.5" in p.events[0].message


@pytest.mark.parametrize("which", ["cantilever", pytest.param("hanging", marks=pytest.mark.slow)])
def test_ipopt_cross_check_under_load(which):
    """IPOPT on the same formulation (the total potential as its objective, the end conditions as
    its constraints, none for a free end) finds Newton's equilibria under load; the slow set runs
    it on the Darboux formulation too."""
    pytest.importorskip("cyipopt")
    scene = cantilever(30.0) if which == "cantilever" else _hanging(20.0)
    for model in [PLANAR] + ([js.Model()] if which == "hanging" else []):
        newton = js.solve(scene)
        ipopt = js.solve(scene, method="ipopt", model=model)
        assert ipopt.converged and newton.stats["formulation"] == "planar"
        np.testing.assert_allclose(float(ipopt.stats["potential"]), float(newton.stats["potential"]), rtol=1e-8)
        np.testing.assert_allclose(float(ipopt.energy), float(newton.energy), rtol=1e-8)


def test_gravity_is_the_weight_per_length():
    """Scene(gravity=g) with Strip(density=rho) is the distributed load rho h b g (and adds to a
    distributed_load); a negative density and gravity without a density are refused in one line;
    the scene file keeps both."""
    rho, g = 2000.0, np.array([0.0, 0.0, -9.81])
    strip = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3, density=rho)
    weight = rho * 1e-3 * 0.03 * g
    a = js.solve(js.Scene(strip, START, None, gravity=g))
    b = js.solve(js.Scene(strip, START, None, distributed_load=weight))
    np.testing.assert_allclose(float(a.stats["potential"]), float(b.stats["potential"]), rtol=1e-13)
    c = js.solve(js.Scene(strip, START, None, gravity=g, distributed_load=weight))
    d = js.solve(js.Scene(strip, START, None, distributed_load=2 * weight))
    np.testing.assert_allclose(float(c.stats["potential"]), float(d.stats["potential"]), rtol=1e-13)
    for build, message in [
        (lambda: js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3, density=-1.0),
         "strip density must be >= 0"),
        (lambda: js.Scene(STRIP, START, None, gravity=g), "scene gravity needs the strip's mass"),
    ]:
        with pytest.raises(js.InvalidSceneError, match=message) as info:
            build()
        assert "\n" not in str(info.value)


def test_scene_file_keeps_density_and_gravity(tmp_path):
    strip = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3, density=1500.0)
    scene = js.Scene(strip, START, None, gravity=[0.0, 0.0, -9.81])
    js.save_scene(scene, tmp_path / "s.toml")
    back, _ = js.load_scene(tmp_path / "s.toml")
    assert float(back.strip.density) == 1500.0 and np.asarray(back.gravity).tolist() == [0.0, 0.0, -9.81]


def test_cli_solves_a_free_end_and_refuses_its_path(tmp_path, capsys):
    """`jaxstrip solve` writes the cantilever's result (with its potential); `jaxstrip path`
    refuses a scene without an end clamp in one line and writes nothing."""
    from jaxstrip import cli

    scene_file = tmp_path / "cantilever.toml"
    js.save_scene(cantilever(3.0), scene_file)
    out = tmp_path / "result.json"
    assert cli.main(["solve", str(scene_file), "--out", str(out)]) == 0
    doc = js.read_result(out)
    np.testing.assert_allclose(doc["stats"]["potential"] / B, loaded_cantilever(3.0).potential, rtol=1e-8)
    capsys.readouterr()
    bad = tmp_path / "path.json"
    assert cli.main(["path", str(scene_file), "--out", str(bad), "--end-position", "0.5", "0", "0", "--steps", "2"]) != 0
    err = capsys.readouterr().err.strip()
    assert "the end is free" in err and "\n" not in err and not bad.exists()


def _tip_loaded(P, qbar=0.0):
    return js.Scene(STRIP, START, None, distributed_load=[0.0, 0.0, -qbar * B] if qbar else None,
                    point_loads=[js.PointLoad(1.0, [0.0, 0.0, -P * B])])


def test_point_force_at_the_free_end():
    """A dead force P at the free end: small P L^2 / B = 1e-4 gives the linear tip deflection
    P L^3 / (3B) and rotation P L^2 / (2B) to 1e-8; P L^2 / B = 5 with the weight q L^3 / B = 10
    matches the shooting solution (tip to 1e-8 L, potential to 1e-8); the start clamp carries
    P + q L."""
    small = js.solve(_tip_loaded(1e-4))
    assert small.converged and small.stats["formulation"] == "planar"
    np.testing.assert_allclose(tip(small)[2], -1e-4 / 3, rtol=1e-8)
    np.testing.assert_allclose(tip_angle(small), -1e-4 / 2, rtol=1e-8)
    ref = loaded_cantilever(10.0, tip=5.0)
    sol = js.solve(_tip_loaded(5.0, qbar=10.0))
    x = tip(sol)
    np.testing.assert_allclose([x[0], x[2]], ref.tip, rtol=0, atol=1e-8)
    np.testing.assert_allclose(float(sol.stats["potential"]) / B, ref.potential, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(sol.reactions.start.force)[2], 15.0 * B, rtol=1e-8)


@pytest.mark.parametrize("build, message", [
    (lambda: js.Scene(STRIP, START, None, point_loads=[js.PointLoad(1.5, [0.0, 0.0, -1.0])]), "inside the strip"),
    (lambda: js.Scene(STRIP, START, js.Clamp([0.5, 0, 0], [1, 0, 0], [0, 1, 0]),
                      point_loads=[js.PointLoad(1.0, [0.0, 0.0, -1.0])]), "the clamp carries it"),
    (lambda: js.PointLoad(1.0, [0.0, 0.0, -1.0], moment=[0.0, float("nan"), 0.0]), "moment must be finite"),
    (lambda: js.PointLoad(1.0, [0.0, float("nan"), 0.0]), "must be finite"),
])
def test_bad_point_loads_are_refused_in_one_line(build, message):
    with pytest.raises(js.InvalidSceneError, match=message) as info:
        build()
    assert "\n" not in str(info.value)


def test_a_load_out_of_the_bending_plane_takes_the_full_model():
    """The planar reduction is chosen only where every load lies in the bending plane: a load, a
    weight or a point force along the width direction makes the scene 3D (the plan, without a
    solve)."""
    from jaxstrip._plan import plan

    strip = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3, density=1000.0)
    side = [0.0, 1.0, 0.0]
    for scene, planar in [
        (js.Scene(strip, START, None, distributed_load=[0.0, 0.0, -1.0]), True),
        (js.Scene(strip, START, None, distributed_load=side), False),
        (js.Scene(strip, START, None, gravity=[0.0, 0.0, -9.81]), True),
        (js.Scene(strip, START, None, gravity=[0.0, -9.81, 0.0]), False),
        (js.Scene(strip, START, None, point_loads=[js.PointLoad(1.0, side)]), False),
    ]:
        assert (plan(scene).problem.formulation == "planar") == planar, scene


def test_point_force_derivatives_through_the_end_pose_equal_autodiff():
    """A point force at the free end is a load on the end pose: its gradient and Hessian come from
    the structured second variation of the end pose (no end conditions), and equal autodiff of
    the objective through the integrator."""
    from jaxstrip._darboux import make_darboux_problem
    from jaxstrip._loads import loads_of
    from jaxstrip._problem import scene_data

    scene = js.Scene(STRIP, START, None, point_loads=[js.PointLoad(1.0, [0.3 * B, -0.2 * B, -5 * B])])
    problem = make_darboux_problem(js.Discretisation(), js.Model(), loads=loads_of(scene))
    data = scene_data(scene)
    z = jnp.asarray(np.random.default_rng(1).normal(size=problem.n_free)) * 0.3
    # (Each side one jitted program: op by op, the autodiff Hessian through the integrator's
    # scans takes about a minute.)
    g, c, H, C = jit(problem.derivatives)(z, data, jnp.zeros(0), 10.0)
    assert c.shape == (0,) and C.shape == (0, problem.n_free)
    g_ad, H_ad = jit(lambda z, d: (jax.grad(problem.objective)(z, d, jnp.zeros(0), 10.0),
                                   jax.hessian(problem.lagrangian)(z, d, jnp.zeros(0))))(z, data)
    np.testing.assert_allclose(g, g_ad, rtol=0, atol=1e-12 * np.abs(g_ad).max())
    np.testing.assert_allclose(H, H_ad, rtol=0, atol=1e-12 * np.abs(H_ad).max())


def _loaded_state(formulation):
    """A cantilever under a distributed load and two interior point forces, and a state far from
    equilibrium: a tilted start clamp off the origin, kinks at the forces (steps of unequal
    length), a reference curvature (kg0 != 0)."""
    from jaxstrip._darboux import make_darboux_problem
    from jaxstrip._loads import loads_of
    from jaxstrip._problem import scene_data

    start = js.Clamp([0.1, 0.2, -0.1], [0.6, 0.0, 0.8], [0.0, 1.0, 0.0])
    forces = [js.PointLoad(0.37, [6 * B, 15 * B, -30 * B]), js.PointLoad(0.6, [0.0, -15 * B, 9 * B])]
    scene = js.Scene(dataclasses.replace(STRIP, reference_curvature=0.7), start, None,
                     distributed_load=[9 * B, -6 * B, -30 * B], point_loads=forces)
    model = js.Model(formulation=formulation) if formulation == "ribbon" else js.Model()
    problem = make_darboux_problem(js.Discretisation(16, kinks=(0.37, 0.6)), model, loads=loads_of(scene))
    data = scene_data(scene)
    rng = np.random.default_rng(7)
    z = jnp.asarray(np.concatenate([0.6 + 0.3 * rng.standard_normal(problem.n),
                                    0.2 * rng.standard_normal(problem.n_free - problem.n)]))
    assert float(data.kg0) != 0.0
    return problem, data, z


# (The ribbon model's twist map in the slow set: its loads' terms are the same code, and the
# lateral buckling test above checks its second variation under load.)
@pytest.mark.parametrize("formulation", ["darboux", pytest.param("ribbon", marks=pytest.mark.slow)])
def test_load_derivatives_along_the_strip_match_reverse_mode_and_differences(formulation):
    """The Newton loop's one-pass gradient and Hessian of a cantilever's total potential under a
    distributed load and interior point forces (the loads' part assembled from the steps' pieces
    and prefix sums, ``Kinematics.chain_derivatives``) against reverse mode of the objective
    through the integrator (the gradient, to round-off) and central differences of it (the
    Hessian, step 1e-4: to 1e-7 of its largest entry), for both torsion maps (the ruling fields
    and the ribbon model's twist).  (The slow set compares the loads' Hessian with jax.hessian
    to round-off.)"""
    problem, data, z = _loaded_state(formulation)
    g, _, H, _ = jit(lambda z: problem.derivatives(z, data, jnp.zeros(0), 10.0))(z)
    # (Reverse mode at z and at z -+ 1e-4 e_i: one vmapped program.)
    n = problem.n_free
    moves = jnp.concatenate([jnp.zeros((1, n)), 1e-4 * jnp.eye(n), -1e-4 * jnp.eye(n)])
    grads = jit(jax.vmap(lambda dz: jax.grad(problem.objective)(z + dz, data, jnp.zeros(0), 10.0)))(moves)
    g_rev, H_fd = grads[0], (grads[1:n + 1] - grads[n + 1:]) / 2e-4
    _, H_energy = jit(lambda z: problem._energy_derivatives(z, data))(z)
    assert np.abs(H_fd - H_energy).max() > 0.1 * np.abs(H_fd).max()  # (the loads' part matters)
    np.testing.assert_allclose(g, g_rev, rtol=0, atol=1e-13 * np.abs(g_rev).max())
    np.testing.assert_allclose(H, H_fd, rtol=0, atol=1e-7 * np.abs(H_fd).max())


@pytest.mark.slow  # (jax.hessian through the integrator: a compile of about half a minute each)
@pytest.mark.parametrize("formulation", ["darboux", "ribbon"])
def test_load_hessian_along_the_strip_equals_autodiff(formulation):
    """The structured Hessian of the loads along the strip equals jax.hessian of their potential
    through the integrator to round-off (1e-12 of its largest entry)."""
    problem, data, z = _loaded_state(formulation)
    _, H = jit(lambda z: problem._load_derivatives(z, data))(z)
    _, H_ad = jit(lambda z: problem.autodiff_load_derivatives(z, data))(z)
    np.testing.assert_allclose(H, H_ad, rtol=0, atol=1e-12 * np.abs(H_ad).max())
