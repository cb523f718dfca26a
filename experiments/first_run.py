"""First answers: the command line's start-up, and a first solve with and without the persistent
compilation cache (prints tables; docs/benchmark.md keeps them).

    python experiments/first_run.py [--repeat N] [--grad-only | --no-grad]

Every timing is a fresh Python process (wall clock, median of N runs, default 3), so that nothing
is loaded or compiled beforehand:

1. ``import jaxstrip``, ``import jax``, ``jaxstrip --help``, ``--version`` and rejected command
   lines (argument errors, a missing or malformed scene file, a scene file with a bad value).
2. The spatial and the planar example's first solve in a new process, timed after the imports: with an empty
   cache folder (a cold compile), then again with the folder the first process filled
   (``js.enable_compilation_cache``), and the energies of both (the same executable, so the same
   numbers).  The cold solve runs once per repeat in its own empty folder.  JAX's debug log gives
   the time its programs spent in tracing, lowering and compilation (or loading from the cache).
3. The first ``jax.grad`` of each example's energy with respect to the end clamp's position, in a
   new process after its first solve (no cache), from the default start and warm-started from the
   solve (``init=``, as in a design loop): its time against the solve's, the number of XLA
   compilations it triggers (the solve's own programs are reused; the program of the derivative
   matrices is new, and a warm start's set-up where the solve had none), and its agreement with the
   end clamp's reaction force (the same derivative, by the envelope theorem).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

_SOLVE = r"""
import json, logging, re, sys, time
t0 = time.perf_counter()
import jaxstrip as js
from jaxstrip import examples
js.enable_compilation_cache(sys.argv[1])
scene = examples.EXAMPLES[sys.argv[2]]()
js.Scene  # (loads the package's modules: part of the import time)
import jax
# JAX's own timings of each program's tracing, lowering and compilation (or cache load).
phases = dict(tracing=0.0, lowering=0.0, compiling=0.0)
class Collect(logging.Handler):
    def emit(self, record):
        m = re.match(r"Finished (tracing|jaxpr to MLIR|XLA compilation).* in ([0-9.e-]+) sec", record.getMessage())
        if m:
            phases[{"tracing": "tracing", "jaxpr to MLIR": "lowering"}.get(m.group(1), "compiling")] += float(m.group(2))
log = logging.getLogger("jax._src.dispatch")
log.setLevel(logging.DEBUG)
log.addHandler(Collect())
log.propagate = False
t1 = time.perf_counter()
sol = js.solve(scene)
e = float(sol.energy)
t2 = time.perf_counter()
print(json.dumps(dict(imports=t1 - t0, solve=t2 - t1, energy=e, converged=bool(sol.converged), **phases)))
"""


_GRAD = r"""
import json, logging, sys, time
import jaxstrip as js
from jaxstrip import examples
import jax, jax.numpy as jnp
count = [0]
class Count(logging.Handler):
    def emit(self, record):
        if record.getMessage().startswith("Finished XLA compilation"):
            count[0] += 1
log = logging.getLogger("jax._src.dispatch")
log.setLevel(logging.DEBUG)
log.addHandler(Count())
log.propagate = False
name, start = sys.argv[1], sys.argv[2]
scene = examples.EXAMPLES[name]()
disc = examples.EXAMPLE_DISCRETISATION[name]
t = time.perf_counter()
sol = js.solve(scene, discretisation=disc)
float(sol.energy)
t_solve = time.perf_counter() - t
before = count[0]
init = sol if start == "warm" else None
energy = lambda p: js.solve(js.Scene(scene.strip, scene.start, scene.end.moved(p)), init=init,
                            discretisation=disc).energy
t = time.perf_counter()
g = jax.grad(energy)(jnp.zeros(3)).block_until_ready()
t_grad = time.perf_counter() - t
F = sol.reactions.end.force
print(json.dumps(dict(solve=t_solve, grad=t_grad, compiles=count[0] - before, formulation=sol.stats["formulation"],
                      mismatch=float(jnp.max(jnp.abs(g - F)) / jnp.max(jnp.abs(F))))))
