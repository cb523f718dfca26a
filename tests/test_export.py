"""Export round trips: every file written is read back and compared with the solution."""

from __future__ import annotations

import os

import numpy as np
import pytest

import jaxstrip as js
from jaxstrip import _export as ex


def test_obj_round_trip(planar_solution, tmp_path):
    path = tmp_path / "strip.obj"
    js.export_obj(planar_solution, path, n_length=41, n_width=5)
    V, F = ex.read_obj(path)
    _, _, X = planar_solution.surface(41, 5)
    np.testing.assert_allclose(V, np.asarray(X).reshape(-1, 3), rtol=0, atol=1e-15)
    assert F.shape == (40 * 4, 4) and F.min() == 0 and F.max() == 41 * 5 - 1
    # Faces are the grid quads: opposite corners are one arc-length step and one width step apart.
    d = np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1)
    np.testing.assert_allclose(d, 1.0 / 40, rtol=1e-3)
    d = np.linalg.norm(V[F[:, 0]] - V[F[:, 3]], axis=1)
    np.testing.assert_allclose(d, float(planar_solution.scene.strip.width) / 4, rtol=1e-9)


def test_vtk_round_trip(planar_solution, tmp_path):
    path = tmp_path / "strip.vtk"
    js.export_vtk(planar_solution, path, n_length=31, n_width=3)
    P, F, data = ex.read_vtk(path)
    _, _, X = planar_solution.surface(31, 3)
    np.testing.assert_allclose(P, np.asarray(X).reshape(-1, 3), rtol=0, atol=1e-15)
    assert F.shape == (30 * 2, 4)
    f = planar_solution.fields(31)
    for name in ("energy_density", "kappa_n", "d0", "regularity", "bending_stress"):
        np.testing.assert_allclose(data[name], np.repeat(np.asarray(f[name]), 3), rtol=1e-15, atol=1e-300)
    np.testing.assert_allclose(data["arc_length"][::3], np.asarray(f["s"]), rtol=1e-15)


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_centre_line_round_trip(planar_solution, tmp_path, fmt):
    path = tmp_path / f"line.{fmt}"
    js.export(planar_solution, path, n=57)
    back = ex.read_csv(path) if fmt == "csv" else ex.read_json(path)
    assert tuple(back) == ex.CENTRE_LINE_COLUMNS
    s, x, d = (np.asarray(a) for a in planar_solution.sample(57))
    np.testing.assert_allclose(back["s"], s, rtol=0, atol=1e-16)
    np.testing.assert_allclose(np.stack([back["x"], back["y"], back["z"]], 1), x, rtol=0, atol=1e-16)
    np.testing.assert_allclose(np.stack([back["director_x"], back["director_y"], back["director_z"]], 1), d,
                               rtol=0, atol=1e-16)


def test_export_refuses_bad_requests(planar_solution, tmp_path):
    with pytest.raises(ValueError, match="use one of"):
        js.export(planar_solution, tmp_path / "strip.stl")
    with pytest.raises(ValueError, match="n_length must be an integer >= 2"):
        js.export_obj(planar_solution, tmp_path / "a.obj", n_length=1)
    with pytest.raises(TypeError, match="expected a jaxstrip Solution"):
        js.export_csv("not a solution", tmp_path / "a.csv")
    assert os.listdir(tmp_path) == []  # nothing half-written
