"""Convergence study that picks the default discretisation (docs/convergence.md).

    python experiments/convergence.py

1. Planar example 1 against the exact elastica (SciPy shooting), solved with the full model
   (Darboux formulation, as in 3D; the default solve of a planar scene takes the planar reduction):
   relative energy and end-force errors for degrees 4, 5, 6 and several numbers of control
   points, with a warm solve's time.  Every solve with ``accuracy=None`` (no built-in estimate:
   the study measures the error itself).
2. Examples 2 and 3 (3D, no closed form): energy against the finest solve (n = 48), and the
   observed order log2(err(n) / err(2n)) where both are available.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.reference import clamped_elastica


def _warm(scene, disc, model=None):
    # (accuracy=None: the study measures the discretisation error itself, and a coarse answer is
    # what it is about; the default solve would refuse it as unresolved.)
    kw = dict(discretisation=disc, accuracy=None, **({} if model is None else {"model": model}))
    sol = js.solve(scene, throw=False, **kw)
    if not sol.converged:
        return sol, float("nan")
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        sol = js.solve(scene, **kw)
        ts.append(time.perf_counter() - t)
    return sol, float(np.median(ts))


def planar_table():
    scene = examples.planar()
    B = float(np.asarray(scene.strip.bending_stiffness))
    ref = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20)
    lines = ["| degree | n_control | unknowns | energy error | force error | warm solve (ms) | iterations |",
             "|---|---|---|---|---|---|---|"]
    for p, ns in [(4, (12, 16, 24)), (5, (12, 16, 20, 24, 32)), (6, (14, 20, 28))]:
        for n in ns:
            disc = js.Discretisation(n, p, p + 1)
            sol, warm = _warm(scene, disc, js.Model())  # (the full model, as in 3D)
            if not sol.converged:
                lines.append(f"| {p} | {n} | — | failed: {sol.reason} | | | |")
                continue
            eE = abs(float(sol.energy) / B - ref.energy) / ref.energy
            F = np.asarray(sol.reactions.end.force)[[0, 2]] / B
            eF = np.max(np.abs(F - ref.force)) / np.linalg.norm(ref.force)
            nf = 2 * n
            lines.append(f"| {p} | {n} | {nf} | {eE:.2e} | {eF:.2e} | {1e3 * warm:.0f} | {int(sol.stats['iterations'])} |")
            print(lines[-1], flush=True)
    return lines


def spatial_table(name, ns=(12, 16, 20, 24, 32, 40), n_ref=48):
    scene = examples.EXAMPLES[name]()
    unit = float(np.asarray(scene.strip.bending_stiffness)) / float(np.asarray(scene.strip.length))
    ref = js.solve(scene, discretisation=js.Discretisation(n_ref))
    E_ref = float(ref.energy) / unit
    lines = [f"Example `{name}`: E_ref / (B/L) = {E_ref:.12g} (n = {n_ref}, degree 5).", "",
             "| n_control | E / (B/L) | relative error | observed order | warm solve (ms) | iterations | max violation |",
             "|---|---|---|---|---|---|---|"]
    errs = {}
    for n in ns:
        sol, warm = _warm(scene, js.Discretisation(n))
        if not sol.converged:
            lines.append(f"| {n} | failed: {sol.reason} | | | | | |")
            continue
        E = float(sol.energy) / unit
        errs[n] = abs(E - E_ref) / abs(E_ref)
        order = ""
        half = n // 2 if n // 2 in errs else None
        prev = [m for m in errs if m < n]
        if prev:
            m = max(prev)
            if errs[m] > 0 and errs[n] > 0:
                order = f"{math.log(errs[m] / errs[n]) / math.log((n - 5) / (m - 5)):.2f}"
        lines.append(f"| {n} | {E:.12g} | {errs[n]:.2e} | {order} | {1e3 * warm:.0f} | "
                     f"{int(sol.stats['iterations'])} | {float(sol.stats['max_constraint_violation']):.1e} |")
        print(lines[-1], flush=True)
    lines.append("")
    lines.append("Observed order: log(err_m / err_n) / log(spans_n / spans_m) between consecutive rows "
                 "(spans = n_control - 5).")
    return lines


def main():
    out = ["## Planar example 1 against the exact elastica", ""] + planar_table()
    for name in ("spatial", "curved"):
        out += ["", f"## Example {name}: refinement", ""] + spatial_table(name)
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
