"""Resolved or refused: the a-posteriori error estimate of every solve (``_resolution.py``)
against refinement studies, the refusal of unresolved answers, and the regularised ribbon model
(``Model(formulation="ribbon")``) against closed forms and its limits."""

import math

import jax
import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._resolution import refined
from scipy.linalg import expm

def _reactions(sol):
    r = sol.reactions
    return np.concatenate([np.ravel(x) for x in (r.start.force, r.start.moment, r.end.force, r.end.moment)])


@pytest.fixture(scope="module")
def spatial_ladder():
    """The spatial example at n_control 16 (unresolved in the reactions at 1e-6), 24 (the
    default) and 40 (the reference: its own estimate is below 1e-11)."""
    scene = examples.spatial()
    return scene, {n: js.solve(scene, discretisation=js.Discretisation(n_control=n), throw=False)
                   for n in (16, 24, 40)}


def test_estimate_is_the_error_measured_by_refinement(spatial_ladder):
    """The estimates of the energy's and the reactions' relative errors agree with the errors
    measured against a much finer discretisation (n = 40) to within a factor 1.5, where they are
    far above round-off.  (experiments/convergence.py measures more discretisations.)"""
    _, sols = spatial_ladder
    ref = sols[40]
    assert ref.converged and float(ref.stats["energy_error_estimate"]) < 1e-11
    E, R = float(ref.energy), _reactions(ref)
    for n in (16, 24):
        sol = sols[n]
        true_e = abs(float(sol.energy) - E) / abs(E)
        true_r = np.max(np.abs(_reactions(sol) - R)) / np.max(np.abs(R))
        est_e, est_r = float(sol.stats["energy_error_estimate"]), float(sol.stats["reaction_error_estimate"])
        assert true_e / 1.5 < est_e < 1.5 * true_e, (n, est_e, true_e)
        assert true_r / 1.5 < est_r < 1.5 * true_r, (n, est_r, true_r)


def test_estimate_holds_on_extra_knots(spatial_ladder):
    """On knots refined locally by extra simple knots (non-uniform spans; the refined
    discretisation of the estimate halves every span, extra knots kept) the solve converges to
    the reference's equilibrium, and the estimates agree with the errors measured against the
    n = 40 reference to within a factor 1.5."""
    scene, sols = spatial_ladder
    ref = sols[40]
    sol = js.solve(scene, discretisation=js.Discretisation(n_control=19, extra_knots=(0.1, 0.55, 0.8)))
    assert sol.meta.problem.disc.extra_knots == (0.1, 0.55, 0.8)
    true_e = abs(float(sol.energy) - float(ref.energy)) / abs(float(ref.energy))
    R = _reactions(ref)
    true_r = np.max(np.abs(_reactions(sol) - R)) / np.max(np.abs(R))
    est_e, est_r = float(sol.stats["energy_error_estimate"]), float(sol.stats["reaction_error_estimate"])
    assert 1e-10 < true_e < 1e-6 and true_r < 1e-6
    assert true_e / 1.5 < est_e < 1.5 * true_e, (est_e, true_e)
    assert true_r / 1.5 < est_r < 1.5 * true_r, (est_r, true_r)


def test_unresolved_answers_are_refused(spatial_ladder):
    """At n_control 16 the reactions' estimated error exceeds the default accuracy: the solve
    refuses (RESULTS.unresolved, and SolveError with throw=True); a looser accuracy accepts the
    same equilibrium, and accuracy=None reports no estimate and requires none."""
    scene, sols = spatial_ladder
    coarse = js.Discretisation(n_control=16)
    sol = sols[16]
    assert int(sol.result) == int(js.RESULTS.unresolved) and not sol.converged
    assert float(sol.stats["reaction_error_estimate"]) > 1e-6 and float(sol.stats["energy_error_estimate"]) < 1e-4
    with pytest.raises(js.SolveError, match="not resolved"):
        js.solve(scene, discretisation=coarse)
    loose = js.solve(scene, discretisation=coarse, accuracy=1e-4)
    assert loose.converged and float(loose.energy) == float(sol.energy)
    unchecked = js.solve(scene, discretisation=coarse, accuracy=None)
    assert unchecked.converged and math.isnan(float(unchecked.stats["energy_error_estimate"]))
    assert abs(float(unchecked.energy) - float(sol.energy)) <= 1e-12 * abs(float(sol.energy))
    assert sols[24].converged and float(sols[24].stats["accuracy"]) == 1e-6


def _twisted(a, thickness=1e-3, width=0.03):
    strip = js.Strip(length=1.0, width=width, thickness=thickness, youngs_modulus=1e9, poisson_ratio=0.3)
    return js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]),
                    js.Clamp([0.8, 0, 0.1], [1, 0, 0], [0, math.cos(a), math.sin(a)]))


RIBBON = js.Model(formulation="ribbon")


def _phi(v):
    """Audoly & Neukirch's phi in closed form (independent of the package's series)."""
    q = math.sqrt(abs(v) / 2)
    return 4 / v**2 * (0.5 - (math.cosh(q) - math.cos(q)) / (q * (math.sinh(q) + math.sin(q))))


