"""Newton against IPOPT on the same functional, at equal accuracy, on the three examples.

    python experiments/newton_vs_ipopt.py [--rounds 5] [--tol 1e-10]

Each example on its discretisation (``examples.EXAMPLE_DISCRETISATION``): ``js.solve(scene)``
(the default Newton/SQP solve; the planar reduction for the planar example) and
``js.solve(scene, method="ipopt")`` (IPOPT 3.14 with MUMPS on the Darboux functional, the end
conditions as equality constraints), both from the default start, both with the default error
estimate, warm (each compiled by one untimed solve first).  The two take turns in ``--rounds``
rounds (median of 3 solves each per round), so that a slow phase of the machine affects both; the
table gives the medians over the rounds, the ratio IPOPT / Newton and how far the two answers
agree (relative energy difference: the accuracy is equal when it is below both solves' error
estimates).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples


def timed(f, n=3):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--tol", type=float, default=1e-10)
    args = ap.parse_args(argv)
    print("| example | Newton warm (ms) | iterations | IPOPT warm (ms) | iterations | IPOPT / Newton |"
          " energy difference | error estimates (Newton, IPOPT) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, make in examples.EXAMPLES.items():
        scene = make()
        disc = examples.EXAMPLE_DISCRETISATION[name]
        newton = lambda: js.solve(scene, discretisation=disc, tol=args.tol)  # noqa: E731
        ipopt = lambda: js.solve(scene, method="ipopt", discretisation=disc, tol=args.tol)  # noqa: E731
        a, b = newton(), ipopt()
        if not (a.converged and b.converged):
            print(f"| {name} | {a.reason} | | {b.reason} | | | | |")
            continue
        tn, ti = [], []
        for _ in range(args.rounds):
            t, a = timed(newton)
            tn.append(t)
            t, b = timed(ipopt)
            ti.append(t)
        ratio = np.median(np.array(ti) / np.array(tn))
        diff = abs(float(a.energy) / float(b.energy) - 1.0)
        print(f"| {name} | {1e3 * np.median(tn):.1f} | {int(a.stats['iterations'])} | {1e3 * np.median(ti):.1f} |"
              f" {int(b.stats['iterations'])} | {ratio:.1f} | {diff:.1e} |"
              f" {float(a.stats['energy_error_estimate']):.1e}, {float(b.stats['energy_error_estimate']):.1e} |",
              flush=True)


if __name__ == "__main__":
    main()
