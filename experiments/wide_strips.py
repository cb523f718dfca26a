"""Wide twisted strips: why the twist map's wide cells are refused (prints two tables).

    python experiments/wide_strips.py

The twist map's scene (experiments/twist_map.py) with width b = 0.1 L (lambda = 33) and an end
twist of 60 degrees, end shortening 0.2 L, solved with the regularised ribbon model, against the
same scene with b = 0.03 L (lambda = 3) at 30 degrees, whose ribbon answer is resolved.

1. The branch.  The default start's homotopy (clamps moved from the fitted start state) and a
   continuation in the thickness (from h = 1e-2, a thick strip where the model is the Kirchhoff
   rod's, down to h = 1e-3 in 7 geometric steps, each warm-started from the last) reach
   different stable equilibria: their energies at n_control = 24 (accuracy=None).
2. Refinement.  From the lowest of them, every knot span halved three times (24, 43, 81, 157
   control values), each solve warm-started from the last (its fields exactly representable
   there): energy, the solve's error estimate, and ``ribbon_convexity`` (the smallest eigenvalue
   of the density's Hessian in (kappa_n, tau_g) along the answer, units B L) with lambda |tau_g|
   where it is smallest.  A convex answer converges at the B-spline rate; one across the
   density's non-convex ridge changes at first order (the differences of successive energies
   halve), the signature of a functional without a length scale there.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxstrip as js  # noqa: E402
from jaxstrip._resolution import refined  # noqa: E402
from twist_map import scene  # noqa: E402  (the twist map's scene; this script's folder is on sys.path)

RIBBON = js.Model(formulation="ribbon")


def thickness_path(sc, disc):
    sol = None
    for h in np.geomspace(1e-2, sc.strip.thickness, 8):
        step = dataclasses.replace(sc, strip=dataclasses.replace(sc.strip, thickness=float(h)))
        sol = js.solve(step, model=RIBBON, discretisation=disc, init=sol, accuracy=None, throw=False)
        if not sol.converged:
            return None
    return sol


def ladder(sc, start, levels=3):
    rows, sol = [], start
    B = float(sc.strip.bending_stiffness)
    for k in range(levels + 1):
        if k:
            sol = js.solve(sc, model=RIBBON, discretisation=refined(sol.meta.problem.disc), init=sol, throw=False)
        st = sol.stats
        rows.append(dict(n=int(st["n_control"]), result=js.RESULTS(int(sol.result)).name, energy=float(sol.energy) / B,
                         estimate=float(st["energy_error_estimate"]), convexity=float(st["ribbon_convexity"]),
                         at=float(st["ribbon_convexity_at"]), twist=float(st["ribbon_twist_parameter"]),
                         stable=bool(st["stable"])))
        if int(sol.result) not in (0, int(js.RESULTS.unresolved)):
            break
    return rows


def main(argv=None):
    t0 = time.perf_counter()
    disc = js.Discretisation()
    cases = {"b = 0.1 L, 60 deg (lambda = 33)": scene(60, 0.2, 0.1), "b = 0.03 L, 30 deg (lambda = 3)": scene(30, 0.2, 0.03)}
    print("## The branch (n_control = 24, accuracy=None)\n")
    print("| scene | start | result | E L / B | stable |")
    print("|---|---|---|---|---|")
    starts = {}
    for name, sc in cases.items():
        B = float(sc.strip.bending_stiffness)
        homotopy = js.solve(sc, model=RIBBON, discretisation=disc, accuracy=None, throw=False)
        path = thickness_path(sc, disc)
        found = [(label, s) for label, s in (("default start (homotopy)", homotopy), ("thickness path", path))
                 if s is not None]
        for label, s in found:
            print(f"| {name} | {label} | {js.RESULTS(int(s.result)).name} | {float(s.energy) / B:.8f} | "
                  f"{bool(s.stats['stable'])} |")
        ok = [s for _, s in found if s.converged]
        starts[name] = min(ok, key=lambda s: float(s.energy))
    print("\n## Refinement from the lowest (every span halved, warm-started)\n")
    print("| scene | n_control | result | E L / B | change from previous | error estimate | ribbon_convexity "
          "| at s / L | lambda abs(tau_g) there |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, sc in cases.items():
        prev = None
        for r in ladder(sc, starts[name]):
            change = "—" if prev is None else f"{abs(r['energy'] - prev) / abs(r['energy']):.2e}"
            print(f"| {name} | {r['n']} | {r['result']} | {r['energy']:.9f} | {change} | {r['estimate']:.2e} | "
                  f"{r['convexity']:.3g} | {r['at']:.3f} | {r['twist']:.3g} |")
            prev = r["energy"]
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    sys.exit(main())
