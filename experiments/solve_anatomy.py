"""Where a full-model solve's time goes: its compile, program by program, and its run, part by part
(prints two tables; docs/benchmark.md keeps them).

    python experiments/solve_anatomy.py [--example spatial] [--repeat 15]

**Compile.** A solve of the full model is two XLA programs (``_solve._compiled``): the
continuation loop (the Newton iterations) and the end of the solve (energy, reactions,
diagnostics, the a-posteriori error estimate), plus the small program of the Hessian
diagnostics.  ``js.solve`` compiles the first two concurrently; here each is lowered and
compiled alone, one after the other, in a new process without the persistent cache, with the
number of HLO instructions and fused kernels XLA made of it.  For comparison the programs of the
parts: the derivatives pass at the example's discretisation and at the error estimate's refined
one, and the merit evaluation (objective and end conditions).  Then the share of the loop's
StableHLO operations by the jaxstrip function that wrote them (the innermost of the solver's and
the formulation's modules in each operation's call stack).

**Run.** The warm solve (default start) and the incremental solve (a 1% move of the end clamp
along x, from the equilibrium; out of the plane for the curved band) split into the loop
program, the end program and the rest (the warm start's set-up program, dispatch and Python),
medians of ``--repeat`` solves; then the end program's parts, each compiled alone at the
equilibrium, and the derivatives pass alone, so that a solve can be counted in passes.
"""

from __future__ import annotations

import argparse
import ast
import collections
import functools
import os
import re
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import _compile, examples
from jaxstrip._compile import compiler_options
from jaxstrip._resolution import error_estimate, prolongation
from jaxstrip._solver import RESULTS
from jaxstrip._plan import make_formulation
from jaxstrip._solve import _default_start, _mechanics, _refined_problem, _scene_data

from benchmark import timed

# The modules whose functions the attribution names (the solver's and the formulation's).
_OWNERS = ("_solver.py", "_darboux.py", "_resolution.py", "_solve.py", "_linalg.py", "_structured.py",
           "_kinematics.py", "_diagnostics.py", "_reactions.py", "_energy.py", "_clamps.py")


def _hlo_counts(compiled):
    hlo = compiled.as_text()
    return (len(re.findall(r"^\s*\S+ = ", hlo, re.M)), len(re.findall(r"^\s*\S+ = .* fusion\(", hlo, re.M)))


def _capture_programs(scene, disc):
    """The lowered loop and end programs of the scene's cold solve (stops the solve there)."""
    got = {}

    class _Stop(Exception):
        pass

    def capture(self, args, signature):
        t = time.perf_counter()
        first = self._first.lower(*args)
        t1 = time.perf_counter()
        second = self._second.lower(first.out_info, *args)
        got.update(loop=(first, t1 - t), end=(second, time.perf_counter() - t1), meanwhile=self._meanwhile)
        raise _Stop

    saved = _compile._Chained._compile
    _compile._Chained._compile = capture
    try:
        js.solve(scene, discretisation=disc)
    except _Stop:
        pass
    finally:
        _compile._Chained._compile = saved
    return got


