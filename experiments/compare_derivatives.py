"""The full model's derivatives pass of this tree against another checkout's, interleaved.

    git worktree add /tmp/base <revision>
    python experiments/compare_derivatives.py /tmp/base [--rounds 15] [--calls 60] [--loads]

Two worker processes, one importing jaxstrip from this tree and one from the other checkout,
compile ``DarbouxProblem.derivatives`` at the spatial example's equilibrium on its
discretisation (24 control values per field) and on the error estimate's refined one (43), then
take turns, in alternating order: in each round each worker times ``--calls`` calls of each and
reports the medians.  The table gives the medians over the rounds and of the per-round ratio
this tree / other, so that a slow phase of a shared machine affects both sides of a ratio alike;
also the largest difference of the two Hessians at 24 (relative to its largest entry), which must
be round-off for a change of evaluation order.  ``--loads``: instead, the pass of the loaded
scenes of ``experiments/load_derivatives.py`` (the cantilever under gravity and a point force,
the spatial clamps under gravity: the loads' derivatives along the strip), at the same
perturbed start state as there.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]

WORKER = r"""
import json, sys, time
import jax, jax.numpy as jnp, numpy as np
import jaxstrip as js
from jaxstrip import examples
from jaxstrip._compile import CPU_OPTIONS
from jaxstrip._resolution import prolongation
from jaxstrip._solve import _refined_problem, _scene_data

scene = examples.spatial()
sol = js.solve(scene, discretisation=examples.EXAMPLE_DISCRETISATION["spatial"])
problem = sol.meta.problem
data = _scene_data(scene)
z = problem.compress(sol.control, data)
fine = _refined_problem(problem)
zf = fine.compress(tuple(jnp.asarray(prolongation(problem.disc)) @ f for f in problem.expand(z, data)), data)
passes = []
if sys.argv[3] == "loads":
    sys.path.insert(0, sys.argv[4])
    import load_derivatives
    from jaxstrip._plan import plan
    from jaxstrip._solve import _default_start
    for name, (sc, model) in list(load_derivatives.scenes().items())[:2]:
        p = plan(sc, model=model).problem
        d = _scene_data(sc)
        zz = _default_start(p)(d)[0] + jnp.asarray(0.05 * np.random.default_rng(0).standard_normal(p.n_free))
        call = (zz, d, jnp.zeros(p.n_constraints), jnp.asarray(10.0))
        passes.append((jax.jit(p.derivatives).lower(*call).compile(dict(CPU_OPTIONS)), call))
else:
    for p, zz in ((problem, z), (fine, zf)):
        call = (zz, data, sol.multipliers, sol.penalty)
        passes.append((jax.jit(p.derivatives).lower(*call).compile(dict(CPU_OPTIONS)), call))
np.save(sys.argv[1], np.asarray(passes[0][0](*passes[0][1])[2]))
print("ready", flush=True)
calls = int(sys.argv[2])
for _ in sys.stdin:
    out = []
    for ex, call in passes:
        ts = []
        for _ in range(calls):
            t = time.perf_counter()
            jax.block_until_ready(ex(*call))
            ts.append(time.perf_counter() - t)
        out.append(1e3 * float(np.median(ts)))
    print(json.dumps(out), flush=True)
"""


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("other", help="the other checkout (its root: the folder holding jaxstrip/)")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--calls", type=int, default=60)
    ap.add_argument("--loads", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        workers, hessians = [], []
        for i, tree in enumerate((str(HERE), args.other)):
            env = dict(os.environ, PYTHONPATH=tree)  # (run in tmp: "python -c" puts its folder first on the path)
            path = f"{tmp}/H{i}.npy"
            w = subprocess.Popen([sys.executable, "-c", WORKER, path, str(args.calls),
                                  "loads" if args.loads else "clamps", str(HERE / "experiments")], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=tmp)
            if w.stdout.readline().strip() != "ready":
                raise SystemExit(f"the worker on {tree} did not start")
            workers.append(w)
            hessians.append(np.load(path))
        times = [[], []]
        for k in range(args.rounds):
            for i in ((0, 1) if k % 2 == 0 else (1, 0)):
                workers[i].stdin.write("go\n")
                workers[i].stdin.flush()
                times[i].append(json.loads(workers[i].stdout.readline()))
        for w in workers:
            w.stdin.close()
            w.wait()
    new, old = np.array(times[0]), np.array(times[1])
    diff = np.max(np.abs(hessians[0] - hessians[1])) / np.max(np.abs(hessians[1]))
    first = "the first loaded scene" if args.loads else "24"
    print(f"{args.rounds} rounds of {args.calls} calls (medians); Hessians at {first} agree to {diff:.1e} relative")
    print()
    print("| pass | this tree (ms) | other (ms) | ratio this / other |")
    print("|---|---|---|---|")
    names = (("cantilever, gravity and a point force", "spatial clamps, gravity") if args.loads else
             ("24 control values per field", "43 control values per field"))
    for j, n in enumerate(names):
        print(f"| derivatives, {n} | {np.median(new[:, j]):.3f} | {np.median(old[:, j]):.3f} |"
              f" {np.median(new[:, j] / old[:, j]):.3f} |")


if __name__ == "__main__":
    main()
