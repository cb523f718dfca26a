"""What each automatic model choice saves in time and costs in accuracy.

    python experiments/model_selection.py [--quick]

Three tables, printed and written to docs/model_selection.md:

1. The planar reduction: the planar example solved (a) by default (the planar reduction and its
   own solver), (b) by the planar reduction through the general continuation driver, (c) by the
   full model; warm medians, iterations and the energy error against the exact elastica (SciPy
   shooting, ``jaxstrip.reference``).
2. The Sadowsky limit: spatial and curved examples at three widths, Wunderlich against Sadowsky,
   warm medians, the energy change and the a-posteriori width estimate of ``model_tol``.
3. ``solve(scene, model_tol=...)``: the chosen width term and control points, the selection's
   own warm time and number of solves, one warm solve of the chosen model against the default
   model, and the true energy error (planar: exact elastica; 3D: the Wunderlich model at
   n = 56, tol 1e-12).

Warm times are medians of ``REPEAT`` runs after one run that compiles; every row of a table is
measured in the same run.  ``--quick`` drops the curved example and the tightest model_tol.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.reference import clamped_elastica

REPEAT = 5
DOCS = Path(__file__).resolve().parent.parent / "docs"


def warm(f, repeat=REPEAT):
    out = f()  # compiles (or reuses the compilation)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def bending(scene):
    return float(np.asarray(scene.strip.bending_stiffness))


def planar_table():
    scene = examples.planar()
    exact = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20).energy
    import jaxstrip._solve as solve_module

    rows = []
    t_default, sol = warm(lambda: js.solve(scene))
    rows.append(("default: planar reduction, its own solver", t_default, sol))
    saved = solve_module._solve_planar
    solve_module._solve_planar = lambda *a, **k: None  # force the general driver
    try:
        t, sol = warm(lambda: js.solve(scene, model=js.Model(formulation="planar")))
        rows.append(("planar reduction, general driver", t, sol))
    finally:
        solve_module._solve_planar = saved
    t, sol = warm(lambda: js.solve(scene, model=js.Model()))
    rows.append(("full model (Darboux)", t, sol))
    out = ["| solve | driver | warm (ms) | x default | iterations | stages | energy error |",
           "|---|---|---|---|---|---|---|"]
    for name, t, s in rows:
        err = abs(float(s.energy) / bending(scene) / exact - 1.0)
        out.append(f"| {name} | {s.stats['driver']} | {1e3 * t:.2f} | {t / t_default:.1f} | "
                   f"{int(s.stats['iterations'])} | {int(s.stats['continuation_stages'])} | {err:.1e} |")
    return out


def sadowsky_table(names):
    from jaxstrip._adaptive import _width_estimate

    out = ["| example | b/L | Wunderlich warm (ms) | Sadowsky warm (ms) | ratio | energy change | width estimate |",
           "|---|---|---|---|---|---|---|"]
    for name in names:
        # widths in the examples' units: the spatial strip has L = 1, the curved band L = 2 pi.
        for width in ((0.01, 0.05, 0.1) if name == "spatial" else (0.1, 0.5, 1.0)):
            scene = examples.spatial(width=width) if name == "spatial" else examples.curved(width=width)
            L = float(np.asarray(scene.strip.length))
            bl = float(np.asarray(scene.strip.width)) / L
            tw, w = warm(lambda: js.solve(scene, throw=False))
            ts, s = warm(lambda: js.solve(scene, model=js.Model(width_term="sadowsky"), throw=False))
            if not (w.converged and s.converged):
                out.append(f"| {name} | {bl:.3g} | {1e3 * tw:.0f}{'' if w.converged else ' (failed)'} | "
                           f"{1e3 * ts:.0f}{'' if s.converged else ' (failed: ' + s.reason[:60] + '...)'} | — | — | — |")
                continue
            change = abs(float(w.energy) - float(s.energy)) / float(s.energy)
            out.append(f"| {name} | {bl:.3g} | {1e3 * tw:.0f} | {1e3 * ts:.0f} | {ts / tw:.2f} | {change:.1e} | "
                       f"{_width_estimate(s):.1e} |")
            print(out[-1], flush=True)
    return out


def selection_table(names, tols):
    out = ["| example | model_tol | chosen | selection warm (s) | solves | chosen warm (ms) | default warm (ms) | "
           "true error (chosen) | true error (default) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        scene = getattr(examples, name)()
        if name == "planar":
            ref = clamped_elastica(0.7, 0.0, math.pi / 4, guess=(-0.7, -4 * math.pi**2, 0.0), steps=20).energy * bending(scene)
        else:
            ref = float(js.solve(scene, discretisation=js.Discretisation(n_control=56), tol=1e-12).energy)
        t_def, default = warm(lambda: js.solve(scene))
        for mt in tols:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t_sel, sol = warm(lambda: js.solve(scene, model_tol=mt), repeat=3)
            st = sol.stats
            model = js.Model(formulation=st["formulation"], width_term=st["width_term"])
            disc = js.Discretisation(n_control=st["n_control"])
            # (The chosen model and discretisation were picked for model_tol, not for the default
            # accuracy=1e-6: timed without the built-in estimate, which would refuse a coarse choice.)
            t_ch, _ = warm(lambda: js.solve(scene, model=model, discretisation=disc, accuracy=None))
            chosen = f"{st['formulation']}, {st['width_term'] if st['formulation'] != 'planar' else '-'}, n = {st['n_control']}"
            if not bool(st["model_tol_met"]):
                chosen += " (not met)"
            out.append(f"| {name} | {mt:g} | {chosen} | {t_sel:.2f} | {int(st['model_solves'])} | {1e3 * t_ch:.1f} | "
                       f"{1e3 * t_def:.1f} | {abs(float(sol.energy) / ref - 1):.1e} | {abs(float(default.energy) / ref - 1):.1e} |")
            print(out[-1], flush=True)
    return out


def main(argv):
    quick = "--quick" in argv
    names3d = ["spatial"] if quick else ["spatial", "curved"]
    tols = (1e-3, 1e-5) if quick else (1e-3, 1e-5, 1e-7)
    t0 = time.perf_counter()
    t1 = planar_table()
    print("\n".join(t1), flush=True)
    t2 = sadowsky_table(names3d)
    print("\n".join(t2), flush=True)
    t3 = selection_table(["planar"] + names3d, tols)
    print("\n".join(t3), flush=True)
    elapsed = time.perf_counter() - t0
    text = f"""# What the automatic model choices save

