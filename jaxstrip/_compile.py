"""Compiler options of the package's jitted programs.

XLA:CPU has two code generators for fused element-wise kernels: the newer MLIR "fusion
emitters" and the classic elemental IR emitters.  The solver's programs consist of several
hundred small fusions over short arrays (per-step 4 x 4 and 6 x 6 blocks), and for them the
classic emitters compile in about 60% of the time at the same run time
(``experiments/compile_options.py``; the spatial example's solve: about 24 s against 17 s to
compile on a 2-core CPU).  The option is passed per program (``jax.jit(compiler_options=...)``),
never as a global flag, and only on the CPU backend and where this XLA knows it.  Inside a user's
own ``jax.jit`` the outer program's options apply (jaxstrip's inner jits are inlined).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools

import jax

try:  # whether no JAX transformation is tracing (jax's own test for this; private, so guarded)
    from jax._src.core import trace_state_clean as _top_level
except ImportError:  # pragma: no cover
    def _top_level():
        return False

try:  # (jax's context that makes the evaluation trace the current one; private, so guarded)
    from jax._src.core import eval_trace as _eval_trace, set_current_trace as _set_current_trace
except ImportError:  # pragma: no cover
    _eval_trace = None

__all__ = ["jit", "jit_chain", "compiler_options", "outside_transformations"]


def outside_transformations():
    """A context in which calls on concrete arrays run as outside any JAX transformation, for
    the solve of a scene's values under an eager ``jax.grad`` or ``jax.jvp``
    (``_solve.attach_derivatives``): a jitted call there would otherwise be bound to the
    ambient transformation and compile its program anew instead of reusing the solve's."""
    if _eval_trace is None:  # pragma: no cover
        return contextlib.nullcontext()
    return _set_current_trace(_eval_trace)


def _concrete(args) -> bool:
    """Whether a call may run the top-level programs: outside any JAX transformation, or inside
    one on concrete arrays only (inside the derivative rules of an eager ``jax.grad``,
    ``_solve.attach_derivatives``), where the programs compiled for the solve serve unchanged."""
    if _top_level():
        return True
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args))

CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.lru_cache(maxsize=None)
def compiler_options():
    """``CPU_OPTIONS`` on a CPU backend whose XLA accepts them, else None (XLA's defaults)."""
    if jax.default_backend() != "cpu":
        return None
    try:  # (an XLA that has dropped the option refuses it: then its defaults)
        jax.jit(lambda x: x + 1.0).lower(1.0).compile(dict(CPU_OPTIONS))
    except Exception:  # noqa: BLE001
        return None
    return dict(CPU_OPTIONS)


class _Jitted:
    """``jax.jit(f)`` twice: with ``compiler_options()`` for calls from outside any JAX
    transformation, without for calls inside one (jax accepts compiler options on top-level
    programs only; inside a user's jit, vmap or grad the outer program decides anyway)."""

    def __init__(self, f, **kwargs):
        self._top = jax.jit(f, compiler_options=compiler_options(), **kwargs)
        self._inner = jax.jit(f, **kwargs)
        functools.update_wrapper(self, f)

    def __call__(self, *args, **kwargs):
        fn = self._top if _concrete((args, kwargs)) else self._inner
        return fn(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._top.lower(*args, **kwargs)

    def _cache_size(self):
        return self._top._cache_size() + self._inner._cache_size()


def jit(f, **kwargs):
    """``jax.jit`` with ``compiler_options()`` where jax allows them (``_Jitted``)."""
    return _Jitted(f, **kwargs)


def _signature(leaf):
    """What a compiled program's input depends on: shape, dtype and weak type (attribute reads,
    about 0.3 us a leaf; ``jax.typeof`` costs ten times that)."""
    shape = getattr(leaf, "shape", None)
    if shape is None:  # a Python scalar
        return jax.typeof(leaf)
    return shape, leaf.dtype, getattr(leaf, "weak_type", False)


class _Chained:
    """``second(first(*args), *args)`` as two jitted programs, compiled concurrently.

    Why: XLA compiles a program mostly on one thread (its HLO passes; code generation uses two),
    and its passes cost more than linearly in the program's size.  The solve's continuation loop
    and its end-of-solve diagnostics compiled as two programs, the first on a worker thread
    while this one traces and compiles the second (XLA releases the GIL), start about a fifth
    sooner than one program holding both (docs/benchmark.md).  A call costs one more
    dispatch (about 15 us).

    Outside JAX transformations the two compiled executables are kept per input signature (the
    tree structure, shapes, dtypes and weak types of ``args``; a new signature compiles anew, like
    ``jax.jit``).  Inside a user's jit, vmap or grad both parts are traced into the outer program.
    """

    def __init__(self, first, second, meanwhile=None):
        self._first = _Jitted(first)
        self._second = _Jitted(second)
        # Called on this thread after the second program's compile, while the first is still
        # compiling on the worker (for example to compile a program a caller will need next).
        self._meanwhile = meanwhile
        self._programs = {}
        functools.update_wrapper(self, first)

    def __call__(self, *args):
        if not _concrete(args):
            return self._second(self._first(*args), *args)
        leaves, tree = jax.tree.flatten(args)
        key = (tree, tuple(_signature(x) for x in leaves))
        programs = self._programs.get(key)
        if programs is None:
            programs = self._programs[key] = self._compile(args)
        first, second = programs
        return second(first(*args), *args)

    def _compile(self, args):
        lowered = self._first.lower(*args)
        with concurrent.futures.ThreadPoolExecutor(1) as worker:
            # The first compiles on the worker while this thread traces the second (its inputs
            # are the first's outputs, as abstract values) and then compiles it.
            pending = worker.submit(lowered.compile)
            second = self._second.lower(lowered.out_info, *args).compile()
            if self._meanwhile is not None:
                self._meanwhile()
            return pending.result(), second

    def lower(self, *args):
        """The first program, lowered (its compile time is the chain's, the second in parallel)."""
        return self._first.lower(*args)

    def _cache_size(self):
        return len(self._programs) + self._first._inner._cache_size() + self._second._inner._cache_size()


def jit_chain(first, second, meanwhile=None):
    """``second(first(*args), *args)`` as two concurrently compiled programs (``_Chained``);
    ``meanwhile()`` runs while the first still compiles."""
    return _Chained(first, second, meanwhile)
