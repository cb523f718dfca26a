"""Compiler options of the package's jitted programs.

XLA:CPU has two code generators for fused element-wise kernels: the newer MLIR "fusion
emitters" and the classic elemental IR emitters.  The solver's programs consist of several
hundred small fusions over short arrays (per-step 4 x 4 and 6 x 6 blocks), and for them the
classic emitters compile in about 60% of the time at the same run time
(``experiments/compile_options.py``; the spatial example's solve: about 24 s against 17 s to
compile on a 2-core CPU).  The option is passed per program (``jax.jit(compiler_options=...)``),
never as a global flag, and only on the CPU backend and where this XLA knows it.  Inside a user's
own ``jax.jit`` the outer program's options apply (jaxstrip's inner jits are inlined).

Where JAX's persistent compilation cache is on (``enable_compilation_cache``, the command line's
default), the solve's two programs are also kept on disk as exported StableHLO
(``jax.export``, ``_ProgramStore``): a later process with the same jaxstrip, JAX and settings
reads them instead of tracing and lowering the solver again (seconds of Python), and XLA's cache
gives their executables.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import os
import pickle
import tempfile
from pathlib import Path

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

__all__ = ["jit", "jit_chain", "ChainStart", "compiler_options", "outside_transformations"]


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

    def __init__(self, f, key=None, **kwargs):
        self._top = jax.jit(f, compiler_options=compiler_options(), **kwargs)
        self._inner = jax.jit(f, **kwargs)
        # What identifies the program across processes (``_ProgramStore``); None: not stored.
        self._key = key
        self._stored = {}
        functools.update_wrapper(self, f)

    def __call__(self, *args, **kwargs):
        concrete = _concrete((args, kwargs))
        if concrete and self._key is not None and not kwargs:
            store = _store()
            if store is not None:
                return self._call_stored(store, args)
        fn = self._top if concrete else self._inner
        return fn(*args, **kwargs)

    def _call_stored(self, store, args):
        signature = _input_signature(args)
        program = self._stored.get(signature)
        if program is None:
            program = self._stored[signature] = _lower_stored(store, self._key, "program", self, args).compile()
        return program(*args)

    def lower(self, *args, **kwargs):
        return self._top.lower(*args, **kwargs)

    def _cache_size(self):
        return self._top._cache_size() + self._inner._cache_size() + len(self._stored)


def jit(f, key=None, **kwargs):
    """``jax.jit`` with ``compiler_options()`` where jax allows them (``_Jitted``).  ``key``: a
    value whose ``repr`` identifies ``f`` across processes (then its concrete calls use programs
    kept where JAX's persistent compilation cache is on, ``_ProgramStore``)."""
    return _Jitted(f, key, **kwargs)


def _input_signature(args):
    """(tree structure, leaf signatures) of a call's arguments: what selects its compiled program."""
    leaves, tree = jax.tree.flatten(args)
    return tree, tuple(_signature(x) for x in leaves)


def _signature(leaf):
    """What a compiled program's input depends on: shape, dtype and weak type (attribute reads,
    about 0.3 us a leaf; ``jax.typeof`` costs ten times that)."""
    shape = getattr(leaf, "shape", None)
    if shape is None:  # a Python scalar
        return jax.typeof(leaf)
    return shape, leaf.dtype, getattr(leaf, "weak_type", False)


class _ProgramStore:
    """Exported programs (``jax.export``: StableHLO, serialized) in a folder next to JAX's
    persistent compilation cache, one file per program and input signature.

    Why: a solve's first call in a new process spends most of its time tracing and lowering the
    solver in Python (about 4 of 6 s for the spatial example with the executables in XLA's cache);
    an exported program is read in milliseconds, and compiling it finds the executable in XLA's
    cache.  A file's name hashes everything the program depends on (``_fingerprint``: jaxstrip's
    sources, the JAX and jaxlib versions, the backend, x64 and the compiler options, the program's
    key and its input signature), so a change of any of them writes a new file; an unreadable
    file is ignored and replaced.  Files are written to a temporary name and renamed: never
    half-written.  The functions are exported flat (leaves in, leaves out, the pytree structures
    pickled beside them), so that jaxstrip's pytree types need no serialization rules."""

    VERSION = 1

    def __init__(self, folder: Path):
        self.folder = folder

    def _path(self, key) -> Path:
        digest = hashlib.sha256(repr((self.VERSION, _fingerprint(), key)).encode()).hexdigest()[:40]
        return self.folder / f"{digest}.jaxstrip-program"

    def load(self, key):
        """(Exported, output pytree structure), or None when there is no usable file."""
        try:
            with open(self._path(key), "rb") as f:
                version, blob, out_tree = pickle.load(f)
            if version != self.VERSION:
                return None
            return jax.export.deserialize(bytearray(blob)), out_tree
        except Exception:  # noqa: BLE001  (missing, truncated by a crash, or from another version)
            return None

    def save(self, key, exported, out_tree) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            blob = pickle.dumps((self.VERSION, bytes(exported.serialize()), out_tree))
            fd, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(blob)
                os.replace(tmp, self._path(key))
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        except Exception:  # noqa: BLE001  (a read-only or full disk: the program still runs)
            pass


def _store():
    """The program store of JAX's persistent compilation cache folder, or None where that cache
    is off (or this JAX cannot serialize exported programs)."""
    folder = jax.config.jax_compilation_cache_dir
    if not folder or not _can_serialize():
        return None
    return _ProgramStore(Path(folder) / "jaxstrip-programs")


@functools.lru_cache(maxsize=None)
def _can_serialize() -> bool:
    try:  # (jax.export's serialization needs the flatbuffers package)
        from jax._src.export import serialization  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return True


@functools.lru_cache(maxsize=None)
def _fingerprint():
    """What every stored program depends on besides its own key and inputs."""
    sources = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        sources.update(path.name.encode())
        sources.update(path.read_bytes())
    import jaxlib

    # (And the JAX options that change what tracing produces.)
    options = tuple(str(getattr(jax.config, name, None)) for name in
                    ("jax_enable_x64", "jax_default_matmul_precision", "jax_numpy_dtype_promotion"))
    return (sources.hexdigest(), jax.__version__, jaxlib.__version__, jax.default_backend(), options,
            repr(compiler_options()))


def _flat_export(jitted, args):
    """``jitted`` exported for the leaves of ``args`` (its outputs flattened): (Exported, the
    output pytree structure)."""
    leaves, tree = jax.tree.flatten(args)
    box = {}

    def flat(*x):
        out, box["tree"] = jax.tree.flatten(jitted(*jax.tree.unflatten(tree, x)))
        return out

    def spec(x):  # (arrays, abstract values, Python scalars)
        x = x if hasattr(x, "shape") else jax.numpy.asarray(x)
        return jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=getattr(x, "weak_type", False))

    specs = [spec(x) for x in leaves]
    return jax.export.export(jax.jit(flat))(*specs), box["tree"]