`python experiments/model_selection.py{' --quick' if quick else ''}` on the 2-core CPU development machine
(no GPU), jax {__import__('jax').__version__}; warm times are medians of {REPEAT} runs; every table is measured in
one run ({elapsed / 60:.0f} min including compilations). See [the model](model.md#no-more-model-than-the-scene-needs)
for what each choice is.

## The planar reduction

The planar example (end at (0.7, 0, 0), tangent tilted up by pi/4), default settings (n = 20);
the energy error is against the exact elastica.

{chr(10).join(t1)}

## The Sadowsky limit

The Wunderlich width term against its narrow-strip (Sadowsky) limit V = 1, default settings. The
width estimate is what `model_tol` uses: the Wunderlich functional evaluated at the Sadowsky
equilibrium (no extra solve). b/L is the full width over the length (the curved band: widths
0.1, 0.5 and 1 on its length 2 pi).

{chr(10).join(t2)}

## `solve(scene, model_tol=...)`

The selection solves the Sadowsky model on the ladder of control points {__import__('jaxstrip._adaptive', fromlist=['LADDER']).LADDER}
until two rungs agree to model_tol / 2, then checks the width term, and climbs again with the
Wunderlich term where it is needed. "Selection warm" is the whole selection (all its solves, warm);
"chosen warm" is one solve of the chosen model, "default warm" one default solve (n = 20, Wunderlich),
which is what every later warm-started solve (a path, a sweep, a design loop) costs.

{chr(10).join(t3)}

## Reading the tables

- The planar reduction's own solver against the general driver on the same functional is what the
  dedicated solver saves; against the full model, what the reduction saves. All three reach the
  same equilibrium (energy errors against the exact elastica).
- The Sadowsky limit's ratio is what it saves per solve: its integrand is cheaper, but a solve is
  dominated by the end conditions' second derivatives, which are the same for both width terms.
  The agreement of the width estimate with the energy change (two separate solves) is the check
  of the envelope-theorem estimate that `model_tol` relies on.
- The selection's own cost is several solves (and one compilation per rung when cold); it pays
  back over the solves that follow at the chosen discretisation (paths, sweeps, design loops
  warm-started from the returned Solution).
"""
    (DOCS / "model_selection.md").write_text(text)
    print(f"wrote {DOCS / 'model_selection.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
