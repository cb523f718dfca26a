"""A plain ``jax.vmap`` of ``js.solve`` over widths against a Python loop of solves.

    python experiments/vmap_benchmark.py [--count 64] [--example spatial] [--rounds 3]

``jax.jit(jax.vmap(lambda w: js.solve(scene(w)).energy))`` over COUNT widths (b/L from 0.02 to
0.2, geometric) of an example on its discretisation (``examples.EXAMPLE_DISCRETISATION``), each
member from the default start, against a loop of concrete ``js.solve`` calls on the same widths
(warm: both compiled before timing).  The two take turns in ``--rounds`` rounds; the table gives
the medians and the ratio loop / vmap, and the largest relative energy difference between them
(a vmapped solve must equal the loop member by member).  ``js.sweep`` is the package's own batch
(``experiments/sweep_benchmark.py``).

A second table bounds what any vmapped solve can gain on this machine: the compiled derivatives
pass (``DarbouxProblem.derivatives``, most of a Newton iteration) of one member against the same
pass vmapped over ``--count`` members' scenes at one equilibrium, per member (medians of
``--repeat`` calls each, interleaved).  A batch that paid no member's extra iterations and no
conditional's second branch would still pay this per member and iteration.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._compile import CPU_OPTIONS
from jaxstrip._solve import _scene_data


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--example", default="spatial")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args(argv)
    scene = examples.EXAMPLES[args.example]()
    disc = examples.EXAMPLE_DISCRETISATION[args.example]
    st = scene.strip

    def of(w):
        return js.Scene(js.Strip(st.length, w, st.thickness, st.youngs_modulus, st.poisson_ratio,
                                 st.reference_curvature), scene.start, scene.end)

    widths = jnp.asarray(np.geomspace(0.02, 0.2, args.count) * float(st.length))
    batched = jax.jit(jax.vmap(lambda w: js.solve(of(w), discretisation=disc).energy))
    t = time.perf_counter()
    np.asarray(batched(widths * 1.001))
    first = time.perf_counter() - t
    js.solve(of(float(widths[0])), discretisation=disc)
    tb, tl = [], []
    for _ in range(args.rounds):
        t = time.perf_counter()
        Eb = np.asarray(batched(widths))
        tb.append(time.perf_counter() - t)
        t = time.perf_counter()
        El = np.array([float(js.solve(of(float(w)), discretisation=disc).energy) for w in widths])
        tl.append(time.perf_counter() - t)
    diff = float(np.max(np.abs(Eb - El) / np.abs(El)))
    print("| example | widths | vmap (s) | per member (ms) | loop (s) | per member (ms) | loop / vmap |"
          " max rel. energy difference | first vmap, compile included (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    b, lo = np.median(tb), np.median(tl)
    print(f"| {args.example} | {args.count} | {b:.3f} | {1e3 * b / args.count:.1f} | {lo:.3f} |"
          f" {1e3 * lo / args.count:.1f} | {np.median(np.array(tl) / np.array(tb)):.2f} | {diff:.1e} | {first:.1f} |")
    print()
    _pass_table(of, widths, disc, args)


def _pass_table(of, widths, disc, args):
    """The derivatives pass alone and vmapped over the members' scenes, per member."""
    sol = js.solve(of(float(widths[0])), discretisation=disc)
    problem = sol.meta.problem
    datas = [_scene_data(of(float(w))) for w in widths]
    z = problem.compress(sol.control, datas[0])
    one_args = (z, datas[0], sol.multipliers, sol.penalty)
    one = jax.jit(problem.derivatives).lower(*one_args).compile(dict(CPU_OPTIONS))
    B = len(datas)
    batch_args = (jnp.stack([z] * B), jax.tree.map(lambda *x: jnp.stack(x), *datas),
                  jnp.stack([sol.multipliers] * B), jnp.stack([sol.penalty] * B))
    batched = jax.jit(jax.vmap(problem.derivatives)).lower(*batch_args).compile(dict(CPU_OPTIONS))
    for f, a in ((one, one_args), (batched, batch_args)):
        jax.block_until_ready(f(*a))
    t1, tb = [], []
    for _ in range(args.repeat):
        for f, a, ts in ((one, one_args, t1), (batched, batch_args, tb)):
            t = time.perf_counter()
            jax.block_until_ready(f(*a))
            ts.append(time.perf_counter() - t)
    H1 = np.asarray(one(*one_args)[2])
    Hb = np.asarray(batched(*batch_args)[2][0])
    print("| derivatives pass | members | alone (ms) | vmapped, per member (ms) | alone / vmapped per member |"
          " max rel. Hessian difference |")
    print("|---|---|---|---|---|---|")
    a, b = np.median(t1), np.median(tb) / B
    print(f"| {problem.n} control values per field | {B} | {1e3 * a:.3f} | {1e3 * b:.3f} | {a / b:.2f} |"
          f" {np.max(np.abs(H1 - Hb)) / np.max(np.abs(H1)):.1e} |")


if __name__ == "__main__":
    main()
