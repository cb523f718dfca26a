"""jaxstrip: static equilibria of thin developable elastic strips, in JAX.

Float64: jaxstrip needs JAX's ``jax_enable_x64`` (a strip solved in float32 cannot reach the
accuracy the package promises), and importing jaxstrip turns it on for the process.  This is a
process-wide JAX setting, stated here and in the README so that it is never a surprise: if JAX is
already imported, ``import jaxstrip`` sets the flag at once; otherwise it sets the environment
variable ``JAX_ENABLE_X64=1``, which JAX reads when it is imported (by jaxstrip or by you), so
that ``import jaxstrip`` itself does not load JAX.

The public names are loaded on first use (PEP 562): ``import jaxstrip`` takes milliseconds, and
the command line answers ``--help`` and argument errors without loading JAX.
"""

import importlib
import os
import sys
from typing import TYPE_CHECKING

from ._version import __version__

if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    os.environ["JAX_ENABLE_X64"] = "1"

# Public name -> the private module that defines it.
_PUBLIC = {
    "Clamp": "_scene", "Discretisation": "_scene", "InvalidSceneError": "_scene", "Model": "_scene",
    "PointLoad": "_scene", "Scene": "_scene", "Strip": "_scene", "Clip": "_scene", "ClippedSolution": "_clips",
    "Reaction": "_solution", "Reactions": "_solution", "Solution": "_solution", "SolveError": "_solution",
    "solve": "_solve", "MESSAGES": "_solver", "RESULTS": "_solver",
    "load_scene": "_io", "read_result": "_io", "save_scene": "_io", "write_result": "_io",
    "animate_path": "_plot", "plot_fields": "_plot", "plot_solution": "_plot", "plot_solutions": "_plot",
    "export": "_export", "export_csv": "_export", "export_json": "_export", "export_obj": "_export",
    "export_vtk": "_export",
    "Path": "_path", "PathEvent": "_path", "interpolate_poses": "_path", "path": "_path",
    "SWEEP_FIELDS": "_sweep", "sweep": "_sweep",
    "SolveStats": "_diagnostics",
    "enable_compilation_cache": "_cache",
}

if TYPE_CHECKING:  # (for type checkers and the API reference's static analysis; not run)
    from ._cache import enable_compilation_cache
    from ._diagnostics import SolveStats
    from ._export import export, export_csv, export_json, export_obj, export_vtk
    from ._io import load_scene, read_result, save_scene, write_result
    from ._path import Path, PathEvent, interpolate_poses, path
    from ._plot import animate_path, plot_fields, plot_solution, plot_solutions
    from ._clips import ClippedSolution
    from ._scene import Clamp, Clip, Discretisation, InvalidSceneError, Model, PointLoad, Scene, Strip
    from ._solution import Reaction, Reactions, Solution, SolveError
    from ._solve import solve
    from ._solver import MESSAGES, RESULTS
    from ._sweep import SWEEP_FIELDS, sweep

# Public submodules, loaded on first use like the names.
_SUBMODULES = ("examples", "reference", "cli")

__all__ = list(_PUBLIC) + ["__version__"]


def __getattr__(name):
    if name in _PUBLIC:
        module = importlib.import_module(f".{_PUBLIC[name]}", __name__)
        # Whoever imported JAX since ``import jaxstrip`` (before the env variable could act) still
        # gets float64 before any jaxstrip code runs.
        if "jax" in sys.modules:
            sys.modules["jax"].config.update("jax_enable_x64", True)
        value = getattr(module, name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'jaxstrip' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))
