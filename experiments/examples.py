"""The main job: solve the paper's three examples, draw them, and write a results table.

    python experiments/examples.py [--out docs]

Writes docs/figures/example_<name>.png for each converged example and docs/results.md.  A
failed example is reported as failed with its reason (never drawn as if it were an equilibrium).
Dimensions and end displacements are in jaxstrip/examples.py (the paper gives none).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.reference import clamped_elastica


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs"))
    args = ap.parse_args(argv)
    figdir = os.path.join(args.out, "figures")
    os.makedirs(figdir, exist_ok=True)
    rows = []
    for name, make in examples.EXAMPLES.items():
        scene = make()
        t = time.perf_counter()
        sol = js.solve(scene, throw=False)
        wall = time.perf_counter() - t
        B = float(np.asarray(scene.strip.bending_stiffness))
        L = float(np.asarray(scene.strip.length))
        st = sol.stats
        row = dict(name=name, converged=sol.converged, reason=sol.reason, wall=wall,
                   energy=float(np.asarray(sol.energy)), unit=B / L, iterations=int(st["iterations"]),
                   dev=float(st["developability"]), geo=float(st["geodesic_curvature"]),
                   stretch=float(st["speed_deviation"]), closure=float(st.get("clamp_closure", 0.0)),
                   margin=float(st["regularity_margin"]),
                   cond=float(st["hessian_condition"]))
        if sol.converged:
            js.plot_solution(sol, os.path.join(figdir, f"example_{name}.png"))
        if name == "planar":
            ref = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20)
            row["reference"] = ref.energy
        rows.append(row)
        print(f"{name:8s} converged={sol.converged} E/(B/L)={row['energy'] / row['unit']:.10g} "
              f"iterations={row['iterations']} wall={wall:.2f}s  {sol.reason}", flush=True)
    lines = [
        "# The paper's examples",
        "",
        "Produced by `python experiments/examples.py` (the README's main job).  Energies in units",
        "of B/L (B = D b).  Violations are the largest pointwise values on a 16-point-per-span grid,",
        "dimensionless, measured on the returned surface: developability L|det[t,d,d']|, geodesic",
        "L|kg - kg0|, stretch ||gamma'|| - 1|, and the closure of the second clamp (position / L and",
        "rotation in rad).  Dimensions and end poses: `jaxstrip/examples.py`.",
        "",
        "| example | converged | E / (B/L) | exact | iterations | wall (s, incl. compile) | developability | geodesic | stretch | clamp closure | regularity margin | Hessian condition |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        e = f"{r['energy'] / r['unit']:.10g}" if r["converged"] else "—"
        exact = f"{r['reference']:.10g}" if "reference" in r else "—"
        if r["converged"]:
            lines.append(f"| {r['name']} | yes | {e} | {exact} | {r['iterations']} | {r['wall']:.2f} | "
                         f"{r['dev']:.1e} | {r['geo']:.1e} | {r['stretch']:.1e} | {r['closure']:.1e} | {r['margin']:.3f} | {r['cond']:.1e} |")
        else:
            lines.append(f"| {r['name']} | **no**: {r['reason']} | — | {exact} | {r['iterations']} | {r['wall']:.2f} | — | — | — | — | — | — |")
    with open(os.path.join(args.out, "results.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return 0 if all(r["converged"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
