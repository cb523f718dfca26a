"""The bad-input table: every invalid scene, and degenerate ones, gets a clear one-line error or a
solve with converged = False and a reason -- never a crash, never a NaN energy called converged.

Each row is (what, build, expected): ``build()`` makes the scene (and may raise); ``expected`` is
either ("error", words the one-line message must contain) or ("solve", check) where check gets the
Solution (solved with throw=False) and asserts what the row promises."""

import math

import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples

ST = examples.planar().strip
START = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])


def strip(**change):
    kw = dict(length=1.0, width=0.1, thickness=1e-4, youngs_modulus=4e9, poisson_ratio=0.38)
    kw.update(change)
    return js.Strip(**kw)


def scene(end, st=ST, start=START):
    return js.Scene(st, start, end)


def units(sol):
    return float(np.asarray(sol.scene.strip.bending_stiffness)) / float(np.asarray(sol.scene.strip.length))


def ring(sol):
    """Coincident clamps with equal frames: the strip closes into a circle, E = 2 pi^2 B / L."""
    assert sol.converged, sol.reason
    assert abs(float(sol.energy) / units(sol) - 2 * math.pi**2) < 1e-8 * 2 * math.pi**2


def converged_or_reason(sol):
    if not sol.converged:
        assert sol.reason and sol.reason != js.MESSAGES[js.RESULTS.successful]
        with pytest.raises(js.SolveError):
            sol.sample(5)


ROWS = [
    # strips
    ("negative length", lambda: strip(length=-1.0), ("error", "length must be positive")),
    ("zero width", lambda: strip(width=0.0), ("error", "width must be positive")),
    ("NaN thickness", lambda: strip(thickness=float("nan")), ("error", "thickness must be finite")),
    ("infinite modulus", lambda: strip(youngs_modulus=float("inf")), ("error", "youngs_modulus must be finite")),
    ("Poisson ratio above 1/2", lambda: strip(poisson_ratio=0.51), ("error", "poisson_ratio must lie in")),
    ("Poisson ratio -1", lambda: strip(poisson_ratio=-1.0), ("error", "poisson_ratio must lie in")),
    ("boolean width", lambda: strip(width=True), ("error", "got a boolean")),
    ("text width", lambda: strip(width="wide"), ("error", "must be a number")),
    ("curved band wider than its regularity limit", lambda: strip(width=2.5, reference_curvature=0.8),
     ("error", "beyond the regularity limit")),
    # clamps
    ("zero tangent", lambda: js.Clamp([0, 0, 0], [0, 0, 0], [0, 1, 0]), ("error", "tangent has zero length")),
    ("zero width direction", lambda: js.Clamp([0, 0, 0], [1, 0, 0], [0, 0, 0]), ("error", "width_direction has zero length")),
    ("width not normal to the tangent", lambda: js.Clamp([0, 0, 0], [1, 0, 0], [0.1, 1, 0]), ("error", "not orthogonal")),
    ("NaN position", lambda: js.Clamp([0, float("nan"), 0], [1, 0, 0], [0, 1, 0]), ("error", "position must be finite")),
    ("position with two components", lambda: js.Clamp([0, 0], [1, 0, 0], [0, 1, 0]), ("error", "shape")),
    # scenes
    ("clamps farther apart than the length", lambda: scene(js.Clamp([1.2, 0, 0], [1, 0, 0], [0, 1, 0])),
     ("error", "apart but the strip is only")),
    ("clamps one length apart, tangents not along the chord",
     lambda: scene(js.Clamp([1.0, 0, 0], [0, 0, 1], [0, 1, 0])), ("error", "pulled taut")),
    ("clamps one length apart, straight", lambda: scene(js.Clamp([0, 0, 1.0], [0, 0, 1], [0, 1, 0]),
                                                        start=js.Clamp([0, 0, 0], [0, 0, 1], [0, 1, 0])),
     ("error", "pulled taut")),
    # load control (Scene(end_force=...))
    ("non-finite end force", lambda: js.Scene(ST, START, js.Clamp([0.7, 0, 0], [1, 0, 0], [0, 1, 0]),
                                              end_force=[float("nan"), 0, 0]), ("error", "end_force must be finite")),
    ("zero end force", lambda: js.Scene(ST, START, js.Clamp([0.7, 0, 0], [1, 0, 0], [0, 1, 0]), end_force=[0, 0, 0]),
     ("error", "end_force is zero")),
    ("end force line farther than the length", lambda: js.Scene(ST, START, js.Clamp([0, 0, 1.5], [1, 0, 0], [0, 1, 0]),
                                                                 end_force=[1.0, 0, 0]),
     ("error", "apart across the end force but")),
    # degenerate scenes that have an answer
    ("coincident clamps, equal frames (a ring)", lambda: scene(js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])), ("solve", ring)),
    ("coincident clamps, opposite tangents", lambda: scene(js.Clamp([0, 0, 0], [-1, 0, 0], [0, 1, 0])),
     ("solve", converged_or_reason)),
    ("half-turn twist between the clamps", lambda: scene(js.Clamp([0.9, 0, 0], [1, 0, 0], [0, -1, 0])),
     ("solve", converged_or_reason)),
    ("half-turn twist, clamps close", lambda: scene(js.Clamp([0.5, 0, 0], [1, 0, 0], [0, -1, 0])),
     ("solve", converged_or_reason)),
    ("a twisted inflection point (S-shaped, sideways)", lambda: scene(js.Clamp([0.8, 0.3, 0], [1, 0, 0], [0, 1, 0])),
     ("solve", converged_or_reason)),
]


# The half-turn rows run the whole default fallback (the developable model refused, the ribbon model,
# a refinement): several compilations of their own, in the slow set.
SLOW_ROWS = ("half-turn twist between the clamps", "half-turn twist, clamps close")


@pytest.mark.parametrize("what,build,expected", [
    pytest.param(*r, id=r[0], marks=[pytest.mark.slow] if r[0] in SLOW_ROWS else []) for r in ROWS])
def test_bad_input_table(what, build, expected):
    kind, detail = expected
    if kind == "error":
        with pytest.raises(js.InvalidSceneError) as info:
            build()
        message = str(info.value)
        assert detail in message and "\n" not in message, message
        return
    sol = js.solve(build(), throw=False)
    energy = float(sol.energy)
    assert not (sol.converged and not math.isfinite(energy)), "a non-finite energy reported as converged"
    if sol.converged:
        assert sol.stats["regularity_margin"] > 0
        assert float(sol.stats["clamp_closure"]) < 1e-8
    detail(sol)
