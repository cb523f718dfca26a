"""IPOPT (cyipopt) as a cross-check: every variant against independent references and against the
Newton solver, and its failure modes (missing cyipopt, transformations, a solve that stops).

References: the exact elastica (SciPy shooting, ``jaxstrip.reference``) for the planar example;
for the 3D examples the Newton solution of the same Darboux functional (a different method on
the same discrete problem), and for the local formulation its convergence towards that solution
under refinement (it is a different discretisation of the same continuum problem)."""

import math
import sys

import jax
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples

from conftest import reference_elastica

pytest.importorskip("cyipopt")

LOCAL = js.Model(formulation="local")


@pytest.fixture(scope="module")
def elastica():
    return reference_elastica(0.7, 0.0, math.pi / 4, (-0.7, -4 * math.pi**2, 0.0), 20)


def _units(scene):
    B = float(np.asarray(scene.strip.bending_stiffness))
    L = float(np.asarray(scene.strip.length))
    return B / L, B / L**2


def _check_planar(sol, scene, ref, e_tol, f_tol):
    E_unit, F_unit = _units(scene)
    assert sol.converged, (sol.reason, sol.stats.get("ipopt_message"))
    assert abs(float(sol.energy) / E_unit - ref.energy) <= e_tol * ref.energy
    F = np.asarray(sol.reactions.end.force) / F_unit
    F_ref = np.array([ref.force[0], 0.0, ref.force[1]])
    assert np.max(np.abs(F - F_ref)) <= f_tol * np.linalg.norm(F_ref)
    _, x, _ = sol.sample(101)
    assert np.max(x[:, 2]) <= 1e-9 and np.min(x[:, 2]) < -0.3  # the branch below the chord


@pytest.mark.slow  # (IPOPT on the full model of a planar scene; the 3D cross-check below runs by default)
def test_darboux_ipopt_matches_exact_elastica(planar_scene, elastica):
    sol = js.solve(planar_scene, method="ipopt")
    _check_planar(sol, planar_scene, elastica, 1e-6, 1e-5)
    st = sol.stats
    assert st["method"] == "ipopt" and st["constraints"] == "exact"
    assert st["formulation"] == "darboux"  # only the default method picks the planar reduction
    assert st["ipopt_message"] == "Solve_Succeeded" and st["iterations"] > 0
    assert st["clamp_closure"] < 1e-9


@pytest.mark.slow  # the local formulation's IPOPT programs, two variants (about two minutes)
def test_local_ipopt_exact_and_penalty_match_exact_elastica(planar_scene, elastica):
    """Both of the paper-style variants (isometry as equality constraints, and as one fixed
    penalty weight) reach the exact elastica; the penalty's error shrinks like 1 / weight."""
    exact = js.solve(planar_scene, method="ipopt", model=LOCAL)
    _check_planar(exact, planar_scene, elastica, 1e-6, 1e-5)
    errors = []
    for weight in (1e4, 1e6):
        sol = js.solve(planar_scene, method="ipopt", model=LOCAL, constraints="penalty", penalty=weight, tol=1e-6)
        assert sol.converged, sol.stats["ipopt_message"]
        assert float(sol.stats["penalty_weight"]) == weight
        errors.append(abs(float(sol.energy) / _units(planar_scene)[0] - elastica.energy) / elastica.energy)
    assert errors[1] < errors[0] / 10


