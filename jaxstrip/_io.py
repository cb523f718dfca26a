"""Scene files (TOML) and result files (JSON).

A scene file has three required tables and three optional ones::

    [strip]                      # the Strip fields
    length = 1.0
    width = 0.1
    thickness = 0.001
    youngs_modulus = 1.2e4
    poisson_ratio = 0.0
    reference_curvature = 0.0    # optional

    [start]                      # the Clamp fields, 3-lists
    position = [0.0, 0.0, 0.0]
    tangent = [1.0, 0.0, 0.0]
    width_direction = [0.0, 1.0, 0.0]

    [end]
    position = [0.7, 0.0, 0.0]
    tangent = [0.70710678118654757, 0.0, 0.70710678118654757]
    width_direction = [0.0, 1.0, 0.0]
    force = [-1.0, 0.0, 0.0]     # optional: load control (Scene.end_force), the end slides along it
    # (or only  free = true: a free end, Scene(end=None))

    [loads]                      # optional
    distributed = [0.0, 0.0, -0.3]   # Scene.distributed_load: force per unit length, world axes
    gravity = [0.0, 0.0, -9.81]      # Scene.gravity: with [strip] density = ..., the strip's weight

    [[loads.point]]              # optional, repeatable: Scene.point_loads (inside the strip, or at a free end)
    arc_length = 1.0
    force = [0.0, 0.0, -0.01]
    # moment = [0.0, 0.002, 0.0]     # optional: a point moment (planar scenes, along the width direction)

    [[clips]]                    # optional, repeatable: Scene.clips, in increasing arc length
    arc_length = 0.5
    position = [0.4, 0.0, 0.1]
    tangent = [1.0, 0.0, 0.0]
    width_direction = [0.0, 1.0, 0.0]

    [solver]                     # optional: method, tolerance, constraints, and the Discretisation's
    method = "newton"            #   n_control, degree, n_gauss, test_degree, grading, kinks, jumps, extra_knots

    [model]                      # optional: width_term, clamp_ruling, formulation
    width_term = "wunderlich"

``load_scene`` returns ``(scene, options)`` where ``options`` holds only what the file gives, under
the keyword names of ``jaxstrip.solve`` (``method``, ``tol``, ``constraints``, ``model``,
``discretisation``), so that ``solve(scene, **options)`` solves the scene as the file describes.

Every file is written atomically: to a temporary file in the destination's directory, then moved
over the destination with ``os.replace``, so a reader never sees a half-written file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile

import numpy as np

from ._input import MIN_SAMPLES, read_scene_document
from ._version import __version__
from ._scene import CONSTRAINTS, METHODS, Clamp, Clip, Discretisation, InvalidSceneError, Model, PointLoad, Scene, Strip

__all__ = ["load_scene", "save_scene", "write_result", "read_result", "MIN_SAMPLES"]

_STRIP_REQUIRED = ("length", "width", "thickness", "youngs_modulus", "poisson_ratio")
_STRIP_OPTIONAL = ("reference_curvature", "density")
_CLAMP_KEYS = ("position", "tangent", "width_direction")
_END_OPTIONAL = ("force", "free")  # Scene.end_force; free = true: Scene(end=None)
_LOAD_KEYS = ("distributed", "gravity", "point")  # Scene.distributed_load, Scene.gravity, Scene.point_loads
_POINT_KEYS = ("arc_length", "force")  # a PointLoad
_CLIP_KEYS = ("arc_length",) + _CLAMP_KEYS  # a Clip
_DISC_INTEGERS = ("n_control", "degree", "n_gauss", "test_degree")
_DISC_LISTS = ("kinks", "jumps", "extra_knots")  # (arc lengths / L)
_DISC_KEYS = _DISC_INTEGERS + ("grading",) + _DISC_LISTS  # (a Discretisation's fields)
_SOLVER_KEYS = ("method", "tolerance", "constraints") + _DISC_KEYS
_MODEL_KEYS = ("width_term", "clamp_ruling", "formulation")
_TABLES = {
    "strip": _STRIP_REQUIRED + _STRIP_OPTIONAL,
    "start": _CLAMP_KEYS,
    "end": _CLAMP_KEYS + _END_OPTIONAL,
    "loads": _LOAD_KEYS,
    "solver": _SOLVER_KEYS,
    "model": _MODEL_KEYS,
    "clips": _CLIP_KEYS,
}
_REQUIRED_TABLES = ("strip", "start", "end")
_OPTION_KEYS = ("method", "tol", "constraints", "model", "discretisation")


def _methods():
    # Every constraint treatment of some method; solve() checks the method's own list.
    return METHODS, tuple(dict.fromkeys(c for m in METHODS for c in CONSTRAINTS[m]))


# ---------------------------------------------------------------------------------------------
# atomic writes


def _umask() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on success move it over ``path`` (os.replace).

    On any exception the temporary file is removed and ``path`` is left untouched.  The final file
    gets the permissions an ordinary ``open(path, "w")`` would give it.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _atomic_write_text(path, text: str):
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())


# ---------------------------------------------------------------------------------------------
# scene files


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(table, key, value):
    if not _is_number(value):
        raise InvalidSceneError(f"[{table}] {key} must be a number, got {value!r}")
    return float(value)


def _vector(table, key, value):
    if not (isinstance(value, list) and len(value) == 3 and all(_is_number(x) for x in value)):
        raise InvalidSceneError(f"[{table}] {key} must be a list of 3 numbers, got {value!r}")
    return [float(x) for x in value]


def _check_keys(table, given, allowed, required=()):
    for key in given:
        if key not in allowed:
            raise InvalidSceneError(
                f"unknown key {key!r} in [{table}]; allowed keys: {', '.join(allowed)}"
            )
    missing = [k for k in required if k not in given]
    if missing:
        raise InvalidSceneError(
            f"[{table}] is missing required key{'s' if len(missing) > 1 else ''} "
            f"{', '.join(repr(k) for k in missing)}; required keys: {', '.join(required)}"
        )


def _clamp(name, table):
    _check_keys(name, table, _TABLES[name], _CLAMP_KEYS)
    values = {k: _vector(name, k, table[k]) for k in _CLAMP_KEYS}
    try:
        return Clamp(**values)
    except InvalidSceneError as e:
        raise InvalidSceneError(f"[{name}] {str(e).removeprefix('clamp ')}") from None


def scene_from_dict(doc: dict):
    """(Scene, options) from a parsed scene document (the dict ``tomllib`` returns)."""
    if not isinstance(doc, dict):
        raise InvalidSceneError("a scene must be a table of tables")
    for name, value in doc.items():
        if name not in _TABLES:
            if isinstance(value, dict):
                raise InvalidSceneError(f"unknown table [{name}]; allowed tables: {', '.join(_TABLES)}")
            raise InvalidSceneError(
                f"unknown top-level key {name!r}; keys belong in the tables {', '.join(_TABLES)}")
        if name == "clips":
            if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
                raise InvalidSceneError("clips must be an array of tables: [[clips]] with arc_length, position, tangent, "
                                        "width_direction")
        elif not isinstance(value, dict):
            raise InvalidSceneError(f"[{name}] must be a table, got {type(value).__name__} {value!r}")
    missing = [t for t in _REQUIRED_TABLES if t not in doc]
    if missing:
        raise InvalidSceneError(
            f"missing table{'s' if len(missing) > 1 else ''} {', '.join(f'[{t}]' for t in missing)}; "
            f"a scene needs {', '.join(f'[{t}]' for t in _REQUIRED_TABLES)}"
        )

    strip_t = doc["strip"]
    _check_keys("strip", strip_t, _TABLES["strip"], _STRIP_REQUIRED)
    values = {k: _number("strip", k, v) for k, v in strip_t.items()}
    try:
        strip = Strip(**values)
    except InvalidSceneError as e:
        raise InvalidSceneError(f"[strip] {str(e).removeprefix('strip ')}") from None
    start = _clamp("start", doc["start"])
    end_t = doc["end"]
    free = end_t.get("free", False)
    if not isinstance(free, bool):
        raise InvalidSceneError(f"[end] free must be true or false, got {free!r}")
    if free:
        extra = [k for k in end_t if k != "free"]
        if extra:
            raise InvalidSceneError(f"[end] free = true is a free end and takes no {extra[0]!r}; "
                                    "drop the clamp's keys or free = true")
        end = None
    else:
        end = _clamp("end", {k: v for k, v in end_t.items() if k != "free"})
    force = None
    if "force" in end_t:  # (beside free = true refused above)
        force = _vector("end", "force", end_t["force"])
    distributed = gravity = None
    points = []
    loads_t = doc.get("loads")
    if loads_t is not None:
        _check_keys("loads", loads_t, _LOAD_KEYS)
        if "distributed" in loads_t:
            distributed = _vector("loads", "distributed", loads_t["distributed"])
        if "gravity" in loads_t:
            gravity = _vector("loads", "gravity", loads_t["gravity"])
        if "point" in loads_t:
            entries = loads_t["point"]
            if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
                raise InvalidSceneError("[loads] point must be an array of tables: [[loads.point]] with arc_length and force")
            for e in entries:
                _check_keys("loads.point", e, _POINT_KEYS + ("moment",), _POINT_KEYS)
                try:
                    points.append(PointLoad(_number("loads.point", "arc_length", e["arc_length"]),
                                            _vector("loads.point", "force", e["force"]),
                                            _vector("loads.point", "moment", e["moment"]) if "moment" in e else None))
                except InvalidSceneError as err:
                    raise InvalidSceneError(f"[[loads.point]] {err}") from None
    clips = []
    for i, e in enumerate(doc.get("clips", [])):
        _check_keys("clips", e, _CLIP_KEYS, _CLIP_KEYS)
        try:
            clips.append(Clip(_number("clips", "arc_length", e["arc_length"]),
                              _clamp("clips", {k: v for k, v in e.items() if k != "arc_length"})))
        except InvalidSceneError as err:
            raise InvalidSceneError(f"[[clips]] number {i + 1}: {err}") from None
    try:
        scene = Scene(strip, start, end, end_force=force, distributed_load=distributed, gravity=gravity,
                      point_loads=tuple(points), clips=tuple(clips))
    except InvalidSceneError as e:
        raise InvalidSceneError(f"[end] {str(e).removeprefix('scene end_').removeprefix('scene ')}"
                                if "end_force" in str(e) else str(e)) from None

    options = {}
    methods, constraints = _methods()
    solver = doc.get("solver")
    if solver is not None:
        _check_keys("solver", solver, _SOLVER_KEYS)
        if "method" in solver:
            m = solver["method"]
            if m not in methods:
                raise InvalidSceneError(f"[solver] method must be one of {', '.join(methods)}, got {m!r}")
            options["method"] = m
        if "tolerance" in solver:
            tol = _number("solver", "tolerance", solver["tolerance"])
            if not (math.isfinite(tol) and tol > 0):
                raise InvalidSceneError(f"[solver] tolerance must be positive and finite, got {tol}")
            options["tol"] = tol
        if "constraints" in solver:
            c = solver["constraints"]
            if c not in constraints:
                raise InvalidSceneError(
                    f"[solver] constraints must be one of {', '.join(constraints)}, got {c!r}")
            options["constraints"] = c
        disc = {k: solver[k] for k in _DISC_KEYS if k in solver}
        if disc:
            for k, v in disc.items():
                if k in _DISC_INTEGERS and (not isinstance(v, int) or isinstance(v, bool)):
                    raise InvalidSceneError(f"[solver] {k} must be an integer, got {v!r}")
                if k == "grading":
                    disc[k] = _number("solver", k, v)
                if k in _DISC_LISTS:
                    if not isinstance(v, list):
                        raise InvalidSceneError(f"[solver] {k} must be a list of arc lengths / L, got {v!r}")
                    disc[k] = tuple(_number("solver", k, x) for x in v)
            try:
                options["discretisation"] = Discretisation(**disc)
            except InvalidSceneError as e:
                raise InvalidSceneError(f"[solver] {e}") from None
    model = doc.get("model")
    if model is not None:
        _check_keys("model", model, _MODEL_KEYS)
        for k, v in model.items():
            if not isinstance(v, str):
                raise InvalidSceneError(f"[model] {k} must be a string, got {v!r}")
        try:
            options["model"] = Model(**model)
        except InvalidSceneError as e:
            raise InvalidSceneError(f"[model] {e}") from None
    return scene, options


def load_scene(path):
    """Read a TOML scene file; returns ``(Scene, options)``.

    ``options`` has only the keys the file sets, named as ``jaxstrip.solve``'s keywords: ``method``,
    ``tol`` (from ``[solver] tolerance``), ``constraints``, ``discretisation`` (a Discretisation,
    from ``[solver] n_control / degree / n_gauss``; unset fields take their defaults) and ``model``
    (a Model).  Raises InvalidSceneError (one line, prefixed with the path) for malformed TOML,
    unknown tables or keys, missing keys and values that describe no physical strip;
    FileNotFoundError / OSError when the file cannot be read.
    """
    path = os.fspath(path)
    return scene_from_document(read_scene_document(path), path)


def scene_from_document(doc: dict, path: str):
    """``scene_from_dict`` of the document read from the scene file ``path``, its errors prefixed
    with the path (the command line reads the file once, before it loads JAX)."""
    try:
        return scene_from_dict(doc)
    except InvalidSceneError as e:
        raise InvalidSceneError(f"{path}: {e}") from None


def _toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    x = float(v)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)  # shortest repr that round-trips; always has a '.' or an exponent


def _host(a):
    return np.asarray(a, dtype=np.float64)


def scene_to_dict(scene: Scene, options: dict | None = None) -> dict:
    """The scene document (tables of plain Python values) that ``scene_from_dict`` reads back."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    options = dict(options or {})
    unknown = [k for k in options if k not in _OPTION_KEYS]
    if unknown:
        raise InvalidSceneError(
            f"unknown option {unknown[0]!r}; allowed options: {', '.join(_OPTION_KEYS)}")
    strip = scene.strip
    doc = {
        "strip": {k: float(_host(getattr(strip, k))) for k in _STRIP_REQUIRED + _STRIP_OPTIONAL
                  if k != "density" or float(_host(strip.density)) != 0.0},
        "start": {k: _host(getattr(scene.start, k)).tolist() for k in _CLAMP_KEYS},
        "end": ({"free": True} if scene.end is None
                else {k: _host(getattr(scene.end, k)).tolist() for k in _CLAMP_KEYS}),
    }
    if scene.end_force is not None:
        doc["end"]["force"] = _host(scene.end_force).tolist()
    loads = {k: _host(v).tolist() for k, v in (("distributed", scene.distributed_load), ("gravity", scene.gravity))
             if v is not None}
    if scene.point_loads:
        loads["point"] = [{"arc_length": float(_host(pl.arc_length)), "force": _host(pl.force).tolist(),
                           **({} if pl.moment is None else {"moment": _host(pl.moment).tolist()})}
                          for pl in scene.point_loads]
    if loads:
        doc["loads"] = loads
    if scene.clips:
        doc["clips"] = [dict(arc_length=float(_host(c.arc_length)),
                             **{k: _host(getattr(c.clamp, k)).tolist() for k in _CLAMP_KEYS}) for c in scene.clips]
    solver = {}
    if "method" in options:
        solver["method"] = str(options["method"])
    if "tol" in options:
        tol = np.asarray(options["tol"], dtype=np.float64)
        if tol.shape != ():
            raise InvalidSceneError("option tol must be a scalar to be saved in a scene file")
        solver["tolerance"] = float(tol)
    if "constraints" in options:
        solver["constraints"] = str(options["constraints"])
    disc = options.get("discretisation")
    if disc is not None:
        if not isinstance(disc, Discretisation):
            raise TypeError(f"option discretisation must be a Discretisation, got {type(disc).__name__}")
        solver.update(n_control=int(disc.n_control), degree=int(disc.degree), n_gauss=int(disc.n_gauss))
        if disc.test_degree is not None:
            solver["test_degree"] = int(disc.test_degree)
        if disc.grading != 0.0:
            solver["grading"] = float(disc.grading)
        solver.update({k: [float(x) for x in getattr(disc, k)] for k in _DISC_LISTS if getattr(disc, k)})
    if solver:
        doc["solver"] = solver
    model = options.get("model")
    if model is not None:
        if not isinstance(model, Model):
            raise TypeError(f"option model must be a Model, got {type(model).__name__}")
        doc["model"] = {"width_term": model.width_term, "clamp_ruling": model.clamp_ruling,
                        "formulation": model.formulation}
    return doc


