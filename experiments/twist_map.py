"""The twist map: which twisted-clamp scenes the default solve resolves, with which model, and
which it refuses (and why).

    python experiments/twist_map.py [OUT_DIR]        (default: docs)

The scene is the flat cable between two connectors: strip L = 1, thickness 1e-3, E = 1e9,
nu = 0.3; start clamp at the origin (tangent +x, width direction +y); end clamp at
((1 - shortening) L, 0, 0.1 L) with tangent +x and width direction (0, cos a, sin a).  The grid:
end twist a = 0, 15, ..., 180 degrees, shortening {0.1, 0.2, 0.4} L, width {0.01, 0.03, 0.1} L.

Each cell is solved with the defaults (``js.solve(scene)``: the developable model, and the
regularised ribbon model where the developable answer is refused).  A cell is *resolved* when the
solve reports converged; the claim is then checked independently of the solve's own error
estimate: the same model is solved again on the discretisation with every knot span halved
(warm-started from the answer, whose fields are exactly representable there), and the relative
energy change must be <= 1e-6.  Writes
OUT_DIR/twist_map.md (the table and the counts), OUT_DIR/figures/twist_map.png and
OUT_DIR/twist_map.json.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxstrip as js  # noqa: E402
from jaxstrip._io import _atomic_write_text  # noqa: E402
from jaxstrip._resolution import refined  # noqa: E402

TWISTS = list(range(0, 181, 15))
SHORTENINGS = (0.1, 0.2, 0.4)
WIDTHS = (0.01, 0.03, 0.1)
LIFT = 0.1
REFINEMENT_TOL = 1e-6


def scene(a_deg, shortening, width):
    a = math.radians(a_deg)
    strip = js.Strip(length=1.0, width=width, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
    return js.Scene(strip, js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0]),
                    js.Clamp([1.0 - shortening, 0.0, LIFT], [1, 0, 0], [0, math.cos(a), math.sin(a)]))


def cell(a, s, w):
    sc = scene(a, s, w)
    B = float(sc.strip.bending_stiffness)
    t = time.perf_counter()
    sol = js.solve(sc, throw=False)
    wall = time.perf_counter() - t
    st = sol.stats
    out = dict(twist=a, shortening=s, width=w, converged=bool(sol.converged), result=js.RESULTS(int(sol.result)).name,
               formulation=st["formulation"], model_reason=st["model_reason"], wall_s=wall,
               n_control=int(st["n_control"]),
               energy=float(sol.energy) / B, energy_error_estimate=float(st["energy_error_estimate"]),
               reaction_error_estimate=float(st["reaction_error_estimate"]), stable=bool(st["stable"]))
    # (A refusal because the ribbon model's answer crosses its density's non-convex ridge: the
    # reason says so, with lambda |tau_g| there.)
    ridge = re.search(r"not convex where this answer crosses it \(at s = ([^ ]+) L, lambda \|tau_g\| = ([^)]+)\)",
                      st["model_reason"] + " " + sol.reason)
    out["ribbon_nonconvex"] = None if ridge is None else float(ridge.group(2))
    if sol.converged:
        model = sol.meta.problem.model
        # (Warm-started from the answer, its fields interpolated exactly onto the finer splines:
        # the same branch, whatever a cold continuation on the finer discretisation would reach.)
        fine = js.solve(sc, init=sol, model=model, discretisation=refined(sol.meta.problem.disc), accuracy=None,
                        throw=False)
        out["refined_converged"] = bool(fine.converged)
        out["refinement_change"] = (abs(float(sol.energy) - float(fine.energy)) / abs(float(fine.energy))
                                    if fine.converged else float("nan"))
    return out


def status(c):
    if not c["converged"]:
        return "refused"
    if not c.get("refined_converged"):
        return "converged, refinement check failed"
    ok = c.get("refined_converged") and c["refinement_change"] <= REFINEMENT_TOL
    return ("resolved, " + c["formulation"]) if ok else "converged but NOT resolved"


COLOURS = {"resolved, planar": "#08519c", "resolved, darboux": "#2b8cbe", "resolved, ribbon": "#7bccc4", "refused": "#d9d9d9",
           "converged but NOT resolved": "#e34a33", "converged, refinement check failed": "#fdae61"}


def figure(cells, path):
    fig, axes = plt.subplots(1, len(WIDTHS), figsize=(4.2 * len(WIDTHS), 2.8), sharey=True)
    for ax, w in zip(axes, WIDTHS):
        for c in cells:
            if c["width"] != w:
                continue
            y = SHORTENINGS.index(c["shortening"])
            ax.add_patch(plt.Rectangle((c["twist"] - 7.5, y - 0.5), 15, 1, color=COLOURS[status(c)], ec="white"))
        ax.set_xlim(-7.5, 187.5)
        ax.set_ylim(-0.5, len(SHORTENINGS) - 0.5)
        ax.set_yticks(range(len(SHORTENINGS)), [f"{s:g} L" for s in SHORTENINGS])
        ax.set_xticks(TWISTS[::2])
        ax.set_xlabel("end twist a (degrees)")
        ax.set_title(f"width {w:g} L")
    axes[0].set_ylabel("end shortening")
    handles = [plt.Rectangle((0, 0), 1, 1, color=v) for v in COLOURS.values()]
    fig.legend(handles, list(COLOURS), loc="lower center", ncol=len(COLOURS), frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def main(out_dir="docs"):
    cells = []
    for w in WIDTHS:
        for s in SHORTENINGS:
            for a in TWISTS:
                c = cell(a, s, w)
                cells.append(c)
                print(f"a={a:3d} s={s:.1f} w={w:.2f}: {status(c):28s} {c['result']:20s} "
                      f"E L/B={c['energy']:.6g} est={c['energy_error_estimate']:.1e} "
                      f"refine={c.get('refinement_change', float('nan')):.1e} {c['wall_s']:.1f}s", flush=True)
    os.makedirs(os.path.join(out_dir, "figures"), exist_ok=True)
    figure(cells, os.path.join(out_dir, "figures", "twist_map.png"))
    counts = {k: sum(status(c) == k for c in cells) for k in COLOURS}
    n = len(cells)
    lines = ["# Twist map", "",
             "Which twisted-clamp scenes the default solve resolves, with which model, and which it refuses.",
             "Produced by `python experiments/twist_map.py` (the scene and the check are in its docstring): strip",
             "L = 1, thickness 1e-3, E = 1e9, nu = 0.3; end clamp at ((1 - shortening) L, 0, 0.1 L), tangent +x,",
             "width direction turned by the end twist a about it.  *Resolved* means that the solve said converged",
             f"and that an independent solve on the discretisation with every knot span halved changes the energy by at most {REFINEMENT_TOL:g}.",
             "",
             "![twist map](figures/twist_map.png)", "",
             f"Of {n} cells: " + ", ".join(f"{counts[k]} {k}" for k in COLOURS) + ".", ""]
    refused = [c for c in cells if not c["converged"]]
    ridge = [c for c in refused if c.get("ribbon_nonconvex") is not None]
    lines += [f"Of the {len(refused)} refused cells, {len(ridge)} are refused because the regularised ribbon model's "
              "answer crosses its density's non-convex ridge (lambda |tau_g| there: "
              + (f"{min(c['ribbon_nonconvex'] for c in ridge):.3g} to {max(c['ribbon_nonconvex'] for c in ridge):.3g}"
                 if ridge else "—")
              + "), where the one-dimensional models have no mesh-independent answer (docs/model.md, "
              "`experiments/wide_strips.py`); the column *ridge* gives lambda |tau_g| for them.", "",
              "| width | shortening | twist | status | result | model | n_control | E L / B | energy error estimate | "
              "change under refinement | ridge |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cells:
        e = f"{c['energy']:.8g}" if c["converged"] else "—"
        ch = f"{c['refinement_change']:.1e}" if c.get("refined_converged") else "—"
        r = f"{c['ribbon_nonconvex']:.3g}" if c.get("ribbon_nonconvex") is not None else "—"
        lines.append(f"| {c['width']:g} | {c['shortening']:g} | {c['twist']} | {status(c)} | {c['result']} | "
                     f"{c['formulation']} | {c['n_control']} | {e} | {c['energy_error_estimate']:.1e} | {ch} | {r} |")
    _atomic_write_text(os.path.join(out_dir, "twist_map.md"), "\n".join(lines) + "\n")
    _atomic_write_text(os.path.join(out_dir, "twist_map.json"), json.dumps(cells, indent=1))
    print(counts)


if __name__ == "__main__":
    main(*sys.argv[1:])