@pytest.mark.parametrize("name", ["spatial", pytest.param("curved", marks=pytest.mark.slow)])
def test_darboux_ipopt_agrees_with_newton_in_3d(name):
    scene = getattr(examples, name)()
    disc = examples.EXAMPLE_DISCRETISATION[name]
    newton = js.solve(scene, tol=1e-11, discretisation=disc)
    ipopt = js.solve(scene, method="ipopt", tol=1e-11, discretisation=disc)
    assert ipopt.converged
    E_unit, F_unit = _units(scene)
    assert abs(float(ipopt.energy) - float(newton.energy)) <= 1e-9 * abs(float(newton.energy))
    for end in ("start", "end"):
        for what, unit in (("force", F_unit), ("moment", E_unit)):
            a = np.asarray(getattr(getattr(ipopt.reactions, end), what)) / unit
            b = np.asarray(getattr(getattr(newton.reactions, end), what)) / unit
            assert np.max(np.abs(a - b)) <= 1e-7 * max(np.max(np.abs(b)), 1.0)
    _, xa, da = ipopt.sample(101)
    _, xb, db = newton.sample(101)
    L = float(np.asarray(scene.strip.length))
    assert np.max(np.abs(xa - xb)) <= 1e-8 * L and np.max(np.abs(da - db)) <= 1e-7


@pytest.mark.slow  # (the Darboux NLP on another discretisation: its own compilation)
def test_ipopt_without_accuracy_requirement_is_newtons():
    """accuracy=None asks nothing of the answer on every route: at 12 control values the spatial
    example's answer is refused as unresolved by default, and accepted with accuracy=None by
    IPOPT as by Newton, at the same equilibrium."""
    scene = examples.spatial()
    disc = js.Discretisation(n_control=12)
    assert not js.solve(scene, method="ipopt", discretisation=disc, throw=False).converged
    ipopt = js.solve(scene, method="ipopt", discretisation=disc, accuracy=None)
    newton = js.solve(scene, discretisation=disc, accuracy=None)
    assert ipopt.converged and np.isnan(float(ipopt.stats["energy_error_estimate"]))
    assert abs(float(ipopt.energy) - float(newton.energy)) <= 1e-9 * abs(float(newton.energy))


@pytest.mark.slow  # two extra compilations per discretisation and about 30 s of IPOPT per example
@pytest.mark.parametrize("name", ["spatial", "curved"])
def test_local_ipopt_converges_to_the_darboux_equilibrium_in_3d(name):
    """The local formulation (weak isometry constraints as IPOPT equality constraints) is another
    discretisation of the same strip: its energy approaches the Darboux equilibrium's under
    refinement.  The penalty variant approaches it as the weight grows (error O(1 / weight):
    measured 6e-2, 7e-3, 7e-4 on the spatial example at 1e4, 1e5, 1e6), and is accepted as an
    equilibrium by the penalised conditions it leaves, not by the fine-grid isometry violation
    (that one is the local discretisation's own error, 0.14 on the spatial example at n = 20
    with the constraints exact as well)."""
    scene = getattr(examples, name)()
    ref = float(js.solve(scene, discretisation=js.Discretisation(n_control=32), tol=1e-11).energy)
    # The local formulation's answers are measured here against the resolved Darboux reference
    # (errors of 1e-3 and less by design: a refinement study, and the penalty's O(1 / weight)):
    # they skip the a-posteriori estimate, which would refuse them (accuracy=None).
    errs = []
    for n in (20, 32):
        sol = js.solve(scene, method="ipopt", model=LOCAL, discretisation=js.Discretisation(n_control=n), tol=1e-9,
                       accuracy=None)
        assert sol.converged, sol.stats["ipopt_message"]
        errs.append(abs(float(sol.energy) / ref - 1.0))
    assert errs[0] < 1e-3 and errs[1] < errs[0] / 2
    pen, weak = [], []
    for weight in (1e4, 1e5):
        # (At the default discretisation: at the curved example's n_control = 28 the weight 1e5
        # lands IPOPT on a state with an edge of regression inside the band, regularity margin
        # -2e-4, refused; at 20 and 24 the margin is 0.17.)
        sol = js.solve(scene, method="ipopt", model=LOCAL, constraints="penalty", penalty=weight, tol=1e-4,
                       accuracy=None)
        assert sol.converged, sol.reason
        pen.append(abs(float(sol.energy) / ref - 1.0))
        weak.append(float(sol.stats["penalised_violation"]))
    assert pen[1] < pen[0] / 5 and pen[1] < 5e-2
    # The penalised conditions (what the weight acts on) fall like 1 / weight.
    assert weak[1] < weak[0] / 5, weak


