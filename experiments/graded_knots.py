"""Graded knots against uniform knots: energy convergence under refinement.

    python experiments/graded_knots.py [OUT_DIR]        (default: docs)

``Discretisation(grading=g)`` shrinks the knot spans to (1 - g) times the uniform span at the
clamps and stretches them to (1 + g) times it in the middle.  This script measures what that buys
on two scenes, each solved with the full model at n_control = 20, 28, 40, 56, 80 on uniform
knots and on knots graded with g = 0.8, without the a-posteriori estimate (``accuracy=None``: the
refinement itself is the check).  The reference energy is the uniform n_control = 80 solve.

  curved, narrow  the curved band example (``examples.curved``) at width 0.1 (b / L = 0.016),
                  whose ruling angle could form boundary layers of the width's size at the clamps
  spatial, fixed  the spatial example with the rulings pinned at the clamps
                  (``Model(clamp_ruling="fixed")``), whose rulings fan out at the clamps

Writes OUT_DIR/graded_knots.md.
"""

from __future__ import annotations

import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxstrip as js  # noqa: E402
from jaxstrip import examples  # noqa: E402
from jaxstrip._io import _atomic_write_text  # noqa: E402

NS = (20, 28, 40, 56, 80)
GRADINGS = (0.0, 0.8)
SCENES = {
    "curved, narrow": (lambda: examples.curved(width=0.1), js.Model()),
    "spatial, fixed": (examples.spatial, js.Model(clamp_ruling="fixed")),
}


def main(out_dir="docs"):
    rows = ["| scene | grading | n_control | converged | E L / B | change against uniform n = 80 | solve (s) |",
            "|---|---|---|---|---|---|---|"]
    for name, (make, model) in SCENES.items():
        scene = make()
        B, L = float(scene.strip.bending_stiffness), float(scene.strip.length)
        energies = {}
        for g in GRADINGS:
            for n in NS:
                t = time.perf_counter()
                sol = js.solve(scene, model=model, discretisation=js.Discretisation(n_control=n, grading=g),
                               accuracy=None, throw=False)
                wall = time.perf_counter() - t
                energies[(g, n)] = (bool(sol.converged), float(sol.energy) * L / B, wall,
                                    None if sol.converged else sol.reason.split(";")[0][:60])
                print(name, g, n, energies[(g, n)], flush=True)
        ok, ref, _, _ = energies[(0.0, NS[-1])]
        for (g, n), (conv, E, wall, why) in energies.items():
            change = f"{abs(E / ref - 1):.1e}" if conv and ok else "—"
            energy = f"{E:.10g}" if conv else "—"  # (a refused solve's last iterate is not an equilibrium)
            rows.append(f"| {name} | {g:g} | {n} | {'yes' if conv else 'no: ' + why} | "
                        f"{energy} | {change} | {wall:.1f} |")
    page = f"""# Graded knots

`Discretisation(grading=g)` grades the knot spans towards both clamps (spans (1 - g) times the
uniform span there, (1 + g) times it in the middle; a smooth map, so refinements stay nested and
the B-spline rate is kept).  Produced by `python experiments/graded_knots.py` (the scenes are in
its docstring): full model, `accuracy=None`, the reference the uniform n_control = 80 solve.

{chr(10).join(rows)}

**What this shows.** On the narrow curved band uniform knots converge faster at every n: its
fields are smooth along the whole band, with no boundary layer at the clamps, and grading only
coarsens the middle.  With the rulings pinned at the clamps the continuation reaches the edge of
regression on either knot vector: that corner singularity is a property of the model's solution,
not a layer that finer spans resolve.  Uniform knots stay the default; grading is there for
scenes with a genuine layer at a clamp.  Where a twisted scene is refused (docs/twist_map.md) the
developable model's answer is singular (a twisted inflection point) or the continuation fails;
neither is a resolution problem, and the regularised ribbon model is the remedy there.
"""
    _atomic_write_text(os.path.join(out_dir, "graded_knots.md"), page)
    print(page)


if __name__ == "__main__":
    main(*sys.argv[1:])