def save_scene(scene: Scene, path, options: dict | None = None):
    """Write ``scene`` (and the solve ``options``, as ``load_scene`` returns them) as a TOML scene
    file, atomically.  ``load_scene(path)`` gives back an equal scene and equal options."""
    doc = scene_to_dict(scene, options)
    lines = ["# jaxstrip scene", ""]
    for table, values in doc.items():
        if isinstance(values, list):  # a top-level array of tables ([[clips]])
            for entry in values:
                lines.append(f"[[{table}]]")
                lines.extend(f"{k} = {_toml_value(v)}" for k, v in entry.items())
                lines.append("")
            continue
        # (Lists of tables, [loads] point, as arrays of tables after their table's own keys.)
        plain = {k: v for k, v in values.items() if not (isinstance(v, list) and v and isinstance(v[0], dict))}
        if plain or not values:
            lines.append(f"[{table}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in plain.items())
            lines.append("")
        for k, entries in values.items():
            if k in plain:
                continue
            for entry in entries:
                lines.append(f"[[{table}.{k}]]")
                lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in entry.items())
                lines.append("")
    _atomic_write_text(path, "\n".join(lines))


# ---------------------------------------------------------------------------------------------
# result files


def _plain(v):
    """JSON-ready plain Python value: arrays to (nested) lists, non-finite floats to None."""
    if isinstance(v, (str, type(None))):
        return v
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    a = np.asarray(v)
    if a.dtype == np.bool_:
        return a.tolist()
    if np.issubdtype(a.dtype, np.integer):
        return a.tolist()
    if np.issubdtype(a.dtype, np.floating):
        if a.ndim == 0:
            x = float(a)
            return x if math.isfinite(x) else None
        return [_plain(x) for x in a]
    return str(v)


