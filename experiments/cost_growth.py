"""Cost of a Newton iteration and of a solve against the number of control values.

    python experiments/cost_growth.py [--max 640] [--solve-max 640] [--dense-max 640] [--figure PATH]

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

and, for n <= --solve-max, the whole warm solve of the planar example with the full model (what
``js.solve`` picks: the structured iteration from ``_plan.STRUCTURED_MIN_CONTROL`` values on),
its iterations, and the part of it spent in the end-of-solve Hessian diagnostics (condition
number and stability eigenvalue: three dense symmetric eigenproblems, O(n^3), timed alone on the
solution's Hessian).  Prints a table and the log-log slopes over the three largest n, and draws
the chart docs/benchmark.md shows (--figure, default docs/figures/cost_growth.png).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._darboux import make_darboux_problem
from jaxstrip._plot import _save as save_figure  # atomic: a temporary file, then a rename
from jaxstrip._solution import scene_data
from jaxstrip._diagnostics import _hessian_diagnostics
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
    ap.add_argument("--solve-max", type=int, default=640)
    ap.add_argument("--dense-max", type=int, default=640)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--figure", default=os.path.join(os.path.dirname(__file__), "..", "docs", "figures", "cost_growth.png"))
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
        t_s, t_d, its = nan, nan, 0
        if n <= args.solve_max:
            full = js.Model()  # (the planar example would run the planar reduction by default)
            # (Without the error estimate: the cost of the iteration, not whether n = 10 resolves it.)
            sol = js.solve(scene, discretisation=disc, model=full, accuracy=None)
            # (stats read: the Hessian diagnostics are evaluated on first access, part of a solve's cost here.)
            t_s = median(lambda: js.solve(scene, discretisation=disc, model=full, accuracy=None).stats["stable"],
                         repeat=3)
            its = int(sol.stats["iterations"])
            diag = jax.jit(lambda H, C: _hessian_diagnostics(H, C, P.metric()))
            t_d = median(lambda: diag(sol.hessian, sol.constraint_jacobian), repeat=3)
        (hd, fd, itd), (hs, fs, its_) = times["dense"], times["structured"]
        rows.append((n, hd, fd, itd, hs, fs, its_, t_g, t_s, t_d, its))
        ms = lambda t: "—" if np.isnan(t) else f"{1e3 * t:.2f}"  # noqa: E731
        line = (f"| {n} | {2 * n} | {ms(hd)} | {ms(hs)} | {ms(fd)} | {ms(fs)} | {ms(itd)} | {ms(its_)} | {ms(t_g)} | "
                + (f"{1e3 * t_s:.0f} | {1e3 * t_d:.0f} | {its} |" if its else "— | — | — |"))
        table.append(line)
        print(line, flush=True)
    r = np.array(rows, dtype=float)
    names = ["derivatives dense", "factor dense", "iteration dense", "derivatives structured",
             "factor structured", "iteration structured", "gradient", "solve", "Hessian diagnostics"]
    header = ["| n per field | unknowns | derivatives dense (ms) | derivatives structured (ms) | "
              "factor + KKT solve dense (ms) | structured (ms) | iteration dense (ms) | iteration structured (ms) | "
              "gradient (ms) | warm solve (ms) | of it Hessian diagnostics (ms) | iterations |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(header + table))
    parts = []
    # Columns: n, the seven timings of ``names``, solve, its diagnostics, and (last) the solve less
    # its diagnostics (the iteration count is dropped).
    r = np.column_stack([r[:, :10], r[:, 8] - r[:, 9]])
    names.append("solve less Hessian diagnostics")
    for k, name in enumerate(names, start=1):
        ok = np.isfinite(r[:, k]) & (r[:, k] > 0)
        if ok.sum() >= 2:
            x, y = np.log(r[ok, 0][-3:]), np.log(r[ok, k][-3:])
            parts.append(f"{name} {np.polyfit(x, y, 1)[0]:.2f}")
    print("log-log slopes over the three largest n: " + ", ".join(parts))
    if args.figure:
        draw(r, args.figure)
    return 0


def draw(r, path):
    """Time per Newton iteration (dense and structured) and per solve against n, log-log, with a
    slope-1 guide; written atomically (a temporary file, then a rename)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = r[:, 0]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    ax.loglog(n, 1e3 * r[:, 3], "o-", label="dense Hessian, dense Cholesky")
    ax.loglog(n, 1e3 * r[:, 6], "s-", label="structured Hessian, Riccati recursion")
    ax.loglog(n, 1e3 * r[-1, 6] * n / n[-1], "k:", label="slope 1")
    ax.loglog(n, 1e3 * r[-1, 3] * (n / n[-1]) ** 2, "k--", lw=0.8, label="slope 2")
    ax.set(xlabel="control values per field n", ylabel="time per Newton iteration (ms)", title="one iteration")
    ax.legend(fontsize=8)
    ax = axes[1]
    ok = np.isfinite(r[:, 8])
    if ok.any():
        ax.loglog(n[ok], 1e3 * r[ok, 8], "o-", label="warm solve (js.solve)")
        ax.loglog(n[ok], 1e3 * r[ok, 10], "s-", label="less its Hessian diagnostics")
        ax.loglog(n[ok], 1e3 * r[ok, 9], "^-", label="Hessian diagnostics (dense eigenproblems)")
        last = np.flatnonzero(ok)[-1]
        ax.loglog(n, 1e3 * r[last, 10] * n / n[last], "k:", label="slope 1")
    ax.set(xlabel="control values per field n", ylabel="time (ms)", title="one solve (planar example, full model)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
