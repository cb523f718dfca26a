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
from pathlib import Path

import numpy as np

from compare_revisions import _start, alternate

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
if sys.argv[1] == "loads":
    sys.path.insert(0, sys.argv[2])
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
print(json.dumps({"ready": True, "hessian": np.asarray(passes[0][0](*passes[0][1])[2]).tolist()}), flush=True)
for line in sys.stdin:
    calls = int(line)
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
    argv = ("loads" if args.loads else "clamps", str(HERE / "experiments"))
    new, _, ready_new = _start(HERE, WORKER, argv)
    old, _, ready_old = _start(Path(args.other).resolve(), WORKER, argv)
    hessians = [np.asarray(ready_new["hessian"]), np.asarray(ready_old["hessian"])]
    times = alternate(new, old, args.rounds, args.calls)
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