def _helix_scene(c, t, width, thickness, nu=0.3):
    """Clamps at the ends of the uniform helix kappa_n L = c, tau_g L = t (constant Darboux
    vector (t, -c, 0) in the frame (tangent, width direction, normal)): the end pose is the SE(3)
    exponential of the twist, by scipy's expm."""
    X = np.zeros((4, 4))
    w = np.array([t, -c, 0.0])
    X[:3, :3] = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    X[0, 3] = 1.0
    G = expm(X)
    strip = js.Strip(length=1.0, width=width, thickness=thickness, youngs_modulus=1e9, poisson_ratio=nu)
    return js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]), js.Clamp(G[:3, 3], G[:3, 0], G[:3, 1]))


@pytest.mark.parametrize("width, thickness", [(0.03, 1e-3), (0.003, 1e-2)])
def test_uniform_helix_has_the_closed_form_ribbon_energy(width, thickness):
    """Every uniform helix is an equilibrium of a rod whose energy depends on its curvature
    strains (a wrench along the axis); clamped at its ends, the ribbon model returns it with
    the energy E L / B = W(c, t) = (1/2)[(1 - nu^2) c^2 + 2 (1 - nu) t^2
    + (lam^2 / 2)(nu c^2 + t^2)^2 phi(lam c)].  For the thick, narrow strip (lam = 3e-3) that is
    the Kirchhoff rod with EI = (1 - nu^2) B and the plate strip's GJ = 2 (1 - nu) B."""
    c, t, nu = 1.2, 0.7, 0.3
    scene = _helix_scene(c, t, width, thickness, nu)
    sol = js.solve(scene, model=RIBBON)
    lam = math.sqrt(12 * (1 - nu**2)) * width**2 / (thickness * 1.0)
    exact = 0.5 * ((1 - nu**2) * c**2 + 2 * (1 - nu) * t**2 + 0.5 * lam**2 * (nu * c**2 + t**2) ** 2 * _phi(lam * c))
    e = float(sol.energy) / float(scene.strip.bending_stiffness)
    assert abs(e - exact) <= 1e-9 * exact, (e, exact)
    if lam < 0.01:
        rod = 0.5 * ((1 - nu**2) * c**2 + 2 * (1 - nu) * t**2)
        assert abs(e - rod) <= 1e-6 * rod
    assert sol.stats["formulation"] == "ribbon" and sol.converged


def test_thin_ribbon_tends_to_the_sadowsky_strip():
    """The thin limit (lam -> infinity): on the spatial example the ribbon's energy approaches the
    Sadowsky (narrow developable) strip's from below, with the error falling as lam^(-1/2)
    (the edge layers of width sqrt(h / kappa)): 100 times thinner, 10 times closer."""
    scene = examples.spatial()
    sadowsky = float(js.solve(scene, model=js.Model(width_term="sadowsky")).energy)
    gaps = []
    for h in (1e-6, 1e-8):
        st = scene.strip
        thin = js.Scene(js.Strip(st.length, st.width, h, st.youngs_modulus, st.poisson_ratio), scene.start, scene.end)
        e = float(js.solve(thin, model=RIBBON).energy) / float(thin.strip.bending_stiffness)
        gaps.append((sadowsky / float(st.bending_stiffness) - e) / (sadowsky / float(st.bending_stiffness)))
    assert 0 < gaps[1] < gaps[0] < 0.05, gaps
    assert 7.0 < gaps[0] / gaps[1] < 14.0, gaps


def test_default_solve_falls_back_to_the_ribbon_where_the_developable_answer_is_refused():
    """Twisted clamps at 30 degrees: the developable model's answer is not resolved (its rulings
    spike at the twisted inflection points); the default solve returns the regularised ribbon
    model's resolved answer and says why.  The untwisted spatial example keeps the developable
    model."""
    sol = js.solve(_twisted(math.radians(30)))
    assert sol.converged and sol.stats["formulation"] == "ribbon"
    assert "refused" in sol.stats["model_reason"] and "ribbon" in sol.stats["model_reason"]
    forced = js.solve(_twisted(math.radians(30)), model=js.Model(), throw=False)
    assert not forced.converged and forced.stats["model_reason"] == "given (model=)"
    assert js.solve(examples.spatial()).stats["formulation"] == "darboux"



def _ribbon_W(k, t, lam, nu=0.3):
    """Audoly & Neukirch's density W(k, t) (units B / L, strains in 1 / L) from the closed-form phi."""
    return 0.5 * ((1 - nu**2) * k**2 + 2 * (1 - nu) * t**2 + 0.5 * lam**2 * (nu * k**2 + t**2) ** 2 * _phi(lam * k))


