"""Cost of a Newton iteration and of a solve against the number of control values (issue 5, 5).

    python experiments/cost_growth.py [--max 640] [--solve-max 160]

Darboux formulation (the full model, ``Model()``), degree 5: for n control values per field (2n
unknowns), at the planar example's start state, warm medians of 5 of

  derivatives  what each Newton iteration assembles in one pass (``DarbouxProblem.derivatives``:
               the gradient, the end conditions, the Hessian with the structured second
               variation of the end conditions, and their Jacobian)
  factor       the Jacobi-scaled Cholesky factorisation and the KKT solve
  gradient     the gradient of the augmented Lagrangian by autodiff (the line search's cost
               driver is the objective; its gradient shows how one pass through the integrator grows)

and, for n <= --solve-max, the whole warm solve of the planar example with the full model (its
iterations and time per iteration).  Prints a table and the log-log slopes; docs/benchmark.md keeps them.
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
from jaxstrip._solver import factorise, kkt_solve


def median(f, repeat=5):
    jax.block_until_ready(f())
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--max", type=int, default=640)
    ap.add_argument("--solve-max", type=int, default=160)
    args = ap.parse_args(argv)
    scene = examples.planar()
    data = scene_data(scene)
    ns = [n for n in (10, 20, 40, 80, 160, 320, 640) if n <= args.max]
    rows, table = [], []
    for n in ns:
        disc = js.Discretisation(n)
        P = make_darboux_problem(disc, js.Model())
        control, _ = P.initial_state(data)
        z = P.compress(control, data)
        lam = jnp.zeros(6)
        hess = jax.jit(P.derivatives)
        grad = jax.jit(jax.grad(P.objective))
        _, _, H, C = hess(z, data, lam, 1e4)
        g = grad(z, data, lam, 1e4)
        c = P.constraints(z, data)
        groups = jnp.asarray(P.groups)

        @jax.jit
        def step(H, C, g, c):
            f, _ = factorise(H, groups)
            return kkt_solve(f, C, jnp.ones(6), g, c)

        t_h = median(lambda: hess(z, data, lam, 1e4))
        t_f = median(lambda: step(H, C, g, c))
        t_g = median(lambda: grad(z, data, lam, 1e4))
        t_s, its = float("nan"), 0
        if n <= args.solve_max:
            full = js.Model()  # (the planar example would run the planar reduction by default)
            js.solve(scene, discretisation=disc, model=full)
            t_s = median(lambda: js.solve(scene, discretisation=disc, model=full).energy, repeat=3)
            its = int(js.solve(scene, discretisation=disc, model=full).stats["iterations"])
        rows.append((n, t_h, t_f, t_g, t_s, its))
        line = (f"| {n} | {2 * n} | {1e3 * t_h:.2f} | {1e3 * t_f:.3f} | {1e3 * t_g:.3f} | "
                + (f"{1e3 * t_s:.0f} | {its} | {1e3 * t_s / its:.1f} |" if its else "— | — | — |"))
        table.append(line)
        print(line, flush=True)
    r = np.array([[x[0], x[1], x[2], x[3]] for x in rows])
    slopes = [np.polyfit(np.log(r[-3:, 0]), np.log(r[-3:, k]), 1)[0] for k in (1, 2, 3)]
    header = ["| n per field | unknowns | derivatives (ms) | factor + KKT solve (ms) | gradient (ms) | "
              "warm solve (ms) | iterations | per iteration (ms) |", "|---|---|---|---|---|---|---|---|"]
    print("\n".join(header + table))
    print(f"log-log slopes over the three largest n: derivatives {slopes[0]:.2f}, factor {slopes[1]:.2f}, gradient {slopes[2]:.2f}")
    if sum(1 for x in rows if x[5]) >= 2:
        sv = np.array([[x[0], x[4] / x[5]] for x in rows if x[5]])
        k = min(3, len(sv))
        print(f"log-log slope of the time per iteration over the {k} largest solved n: "
              f"{np.polyfit(np.log(sv[-k:, 0]), np.log(sv[-k:, 1]), 1)[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
