"""A plain ``jax.vmap`` of ``js.solve`` over widths against a Python loop of solves.

    python experiments/vmap_benchmark.py [--count 64] [--example spatial] [--rounds 3]

``jax.jit(jax.vmap(lambda w: js.solve(scene(w)).energy))`` over COUNT widths (b/L from 0.02 to
0.2, geometric) of an example on its discretisation (``examples.EXAMPLE_DISCRETISATION``), each
member from the default start, against a loop of concrete ``js.solve`` calls on the same widths
(warm: both compiled before timing).  The two take turns in ``--rounds`` rounds; the table gives
the medians and the ratio loop / vmap, and the largest relative energy difference between them
(a vmapped solve must equal the loop member by member).  ``js.sweep`` is the package's own batch
(``experiments/sweep_benchmark.py``).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--example", default="spatial")
    ap.add_argument("--rounds", type=int, default=3)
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


if __name__ == "__main__":
    main()