@functools.lru_cache(maxsize=None)
def _functions(path):
    """The function definitions of a source file: (first line, last line, dotted name within its
    enclosing functions and classes)."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + child.name
                if not isinstance(child, ast.ClassDef):
                    out.append((child.lineno, child.end_lineno, name))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    with open(path) as f:
        visit(ast.parse(f.read()), "")
    return out


def _attribution(lowered, top=10):
    """Counts of the lowered program's StableHLO operations by the jaxstrip function that wrote
    them (innermost frame in ``_OWNERS``)."""
    txt = lowered.as_text(debug_info=True)
    locs = {m.group(1): m.group(2) for m in re.finditer(r"^#(loc\d*) = loc\((.*)\)$", txt, re.M)}

    def frames(loc, depth=0, acc=None):
        acc = [] if acc is None else acc
        if depth > 60:
            return acc
        for m in re.finditer(r'"([^"]+\.py)":(\d+)|#(loc\d*)', locs.get(loc, "")):
            if m.group(1):
                acc.append((m.group(1), int(m.group(2))))
            else:
                frames(m.group(3), depth + 1, acc)
        return acc

    def function(path, line):
        # The innermost function definition whose lines contain the line (nested ones too).
        inside = [f for f in _functions(path) if f[0] <= line <= f[1]]
        return max(inside)[2] if inside else "?"

    counts = collections.Counter()
    for m in re.finditer(r'^\s*(%\S+ = )?"?(stablehlo\.\w+)\b.*loc\(#(loc\d*)\)\s*$', txt, re.M):
        owner = next(((p, ln) for p, ln in frames(m.group(3)) if os.path.basename(p) in _OWNERS), None)
        counts["(outside)" if owner is None else f"{os.path.basename(owner[0])}: {function(*owner)}"] += 1
    return sum(counts.values()), counts.most_common(top)


def _refined_start(problem, z, data):
    """The error estimate's refined problem and z carried onto it (``error_estimate``'s z_f)."""
    fine = _refined_problem(problem)
    P = jnp.asarray(prolongation(problem.disc))
    return fine, fine.compress(tuple(P @ f for f in problem.expand(z, data)), data)


def compile_table(scene, disc, problem, data, z, lam, mu):
    got = _capture_programs(scene, disc)
    options = compiler_options()
    rows = []
    for name in ("loop", "end"):
        lowered, lower_s = got[name]
        t = time.perf_counter()
        compiled = lowered.compile(options)
        inst, fus = _hlo_counts(compiled)
        rows.append((f"solve: {'continuation loop' if name == 'loop' else 'end of the solve'}", lower_s,
                     time.perf_counter() - t, inst, fus))
    t = time.perf_counter()
    got["meanwhile"]()
    rows.append(("solve: Hessian diagnostics", np.nan, time.perf_counter() - t, np.nan, np.nan))
    fine, zf = _refined_start(problem, z, data)
    parts = [(f"part: derivatives pass (n = {problem.disc.n_control})",
              lambda z, d: problem.derivatives(z, d, lam, mu), (z, data)),
             (f"part: derivatives pass, refined (n = {fine.disc.n_control})",
              lambda z, d: fine.derivatives(z, d, lam, 0.0), (zf, data)),
             ("part: merit evaluation", lambda z, d: problem.objective_and_constraints(z, d, lam, mu), (z, data))]
    for label, f, args in parts:
        t = time.perf_counter()
        lowered = jax.jit(f).lower(*args)
        t1 = time.perf_counter()
        compiled = lowered.compile(options)
        rows.append((label, t1 - t, time.perf_counter() - t1, *_hlo_counts(compiled)))
    total, top = _attribution(got["loop"][0])
    return rows, total, top


def run_table(scene, disc, repeat, name):
    """Median times (s) of the warm and incremental solves and of their programs."""
    T = collections.defaultdict(list)
    original = _compile._Chained.__call__

    def call(self, *args):  # (the solve's two programs, timed apart)
        programs = self._programs.get(_compile._input_signature(args))
        if programs is None:
            return original(self, *args)
        first, second = programs
        t = time.perf_counter()
        found = jax.block_until_ready(first(*args))
        t1 = time.perf_counter()
        out = jax.block_until_ready(second(found, *args))
        T["loop"].append(t1 - t)
        T["end"].append(time.perf_counter() - t1)
        return out

    sol = js.solve(scene, discretisation=disc)
    L = float(np.asarray(scene.strip.length))
    move = np.array([0, 0, 0.01 * L]) if name == "curved" else np.array([0.01 * L, 0, 0])
    end = js.Clamp(np.asarray(scene.end.position) + move, scene.end.tangent, scene.end.width_direction)
    moved = js.Scene(scene.strip, scene.start, end)
    out = {}
    _compile._Chained.__call__ = call
    try:
        for label, f in (("warm", lambda: js.solve(scene, discretisation=disc)),
                         ("incremental", lambda: js.solve(moved, init=sol, throw=False))):
            s = f()
            jax.block_until_ready(s.energy)
            T.clear()
            tot = []
            for _ in range(repeat):
                t = time.perf_counter()
                s = f()
                jax.block_until_ready(s.energy)
                tot.append(time.perf_counter() - t)
            out[label] = (float(np.median(tot)), float(np.median(T["loop"])), float(np.median(T["end"])),
                          int(s.stats["iterations"]), RESULTS(int(np.asarray(s.result))).name)
    finally:
        _compile._Chained.__call__ = original
    return sol, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", default="spatial", choices=("spatial", "curved"))
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args(argv)
    scene = getattr(examples, args.example)()
    disc = examples.EXAMPLE_DISCRETISATION[args.example]

    # The compile table first, in a process that has compiled nothing of the full model yet.
    problem = make_formulation(disc, js.Model())
    data = _scene_data(scene)
    z0, _ = _default_start(problem)(data)
    lam0, mu0 = jnp.zeros(problem.n_constraints), jnp.asarray(1.0)
    rows, total, top = compile_table(scene, disc, problem, data, z0, lam0, mu0)

    sol, runs = run_table(scene, disc, args.repeat, args.example)
    problem = sol.meta.problem
    data = _scene_data(scene)
    z, lam, mu = problem.compress(sol.control, data), sol.multipliers, sol.penalty
    fine, zf = _refined_start(problem, z, data)
    zero = ((jnp.zeros(3), jnp.zeros(3)), (jnp.zeros(3), jnp.zeros(3)))
    parts = [("derivatives pass", lambda z, d: problem.derivatives(z, d, lam, mu), (z, data)),
             ("derivatives pass, refined", lambda z, d: fine.derivatives(z, d, lam, 0.0), (zf, data)),
             ("end: error estimate", lambda z, d: error_estimate(problem, fine, z, lam, d, 0.0, zero), (z, data)),
             ("end: diagnostics", lambda z, d: problem.diagnostics(z, d), (z, data)),
             ("end: energy and reactions", lambda z, d: _mechanics(problem, z, lam, mu, d), (z, data))]
    part_s = {}
    for label, f, a in parts:
        g = jax.jit(f)
        jax.block_until_ready(g(*a))  # (compiled before it is timed)
        part_s[label] = timed(lambda: jax.block_until_ready(g(*a)), 3 * args.repeat)[0]

    print(f"\nCompile, {args.example} example (n = {disc.n_control}), each program alone, no persistent cache:\n")
    print("| program | trace and lower (s) | compile (s) | HLO instructions | fused kernels |")
    print("|---|---|---|---|---|")
    for label, lo, co, inst, fus in rows:
        fmt = lambda x, f: "—" if not np.isfinite(x) else format(x, f)  # noqa: E731
        print(f"| {label} | {fmt(lo, '.2f')} | {co:.2f} | {fmt(inst, '.0f')} | {fmt(fus, '.0f')} |")
    print(f"\nThe loop's {total} StableHLO operations by the function that wrote them (the ten largest):\n")
    print("| function | operations | share |")
    print("|---|---|---|")
    for k, c in top:
        print(f"| {k} | {c} | {c / total:.1%} |")
    pass_s = part_s["derivatives pass"]
    print(f"\nRun, {args.example} example, medians of {args.repeat} solves (ms; in derivatives passes of "
          f"{1e3 * pass_s:.2f} ms):\n")
    print("| solve | total | loop program | end program | the rest | Newton iterations | result |")
    print("|---|---|---|---|---|---|---|")
    for label, (tot, loop, end, its, reason) in runs.items():
        cell = lambda x: f"{1e3 * x:.2f} ({x / pass_s:.1f})"  # noqa: E731
        print(f"| {args.example}, {label} | {cell(tot)} | {cell(loop)} | {cell(end)} | {cell(tot - loop - end)} | {its} | "
              f"{reason} |")
    print("\n| part, compiled alone | ms | in derivatives passes |")
    print("|---|---|---|")
    for label, s in part_s.items():
        print(f"| {label} | {1e3 * s:.3f} | {s / pass_s:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
