"""Rigid motions of both clamps move the equilibrium rigidly; a planar scene stays planar."""


import numpy as np
import pytest

import jaxstrip as js
from jaxstrip._geometry import rotation_matrix


def _moved(scene, R, shift):
    def clamp(c):
        return js.Clamp(R @ np.asarray(c.position) + shift, R @ np.asarray(c.tangent), R @ np.asarray(c.width_direction))
    return js.Scene(scene.strip, clamp(scene.start), clamp(scene.end))


def test_translation(planar_scene, planar_solution):
    shift = np.array([0.4, -2.0, 1.5])
    moved = js.solve(_moved(planar_scene, np.eye(3), shift))
    assert abs(float(moved.energy) - float(planar_solution.energy)) <= 1e-9 * float(planar_solution.energy)
    _, x0, _ = planar_solution.sample(101)
    _, x1, _ = moved.sample(101)
    assert np.max(np.abs(np.asarray(x1) - np.asarray(x0) - shift)) < 1e-8


@pytest.mark.parametrize("w", [
    (0.3, -1.1, 0.7),
    (0.3, 0.0, 0.0),
    (0.0, 0.0, 0.5),
])
def test_rigid_motion(planar_scene, planar_solution, w):
    R = np.asarray(rotation_matrix(np.array(w)))
    shift = np.array([0.4, -2.0, 1.5])
    moved = js.solve(_moved(planar_scene, R, shift))
    E0, E1 = float(planar_solution.energy), float(moved.energy)
    assert abs(E1 - E0) <= 1e-9 * abs(E0)
    _, x0, d0 = planar_solution.sample(101)
    _, x1, d1 = moved.sample(101)
    assert np.max(np.abs(np.asarray(x1) - (np.asarray(x0) @ R.T + shift))) < 1e-8
    assert np.max(np.abs(np.asarray(d1) - np.asarray(d0) @ R.T)) < 1e-7
    F0 = np.asarray(planar_solution.reactions.end.force)
    F1 = np.asarray(moved.reactions.end.force)
    assert np.max(np.abs(F1 - R @ F0)) < 1e-8 * np.linalg.norm(F0)
    M0 = np.asarray(planar_solution.reactions.end.moment)
    M1 = np.asarray(moved.reactions.end.moment)
    assert np.max(np.abs(M1 - R @ M0)) < 1e-8 * np.linalg.norm(M0)


def test_planar_scene_stays_planar(planar_solution):
    s, x, d = planar_solution.sample(201)
    assert np.max(np.abs(np.asarray(x)[:, 1])) < 1e-12
    # the director is the width direction +y (no ruling angle in pure bending)
    assert np.max(np.abs(np.asarray(d) - np.array([0.0, 1.0, 0.0]))) < 1e-10
    assert float(planar_solution.stats["developability"]) < 1e-12
    assert float(planar_solution.stats["geodesic_curvature"]) < 1e-12
