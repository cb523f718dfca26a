"""Bad input gets a clear one-line error; a failed solve says so and never poses as an
equilibrium."""


import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples

GOOD = dict(length=1.0, width=0.1, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(length=0.0), "length must be positive"),
        (dict(length=-1.0), "length must be positive"),
        (dict(width=-0.1), "width must be positive"),
        (dict(thickness=0.0), "thickness must be positive"),
        (dict(youngs_modulus=-5.0), "youngs_modulus must be positive"),
        (dict(poisson_ratio=0.6), "poisson_ratio must lie in (-1, 0.5]"),
        (dict(poisson_ratio=-1.0), "poisson_ratio must lie in (-1, 0.5]"),
        (dict(length=float("nan")), "length must be finite"),
        (dict(width=float("inf")), "width must be finite"),
        (dict(reference_curvature=25.0), "beyond the regularity limit"),
        (dict(length="long"), "must be a number"),
    ],
)
def test_bad_strip(change, words):
    with pytest.raises(js.InvalidSceneError) as info:
        js.Strip(**{**GOOD, **change})
    msg = str(info.value)
    assert words in msg and "\n" not in msg


@pytest.mark.parametrize(
    "position, tangent, width_direction, words",
    [
        ([0, 0, 0], [0, 0, 0], [0, 1, 0], "tangent has zero length"),
        ([0, 0, 0], [1, 0, 0], [0, 0, 0], "width_direction has zero length"),
        ([0, 0, 0], [1, 0, 0], [1, 1, 0], "not orthogonal"),
        ([0, float("nan"), 0], [1, 0, 0], [0, 1, 0], "position must be finite"),
        ([0, 0], [1, 0, 0], [0, 1, 0], "shape (3,)"),
    ],
)
def test_bad_clamp(position, tangent, width_direction, words):
    with pytest.raises(js.InvalidSceneError) as info:
        js.Clamp(position, tangent, width_direction)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_clamps_farther_apart_than_the_length():
    strip = js.Strip(**GOOD)
    start = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
    with pytest.raises(js.InvalidSceneError, match="apart but the strip is only"):
        js.Scene(strip, start, js.Clamp([1.2, 0, 0], [1, 0, 0], [0, 1, 0]))


def test_unknown_method_and_options():
    scene = examples.planar()
    with pytest.raises(js.InvalidSceneError, match="unknown method"):
        js.solve(scene, method="simplex")
    with pytest.raises(js.InvalidSceneError, match="unknown constraints"):
        js.solve(scene, constraints="magic")
    with pytest.raises(js.InvalidSceneError, match="n_control must be"):
        js.Discretisation(n_control=5)
    with pytest.raises(js.InvalidSceneError, match="extra_knots must be increasing arc lengths"):
        js.Discretisation(extra_knots=(0.5, 0.2))
    with pytest.raises(js.InvalidSceneError, match="extra_knots must be at other arc lengths than its kinks"):
        js.Discretisation(n_control=30, kinks=(0.5,), extra_knots=(0.5,))
    with pytest.raises(js.InvalidSceneError, match=r"n_control must be >= 9 for 5 breaks"):
        js.Discretisation(n_control=8, degree=3, extra_knots=(0.1, 0.2, 0.3, 0.4, 0.5))
    with pytest.raises(js.InvalidSceneError, match="width_term"):
        js.Model(width_term="plate")


def test_failed_solve_is_reported_and_not_presented(planar_scene):
    # A tolerance below round-off cannot be met: the solve must say so.
    with pytest.raises(js.SolveError):
        js.solve(planar_scene, tol=1e-30)
    sol = js.solve(planar_scene, tol=1e-30, throw=False)
    assert not sol.converged
    assert isinstance(sol.reason, str) and sol.reason != "converged"
    with pytest.raises(js.SolveError):
        sol.sample(101)
    with pytest.raises(js.SolveError):
        sol.fields(101)


def test_compressed_straight_strip_is_never_an_equilibrium():
    """Pure end shortening of the straight strip is an exact bifurcation.  The default
    continuation never reports the compressed straight state (the strip cannot stretch) and
    reaches the first, symmetric clamped buckling mode: the elastica of the shooting reference."""
    import math

    from jaxstrip.reference import clamped_elastica

    strip = examples.planar().strip
    scene = js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]), js.Clamp([0.8, 0, 0], [1, 0, 0], [0, 1, 0]))
    sol = js.solve(scene)
    B = float(strip.bending_stiffness)
    ref = clamped_elastica(0.8, 0.0, 0.0, guess=(-0.5, -4 * math.pi**2, 0.0), steps=20)
    assert abs(float(sol.energy) / B - ref.energy) < 1e-8 * ref.energy
    F = np.asarray(sol.reactions.end.force)[[0, 2]] / B
    assert np.max(np.abs(F - ref.force)) < 1e-6 * np.linalg.norm(ref.force)
    s, x, d = sol.sample(101)
    assert np.max(np.abs(np.asarray(x)[:, 2])) > 0.1  # buckled out of the line
    assert np.max(np.abs(np.asarray(x)[:, 1])) < 1e-12  # and stayed planar
