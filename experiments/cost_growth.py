"""Cost of a Newton iteration and of a solve against the number of control values (issue 5, 5).

    python experiments/cost_growth.py [--max 640] [--solve-max 160] [--dense-max 640]

Darboux formulation (the full model, ``Model()``), degree 5, for n control values per field (2n
unknowns), at the planar example's start state, warm medians of 5, with the Hessian written out
dense (``DarbouxProblem.derivatives``, dense Cholesky) and kept in its structure
(``structured_derivatives``, the O(n) Riccati factorisation of ``_structured.py``) side by side:

  derivatives   what each Newton iteration assembles in one pass (gradient, end conditions,
                Hessian, constraint Jacobian)
  factor        the Jacobi-scaled factorisation (with its shift search) and the KKT solve
  iteration     one iteration of the primal-dual Newton loop (``kkt_newton_minimise``: the
                derivatives, the factorisation, the step and its line search), measured as
                (t(4 iterations) - t(1 iteration)) / 3 from the start state
  gradient      the gradient of the augmented Lagrangian by autodiff (one pass through the
                integrator; the line search's cost driver is the objective)

and, for n <= --solve-max, the whole warm solve of the planar example with the full model (its
iterations; the solve includes the end-of-solve diagnostics, three dense eigenproblems of the
Hessian, O(n^3), and the dense Hessian the Solution reports).  Prints a table and the log-log
slopes over the three largest n; docs/benchmark.md keeps them.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._darboux import make_darboux_problem
from jaxstrip._solution import scene_data
from jaxstrip._solver import factorise, kkt_newton_minimise, kkt_solve


def median(f, repeat=5):
    jax.block_until_ready(f())
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def iteration_time(P, z, data, structured, repeat):
    """Time per Newton iteration of ``kkt_newton_minimise`` (tolerances 0: it runs max_steps)."""
    run = jax.jit(lambda z, k: kkt_newton_minimise(P, z, jnp.zeros(6), 1e4, data, 0.0, 0.0, k, structured).z)
    t1 = median(lambda: run(z, jnp.asarray(1)), repeat)
    t4 = median(lambda: run(z, jnp.asarray(4)), repeat)
    return max(t4 - t1, 0.0) / 3.0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--max", type=int, default=640)
    ap.add_argument("--solve-max", type=int, default=160)
    ap.add_argument("--dense-max", type=int, default=640)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    scene = examples.planar()
    data = scene_data(scene)
    ns = [n for n in (10, 20, 40, 80, 160, 320, 640) if n <= args.max]
    rows, table = [], []
    nan = float("nan")
    for n in ns:
        disc = js.Discretisation(n)
        P = make_darboux_problem(disc, js.Model())
        control, _ = P.initial_state(data)
        z = P.compress(control, data)
        lam = jnp.zeros(6)
        groups = jnp.asarray(P.groups)
        grad = jax.jit(jax.grad(P.objective))
        g = grad(z, data, lam, 1e4)
        c = P.constraints(z, data)

        @jax.jit
        def step(H, C, g, c):
            f, _ = factorise(H, groups)
            return kkt_solve(f, C, jnp.ones(6), g, c)

        times = {}
        for kind, fn in (("dense", P.derivatives), ("structured", P.structured_derivatives)):
            if kind == "dense" and n > args.dense_max:
                times[kind] = (nan, nan, nan)
                continue
            der = jax.jit(fn)
            _, _, H, C = der(z, data, lam, 1e4)
            times[kind] = (median(lambda: der(z, data, lam, 1e4), args.repeat),
                           median(lambda: step(H, C, g, c), args.repeat),
                           iteration_time(P, z, data, kind == "structured", args.repeat))
        t_g = median(lambda: grad(z, data, lam, 1e4), args.repeat)
        t_s, its = nan, 0
        if n <= args.solve_max:
            full = js.Model()  # (the planar example would run the planar reduction by default)
            js.solve(scene, discretisation=disc, model=full)
            t_s = median(lambda: js.solve(scene, discretisation=disc, model=full).energy, repeat=3)
            its = int(js.solve(scene, discretisation=disc, model=full).stats["iterations"])
        (hd, fd, itd), (hs, fs, its_) = times["dense"], times["structured"]
        rows.append((n, hd, fd, itd, hs, fs, its_, t_g))
        ms = lambda t: "—" if np.isnan(t) else f"{1e3 * t:.2f}"  # noqa: E731
        line = (f"| {n} | {2 * n} | {ms(hd)} | {ms(hs)} | {ms(fd)} | {ms(fs)} | {ms(itd)} | {ms(its_)} | {ms(t_g)} | "
                + (f"{1e3 * t_s:.0f} | {its} |" if its else "— | — |"))
        table.append(line)
        print(line, flush=True)
    r = np.array(rows, dtype=float)
    names = ["derivatives dense", "factor dense", "iteration dense", "derivatives structured",
             "factor structured", "iteration structured", "gradient"]
    header = ["| n per field | unknowns | derivatives dense (ms) | derivatives structured (ms) | "
              "factor + KKT solve dense (ms) | structured (ms) | iteration dense (ms) | iteration structured (ms) | "
              "gradient (ms) | warm solve (ms) | iterations |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(header + table))
    parts = []
    for k, name in enumerate(names, start=1):
        ok = np.isfinite(r[:, k]) & (r[:, k] > 0)
        if ok.sum() >= 2:
            x, y = np.log(r[ok, 0][-3:]), np.log(r[ok, k][-3:])
            parts.append(f"{name} {np.polyfit(x, y, 1)[0]:.2f}")
    print("log-log slopes over the three largest n: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
