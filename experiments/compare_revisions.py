"""Warm and incremental solve times of this tree against another checkout, side by side.

    git worktree add /tmp/base <revision>
    python experiments/compare_revisions.py /tmp/base [--rounds 24] [--burst 10]

Two worker processes, one importing jaxstrip from this tree and one from the other checkout,
compile the three examples' solves, then take turns: in each round each worker times a burst of
solves (warm: from the default start; incremental: from the equilibrium, after moving the end
clamp by 1% of L, along x for the planar and spatial examples and along z, out of its plane, for
the curved band).  The table gives the medians over the rounds of each worker's median burst
time and of the per-round ratio new / old, so that a slow phase of a shared machine affects both
sides of a ratio alike.  Both workers also print each example's energy, to check they solve the
same equilibria.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]

WORKER = r"""
import json, sys, time
import numpy as np
import jaxstrip as js
from jaxstrip import examples

MOVES = {"planar": (1, 0, 0), "spatial": (1, 0, 0), "curved": (0, 0, 1)}
cases = {}
for name, make in examples.EXAMPLES.items():
    scene = make()
    sol = js.solve(scene)
    L = float(np.asarray(scene.strip.length))
    end = js.Clamp(np.asarray(scene.end.position) + 0.01 * L * np.asarray(MOVES[name], float), scene.end.tangent,
                   scene.end.width_direction)
    moved = js.Scene(scene.strip, scene.start, end)
    inc = js.solve(moved, init=sol)
    cases[name + " warm"] = lambda scene=scene: js.solve(scene)
    cases[name + " incremental"] = lambda moved=moved, sol=sol: js.solve(moved, init=sol)
    print(json.dumps({"energy": [name, float(sol.energy), float(inc.energy)]}), flush=True)
print(json.dumps({"ready": list(cases)}), flush=True)
for line in sys.stdin:
    burst = int(line)
    out = {}
    for k, f in cases.items():
        ts = []
        for _ in range(burst):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
        out[k] = float(np.median(ts))
    print(json.dumps(out), flush=True)
"""


def _start(tree: Path, worker: str = WORKER, argv=()):
    """A worker process importing jaxstrip from ``tree`` (run in it: ``python -c`` puts its folder
    first on the path); returns it, the messages it printed before ready, and the ready message."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    p = subprocess.Popen([sys.executable, "-c", worker, *argv], cwd=str(tree), env=env, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    messages = []
    while True:
        msg = json.loads(p.stdout.readline())
        if "ready" in msg:
            return p, messages, msg
        messages.append(msg)


def _round(p, request):
    p.stdin.write(f"{request}\n")
    p.stdin.flush()
    return json.loads(p.stdout.readline())


def alternate(new, old, rounds, request):
    """``rounds`` rounds in which each worker answers ``request`` once, the side going first
    alternating; the two workers' answers (lists), then both workers closed."""
    answers_new, answers_old = [], []
    for i in range(rounds):
        if i % 2 == 0:
            answers_new.append(_round(new, request))
            answers_old.append(_round(old, request))
        else:
            answers_old.append(_round(old, request))
            answers_new.append(_round(new, request))
    for p in (new, old):
        p.stdin.close()
        p.wait()
    return answers_new, answers_old


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path, help="the other checkout (for example a git worktree of main)")
    ap.add_argument("--rounds", type=int, default=24)
    ap.add_argument("--burst", type=int, default=10)
    args = ap.parse_args(argv)
    new, m_new, ready = _start(HERE)
    old, m_old, _ = _start(args.base.resolve())
    cases = ready["ready"]
    for a, b in zip((m["energy"] for m in m_new), (m["energy"] for m in m_old)):
        rel = max(abs(a[1] / b[1] - 1.0), abs(a[2] / b[2] - 1.0))
        print(f"{a[0]}: energies (default start, incremental) agree to {rel:.1e}")
    answers_new, answers_old = alternate(new, old, args.rounds, args.burst)
    rows = {k: ([rn[k] for rn in answers_new], [ro[k] for ro in answers_old],
                [rn[k] / ro[k] for rn, ro in zip(answers_new, answers_old)]) for k in cases}
    print(f"\n{args.rounds} rounds, bursts of {args.burst} solves (medians)\n")
    print("| solve | this tree (ms) | base (ms) | ratio new / old |\n|---|---|---|---|")
    for k, (a, b, r) in rows.items():
        print(f"| {k} | {1e3 * np.median(a):.2f} | {1e3 * np.median(b):.2f} | {np.median(r):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
