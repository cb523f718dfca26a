"""The derivatives of the loads along the strip, two ways, side by side in one run.

    PYTHONPATH=$PWD python experiments/load_derivatives.py [--runs 9]

  structured   ``DarbouxProblem._load_derivatives`` (the default): the potential of the
               distributed load and the interior point forces is linear in the poses at the load
               points, and its gradient and Hessian are assembled from the integration steps'
               per-step pieces, suffix sums of the load weights and prefix sums of the steps'
               velocities (``Kinematics.chain_derivatives``)
  autodiff     ``jax.grad`` and ``jax.hessian`` of the potential through the integrator
               (``DarbouxProblem.autodiff_load_derivatives``)

Three loaded scenes of the full model: a cantilever under gravity with an interior point force
(kinks at the force), the spatial example's clamps under gravity, and a cantilever ribbon whose
clamp is turned 0.5 rad about its axis, under its own weight (``Model(formulation="ribbon")``).  For each: the Newton loop's
derivatives pass alone (``DarbouxProblem.derivatives`` near the default start: compile time,
median run time), the whole
jitted solve from the default start (compile + first solve, warm median and minimum of RUNS
solves, the two variants interleaved), the iterations, the energy and the total potential (they
agree to round-off) and the largest difference of the two Hessians relative to their largest
entry.  (The end of the solve, its error estimate on the refined discretisation, is the
structured one in both variants: the variants differ in the continuation loop only.)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._compile import compiler_options
from jaxstrip._darboux import DarbouxProblem
from jaxstrip._plan import plan
from jaxstrip._solve import _compiled, _default_start, _scene_data, _tolerances


class _Autodiff(DarbouxProblem):
    def _load_derivatives(self, z, data):
        return self.autodiff_load_derivatives(z, data)


def scenes():
    ffc = js.Strip(length=1.0, width=0.01, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.0)
    B = float(ffc.bending_stiffness)
    start = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])
    sp = examples.spatial()
    w = float(sp.strip.bending_stiffness) / float(sp.strip.length) ** 3
    return {
        "cantilever, gravity and a point force": (
            js.Scene(ffc, start, None, distributed_load=[0, 0, -5 * B],
                     point_loads=[js.PointLoad(0.37, [0.0, 1.0 * B, -2.0 * B])]), js.Model()),
        "spatial clamps, gravity": (js.Scene(sp.strip, sp.start, sp.end, distributed_load=[0, 0, -10 * w]), js.Model()),
        "tilted ribbon cantilever, own weight": (
            js.Scene(ffc, js.Clamp([0, 0, 0], [1, 0, 0], [0, math.cos(0.5), math.sin(0.5)]), None,
                     distributed_load=[0, 0, -5 * B]), js.Model(formulation="ribbon")),
    }


def _median_run(fn, args, runs):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args(argv)
    rows = ["| scene | derivatives | pass: compile (s) | pass: run (ms) | solve: compile + first (s) | warm median (ms) "
            "| warm min (ms) | iterations | energy / (B/L) | potential / (B/L) | Hessians differ by |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, (scene, model) in scenes().items():
        p = plan(scene, model=model)
        base, opts = p.problem, p.opts
        fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(DarbouxProblem)}
        variants = {"structured": base, "autodiff": _Autodiff(**fields)}
        data = _scene_data(scene)
        B, L = float(scene.strip.bending_stiffness), float(scene.strip.length)
        # (The pass at the default start, moved a little: a regular state that is not flat.)
        z_start = _default_start(base)(data)[0]
        z_test = z_start + jnp.asarray(0.05 * np.random.default_rng(0).standard_normal(base.n_free))
        lam = jnp.zeros(base.n_constraints)
        passes, hessians, runs = {}, {}, {}
        for k, problem in variants.items():
            t = time.perf_counter()
            derivatives = jax.jit(lambda z, p=problem: p.derivatives(z, data, lam, 10.0),
                                  compiler_options=compiler_options()).lower(z_test).compile()
            passes[k] = [time.perf_counter() - t, _median_run(derivatives, (z_test,), 3 * args.runs)]
            hessians[k] = np.asarray(derivatives(z_test)[2])
            z0, data0 = _default_start(problem)(data)
            fn = _compiled(problem, opts)
            call = (z0, jnp.zeros(problem.n_constraints), data0, data, _tolerances(1e-10), jnp.asarray(opts.first_step),
                    scene.strip.bending_stiffness, jnp.asarray(L))
            t = time.perf_counter()
            out = jax.block_until_ready(fn(*call))
            runs[k] = (fn, call, time.perf_counter() - t, out)
        times = {k: [] for k in variants}
        for _ in range(args.runs):
            for k, (fn, call, _, _) in runs.items():
                t = time.perf_counter()
                jax.block_until_ready(fn(*call))
                times[k].append(time.perf_counter() - t)
        ref = hessians["autodiff"]
        for k, (_, _, first_s, out) in runs.items():
            result, energy, diag = int(out[3]), float(out[4]), out[6]
            if result != 0:
                print(f"{name} [{k}]: the solve failed (result {result})", file=sys.stderr)
                return 1
            diff = np.max(np.abs(hessians[k] - ref)) / np.max(np.abs(ref))
            rows.append(f"| {name} | {k} | {passes[k][0]:.2f} | {passes[k][1] * 1e3:.2f} | {first_s:.1f} | "
                        f"{np.median(times[k]) * 1e3:.1f} | {min(times[k]) * 1e3:.1f} | {int(diag['iterations'])} | "
                        f"{energy * L / B:.12f} | {float(diag['potential']) * L / B:.12f} | {diff:.1e} |")
            print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
