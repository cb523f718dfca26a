"""Shared fixtures: the planar scenes and their solutions, solved once per test session."""

import math

import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import examples


@pytest.fixture(scope="session")
def planar_scene():
    return examples.planar()


@pytest.fixture(scope="session")
def planar_solution(planar_scene):
    return js.solve(planar_scene)


def planar_end(end_xz, angle, strip=None):
    """A planar scene: start at the origin (tangent +x, width +y), end at (x, 0, z) with its
    tangent at ``angle`` from +x towards +z."""
    strip = strip or examples.planar().strip
    start = js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    end = js.Clamp([end_xz[0], 0.0, end_xz[1]], [math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0])
    return js.Scene(strip, start, end)


def bending_stiffness(scene):
    return float(np.asarray(scene.strip.bending_stiffness))
