"""Width sweeps of the paper's three examples, Wunderlich and Sadowsky side by side.

    python experiments/width_sweep.py [--out docs] [--count 48]

For each example, ``js.sweep`` solves COUNT widths from b/L = 0.002 (the narrow, Sadowsky limit)
up to past the regularity limit, once with the Wunderlich width term and once with Sadowsky's V = 1.
Widths where the Wunderlich solve fails with an edge of regression mark the regularity limit of the
scene.  Writes docs/figures/width_sweep.png (energy, |end force|, |end moment| and the midpoint
against b/L) and docs/width_sweep.md (a table of the limits and the energy ratios), and prints the
table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples

HERE = os.path.dirname(os.path.abspath(__file__))
# Largest b/L swept per example (past the regularity limit where there is one; a curved band's
# flat annulus itself reaches its centre at b = 2 / kappa_g, b/L = 0.32 here).
UPPER = {"planar": 1.0, "spatial": 1.0, "curved": 0.3}
# The discretisation per example: the example's default-accuracy one, except the curved band,
# whose narrower widths need more control values than its own width (b/L = 0.16) does at the
# default accuracy (at 28: reaction error estimates up to 9e-5; a default solve refines them to 43).
DISCRETISATION = dict(examples.EXAMPLE_DISCRETISATION, curved=js.Discretisation(n_control=43))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs"))
    ap.add_argument("--count", type=int, default=48)
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 3, figsize=(13, 11), layout="constrained", sharex="col")
    lines = ["| example | widths | Wunderlich converged | first failure b/L (reason) | "
             "E_W / E_S at b/L = 0.1 | largest E_W / E_S converged | sweep time (s, both models) |",
             "|---|---|---|---|---|---|---|"]
    for col, (name, make) in enumerate(examples.EXAMPLES.items()):
        scene = make()
        L = float(np.asarray(scene.strip.length))
        ratios = np.geomspace(0.002, UPPER[name], args.count)
        widths = ratios * L
        t = time.perf_counter()
        res = {}
        for term in ("wunderlich", "sadowsky"):
            sol = js.sweep(scene, width=widths, model=js.Model(width_term=term),
                           discretisation=DISCRETISATION[name])
            ok = np.asarray(sol.converged)
            B = np.asarray(scene.strip.bending_stiffness) / np.asarray(scene.strip.width) * widths
            e = np.where(ok, np.asarray(sol.energy) / (B / L), np.nan)
            F = np.where(ok, np.linalg.norm(np.asarray(sol.reactions.end.force), axis=1) / (B / L**2), np.nan)
            M = np.where(ok, np.linalg.norm(np.asarray(sol.reactions.end.moment), axis=1) / (B / L), np.nan)
            mid = np.full((len(widths), 3), np.nan)
            for i in np.flatnonzero(ok):
                mid[i] = np.asarray(sol[int(i)].sample(3)[1][1]) / L
            res[term] = dict(ok=ok, e=e, F=F, M=M, mid=mid, reasons=sol.reason)
        wall = time.perf_counter() - t
        W, S = res["wunderlich"], res["sadowsky"]
        fail = np.flatnonzero(~W["ok"])
        limit = f"{ratios[fail[0]]:.3g} ({W['reasons'][fail[0]].split(';')[0][:60]})" if len(fail) else "none up to " + f"{ratios[-1]:.3g}"
        i01 = int(np.argmin(np.abs(ratios - 0.1)))
        both = W["ok"] & S["ok"]
        lines.append(f"| {name} | {len(widths)} | {int(W['ok'].sum())} | {limit} | {W['e'][i01] / S['e'][i01]:.6f} | "
                     f"{(np.nanmax(W['e'][both] / S['e'][both]) if both.any() else np.nan):.4f} | {wall:.1f} |")
        print(lines[-1], flush=True)
        for row, (key, label) in enumerate([("e", "E / (B/L)"), ("F", "|F_end| / (B/L²)"), ("M", "|M_end| / (B/L)")]):
            ax = axes[row, col]
            ax.semilogx(ratios, W[key], "o-", ms=3, label="Wunderlich")
            ax.semilogx(ratios, S[key], "s--", ms=3, label="Sadowsky (V = 1)")
            ax.set_ylabel(label)
            if len(fail):
                ax.axvline(ratios[fail[0]], color="tab:red", lw=0.8, ls=":")
        ax = axes[3, col]
        for k, c in zip(range(3), ("x", "y", "z")):
            ax.semilogx(ratios, W["mid"][:, k], "-", label=f"midpoint {c} / L (W)")
            ax.semilogx(ratios, S["mid"][:, k], "--", color=ax.lines[-1].get_color())
        ax.set_xlabel("b / L")
        ax.set_ylabel("midpoint / L")
        axes[0, col].set_title(f"{name}" + ("  (red: first failure)" if len(fail) else ""))
        axes[0, col].legend(fontsize=7)
        axes[3, col].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    figdir = os.path.join(args.out, "figures")
    os.makedirs(figdir, exist_ok=True)
    fig.savefig(os.path.join(figdir, "width_sweep.png"), dpi=120)
    print("\n".join(lines))
    doc = os.path.join(args.out, "width_sweep.md")
    text = ["# Width sweeps: Wunderlich against Sadowsky", "",
            "`python experiments/width_sweep.py` (2-core CPU): each example solved with `js.sweep` "
            f"for {args.count} widths, geometrically spaced from b/L = 0.002 to past the regularity limit, "
            "with both width terms, each member with the default accuracy requirement (an unresolved "
            "answer counts as not converged), on "
            + ", ".join(f"{k} n = {d.n_control}" for k, d in DISCRETISATION.items()) + " control values per field. "
            "Energies, end force and moment in units of the strip's own B (so "
            "that the curves compare shapes, not stiffness), the midpoint in units of L.", "",
            *lines, "", "![width sweep](figures/width_sweep.png)", ""]
    with open(doc + ".tmp", "w") as f:
        f.write("\n".join(text))
    os.replace(doc + ".tmp", doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
