"""Shared fixtures: the planar scenes and their solutions, solved once per test session.

The tests (not the package) turn on JAX's persistent compilation cache, in
.pytest_cache/jax-compilation-cache: the two pytest-xdist workers, and the CLI subprocesses the
tests start, each compile the full model's solve, and with the cache the later ones load the
executable the first one wrote, and the solve programs jaxstrip exported there instead of tracing
them (``_compile._ProgramStore``).  The executables are the same, so are the numbers.  Set
JAX_COMPILATION_CACHE_DIR to use another folder."""

import functools
import math
import os
from pathlib import Path

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax-compilation-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
# One BLAS thread per process (read when NumPy, SciPy and jaxlib load OpenBLAS, after this file):
# the two pytest-xdist workers share two cores, and two OpenBLAS threads each oversubscribe them
# (measured under load: the stability reference's 2000-point second variation 9 to 24 s with
# OpenBLAS's default threads, 4 to 5 s with one).  Only the order of BLAS's partial sums can change.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402  (after the environment above, which jax reads when imported)
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jaxstrip as js  # noqa: E402
from jaxstrip import examples  # noqa: E402
from jaxstrip._compile import compiler_options  # noqa: E402
from jaxstrip.reference import clamped_elastica  # noqa: E402

# (Also when a plugin imported jax before this file: the options are read at import time.)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))

# How pytest-xdist shares the tests between its two workers (pyproject.toml: --dist loadgroup
# --no-loadscope-reorder).  Each test file is a group, run whole on one worker with its module
# fixtures and compiled programs; files that share references form one group (SHARED_GROUPS).
# The groups are handed out longest first (LONGEST_FIRST, with the seconds of each in a cold run of
# the suite in the comments), so that the two workers
# finish within a short group of each other; groups not listed follow in collection order.
SHARED_GROUPS = {"test_stability": "planar_branches", "test_snap_through": "planar_branches"}
LONGEST_FIRST = (
    # (Seconds of each file in a cold run of the whole suite, both workers busy.)
    "test_loads",  # 123
    "test_darboux",  # 114
    "test_resolution",  # 83
    "test_implicit",  # 76
    "test_sweep_path",  # 76
    "test_point_loads",  # about 150 (both formulations under point loads, a 3D derivative check)
    "test_ribbon_energy",  # 62
    "test_structured",  # 51
    "test_cli_workbench",  # 37
    "planar_branches",  # 37 (test_stability, test_snap_through: the same elastica branches)
    "test_ipopt",  # 26
    "test_buckling",  # 25
    "test_bad_input_table",  # 23
    "test_functional",  # 22
    "test_model_selection",  # 22
    "test_lie",  # 18
    "test_bishop",  # 18
    "test_export",  # 17
    "test_planar_reduction",  # 16
    "test_planar_accuracy",  # 12
    "test_rotations",  # 6
    "test_io_cli",  # 6
    "test_scene_and_failures",  # 4
    "test_plan",
    "test_invariance",
)


def _group(item):
    return SHARED_GROUPS.get(item.path.stem, item.path.stem)


@pytest.hookimpl(trylast=True)  # (after pytest's own reordering for module-scoped fixtures)
def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item)))
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(_group(item), len(rank)))  # (stable: a file keeps its order)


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


@functools.lru_cache(maxsize=None)
def reference_elastica(end_x, end_z, end_angle, guess, steps):
    """``jaxstrip.reference.clamped_elastica`` (SciPy shooting, seconds each), once per worker
    process for the references several tests and files share (the planar example's three
    branches).  ``guess``: a tuple.  The result is read, never changed."""
    return clamped_elastica(end_x, end_z, end_angle, guess=guess, steps=steps)


def jit(f, **kwargs):
    """``jax.jit`` with the package's XLA:CPU compiler options (``jaxstrip._compile``), for the
    tests' own programs through the model (autodiff references, derivatives through a solve):
    ``jax.jit`` alone compiles them with XLA's defaults, which take longer (measured on a loaded
    2-core machine: the implicit tests' ``jacfwd`` through the spatial solve 78 s against 38 s, the
    end Hessian's autodiff reference 11 s against 8 s).  The options choose XLA's code generator,
    not the computation.  Top level only (jax refuses compiler options on a nested jit)."""
    return jax.jit(f, compiler_options=compiler_options(), **kwargs)
