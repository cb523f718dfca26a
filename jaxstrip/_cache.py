"""JAX's persistent compilation cache, for programs reused across processes.

A jaxstrip solve compiles one XLA program per discretisation and model (seconds on a CPU).  JAX
can store compiled executables on disk and load them in later processes instead of compiling
again; the executables are the same, so are the results.  With the cache on, jaxstrip also keeps
its solve programs there as exported StableHLO (``_compile._ProgramStore``), so that a later
process does not trace them again either.  The command line turns this on by default; library
users call ``enable_compilation_cache()`` once, before their first solve.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["enable_compilation_cache", "default_cache_dir", "quiet_xla_log", "CACHE_ENV"]

#: Environment variable read by the command line: a folder to hold the cache, or ``off``.
CACHE_ENV = "JAXSTRIP_COMPILATION_CACHE"


def default_cache_dir() -> Path:
    """The per-user cache folder: ``$XDG_CACHE_HOME/jaxstrip/jax`` (``~/.cache/jaxstrip/jax``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxstrip" / "jax"


def quiet_xla_log() -> None:
    """Silence XLA's C++ log lines below FATAL (``TF_CPP_MIN_LOG_LEVEL=3``) unless the variable is
    set already; it acts only if JAX is not imported yet.

    Why: this jaxlib logs two error lines per executable it loads from the persistent cache, a
    spurious machine-feature mismatch (``+prefer-no-gather``, jax-ml/jax#38445; the executable
    loads and runs).  Errors that matter reach Python as exceptions."""
    if "jax" not in sys.modules:
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def enable_compilation_cache(path: str | os.PathLike | None = None, min_compile_time_s: float = 0.1,
                             quiet: bool = True) -> Path:
    """Turn on JAX's persistent compilation cache for this process and return its folder.

    With it on, a later process reads jaxstrip's solve programs (exported StableHLO, in the
    folder's ``jaxstrip-programs``) instead of tracing them, and their executables instead of
    compiling them (``docs/benchmark.md``: the spatial example's first solve in a new process).

    Args:
      path: the folder (created if missing); default ``default_cache_dir()``.
      min_compile_time_s: programs that compile faster than this are not stored (JAX's default is
        1 s; jaxstrip's solves take several, its helper programs 0.1 to 0.4 s each, together
        about a second of a new process's first solve).
      quiet: also ``quiet_xla_log()`` (only before JAX is imported): without it every cached
        executable logs two spurious error lines on this jaxlib.

    This sets JAX's process-wide options ``jax_compilation_cache_dir`` and
    ``jax_persistent_cache_min_compile_time_secs`` (before JAX is imported: their environment
    variables, which JAX reads when it loads, so that this call does not load JAX); it affects
    every JAX program of the process, not only jaxstrip's.  Delete the folder to clear the cache.  Raises ``ValueError`` (one line)
    when the folder cannot be created or written.
    """
    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot create the compilation cache folder {folder}: {e.strerror}; "
                         "give another path") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"the compilation cache folder {folder} is not writable; give another path")
    if quiet:
        quiet_xla_log()
    if "jax" in sys.modules:
        jax = sys.modules["jax"]
        jax.config.update("jax_compilation_cache_dir", str(folder))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    else:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
        os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = repr(float(min_compile_time_s))
    return folder
