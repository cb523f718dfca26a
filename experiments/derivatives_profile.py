"""What one Newton derivatives pass of the full model costs, and of which kernels it is made.

    python experiments/derivatives_profile.py [--repeat 300]

For the spatial example at its discretisation (24 control values per field) and at the refined
one of its error estimate (43): the compiled ``DarbouxProblem.derivatives`` (gradient, end
conditions, Hessian and Jacobian) at the equilibrium, its median and minimum wall time over
``--repeat`` calls, and, from a JAX profiler trace of 20 calls, the number of XLA:CPU kernels
(thunks) one call executes, their summed run time (serial: the two threads of XLA's pool overlap
some of them) and the five most expensive kernels with their output shapes.  Also the structured
pass (``structured_derivatives``, the O(n) form that many control values use) for comparison.

Run it with another checkout on PYTHONPATH to compare versions (docs/benchmark.md gives both).
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._compile import CPU_OPTIONS
from jaxstrip._resolution import prolongation
from jaxstrip._solve import _refined_problem, _scene_data

# Profiler events that are not kernels: the host's call, the executor's bookkeeping, and
# control flow (whose bodies' kernels are counted themselves).
_NOT_KERNELS = ("ParseArguments", "Handle inputs", "AllocateOutputBuffersWithInputReuse",
                "Handle input event recording", "Wait for donation holds", "Wait for usage holds")


def _kernels(executable, args, calls=20):
    with tempfile.TemporaryDirectory() as d:
        jax.profiler.start_trace(d, create_perfetto_trace=True)
        for _ in range(calls):
            jax.block_until_ready(executable(*args))
        jax.profiler.stop_trace()
        path = glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)[-1]
        events = json.load(gzip.open(path))["traceEvents"]
    ev = [e for e in events if e.get("ph") == "X" and not e["name"].startswith(("end:", "$", "Pjit", "while", "cond",
                                                                                 "call"))
          and "::" not in e["name"] and e["name"] not in _NOT_KERNELS]
    total = collections.Counter()
    for e in ev:
        total[e["name"]] += e["dur"] / calls
    return len(ev) / calls, sum(total.values()) / 1e3, total


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=300)
    args = ap.parse_args(argv)
    scene = examples.spatial()
    disc = examples.EXAMPLE_DISCRETISATION["spatial"]
    sol = js.solve(scene, discretisation=disc)
    problem = sol.meta.problem
    data = _scene_data(scene)
    z = problem.compress(sol.control, data)
    fine = _refined_problem(problem)
    zf = fine.compress(tuple(jnp.asarray(prolongation(problem.disc)) @ f for f in problem.expand(z, data)), data)
    print("| pass | n per field | unknowns | median (ms) | min (ms) | kernels per call | kernels' summed time (ms) |"
          " most expensive kernels (ms, output shape) |")
    print("|---|---|---|---|---|---|---|---|")
    for p, zz in ((problem, z), (fine, zf)):
        for name in ("derivatives", "structured_derivatives"):
            f = getattr(p, name)
            call = (zz, data, sol.multipliers, sol.penalty)
            ex = jax.jit(f).lower(*call).compile(dict(CPU_OPTIONS))
            hlo = ex.as_text()
            for _ in range(20):
                jax.block_until_ready(ex(*call))
            ts = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                jax.block_until_ready(ex(*call))
                ts.append(time.perf_counter() - t)
            count, summed, per = _kernels(ex, call)
            top = []
            for k, d in per.most_common(5):
                m = re.search(r"^\s*(?:ROOT )?%" + re.escape(k) + r" = (\w+\[[\d,]*\])", hlo, re.M)
                top.append(f"{d / 1e3:.3f} {m.group(1) if m else k}")
            print(f"| {name} | {p.n} | {p.n_free} | {1e3 * np.median(ts):.3f} | {1e3 * np.min(ts):.3f} | {count:.0f} |"
                  f" {summed:.3f} | {'; '.join(top)} |", flush=True)


if __name__ == "__main__":
    main()