class _Exported:
    """An exported program, lowered for its inputs (``compile`` as for ``jax.stages.Lowered``),
    called with the original pytrees."""

    def __init__(self, exported, out_tree, args):
        self.out_tree = out_tree
        # (Without weak types: a deserialized program's output avals do not keep them, and the
        # second program's stored signature must be the same in every process.)
        self.out_info = jax.tree.unflatten(out_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exported.out_avals])
        self._lowered = jax.jit(exported.call, compiler_options=compiler_options()).lower(*jax.tree.leaves(args))

    def compile(self):
        compiled, tree = self._lowered.compile(), self.out_tree
        return lambda *args: jax.tree.unflatten(tree, compiled(*jax.tree.leaves(args)))


def _lower_stored(store, key, part, program, args):
    """``program`` (a ``_Jitted``) exported (read from ``store``, or traced, exported and written
    there under ``key`` and ``part``, with the input signature) and lowered for ``args``."""
    tree, leaves = _input_signature(args)
    full = (key, part, str(tree), tuple(map(str, leaves)))
    found = store.load(full)
    if found is not None:
        try:
            return _Exported(*found, args)
        except Exception:  # noqa: BLE001  (a file that reads but does not fit: exported anew)
            pass
    try:
        found = _flat_export(program._inner, args)
    except Exception:  # noqa: BLE001  (a program jax cannot export: compiled as usual)
        return program.lower(*args)
    store.save(full, *found)
    return _Exported(*found, args)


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
    ``first`` may be a ``ChainStart`` that other chains start with too: its executables are then
    compiled once for all of them.
    """

    def __init__(self, first, second, meanwhile=None, key=None):
        self._start = first if isinstance(first, ChainStart) else ChainStart(first, key)
        self._first = self._start.jitted
        self._second = _Jitted(second)
        # What identifies the two programs across processes (``_ProgramStore``); None: not stored.
        self._key = key
        # Called on this thread after the second program's compile, while the first is still
        # compiling on the worker (for example to compile a program a caller will need next).
        self._meanwhile = meanwhile
        self._programs = {}
        functools.update_wrapper(self, first)

    def __call__(self, *args):
        if not _concrete(args):
            return self._second(self._first(*args), *args)
        key = _input_signature(args)
        programs = self._programs.get(key)
        if programs is None:
            programs = self._programs[key] = self._compile(args, key)
        first, second = programs
        return second(first(*args), *args)

    def _compile(self, args, signature):
        store = _store() if self._key is not None else None
        lower = self._lower if store is None else functools.partial(_lower_stored, store, self._key)
        found = self._start.programs.get(signature)
        if found is not None:  # (compiled for another chain with the same start)
            first, out_info = found
            return first, lower("second", self._second, (out_info, *args)).compile()
        lower_first = (self._lower if store is None or self._start.key is None
                       else functools.partial(_lower_stored, store, self._start.key))
        lowered = lower_first("first", self._first, args)
        with concurrent.futures.ThreadPoolExecutor(1) as worker:
            # The first compiles on the worker while this thread traces the second (its inputs
            # are the first's outputs, as abstract values) and then compiles it.
            pending = worker.submit(lowered.compile)
            second = lower("second", self._second, (lowered.out_info, *args)).compile()
            if self._meanwhile is not None:
                self._meanwhile()
            first = pending.result()
        self._start.programs[signature] = (first, lowered.out_info)
        return first, second

    @staticmethod
    def _lower(part, program, args):
        return program.lower(*args)

    def lower(self, *args):
        """The first program, lowered (its compile time is the chain's, the second in parallel)."""
        return self._first.lower(*args)

    def _cache_size(self):
        return len(self._programs) + self._first._inner._cache_size() + self._second._inner._cache_size()


class ChainStart:
    """The first program of chains (``jit_chain``) that differ only in their second: jitted
    once, its executables kept per input signature for all of them.  ``key``: what identifies it
    across processes (``_ProgramStore``; None: not stored)."""

    def __init__(self, f, key=None):
        self.jitted = _Jitted(f)
        self.key = key
        self.programs = {}  # input signature -> (compiled executable, its outputs' abstract values)


def jit_chain(first, second, meanwhile=None, key=None):
    """``second(first(*args), *args)`` as two concurrently compiled programs (``_Chained``);
    ``meanwhile()`` runs while the first still compiles.  ``key``: a value whose ``repr``
    identifies the two functions across processes (then they are kept as exported programs
    where JAX's persistent compilation cache is on, ``_ProgramStore``)."""
    return _Chained(first, second, meanwhile, key)
