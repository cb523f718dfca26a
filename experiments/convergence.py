"""Convergence study that picks the default discretisation (docs/convergence.md).

    python experiments/convergence.py

Planar example 1 against the exact elastica (SciPy shooting): relative energy and end-force
errors for degrees 4, 5, 6 and several numbers of control points, with wall time of a warm solve.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.reference import clamped_elastica


def main():
    scene = examples.planar()
    B = float(np.asarray(scene.strip.bending_stiffness))
    ref = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20)
    lines = ["| degree | n_control | unknowns | energy error | force error | warm solve (ms) | iterations |",
             "|---|---|---|---|---|---|---|"]
    for p, ns in [(4, (12, 16, 24, 32)), (5, (12, 16, 20, 24, 32)), (6, (14, 20, 28))]:
        for n in ns:
            disc = js.Discretisation(n, p, p + 1)
            sol = js.solve(scene, discretisation=disc, throw=False)
            if not sol.converged:
                lines.append(f"| {p} | {n} | — | failed: {sol.reason} | | | |")
                continue
            t = time.perf_counter()
            for _ in range(3):
                sol = js.solve(scene, discretisation=disc)
            warm = (time.perf_counter() - t) / 3
            eE = abs(float(sol.energy) / B - ref.energy) / ref.energy
            F = np.asarray(sol.reactions.end.force)[[0, 2]] / B
            eF = np.max(np.abs(F - ref.force)) / np.linalg.norm(ref.force)
            from jaxstrip._problem import make_problem
            nf = make_problem(disc, js.Model()).n_free
            lines.append(f"| {p} | {n} | {nf} | {eE:.2e} | {eF:.2e} | {1e3 * warm:.0f} | {int(sol.stats['iterations'])} |")
            print(lines[-1], flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
