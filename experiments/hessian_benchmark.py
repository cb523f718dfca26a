"""The Newton loop's derivatives of the Darboux formulation, three ways, side by side in one run.

    PYTHONPATH=$PWD python experiments/hessian_benchmark.py [--runs 9] [spatial curved]

  one pass          ``DarbouxProblem.derivatives`` (the default): gradient, end conditions, Hessian
                    and Jacobian together, the end conditions' second variation assembled from
                    per-span blocks and prefix sums (``end_derivatives``), the gradient from the
                    end Jacobian
  structured H      the same Hessian, but the gradient and end conditions by autodiff
  autodiff          ``jax.hessian`` of the Lagrangian through the whole integrator

For each example: compile time of the whole jitted solve, warm median and minimum of RUNS solves
(the three variants interleaved, so machine load hits them alike), energy and iterations (they
agree to round-off).  Prints a markdown table (docs/benchmark.md keeps it).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._darboux import DarbouxProblem
from jaxstrip._plan import make_formulation as make_any_problem
from jaxstrip._solve import _compiled, _default_start, _scene_data, _tolerances
from jaxstrip._solver import SolverOptions


class _StructuredHessianOnly(DarbouxProblem):
    def derivatives(self, z, data, lam, mu):
        # The gradient and the end conditions apart, by autodiff through the integrator.
        H, C = self.hessian_and_jacobian(z, data, lam, mu)
        return jax.grad(self.objective)(z, data, lam, mu), self.constraints(z, data), H, C


class _Autodiff(_StructuredHessianOnly):
    def hessian_and_jacobian(self, z, data, lam, mu):
        return self.autodiff_hessian_and_jacobian(z, data, lam, mu)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("examples", nargs="*", default=["spatial", "curved"])
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args(argv)
    base = make_any_problem(js.Discretisation(), js.Model())
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(DarbouxProblem)}
    variants = {"one pass": base, "structured H": _StructuredHessianOnly(**fields), "autodiff": _Autodiff(**fields)}
    opts = SolverOptions()
    rows = ["| example | derivatives | compile + first solve (s) | warm median (ms) | warm min (ms) | iterations | energy / (B/L) |",
            "|---|---|---|---|---|---|---|"]
    for name in args.examples:
        scene = examples.EXAMPLES[name]()
        data = _scene_data(scene)
        B, L = float(scene.strip.bending_stiffness), float(scene.strip.length)
        runs = {}
        for k, problem in variants.items():
            z0, data0 = _default_start(problem)(data)
            fn = _compiled(problem, opts)
            call_args = (z0, jnp.zeros(problem.n_constraints), data0, data, _tolerances(1e-10), jnp.asarray(opts.first_step),
                         scene.strip.bending_stiffness, jnp.asarray(float(scene.strip.length)))
            t = time.perf_counter()
            out = jax.block_until_ready(fn(*call_args))
            runs[k] = (fn, call_args, time.perf_counter() - t, out)
        times = {k: [] for k in variants}
        for _ in range(args.runs):
            for k, (fn, call_args, _, _) in runs.items():
                t = time.perf_counter()
                jax.block_until_ready(fn(*call_args))
                times[k].append(time.perf_counter() - t)
        for k, (_, _, compile_s, out) in runs.items():
            energy, diag = float(out[4]), out[6]
            rows.append(f"| {name} | {k} | {compile_s:.1f} | {np.median(times[k]) * 1e3:.1f} | {min(times[k]) * 1e3:.1f} | "
                        f"{int(diag['iterations'])} | {energy * L / B:.12f} |")
            print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