def result_dict(solution, n_samples: int = MIN_SAMPLES) -> dict:
    """The RESULT.json document for one (not batched) Solution."""
    from ._clips import ClippedSolution  # (here: reading and writing scene files needs no solver)
    from ._solution import Solution

    if not isinstance(solution, (Solution, ClippedSolution)):
        raise TypeError(f"solution must be a jaxstrip Solution, got {type(solution).__name__}")
    if np.ndim(solution.result) != 0:
        raise ValueError("write_result takes a single Solution, not a batch (vmap) of solutions")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < MIN_SAMPLES:
        raise ValueError(f"n_samples must be an integer >= {MIN_SAMPLES}, got {n_samples!r}")
    stats = _plain(dict(solution.stats))
    converged = bool(solution.converged)
    doc = {
        "format": "jaxstrip-result",
        "format_version": 1,
        "jaxstrip_version": __version__,
        "converged": converged,
        "reason": solution.reason,
        "method": stats.get("method"),
        "energy": None,
        "iterations": stats.get("iterations"),
        "solve_time_s": stats.get("solve_time_s"),
        "max_constraint_violation": stats.get("max_constraint_violation"),
        "hessian_condition": stats.get("hessian_condition"),
        "samples": None,
        "reactions": None,
        "scene": scene_to_dict(solution.scene),
        "stats": stats,
    }
    if converged:
        s, x, d = solution.sample(int(n_samples))
        r = solution.reactions
        doc["energy"] = _plain(solution.energy)
        doc["samples"] = {"s": _plain(s), "position": _plain(x), "director": _plain(d)}
        doc["reactions"] = {
            end: {"force": _plain(getattr(r, end).force), "moment": _plain(getattr(r, end).moment)}
            for end in ("start", "end")
        }
        if r.clips:
            doc["reactions"]["clips"] = [{"force": _plain(c.force), "moment": _plain(c.moment)} for c in r.clips]
    return doc


