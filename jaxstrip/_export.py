"""Export of solved strips: the surface mesh to OBJ and VTK (ParaView, Blender, MeshLab), the
sampled centre line and director to CSV and JSON; and readers for each, used by the round-trip
tests and handy for post-processing.

The mesh is the surface phi(s, v) = gamma(s) + v d(s) on a grid of ``n_length`` uniform arc
lengths by ``n_width`` uniform width coordinates v in [-b/2, b/2] (the rulings), with quadrilateral
faces; vertex k = i * n_width + j is (s_i, v_j).  Lengths are in the scene's units.  Every writer
is atomic: the file appears complete or not at all.  A solve that did not converge is refused.
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np

from ._clips import ClippedSolution
from ._io import _atomic_write_text
from ._solution import Solution, SolveError

__all__ = ["export_obj", "export_vtk", "export_csv", "export_json", "read_obj", "read_vtk",
           "read_csv", "read_json", "centre_line_table", "CENTRE_LINE_COLUMNS"]

#: Columns of the centre-line table (CSV header, JSON keys).
CENTRE_LINE_COLUMNS = ("s", "x", "y", "z", "director_x", "director_y", "director_z",
                       "kappa_n", "kappa_g", "tau_g", "d0", "regularity", "energy_density",
                       "bending_stress")


def _check(solution):
    if not isinstance(solution, (Solution, ClippedSolution)):
        raise TypeError(f"expected a jaxstrip Solution, got {type(solution).__name__}")
    if np.ndim(solution.result) != 0:
        raise ValueError("export takes a single Solution, not a batch (vmap) of solutions; index it first")
    if not solution.converged:
        raise SolveError(f"no equilibrium to export: {solution.reason}")


def _check_sizes(n_length, n_width=2):
    for name, v in (("n_length", n_length), ("n_width", n_width)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {v!r}")


def _mesh(solution, n_length, n_width):
    _check(solution)
    _check_sizes(n_length, n_width)
    _, _, X = solution.surface(n_length, n_width)
    X = np.asarray(X, float)
    i, j = np.meshgrid(np.arange(n_length - 1), np.arange(n_width - 1), indexing="ij")
    k = (i * n_width + j).ravel()
    faces = np.stack([k, k + n_width, k + n_width + 1, k + 1], axis=1)  # counter-clockwise about the normal
    return X.reshape(-1, 3), faces, X


def centre_line_table(solution, n: int = 101) -> dict:
    """The centre line, director and fields at n uniform arc lengths: {column: (n,) array} with
    the columns of ``CENTRE_LINE_COLUMNS`` (positions in scene units, curvatures times L)."""
    _check(solution)
    _check_sizes(n)
    s, x, d = (np.asarray(a, float) for a in solution.sample(n))
    f = {k: np.asarray(v, float) for k, v in solution.fields(n).items()}
    out = dict(s=s, x=x[:, 0], y=x[:, 1], z=x[:, 2], director_x=d[:, 0], director_y=d[:, 1], director_z=d[:, 2])
    for k in CENTRE_LINE_COLUMNS[7:]:
        out[k] = f[k]
    return out


# ---------------------------------------------------------------------------------------- OBJ
def export_obj(solution, path, n_length: int = 201, n_width: int = 9):
    """Wavefront OBJ: vertices, per-vertex surface normals and quadrilateral faces."""
    V, F, X = _mesh(solution, n_length, n_width)
    N = _vertex_normals(X).reshape(-1, 3)
    lines = [f"# jaxstrip surface: {n_length} x {n_width} vertices (arc length x width)",
             f"# energy {float(np.asarray(solution.energy)):.17g}"]
    lines += [f"v {a:.17g} {b:.17g} {c:.17g}" for a, b, c in V]
    lines += [f"vn {a:.17g} {b:.17g} {c:.17g}" for a, b, c in N]
    lines += ["f " + " ".join(f"{q + 1}//{q + 1}" for q in face) for face in F]
    _atomic_write_text(path, "\n".join(lines) + "\n")


def _vertex_normals(X):
    du = np.gradient(X, axis=0)
    dv = np.gradient(X, axis=1)
    n = np.cross(du, dv)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def read_obj(path):
    """(vertices (V, 3), faces (F, k) zero-based) of an OBJ file (v and f records only)."""
    V, F = [], []
    with open(path) as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                V.append([float(p) for p in parts[1:4]])
            elif parts[0] == "f":
                F.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    return np.asarray(V, float), np.asarray(F, int)


# ---------------------------------------------------------------------------------------- VTK
_VTK_FIELDS = ("energy_density", "kappa_n", "tau_g", "d0", "regularity", "bending_stress")


def export_vtk(solution, path, n_length: int = 201, n_width: int = 9):
    """Legacy VTK (ASCII POLYDATA): the surface with point data ``energy_density``, ``kappa_n``,
    ``tau_g``, ``d0``, ``regularity``, ``bending_stress`` (constant across the width, as in the
    model) and ``arc_length``; opens in ParaView and VisIt."""
    V, F, _ = _mesh(solution, n_length, n_width)
    f = {k: np.asarray(v, float) for k, v in solution.fields(n_length).items()}
    lines = ["# vtk DataFile Version 3.0", "jaxstrip developable strip surface", "ASCII",
             "DATASET POLYDATA", f"POINTS {len(V)} double"]
    lines += [f"{a:.17g} {b:.17g} {c:.17g}" for a, b, c in V]
    lines.append(f"POLYGONS {len(F)} {5 * len(F)}")
    lines += ["4 " + " ".join(str(q) for q in face) for face in F]
    lines.append(f"POINT_DATA {len(V)}")
    for name in ("arc_length",) + _VTK_FIELDS:
        values = f["s"] if name == "arc_length" else f[name]
        lines += [f"SCALARS {name} double 1", "LOOKUP_TABLE default"]
        lines += [f"{v:.17g}" for v in np.repeat(values, n_width)]
    _atomic_write_text(path, "\n".join(lines) + "\n")


def read_vtk(path):
    """(points (V, 3), polygons (F, k), {name: (V,) point data}) of a legacy ASCII POLYDATA file."""
    with open(path) as fh:
        tokens = fh.read().split("\n")
    it = iter(tokens)
    points, polys, data = None, None, {}
    n_points = 0
    for line in it:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "POINTS":
            n_points = int(parts[1])
            points = np.array([[float(v) for v in next(it).split()] for _ in range(n_points)])
        elif parts[0] == "POLYGONS":
            polys = np.array([[int(v) for v in next(it).split()[1:]] for _ in range(int(parts[1]))])
        elif parts[0] == "SCALARS":
            next(it)  # LOOKUP_TABLE
            data[parts[1]] = np.array([float(next(it)) for _ in range(n_points)])
    if points is None or polys is None:
        raise ValueError(f"{path} is not a legacy VTK POLYDATA file with POINTS and POLYGONS")
    return points, polys, data


# ---------------------------------------------------------------------------------------- CSV / JSON
def export_csv(solution, path, n: int = 101):
    """The centre-line table (``CENTRE_LINE_COLUMNS``) as CSV with a header row."""
    t = centre_line_table(solution, n)
    rows = [",".join(CENTRE_LINE_COLUMNS)]
    rows += [",".join(f"{t[c][i]:.17g}" for c in CENTRE_LINE_COLUMNS) for i in range(n)]
    _atomic_write_text(path, "\n".join(rows) + "\n")


def read_csv(path) -> dict:
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        cols = list(zip(*[[float(v) for v in row] for row in reader]))
    return {h: np.asarray(c) for h, c in zip(header, cols)}


def export_json(solution, path, n: int = 101):
    """The centre-line table as JSON: {"columns": {...}, "length", "width", "energy"}."""
    t = centre_line_table(solution, n)
    strip = solution.scene.strip
    doc = dict(length=float(np.asarray(strip.length)), width=float(np.asarray(strip.width)),
               energy=float(np.asarray(solution.energy)),
               columns={k: [float(v) for v in t[k]] for k in CENTRE_LINE_COLUMNS})
    _atomic_write_text(path, json.dumps(doc, indent=1) + "\n")


def read_json(path) -> dict:
    with open(path) as fh:
        doc = json.load(fh)
    return {k: np.asarray(v, float) for k, v in doc["columns"].items()}


def export(solution, path, **kwargs):
    """Write ``solution`` in the format of ``path``'s extension: .obj, .vtk, .csv or .json."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    writers = {".obj": export_obj, ".vtk": export_vtk, ".csv": export_csv, ".json": export_json}
    if ext not in writers:
        raise ValueError(f"cannot export to '{ext}': use one of {', '.join(writers)}")
    writers[ext](solution, path, **kwargs)
