"""jaxstrip: static equilibria of thin developable elastic strips, in JAX.

Importing jaxstrip enables float64 in JAX (``jax_enable_x64``): every solve needs it, and a strip
solved in float32 cannot reach the accuracy the package promises.  This is a process-wide JAX
setting; it is stated here and in the README so that it is never a surprise.
"""

import jax

jax.config.update("jax_enable_x64", True)

from ._scene import Clamp, Discretisation, InvalidSceneError, Model, PointLoad, Scene, Strip  # noqa: E402
from ._solution import Reaction, Reactions, Solution, SolveError  # noqa: E402
from ._solve import solve  # noqa: E402
from ._solver import MESSAGES, RESULTS  # noqa: E402
from ._io import load_scene, read_result, save_scene, write_result  # noqa: E402
from ._plot import animate_path, plot_fields, plot_solution, plot_solutions  # noqa: E402
from ._export import export, export_csv, export_json, export_obj, export_vtk  # noqa: E402
from ._path import Path, PathEvent, interpolate_poses, path  # noqa: E402
from ._sweep import SWEEP_FIELDS, sweep  # noqa: E402
from ._diagnostics import SolveStats  # noqa: E402
from ._version import __version__  # noqa: E402


__all__ = [
    "Clamp", "Discretisation", "InvalidSceneError", "Model", "PointLoad", "Scene", "Strip",
    "Reaction", "Reactions", "Solution", "SolveError", "SolveStats", "solve", "MESSAGES", "RESULTS",
    "load_scene", "save_scene", "write_result", "read_result",
    "plot_solution", "plot_fields", "plot_solutions", "animate_path",
    "export", "export_obj", "export_vtk", "export_csv", "export_json",
    "path", "Path", "PathEvent", "interpolate_poses", "sweep", "SWEEP_FIELDS",
]
