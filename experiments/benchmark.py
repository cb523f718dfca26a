"""Speed benchmark of the default Newton solve (prints a table; docs/benchmark.md keeps it).

    python experiments/benchmark.py

For each example: cold time (first solve, including compilation), warm time from the default
initial guess (median of 5), incremental solve from the previous equilibrium after moving the end
clamp by 1% of L along x (median of 5), Newton iterations and the Hessian condition number.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples


def timed(f, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main():
    rows = []
    for name, make in examples.EXAMPLES.items():
        scene = make()
        t = time.perf_counter()
        sol = js.solve(scene, throw=False)
        cold = time.perf_counter() - t
        if not sol.converged:
            rows.append(f"| {name} | {cold:.1f} | failed: {sol.reason} | — | — | — | — |")
            print(rows[-1], flush=True)
            continue
        warm, sol = timed(lambda: js.solve(scene))
        L = float(np.asarray(scene.strip.length))
        end = js.Clamp(np.asarray(scene.end.position) + np.array([0.01 * L, 0, 0]), scene.end.tangent, scene.end.width_direction)
        moved = js.Scene(scene.strip, scene.start, end)
        js.solve(moved, init=sol)
        incr, sol2 = timed(lambda: js.solve(moved, init=sol))
        rows.append(f"| {name} | {cold:.1f} | {1e3 * warm:.0f} | {int(sol.stats['iterations'])} | "
                    f"{1e3 * incr:.1f} | {int(sol2.stats['iterations'])} | {float(sol.stats['hessian_condition']):.1e} |")
        print(rows[-1], flush=True)
    header = ["| example | cold (s) | warm (ms) | iterations | incremental (ms) | iterations | Hessian condition |",
              "|---|---|---|---|---|---|---|"]
    print("\n".join(header + rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
