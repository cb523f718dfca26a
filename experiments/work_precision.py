"""Work-precision chart: jaxstrip's solvers against IPOPT, side by side in one run.

    python experiments/work_precision.py [--quick] [--repeats 5] [--figure docs/figures/work_precision.png]

For each example and method, across discretisations (control values per field) and tolerances (or
penalty weights), the warm wall time (median of ``--repeats`` solves after one untimed solve that
compiles) against
  * the relative energy error: planar example against the exact elastica (SciPy shooting,
    ``jaxstrip.reference``), 3D examples against the finest converged solution (Newton on the
    Darboux functional, n = 40, tol 1e-12);
  * the largest pointwise constraint violation of the returned strip (dimensionless, on a
    16-point-per-span grid: developability, geodesic curvature, stretch, clamp closure).
Then a table of iterations and final Hessian condition numbers per method and example (n = 20),
next to the paper's, and the speed ratio at equal accuracy (1e-6 on the planar example).

Methods:
  newton            the default: Darboux unknowns, SQP on the KKT system (augmented Lagrangian);
                    on the planar example js.solve picks the planar reduction (the elastica)
  newton-full       the same with the full model forced (model=js.Model())
  newton-penalty    the same functional with the paper's rising penalty weights (mu raised
                    tenfold per outer step up to 1e12) and a Newton inner minimiser
  lbfgs             optax L-BFGS inside the augmented-Lagrangian loop
  ipopt-darboux     IPOPT on the Darboux functional, the clamp conditions as equality constraints
  ipopt-exact       IPOPT on the local formulation, isometry conditions as equality constraints
  ipopt-penalty     the paper's: IPOPT on the local formulation, isometry as one fixed penalty
                    weight (1e4, 1e6, 1e8), clamps as equality constraints

Prints markdown tables (docs/work_precision.md keeps them) and writes the figure atomically.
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
from jaxstrip._plot import _save as save_figure  # atomic: a temporary file, then a rename
from jaxstrip.reference import clamped_elastica

LOCAL = js.Model(formulation="local")
PAPER_CONDITION = {"planar": 9.5e17, "spatial": 1.1e18, "curved": 1.5e17}
METHODS = {
    "newton": dict(),  # on the planar example: the planar reduction, chosen automatically
    "newton-full": dict(model=js.Model()),
    "newton-penalty": dict(constraints="penalty"),
    "lbfgs": dict(method="lbfgs"),
    "ipopt-darboux": dict(method="ipopt"),
    "ipopt-exact": dict(method="ipopt", model=LOCAL),
    "ipopt-penalty": dict(method="ipopt", model=LOCAL, constraints="penalty"),
}
STYLE = {"newton": ("C0", "o"), "newton-full": ("C7", "o"), "newton-penalty": ("C1", "v"), "lbfgs": ("C2", "s"),
         "ipopt-darboux": ("C3", "D"), "ipopt-exact": ("C4", "^"), "ipopt-penalty": ("C5", "P")}


def settings(method, quick, name):
    """(n_control, tol, penalty) points of one method."""
    ns = (12, 20) if quick else (12, 20, 32)
    if method == "ipopt-penalty":
        return [(n, 1e-6, mu) for n in ns for mu in (1e4, 1e6, 1e8)]
    tols = (1e-6, 1e-10)
    if method == "lbfgs":
        return [(n, t, None) for n in ns[:2] for t in tols]
    if method == "newton-full" and name != "planar":
        return []  # identical to "newton" off the planar example
    if method == "newton-penalty":  # fails everywhere we tried (docs/work_precision.md); one n
        return [(20, t, None) for t in tols]
    return [(n, t, None) for n in ns for t in tols]


def timed(f, repeats):
    f()  # compile / warm up
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def reference_energy(name, scene):
    if name == "planar":
        ref = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20)
        B = float(np.asarray(scene.strip.bending_stiffness))
        return ref.energy * B / float(np.asarray(scene.strip.length))
    return float(js.solve(scene, discretisation=js.Discretisation(n_control=40), tol=1e-12).energy)


def run_point(scene, method, n, tol, mu, repeats):
    # (accuracy=None: the chart measures each point's error itself; the built-in estimate would
    # refuse the coarse discretisations as unresolved.)
    kw = dict(METHODS[method], discretisation=js.Discretisation(n_control=n), tol=tol, throw=False, accuracy=None)
    if mu is not None:
        kw["penalty"] = mu
    if method.startswith("ipopt"):
        kw["ipopt_options"] = {"max_iter": 1000}
    sol = js.solve(scene, **kw)
    if not sol.converged:  # do not time failures five times; report them once
        return None, sol
    return timed(lambda: js.solve(scene, **kw), repeats)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two discretisations only")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--figure", default=os.path.join(os.path.dirname(__file__), "..", "docs", "figures",
                                                      "work_precision.png"))
    ap.add_argument("--examples", default="planar,spatial,curved")
    args = ap.parse_args(argv)
    names = args.examples.split(",")
    points = {}
    print("| example | method | n | tol | penalty | converged | warm (ms) | iterations | energy error | violation | Hessian condition |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        scene = examples.EXAMPLES[name]()
        E_ref = reference_energy(name, scene)
        for method in METHODS:
            for n, tol, mu in settings(method, args.quick, name):
                wall, sol = run_point(scene, method, n, tol, mu, args.repeats)
                st = sol.stats
                err = abs(float(sol.energy) / E_ref - 1.0)
                viol = float(st["max_constraint_violation"])
                cond = float(st["hessian_condition"])
                it = int(st["iterations"])
                ok = sol.converged
                points.setdefault(name, []).append(dict(method=method, n=n, tol=tol, mu=mu, ok=ok, wall=wall,
                                                        err=err, viol=viol, cond=cond, it=it, sol=sol))
                # IPOPT's own message when IPOPT stopped early; jaxstrip's reason when the end
                # point failed its checks (for example an edge of regression inside the strip).
                status = float(st["ipopt_status"])  # (NaN for the methods that are not IPOPT)
                failed_ipopt = math.isfinite(status) and int(status) != 0
                why = "yes" if ok else "no: " + str(st["ipopt_message"] if failed_ipopt else sol.reason)[:40]
                wall_s = f"{1e3 * wall:.1f}" if wall is not None else "—"
                mu_s = "" if mu is None else f"{mu:.0e}"
                print(f"| {name} | {method} | {n} | {tol:.0e} | {mu_s} | {why} | "
                      f"{wall_s} | {it} | {err:.1e} | {viol:.1e} | {cond:.1e} |", flush=True)

    # Iterations and condition numbers at n = 20, tol 1e-10 (penalty: weight 1e8).
    print("\n| example | method | converged | iterations | Hessian condition (Jacobi-scaled) | Hessian condition (raw) | paper |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        for method in METHODS:
            pick = [p for p in points[name] if p["method"] == method and p["n"] == 20
                    and (p["tol"] == 1e-10 or method == "ipopt-penalty") and (p["mu"] in (None, 1e8))]
            for p in pick:
                H = np.asarray(p["sol"].hessian)
                raw = np.linalg.cond(H) if np.all(np.isfinite(H)) else float("nan")
                print(f"| {name} | {method} | {'yes' if p['ok'] else 'no'} | {p['it']} | {p['cond']:.1e} | {raw:.1e} | "
                      f"{PAPER_CONDITION[name]:.1e} |")

    # Speed at equal accuracy: the cheapest converged point with energy error <= 1e-6.
    if "planar" in points:
        print("\n| method | fastest warm solve with planar energy error <= 1e-6 (ms) | n | tol | penalty |")
        print("|---|---|---|---|---|")
        best = {}
        for method in METHODS:
            good = [p for p in points["planar"] if p["method"] == method and p["ok"] and p["err"] <= 1e-6]
            if good:
                p = min(good, key=lambda q: q["wall"])
                best[method] = p["wall"]
                mu = "" if p["mu"] is None else f"{p['mu']:.0e}"
                print(f"| {method} | {1e3 * p['wall']:.1f} | {p['n']} | {p['tol']:.0e} | {mu} |")
            else:
                print(f"| {method} | none reached it | | | |")
        if "newton" in best:
            for other in ("ipopt-exact", "ipopt-penalty", "ipopt-darboux"):
                if other in best:
                    print(f"speed ratio {other} / newton at 1e-6: {best[other] / best['newton']:.1f}")
    figure(points, names, args.figure)
    return 0


def figure(points, names, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 7.5), squeeze=False)
    for j, name in enumerate(names):
        for row, key, label in ((0, "err", "relative energy error"), (1, "viol", "largest constraint violation")):
            ax = axes[row, j]
            for method in METHODS:
                c, m = STYLE[method]
                ps = [p for p in points[name] if p["method"] == method and p["ok"]]
                if ps:
                    ax.loglog([p["wall"] for p in ps], [max(p[key], 1e-16) for p in ps], m, color=c,
                              label=method, alpha=0.85)
            ax.set_xlabel("warm wall time (s)")
            ax.set_ylabel(label)
            ax.set_title(f"{name}" + (" (vs exact elastica)" if name == "planar" and row == 0 else
                                      " (vs finest solution)" if row == 0 else ""))
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    path = os.path.abspath(path)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    sys.exit(main())