def test_an_answer_across_the_ribbon_densitys_non_convex_ridge_is_refused_as_such():
    """A wide strip (b = 0.1 L, lam = 33) between clamps twisted by 60 degrees: the ribbon model's
    answer crosses the density's non-convex ridge at its twisted inflection point, where the
    one-dimensional model has no length scale (its energies keep falling under refinement,
    experiments/wide_strips.py).  The solve refuses it as unresolved and says so;
    ``ribbon_convexity`` is the smallest eigenvalue of W's Hessian in (kappa_n, tau_g) along the
    answer: checked against central differences of the closed-form density at the fields there.
    The narrow strip's resolved ribbon answer (b = 0.03 L, 30 degrees) is convex everywhere."""
    sol = js.solve(_twisted(math.radians(60), width=0.1), model=RIBBON, throw=False)
    st = sol.stats
    assert int(sol.result) == int(js.RESULTS.unresolved) and "not convex" in sol.reason
    assert float(st["ribbon_convexity"]) < -1.0
    n_grid = 16 * (sol.meta.problem.disc.n_control - 5) + 1  # (the check grid: 16 points per span)
    f = sol.fields(n_grid, allow_unconverged=True)
    i = int(np.argmin(np.abs(np.asarray(f["s"]) - float(st["ribbon_convexity_at"]))))
    assert abs(float(f["s"][i]) - float(st["ribbon_convexity_at"])) < 1e-12
    k, t = float(f["kappa_n"][i]), float(f["tau_g"][i])
    lam = math.sqrt(12 * (1 - 0.3**2)) * 0.1**2 / 1e-3
    h = 1e-4
    W = lambda x, y: _ribbon_W(x, y, lam)  # noqa: E731
    H = np.array([[(W(k + h, t) - 2 * W(k, t) + W(k - h, t)) / h**2,
                   (W(k + h, t + h) - W(k + h, t - h) - W(k - h, t + h) + W(k - h, t - h)) / (4 * h * h)],
                  [0.0, (W(k, t + h) - 2 * W(k, t) + W(k, t - h)) / h**2]])
    H[1, 0] = H[0, 1]
    low = np.linalg.eigvalsh(H)[0]
    assert abs(low - float(st["ribbon_convexity"])) <= 1e-4 * abs(low), (low, float(st["ribbon_convexity"]))
    assert abs(lam * abs(t) - float(st["ribbon_twist_parameter"])) <= 1e-9 * lam * abs(t)
    narrow = js.solve(_twisted(math.radians(30)), model=RIBBON)
    assert narrow.converged and float(narrow.stats["ribbon_convexity"]) > 0


def test_default_start_snaps_past_a_fold_of_its_homotopy():
    """Twisted clamps at 60 degrees: the homotopy from the fitted uniform state (an artificial
    path) runs into a fold, and the default solve snaps past it to another branch
    (``stats.homotopy_snaps``).  Its answer is resolved and checked independently of that path:
    continuing the twist from the 45 degree answer (reached without a snap) by a warm start
    reaches the same equilibrium, and the discretisation with every knot span halved moves the
    energy by less than 1e-6.  A warm start never snaps: from the narrow strip's 45 degree
    equilibrium at end shortening 0.1 L the twist to 60 degrees passes a fold, and that solve
    is refused instead of jumping to another branch."""
    sixty = js.solve(_twisted(math.radians(60)))
    assert sixty.converged and sixty.stats["formulation"] == "ribbon" and bool(sixty.stats["stable"])
    assert int(sixty.stats["homotopy_snaps"]) >= 1
    below = js.solve(_twisted(math.radians(45)), model=RIBBON)
    assert below.converged and int(below.stats["homotopy_snaps"]) == 0
    twisted_on = js.solve(_twisted(math.radians(60)), init=below)
    assert int(twisted_on.stats["homotopy_snaps"]) == 0
    assert abs(float(twisted_on.energy) - float(sixty.energy)) <= 1e-10 * abs(float(sixty.energy))
    fine = js.solve(_twisted(math.radians(60)), init=sixty, model=RIBBON,
                    discretisation=refined(sixty.meta.problem.disc), accuracy=None)
    assert abs(float(fine.energy) - float(sixty.energy)) <= 1e-6 * abs(float(sixty.energy))

    def narrow(a):
        strip = js.Strip(length=1.0, width=0.01, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
        return js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]),
                        js.Clamp([0.9, 0, 0.1], [1, 0, 0], [0, math.cos(a), math.sin(a)]))

    start = js.solve(narrow(math.radians(45)), model=RIBBON)
    past = js.solve(narrow(math.radians(60)), init=start, throw=False)
    assert not past.converged and int(past.stats["homotopy_snaps"]) == 0
    assert js.solve(narrow(math.radians(60)), model=RIBBON).converged  # (from the default start: snaps)

@pytest.mark.slow  # (IPOPT on the ribbon model: its own compilations)
def test_ribbon_model_ipopt_cross_check():
    """IPOPT on the ribbon model's NLP (the formulation's own, ``ipopt_nlp``) reaches the Newton
    solver's equilibrium of the helix scene."""
    pytest.importorskip("cyipopt")
    scene = _helix_scene(1.2, 0.7, 0.03, 1e-3)
    newton = js.solve(scene, model=RIBBON)
    ipopt = js.solve(scene, model=RIBBON, method="ipopt")
    assert ipopt.stats["driver"] == "ipopt" and ipopt.stats["formulation"] == "ribbon"
    assert abs(float(ipopt.energy) - float(newton.energy)) <= 1e-9 * abs(float(newton.energy))
