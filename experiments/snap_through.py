"""Snap-through of the planar example's upper arch on a quasi-static path (docs/paths.md).

The end clamp of the planar example (at (0.7, 0, 0) L) is tilted up from pi/4 in steps of 0.02 rad
starting on the stable arch above the chord.  ``js.path`` follows it with warm starts, reports the
fold where the arch ceases to exist and the snap-through to the lower branch.  The reference is
SciPy shooting (``jaxstrip.reference``; the functions are those of tests/test_snap_through.py):
both stable branches continued in the tilt, the unstable branch beyond the fold traced in the
start curvature, the fold as the largest tilt along it, and the stability measure as the
finite-difference Rayleigh quotient of the second variation relative to the bending norm.

    python experiments/snap_through.py [--out docs/figures/snap_through.png] [--full]

prints the table of docs/paths.md and draws the figure (energy and stability measure against the
end tilt for both branches, jaxstrip against the reference, the fold and the snap marked, and the
shapes before and after the snap).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the reference functions of the test

import jaxstrip as js  # noqa: E402
from jaxstrip import _path, examples  # noqa: E402
from jaxstrip.reference import _shoot, clamped_elastica  # noqa: E402

import test_snap_through as ref  # noqa: E402
from test_stability import _start_near  # noqa: E402


def reference_curves(upper0, lower0, fold, tilt_max):
    """Dense reference curves: (tilt, energy, stability measure) for the stable upper branch and
    the unstable branch (both traced in the start curvature k0 from pi/4 to the fold and back to
    pi/4), and for the lower branch (continued in the tilt)."""
    a_star, k_star, fx, fz = fold
    s_shaped = clamped_elastica(ref.END_X, 0.0, ref.TILT0, guess=(0.7, -8 * math.pi**2, 0.0), steps=10)

    def along(k_values, guess):
        out = []
        for k0 in k_values:
            guess = ref._tilt_of_start_curvature(k0, guess)
            fx_, fz_, a = guess
            energy = _shoot(k0, fx_, fz_).y[4, -1]
            out.append((a, energy, ref.reference_stability_ratio(k0, fx_, fz_)))
        return np.array(out)

    # Dense near the fold (the tilt is quadratic in k0 there).
    u = np.linspace(0.0, 1.0, 25)
    stable = along(upper0.start_curvature + (k_star - upper0.start_curvature) * (1 - (1 - u) ** 2),
                   np.array([*upper0.force, ref.TILT0]))
    unstable = along(k_star + (s_shaped.start_curvature - k_star) * u**2, np.array([fx, fz, a_star]))
    tilts = np.linspace(ref.TILT0, tilt_max, 30)[1:]
    lower = [(ref.TILT0, lower0.energy, ref.ratio_of(lower0))]
    lower += [(a, el.energy, ref.ratio_of(el)) for a, el in zip(tilts, ref.reference_branch(lower0, tilts))]
    return stable, unstable, np.array(lower), s_shaped


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=os.path.join(HERE, "..", "docs", "figures", "snap_through.png"))
    parser.add_argument("--full", action="store_true",
                        help="also follow the path in the full model (model=js.Model(); one more compilation)")
    args = parser.parse_args(argv)

    scene = examples.planar()
    B = float(scene.strip.bending_stiffness)
    t0 = time.perf_counter()
    lower = js.solve(scene)
    t_compile = time.perf_counter() - t0

    upper0, lower0 = ref.reference_upper_start(), ref.reference_lower_start()
    fold = ref.reference_fold(upper0)
    upper = js.solve(scene, init=_start_near(lower, upper0))
    poses = [examples.planar(tilt=a).end for a in ref.TILTS]
    js.path(scene, poses, init=upper)  # warm-up (the fresh solve after the snap compiles nothing new)
    t0 = time.perf_counter()
    p = js.path(scene, poses, init=upper)
    t_path = time.perf_counter() - t0

    ref_upper = ref.reference_branch(upper0, ref.TILTS)
    ref_lower = ref.reference_branch(lower0, ref.TILTS)
    j = len(ref_upper)  # first pose past the reference fold
    print(f"compile + first solve {t_compile:.1f} s; path of {len(poses)} poses {t_path:.2f} s warm "
          f"(median solve {1e3 * np.median([s.stats['solve_time_s'] for s in p.solutions]):.0f} ms)")
    print(f"reference fold at tilt a* = {fold[0]:.8f} rad (between poses {j - 1} and {j}: "
          f"{ref.TILTS[j - 1]:.4f}, {ref.TILTS[j]:.4f})")
    est = _path._fold_estimate(p.stability, j)
    for e in p.events:
        print(f"event {e.index} {e.kind}: {e.message}")
    if est is not None:
        print(f"path's extrapolated fold: pose {est:.3f} = tilt {ref.TILT0 + ref.STEP * (est + 1):.5f} rad")
    print("\n| pose | tilt (rad) | branch | E path (B/L) | E reference | rel. error | stability path (B/L) | reference | stable |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i, a in enumerate(ref.TILTS):
        el = ref_upper[i] if i < j else ref_lower[i]
        r = ref.ratio_of(el)
        E = p.energy[i] / B
        print(f"| {i} | {a:.4f} | {'upper' if i < j else 'lower'} | {E:.10f} | {el.energy:.10f} | "
              f"{abs(E / el.energy - 1):.1e} | {p.stability[i]:.7f} | {r:.7f} | {bool(p.solutions[i].stats['stable'])} |")

    if args.full:
        # The same path in the full (Darboux) model, warm-started from the planar arch: it must
        # see the same fold, and out-of-plane perturbations (d0) must not lower the measure.
        t0 = time.perf_counter()
        q = js.path(scene, poses, init=upper, model=js.Model())
        t_full = time.perf_counter() - t0
        warm = [s.stats["solve_time_s"] for s in q.solutions[1:]]
        print(f"\nfull model: {t_full:.1f} s with its compilation, median warm solve {1e3 * np.median(warm):.0f} ms; "
              f"formulation {q.solutions[0].stats['formulation']}; events "
              f"{[(e.index, e.kind) for e in q.events]}")
        print(f"  largest |E_full / E_planar - 1| = {np.max(np.abs(q.energy / p.energy - 1)):.1e}, "
              f"largest |stability_full - stability_planar| = {np.max(np.abs(q.stability - p.stability)):.1e} B/L")

    stable, unstable, lower_curve, s_shaped = reference_curves(upper0, lower0, fold, ref.TILTS[-1])
    plot(args.out, p, stable, unstable, lower_curve, fold, j, B, ref_upper, ref_lower)
    print(f"\nwrote {os.path.relpath(args.out)}")


def plot(out, p, stable, unstable, lower_curve, fold, j, B, ref_upper, ref_lower):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = 180 / math.pi
    tilts = ref.TILTS * deg
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    a_star = fold[0] * deg

    def branches(axis, col):
        axis.plot(stable[:, 0] * deg, stable[:, col], "-", color="C0", label="reference: upper arch (stable)")
        axis.plot(unstable[:, 0] * deg, unstable[:, col], "--", color="C3", label="reference: S-shaped (unstable)")
        axis.plot(lower_curve[:, 0] * deg, lower_curve[:, col], "-", color="C2", label="reference: lower branch (stable)")
        axis.axvline(a_star, color="0.5", ls=":", lw=1)

    e = p.energy / B
    branches(ax[0], 1)
    ax[0].plot(tilts[:j], e[:j], "o", color="C0", mfc="none", ms=7, label="js.path (upper)")
    ax[0].plot(tilts[j:], e[j:], "s", color="C2", mfc="none", ms=7, label="js.path (after the snap)")
    ax[0].annotate("", xy=(tilts[j], e[j]), xytext=(tilts[j - 1], e[j - 1]),
                   arrowprops=dict(arrowstyle="->", color="k", lw=1.2))
    ax[0].text(tilts[j] + 0.3, 0.5 * (e[j] + e[j - 1]), f"snap-through\n(reported at pose {j})", fontsize=8)
    ax[0].text(a_star, ax[0].get_ylim()[1], f" fold {a_star:.2f}°", va="top", fontsize=8, color="0.3")
    ax[0].set(xlabel="end tilt (degrees)", ylabel="energy (B / L)", title="energy along the path")
    ax[0].legend(fontsize=7, loc="center left")

    branches(ax[1], 2)
    ax[1].plot(tilts[:j], p.stability[:j], "o", color="C0", mfc="none", ms=7, label="js.path")
    ax[1].plot(tilts[j:], p.stability[j:], "s", color="C2", mfc="none", ms=7)
    ax[1].axhline(0.0, color="k", lw=0.6)
    ax[1].set(xlabel="end tilt (degrees)", ylabel="stability measure (B / L)",
              title="smallest eigenvalue of the second variation\nrelative to the bending norm")
    ax[1].legend(fontsize=7, loc="lower left")

    for i, style, label in ((j - 1, "-", f"pose {j - 1} (upper arch, last before the fold)"),
                            (j, "-", f"pose {j} (after the snap)")):
        _, x, _ = p.solutions[i].sample(201)
        x = np.asarray(x)
        ax[2].plot(x[:, 0], x[:, 2], style, color="C0" if i < j else "C2", lw=2, label=f"js.path {label}")
    el = ref_upper[j - 1], ref_lower[j]
    for r, c in zip(el, ("C0", "C2")):
        ax[2].plot(r.x, r.z, ":", color="k", lw=1)
    ax[2].plot([], [], ":", color="k", lw=1, label="reference")
    ax[2].set(xlabel="x (L)", ylabel="z (L)", title="shapes before and after the snap", aspect="equal")
    ax[2].set_ylim(-0.36, 0.45)  # room for the legend above the arch
    ax[2].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=130)


if __name__ == "__main__":
    main()