def write_result(solution, path, n_samples: int = MIN_SAMPLES):
    """Write RESULT.json for ``solution`` atomically.

    Keys: ``converged``, ``reason``, ``method``, ``energy``, ``iterations``, ``solve_time_s``,
    ``max_constraint_violation``, ``hessian_condition``, ``samples`` {``s``, ``position``,
    ``director``} at ``n_samples`` (>= 101) uniform arc lengths, ``reactions`` {``start``, ``end``:
    {``force``, ``moment``}, and with clips ``clips``: one {``force``, ``moment``} per clip},
    ``scene`` (the scene tables) and ``stats`` (every diagnostic as a
    plain number or string).  For a solve that did not converge, ``energy``, ``samples`` and
    ``reactions`` are null: the last iterate is not an equilibrium.  Non-finite numbers are written
    as null (strict JSON).  Returns the document written.
    """
    doc = result_dict(solution, n_samples)
    _atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return doc


def read_result(path) -> dict:
    """Read a RESULT.json; ``samples`` and ``reactions`` entries become float64 NumPy arrays."""
    with open(os.fspath(path), encoding="utf-8") as f:
        doc = json.load(f)
    if not isinstance(doc, dict) or "converged" not in doc:
        raise ValueError(f"{os.fspath(path)}: not a jaxstrip RESULT.json (no 'converged' key)")
    if doc.get("samples"):
        doc["samples"] = {k: np.asarray(v, dtype=np.float64) for k, v in doc["samples"].items()}
    if doc.get("reactions"):
        doc["reactions"] = {
            end: {k: np.asarray(v, dtype=np.float64) for k, v in r.items()}
            for end, r in doc["reactions"].items()
        }
    return doc
