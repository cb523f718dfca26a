"""What a session compiles after its first solve (prints a table; docs/benchmark.md keeps it).

    python experiments/after_first_solve.py [--repeat N] [--example spatial] [--tree PATH ...]

In a fresh Python process without the persistent compilation cache, the example is solved once
(the cold solve), and then the calls a user makes next are timed, each with the number of XLA
compilations it triggers (JAX's monitoring events; programs under 0.1 s of compile not counted):
the same solve with ``accuracy=None``, ``sample(n)`` for a few n, ``fields(n)`` and
``surface(n, 5)``.  Median of N processes (default 3).  ``--tree``: run the processes on other
checkouts of jaxstrip as well (``PYTHONPATH``), one row block each, to compare revisions side by
side in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

from first_run import _env  # (this folder is the script's: on sys.path)

_CHILD = r"""
import json, sys, time
import jax
import jaxstrip as js
from jaxstrip import examples
compiles = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, d, **kw: compiles.append(d) if event.endswith("backend_compile_duration") and d > 0.1 else None)
scene = examples.EXAMPLES[sys.argv[1]]()
rows = {}
def timed(name, f):
    compiles.clear()
    t = time.perf_counter()
    out = f()
    jax.block_until_ready(jax.tree.leaves(out))
    rows[name] = (time.perf_counter() - t, len(compiles))
    return out
sol = timed("cold solve", lambda: js.solve(scene))
bare = timed("solve, accuracy=None", lambda: js.solve(scene, accuracy=None))
assert float(bare.energy) == float(sol.energy)
for n in (3, 11, 101, 1000):
    timed(f"sample({n})", lambda: sol.sample(n))
timed("fields(101)", lambda: sol.fields(101))
timed("fields(201)", lambda: sol.fields(201))
timed("surface(61, 5)", lambda: sol.surface(61, 5))
print(json.dumps(rows))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--example", default="spatial")
    ap.add_argument("--tree", action="append", default=[], help="another jaxstrip checkout to time as well")
    args = ap.parse_args(argv)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = [here] + [os.path.abspath(t) for t in args.tree]
    runs = {t: [] for t in trees}
    env0 = _env()  # (without the compilation cache's variables, as first_run.py's processes)
    for _ in range(args.repeat):
        for t in trees:  # (alternating, so that the machine's phases affect every tree alike)
            env = dict(env0, PYTHONPATH=t)
            # (In a neutral folder: ``python -c`` puts the working directory first on sys.path.)
            out = subprocess.run([sys.executable, "-c", _CHILD, args.example], env=env, capture_output=True, text=True,
                                 cwd=tempfile.gettempdir())
            if out.returncode != 0:
                raise SystemExit(f"{t}: {out.stderr.strip().splitlines()[-1]}")
            runs[t].append(json.loads(out.stdout.strip().splitlines()[-1]))
    for t in trees:
        print(f"\n{args.example} example, jaxstrip from {t} (median of {args.repeat} processes)\n")
        print("| call | time (s) | XLA compilations |")
        print("|---|---|---|")
        for name in runs[t][0]:
            times = [r[name][0] for r in runs[t]]
            counts = [r[name][1] for r in runs[t]]
            print(f"| {name} | {np.median(times):.3f} | {int(np.median(counts))} |")


if __name__ == "__main__":
    main()
