"""Planning a solve (``_plan.plan``): which formulation, driver and start each scene gets; warm
starts matched by settings; ``Solution.stats`` as one typed record on every route."""

import dataclasses
import math

import jax
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import _plan, examples
from jaxstrip._darboux import make_darboux_problem
from jaxstrip._planar import make_planar_problem


def test_plan_routes():
    planar, spatial = examples.planar(), examples.spatial()
    p = _plan.plan(planar)
    assert (p.problem.formulation, p.driver, p.start) == ("planar", "planar", "default")
    assert _plan.plan(planar, "lbfgs").problem.formulation == "darboux"  # no reduction off the default method
    assert _plan.plan(planar, model=js.Model()).driver == "general"
    p = _plan.plan(spatial)
    assert (p.problem.formulation, p.driver) == ("darboux", "general")
    assert not p.opts.structured
    assert _plan.plan(spatial, discretisation=js.Discretisation(n_control=48)).opts.structured
    # (The structured Hessian's layout has consecutive span starts: not with a kink.)
    assert not _plan.plan(spatial, discretisation=js.Discretisation(n_control=48, kinks=(0.5,))).opts.structured
    assert _plan.plan(spatial, "ipopt").driver == "ipopt"
    assert _plan.plan(spatial, model=js.Model(formulation="local")).problem.formulation == "local"
    # A traced planar scene keeps the full model (derivatives out of the plane are the full model's).
    seen = []

    def f(x):
        end = js.Clamp(planar.end.position + x * np.array([1.0, 0, 0]), planar.end.tangent, planar.end.width_direction)
        seen.append(_plan.plan(js.Scene(planar.strip, planar.start, end)))
        return x

    jax.jit(f)(0.0)
    assert (seen[0].problem.formulation, seen[0].driver, seen[0].traced) == ("darboux", "general", True)


@pytest.mark.parametrize("kw, message", [
    (dict(method="bfgs"), "unknown method"),
    (dict(constraints="exact"), "unknown constraints"),
    (dict(method="lbfgs", stationary=True), "stationary=True"),
    (dict(penalty=1e4), "penalty= applies to method='ipopt'"),
    (dict(ipopt_options={}), "ipopt_options= applies"),
    (dict(model=js.Model(formulation="planar")), "planar reduction needs a planar scene"),
])
def test_plan_refuses_in_one_line(kw, message):
    with pytest.raises(js.InvalidSceneError, match=message) as err:
        _plan.plan(examples.spatial(), **kw)
    assert "\n" not in str(err.value)


def test_warm_start_matched_by_settings_not_identity(planar_scene, planar_solution):
    """The factories cache their problems (lru_cache(maxsize=32)); after an eviction the same
    settings build a new, equal problem, whose solves a Solution of the old one must warm-start."""
    moved = js.Scene(planar_scene.strip, planar_scene.start, planar_scene.end.moved([0.01, 0.0, 0.0]))
    reference = js.solve(moved, init=planar_solution)
    make_planar_problem.cache_clear()
    fresh = _plan.plan(moved, init=planar_solution).problem
    assert fresh is not planar_solution.meta.problem and fresh == planar_solution.meta.problem
    again = js.solve(moved, init=planar_solution)
    assert again.converged
    assert float(again.energy) == float(reference.energy)
    # A discretisation that init's fields cannot be interpolated onto (another degree) is still
    # refused.  (Another n_control of the same degree is now accepted: init's fields are
    # interpolated onto it, ``_plan._compatible``.)
    with pytest.raises(js.InvalidSceneError, match=r"another model \(or a discretisation of another degree\)"):
        js.solve(moved, init=planar_solution, discretisation=js.Discretisation(degree=4))


def test_problems_equal_by_settings():
    d, m = js.Discretisation(), js.Model()
    a = make_darboux_problem(d, m)
    make_darboux_problem.cache_clear()
    b = make_darboux_problem(d, m)
    assert a is not b and a == b and hash(a) == hash(b)
    assert a != make_darboux_problem(d, dataclasses.replace(m, width_term="sadowsky"))
    assert a != make_darboux_problem(d, m, loaded=True)


def _nan(v):
    return isinstance(v, float) and math.isnan(v)


def test_stats_one_record_on_every_route(planar_solution):
    fields = {f.name for f in dataclasses.fields(js.SolveStats)}
    spatial = js.solve(examples.spatial())
    routes = {"planar": planar_solution, "general": spatial}
    for name, sol in routes.items():
        st = sol.stats
        assert isinstance(st, js.SolveStats)
        assert set(st) == fields and len(st) == len(fields)
        assert st["stable"] == st.stable and st.driver == name
        assert _nan(st.ipopt_status) and st.ipopt_message is None  # not an IPOPT solve
        assert _nan(st.width_gauge)  # a residual of the local formulation only
        assert _nan(st.model_tol)  # no model_tol=
        assert bool(st.stable) and math.isfinite(float(st.stability_eigenvalue))
        assert "ipopt_status" not in st.applicable() and "stable" in st.applicable()
    with pytest.raises(KeyError, match="not a solve statistic"):
        spatial.stats["no_such_field"]


def test_stats_do_not_write_onto_the_solution():
    sol = js.solve(examples.spatial())
    before = dict(sol.__dict__)
    first = sol.stats
    assert sol.__dict__.keys() == before.keys()
    assert all(sol.__dict__[k] is before[k] for k in before)
    second = sol.stats  # the Hessian diagnostics are evaluated once, outside the Solution
    assert second.stability_eigenvalue is first.stability_eigenvalue
    assert float(second.hessian_condition) == float(first.hessian_condition)


def test_a_second_refinement_only_where_the_first_showed_the_b_spline_rate():
    """``further_refinement``: an answer still unresolved after one refinement is refined once more
    (warm, every span halved again) only where its worst estimate fell by at least REFINE_RATE
    from the coarse answer's, and not across the ribbon density's non-convex ridge."""

    @dataclasses.dataclass
    class Answer:  # (what the rule reads of a Solution)
        result: int
        stats: dict

    def answer(result, energy, reaction, convexity=float("nan")):
        return Answer(int(result), dict(energy_error_estimate=energy, reaction_error_estimate=reaction,
                                        ribbon_convexity=convexity))

    p = _plan.plan(examples.spatial(), discretisation=js.Discretisation(n_control=43))
    U, ok = js.RESULTS.unresolved, js.RESULTS.successful
    coarse = answer(U, 2.5e-5, 3.3e-4, 0.8)
    step = _plan.further_refinement(p, coarse, answer(U, 1.1e-6, 2.5e-5, 0.8))  # (13x: the measured 15 deg cell)
    assert step == (js.Discretisation(n_control=81), True)
    assert _plan.further_refinement(p, coarse, answer(U, 1.1e-6, 1.0e-4, 0.8)) is None  # (3.3x)
    assert _plan.further_refinement(p, coarse, answer(U, 1.1e-6, 2.5e-5, -20.0)) is None  # (across the ridge)
    assert _plan.further_refinement(p, coarse, answer(ok, 1e-9, 1e-8)) is None  # (resolved)
    assert _plan.further_refinement(p, coarse, answer(U, float("nan"), float("nan"))) is None
    assert _plan.further_refinement(p, answer(U, 1e-3, 2e-3), answer(U, 1e-7, 2e-6)) == (js.Discretisation(n_control=81), True)