def test_ipopt_failure_is_reported_and_not_an_equilibrium(planar_scene):
    sol = js.solve(planar_scene, method="ipopt", ipopt_options={"max_iter": 2}, throw=False)
    assert not sol.converged
    assert sol.result == js.RESULTS.ipopt_failed
    assert sol.stats["ipopt_message"] == "Maximum_Iterations_Exceeded"
    assert "IPOPT" in sol.reason
    with pytest.raises(js.SolveError):
        sol.sample(11)
    with pytest.raises(js.SolveError, match="Maximum_Iterations_Exceeded"):
        js.solve(planar_scene, method="ipopt", ipopt_options={"max_iter": 2})


def test_ipopt_bad_options_are_clear(planar_scene):
    with pytest.raises(js.InvalidSceneError, match="choose one of exact, penalty"):
        js.solve(planar_scene, method="ipopt", constraints="augmented_lagrangian")
    with pytest.raises(js.InvalidSceneError, match="no isometry constraints to penalise"):
        js.solve(planar_scene, method="ipopt", constraints="penalty")
    with pytest.raises(js.InvalidSceneError, match="penalty= applies to method='ipopt' only"):
        js.solve(planar_scene, penalty=1e6)
    with pytest.raises(js.InvalidSceneError, match="ipopt_options= applies"):
        js.solve(planar_scene, ipopt_options={"max_iter": 3})
    with pytest.raises(js.InvalidSceneError, match="cannot be jit-compiled"):
        jax.jit(lambda w: js.solve(planar_scene.__class__(
            planar_scene.strip.__class__(1.0, w, 1e-4, 4e9, 0.38), planar_scene.start, planar_scene.end),
            method="ipopt").energy)(0.1)


def test_missing_cyipopt_says_how_to_install(planar_scene, monkeypatch):
    monkeypatch.setitem(sys.modules, "cyipopt", None)  # import cyipopt now raises ImportError
    with pytest.raises(ImportError, match=r'pip install -e "\.\[ipopt\]"'):
        js.solve(planar_scene, method="ipopt")


def test_cli_method_ipopt(tmp_path):
    from jaxstrip import cli

    scene = tmp_path / "planar.toml"
    js.save_scene(examples.planar(), scene)
    out = tmp_path / "result.json"
    assert cli.main(["solve", str(scene), "--out", str(out), "--method", "ipopt"]) == 0
    res = js.read_result(out)
    assert res["method"] == "ipopt" and res["converged"]
    assert abs(res["energy"] / float(js.solve(examples.planar()).energy) - 1.0) < 1e-9


@pytest.mark.slow  # the L-BFGS solver's own compilation and 28,000 iterations on the curved band
def test_lbfgs_agrees_with_the_exact_elastica_and_with_newton(planar_scene, elastica):
    """The second method on the same functional: L-BFGS (optax) reaches the exact elastica and
    the Newton equilibrium of the curved band, within the tolerance it is given (1e-8)."""
    sol = js.solve(planar_scene, method="lbfgs", tol=1e-8)
    assert sol.stats["formulation"] == "darboux"
    _check_planar(sol, planar_scene, elastica, 1e-6, 1e-5)
    scene = examples.curved()
    disc = examples.EXAMPLE_DISCRETISATION["curved"]
    newton = js.solve(scene, tol=1e-11, discretisation=disc)
    lb = js.solve(scene, method="lbfgs", tol=1e-8, discretisation=disc)
    assert abs(float(lb.energy) / float(newton.energy) - 1.0) < 1e-6
    _, xa, _ = lb.sample(101)
    _, xb, _ = newton.sample(101)
    assert np.max(np.abs(xa - xb)) < 1e-5 * float(np.asarray(scene.strip.length))