"""


def _env():
    env = dict(os.environ)
    for k in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "JAXSTRIP_COMPILATION_CACHE"):
        env.pop(k, None)
    return env


def wall(cmd, repeat, **kw):
    times, last = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        last = subprocess.run(cmd, capture_output=True, text=True, env=_env(), **kw)
        times.append(time.perf_counter() - t)
    return float(np.median(times)), last


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--grad-only", action="store_true", help="only the first-gradient table")
    ap.add_argument("--no-grad", action="store_true", help="without the first-gradient table")
    args = ap.parse_args()
    py, cli = sys.executable, [sys.executable, "-m", "jaxstrip"]
    if args.grad_only:
        grad_table(py, args.repeat)
        return
    with tempfile.TemporaryDirectory() as tmp:
        bad_toml = os.path.join(tmp, "bad.toml")
        with open(bad_toml, "w") as f:
            f.write("[strip]\nlength = \n")
        bad_value = os.path.join(tmp, "bad_value.toml")
        with open(bad_value, "w") as f:
            f.write("[strip]\nlength = -1.0\nwidth = 0.1\nthickness = 1e-3\nyoungs_modulus = 1e9\n"
                    "poisson_ratio = 0.3\n[start]\nposition = [0, 0, 0]\ntangent = [1, 0, 0]\n"
                    "width_direction = [0, 1, 0]\n[end]\nposition = [0.8, 0, 0]\ntangent = [1, 0, 0]\n"
                    "width_direction = [0, 1, 0]\n")
        out = os.path.join(tmp, "r.json")
        rows = [
            ("python -c 'import jax'", [py, "-c", "import jax"], 0),
            ("python -c 'import jaxstrip'", [py, "-c", "import jaxstrip"], 0),
            ("jaxstrip --help", cli + ["--help"], 0),
            ("jaxstrip --version", cli + ["--version"], 0),
            ("jaxstrip solve (missing arguments)", cli + ["solve"], 2),
            ("jaxstrip solve --samples 3", cli + ["solve", bad_toml, "--out", out, "--samples", "3"], 2),
            ("jaxstrip sweep --width 1:2", cli + ["sweep", bad_toml, "--width", "1:2", "--out", out], 2),
            ("jaxstrip solve missing.toml", cli + ["solve", os.path.join(tmp, "missing.toml"), "--out", out], 2),
            ("jaxstrip solve (malformed TOML)", cli + ["solve", bad_toml, "--out", out], 2),
            ("jaxstrip solve (length = -1)", cli + ["solve", bad_value, "--out", out], 2),
        ]
        print(f"## Command line start-up (fresh process each, median of {args.repeat})\n")
        print("| command | wall time [s] | exit code | message |")
        print("|---|---|---|---|")
        for name, cmd, rc in rows:
            t, res = wall(cmd, args.repeat)
            assert res.returncode == rc, (name, res.returncode, res.stderr)
            msg = res.stderr.strip().splitlines()[-1][:90] if res.stderr.strip() else ""
            print(f"| `{name}` | {t:.2f} | {res.returncode} | {msg.replace('|', '/')} |")

        for example in ("spatial", "planar"):
            first_solve_table(py, tmp, example, args.repeat)
    if not args.no_grad:
        grad_table(py, args.repeat)


def first_solve_table(py, tmp, example, repeat):
    print(f"\n## First solve of the {example} example in a new process (median of {repeat})\n")
    cold, warm, energies = [], [], []
    for _ in range(repeat):
        cache = tempfile.mkdtemp(dir=tmp)
        for bucket in (cold, warm):
            res = subprocess.run([py, "-c", _SOLVE, cache, example], capture_output=True, text=True, env=_env())
            assert res.returncode == 0, res.stderr
            rec = json.loads(res.stdout.strip().splitlines()[-1])
            assert rec["converged"]
            bucket.append(rec)
            energies.append(rec["energy"])
    print("| cache | imports [s] | first solve after import [s] | of which tracing [s] | lowering [s] | "
          "compiling or loading [s] |")
    print("|---|---|---|---|---|---|")
    for name, recs in (("empty folder (cold compile)", cold), ("filled by a previous process", warm)):
        print(f"| {name} | {np.median([r['imports'] for r in recs]):.2f} | "
              f"{np.median([r['solve'] for r in recs]):.2f} | " +
              " | ".join(f"{np.median([r[k] for r in recs]):.2f}" for k in ("tracing", "lowering", "compiling")) + " |")
    spread = (max(energies) - min(energies)) / abs(np.median(energies))
    print(f"\nratio cold / cached first solve: "
          f"{np.median([r['solve'] for r in cold]) / np.median([r['solve'] for r in warm]):.1f}; "
          f"energies of all {len(energies)} solves agree to {spread:.1e} relative")


def grad_table(py, repeat):
    print(f"\n## The first jax.grad through a solve in a new process (no cache, median of {repeat})\n")
    print("| example | formulation | first solve [s] | then the first jax.grad of its energy in the end position, "
          "from the default start [s] | ratio | from the solve (init=) [s] | ratio | XLA compilations during the grad "
          "(default / init) | gradient vs the end reaction force (relative) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ("planar", "spatial", "curved"):
        recs = {}
        for start in ("default", "warm"):
            recs[start] = []
            for _ in range(repeat):
                res = subprocess.run([py, "-c", _GRAD, name, start], capture_output=True, text=True, env=_env())
                assert res.returncode == 0, res.stderr
                recs[start].append(json.loads(res.stdout.strip().splitlines()[-1]))
        solve = np.median([r["solve"] for rs in recs.values() for r in rs])
        cells = []
        for start in ("default", "warm"):
            cells += [f"{np.median([r['grad'] for r in recs[start]]):.2f}",
                      f"{np.median([r['grad'] / r['solve'] for r in recs[start]]):.2f}"]
        compiles = " / ".join(str(int(np.median([r["compiles"] for r in recs[s]]))) for s in ("default", "warm"))
        mismatch = max(r["mismatch"] for rs in recs.values() for r in rs)
        print(f"| {name} | {recs['default'][0]['formulation']} | {solve:.2f} | " + " | ".join(cells)
              + f" | {compiles} | {mismatch:.1e} |")

if __name__ == "__main__":
    main()
