r"""Stability maps: where each solver converges, to which equilibrium, and where it fails.

    PYTHONPATH=$PWD python experiments/stability_map.py [--quick] [--methods a,b,...] [--no-hard]
                                                        [--json PATH] [--page docs/stability_map.md]

Scenes.  The examples' PET strip (length L = 1, width 0.1 L, thickness 0.1 mm, E = 4 GPa,
nu = 0.38).  The start clamp sits at the origin with tangent +x and width direction +y; the end
clamp at ((1 - s) L, 0, 0) (end shortening s) with the start frame rotated by an angle a about
one axis:

  bending     about the width axis (-y): the end tangent tilts up to (cos a, 0, sin a); planar
  twisting    about the tangent (+x): the end width direction turns to (0, cos a, sin a)
  in-plane    about the normal (+z): the end tangent turns to (cos a, sin a, 0) in the strip's
              plane, which a strip can follow only by bending out of it and twisting

Every scene is mirror symmetric in a (a reflection maps the scene of -a to that of a), so the
maps cover 0 <= a <= pi.

Methods (all from jaxstrip's default start: the best-fitting uniform state of the Darboux
formulation, continued by Newton and L-BFGS, IPOPT's initial point; ``throw=False``):

  newton               js.solve default: planar scenes (the bending panel) use the planar reduction
  newton-full          the same with the full model forced (model=js.Model()): the reference
  newton-penalty       Newton on the same functional, constraints="penalty" (the paper's rising
                       penalty weights), tol 1e-6 (it never converges at 1e-10: docs/work_precision.md)
  lbfgs                optax L-BFGS inside the augmented Lagrangian
  ipopt                IPOPT on the Darboux functional (end conditions as equality constraints)
  ipopt-local-exact    IPOPT on the paper's local formulation, isometry as equality constraints
  ipopt-local-penalty  the paper's: local formulation, isometry as one penalty weight 1e6, tol 1e-6

IPOPT runs with max_iter 500 and max_wall_time 60 s (failures would otherwise cost up to 3000
iterations, minutes, each).

Classification of a cell (explicit, also in docs/stability_map.md).  The reference equilibrium is
the newton-full solve of the cell; where it fails, a ``stationary=True`` Newton solve from the same
start (which converges to unstable equilibria too); where that fails as well there is no
reference.  A converged solve is "reference" when its centre line (101 uniform points) stays
within 1e-3 L of the reference's and its energy within 1e-3 of max(|E_ref|, B/L) (relative);
otherwise "other equilibrium" (an equilibrium with the same energy within that tolerance but
another shape is a mirror image or a symmetric twin; the JSON records both deviations).  Failed
solves keep their RESULTS code and message.  stats["stable"] is recorded for every converged
solve (unstable cells are marked with a dot in the charts).

The bending panel's references are checked against the exact elastica (SciPy shooting,
``jaxstrip.reference.clamped_elastica``) started from the reference's own curvature and end force
(the shooting solves the boundary value problem itself; the guess only picks the branch).

Hard cases (a separate table): the S-shaped strip with an inflection point, nearly straight
strips, strong twist (to pi from the default start; beyond pi by continuation, js.path), widths up
to the regularity limit, very high penalty weights.

Writes docs/figures/stability_map_<method>.png (one chart per method, three panels), the page
docs/stability_map.md (tables and the measured numbers; the prose around them is kept between
the markers) and a JSON of every cell (default experiments/out/stability_map.json, gitignored).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

import jaxstrip as js
from jaxstrip import examples
from jaxstrip._plot import _save as save_figure  # atomic: a temporary file, then a rename

L = 1.0
WIDTH = 0.1
LOCAL = js.Model(formulation="local")
# IPOPT stops after 500 iterations or 60 s of wall time, whichever comes first: a failing IPOPT
# solve backtracks through dozens of evaluation errors per iteration (the objective is +inf past
# the edge of regression) and would otherwise cost minutes per cell.
IPOPT_OPTIONS = {"max_iter": 500, "max_wall_time": 60.0}
METHODS = {
    "newton": dict(),
    "newton-full": dict(model=js.Model()),
    "newton-penalty": dict(constraints="penalty", tol=1e-6),
    "lbfgs": dict(method="lbfgs"),
    "ipopt": dict(method="ipopt", ipopt_options=IPOPT_OPTIONS),
    "ipopt-local-exact": dict(method="ipopt", model=LOCAL, constraints="exact", ipopt_options=IPOPT_OPTIONS),
    "ipopt-local-penalty": dict(method="ipopt", model=LOCAL, constraints="penalty", penalty=1e6, tol=1e-6,
                                ipopt_options=IPOPT_OPTIONS),
}
AXES = ("bending", "twisting", "in-plane")
AXIS_VECTOR = {"bending": (0.0, -1.0, 0.0), "twisting": (1.0, 0.0, 0.0), "in-plane": (0.0, 0.0, 1.0)}
SHAPE_TOL = 1e-3  # units of L
# Relative to max(|E_ref|, B/L).  Loose enough for the penalty treatments' own energy error on the
# same equilibrium (of order 1 / weight: 1e-4 to 3e-4 at weight 1e6), tight enough that any
# equilibrium of another shape, which differs by far more, would fail it as well as the shape test.
ENERGY_TOL = 1e-3
CODE_LETTER = {1: "M", 2: "N", 3: "K", 4: "R", 5: "L", 6: "C", 7: "I", 8: "E", 9: "G", 10: "U"}


def strip(width=WIDTH):
    return js.Strip(L, width * L, examples.THICKNESS, examples.E_PET, examples.NU_PET)


def rotation(axis, a):
    """Rotation matrix by angle a (rad) about a unit axis (Rodrigues)."""
    k = np.asarray(axis, float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * K @ K


def end_clamp(axis, s, a, offset=(0.0, 0.0, 0.0)):
    R = rotation(AXIS_VECTOR[axis], a)
    p = np.array([(1.0 - s) * L, 0.0, 0.0]) + np.asarray(offset, float) * L
    return js.Clamp(p.tolist(), (R @ [1.0, 0.0, 0.0]).tolist(), (R @ [0.0, 1.0, 0.0]).tolist())


def scene(axis, s, a, width=WIDTH, offset=(0.0, 0.0, 0.0)):
    start = js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    return js.Scene(strip(width), start, end_clamp(axis, s, a, offset))


# L-BFGS needs thousands of iterations per solve (one to several minutes each on the shared 2-core
# machine), so on the full grid it runs on this subgrid only: shortening 0.3, a = pi/2, pi.
SUBGRID = {"lbfgs": (lambda i, j: i == 1 and j in (2, 4))}


def grid(quick):
    if quick:
        return np.array([0.1, 0.4]), np.linspace(0.0, math.pi, 3)
    return np.array([0.1, 0.3, 0.5, 0.7]), np.linspace(0.0, math.pi, 5)


# ---------------------------------------------------------------------------------------------
# solving and recording one cell


def record(sol, wall):
    """The JSON-able facts of one solve."""
    st = sol.stats
    r = dict(converged=bool(sol.converged), code=int(np.asarray(sol.result)), reason=str(sol.reason),
             wall_s=float(wall), iterations=int(np.asarray(st["iterations"])),
             formulation=str(st["formulation"]))
    if "ipopt_status" in st:
        r["ipopt_message"] = str(st["ipopt_message"])
    for k in ("stability_eigenvalue", "hessian_condition", "max_constraint_violation", "regularity_margin"):
        v = float(np.asarray(st[k]))
        r[k] = v if math.isfinite(v) else None
    B = float(np.asarray(sol.scene.strip.bending_stiffness))
    e = float(np.asarray(sol.energy)) / (B / L)
    r["energy"] = e if math.isfinite(e) else None  # units of B / L
    r["stable"] = bool(np.asarray(st["stable"])) if sol.converged else None
    if sol.converged:
        _, x, _ = sol.sample(101)
        r["_x"] = np.asarray(x) / L
    return r


def run(sc, kw):
    t = time.perf_counter()
    try:
        sol = js.solve(sc, throw=False, **kw)
    except Exception as err:  # a method that raises instead of returning a failed Solution
        return dict(converged=False, code=-1, reason=f"raised {type(err).__name__}: {str(err)[:120]}",
                    wall_s=time.perf_counter() - t, iterations=0, stable=None, energy=None)
    r = record(sol, time.perf_counter() - t)
    r["_sol"] = sol
    return r


def compare(r, ref):
    """Classify a solve against the reference of its cell."""
    if not r["converged"]:
        return "failed"
    if ref is None:
        return "no reference"
    dev = float(np.max(np.linalg.norm(r["_x"] - ref["_x"], axis=1)))
    de = abs(r["energy"] - ref["energy"]) / max(abs(ref["energy"]), 1.0)
    r["shape_deviation"], r["energy_deviation"] = dev, de
    return "reference" if (dev <= SHAPE_TOL and de <= ENERGY_TOL) else "other"


def reference(sc, full):
    """The cell's reference: the newton-full solve, else a stationary=True solve, else None."""
    if full["converged"]:
        return dict(full, kind="newton-full")
    st = run(sc, dict(model=js.Model(), stationary=True))
    if st["converged"]:
        return dict(st, kind="stationary")
    return None


def elastica_check(sol_rec, s, a, sol):
    """Relative energy difference of a planar reference against the exact elastica (SciPy
    shooting from the reference's start curvature and end force; None if the shooting fails)."""
    from jaxstrip.reference import clamped_elastica

    B = float(np.asarray(sol.scene.strip.bending_stiffness))
    f = np.asarray(sol.reactions.end.force) / (B / L**2)
    _, x, _ = sol.sample(201)
    x = np.asarray(x) / L
    th = np.unwrap(np.arctan2(np.gradient(x[:, 2]), np.gradient(x[:, 0])))
    k0 = (-3 * th[0] + 4 * th[1] - th[2]) / (2 * (1.0 / 200))
    try:
        el = clamped_elastica(1.0 - s, 0.0, a, guess=(k0, f[0], f[2]), steps=1)
    except RuntimeError:
        return None
    return abs(el.energy - sol_rec["energy"]) / max(abs(el.energy), 1.0)


def warm_up(methods, log, stationary_first=False):
    """Compile once per method and formulation (untimed in the maps); returns the seconds each took
    (compilation plus one solve).  (Parts run in parallel with a shared JAX compilation cache
    compile in opposite orders, so that each finds the other's compilations in the cache.)"""
    compile_s = {}
    if stationary_first:
        t = time.perf_counter()
        js.solve(scene("twisting", 0.1, 0.2), model=js.Model(), stationary=True, throw=False)
        log(f"warm-up stationary: {time.perf_counter() - t:.1f} s")
    for m in methods:
        t = time.perf_counter()
        # newton compiles the planar reduction (bending panel) and the full model; the others one.
        for axis in (("bending", "twisting") if m == "newton" else ("twisting",)):
            js.solve(scene(axis, 0.1, 0.2), throw=False, **METHODS[m])
        compile_s[m] = time.perf_counter() - t
        log(f"warm-up {m}: {compile_s[m]:.1f} s")
    if not stationary_first:
        t = time.perf_counter()
        js.solve(scene("twisting", 0.1, 0.2), model=js.Model(), stationary=True, throw=False)
        compile_s["stationary"] = time.perf_counter() - t
    return compile_s


def solve_grid(methods, quick, log, checkpoint=None, axes=AXES, resume=None):
    """Solve every cell of the panels ``axes``; cells found in ``resume`` (a dict of cells from
    earlier JSONs of the same grid, with every method of this run) are kept, not solved again."""
    shortenings, angles = grid(quick)
    cells = {}

    def runs(m, i, j):  # whether method m solves cell (i, j) (on the full grid L-BFGS runs its subgrid only)
        return quick or m not in SUBGRID or SUBGRID[m](i, j)

    def kept(key):  # a cell of an earlier run with every method of this one
        return bool(resume) and key in resume and all(m in resume[key]["methods"] for m in methods)

    todo = [(axis, i, s, j, a, f"{axis}|{s:.3f}|{a:.4f}")
            for axis in axes for i, s in enumerate(shortenings) for j, a in enumerate(angles)]
    # Warm up (compile) only the methods that some cell still to be solved runs.
    needed = {m for (_, i, _, j, _, key) in todo if not kept(key) for m in methods if runs(m, i, j)}
    compile_s = warm_up([m for m in methods if m in needed], log)
    for axis, i, s, j, a, key in todo:
        if not quick and not any(runs(m, i, j) for m in methods if m != "newton-full"):
            continue  # a part that runs only subgrid methods (merged with the others later)
        sc = scene(axis, float(s), float(a))
        if kept(key):
            cells[key] = resume[key]
            log(f"{axis:9s} s={s:.2f} a={a / math.pi:.3f}pi kept from --resume")
            continue
        row = {}
        full = run(sc, METHODS["newton-full"])
        ref = reference(sc, full)
        for m in methods:
            if not runs(m, i, j):
                row[m] = {"class": "not run", "converged": False}
                continue
            r = full if m == "newton-full" else run(sc, METHODS[m])
            r = dict(r)
            r["class"] = compare(r, ref)
            row[m] = r
        info = dict(axis=axis, shortening=float(s), angle=float(a))
        if ref is not None:
            info.update(reference_kind=ref["kind"], reference_energy=ref["energy"],
                        reference_stable=ref["stable"])
            if axis == "bending":
                info["elastica_error"] = elastica_check(ref, float(s), float(a), ref["_sol"])
        else:
            info.update(reference_kind="none")
        cells[key] = dict(info, methods=row)
        summary = " ".join(f"{m}:{_short(row[m])}" for m in methods)
        log(f"{axis:9s} s={s:.2f} a={a / math.pi:.3f}pi ref={info['reference_kind']:11s} {summary}")
        if checkpoint:  # after every cell: a part stopped early keeps what it solved
            checkpoint(dict(shortenings=shortenings.tolist(), angles=angles.tolist(), cells=cells,
                            compile_s=compile_s))
    return dict(shortenings=shortenings.tolist(), angles=angles.tolist(), cells=cells, compile_s=compile_s)


def _short(r):
    c = r["class"]
    if c == "not run":
        return "-"
    if c == "failed":
        return "F" + CODE_LETTER.get(r["code"], "?")
    tag = {"reference": "ok", "other": "OTHER", "no reference": "conv"}[c]
    return tag + ("" if r["stable"] else "(u)")


# ---------------------------------------------------------------------------------------------
# hard cases


def hard_cases(methods, quick, log):
    rows = []

    def add(case, sc, mlist, extra=None, note=""):
        for m in mlist:
            if m == "lbfgs" and not quick:
                continue  # minutes per solve; the grid shows where it fails
            kw = dict(METHODS[m], **(extra or {}))
            r = run(sc, kw)
            r.pop("_x", None)
            rows.append(dict(case=case, method=m + ("" if not extra else " " + _kwstr(extra)), note=note, **r))
            log(f"hard {case:40s} {rows[-1]['method']:32s} {_short(dict(r, **{'class': 'failed' if not r['converged'] else 'no reference'}))} "
                f"{r['reason'][:60]}")

    # 1. S-shaped strip: both end tangents along +x, the end moved up by 0.3 L: the centre line
    #    has an inflection point (kappa_n = 0) in the middle.  Planar (no twist): regular.  Then
    #    the same with the end width direction turned by 0.2 rad: a twisted inflection point.
    s_planar = scene("bending", 0.2, 0.0, offset=(0.0, 0.0, 0.3))
    add("S-shape (inflection, no twist)", s_planar, methods)
    s_twist = js.Scene(strip(), s_planar.start, js.Clamp([0.8, 0.0, 0.3], [1.0, 0.0, 0.0],
                                                         [0.0, math.cos(0.2), math.sin(0.2)]))
    add("S-shape + 0.2 rad twist (twisted inflection)", s_twist, methods)
    # 2. Nearly straight strips: end rotation 0, small shortenings.
    for s in ((0.01,) if quick else (0.001, 0.01)):
        add(f"nearly straight, shortening {s}", scene("twisting", s, 0.0), methods)
    # 3. Strong twist: a half turn from the default start, then beyond by continuation.
    add("twist pi, shortening 0.3", scene("twisting", 0.3, math.pi), methods)
    for part in (lambda: twist_continuation(quick, log),
                 # 4. Widths up to the regularity limit (spatial example, newton; then the methods at
                 #    the widest width that still converges and the next one).
                 lambda: width_limit([m for m in methods if m != "lbfgs" or quick], quick, log)):
        try:
            rows.extend(part())
        except Exception as err:  # keep the other cases
            log(f"hard case raised {type(err).__name__}: {err}")
    # 5. Very high penalty weights.
    sc = examples.planar()
    for mu in ((1e8, 1e12) if quick else (1e8, 1e10, 1e12)):
        add(f"planar example, IPOPT penalty {mu:.0e}", sc, ["ipopt-local-penalty"], dict(penalty=mu, tol=1e-10))
    add("planar example, newton penalty tol 1e-10", sc, ["newton-penalty"], dict(tol=1e-10))
    add("spatial example, newton penalty tol 1e-10", examples.spatial(), ["newton-penalty"], dict(tol=1e-10))
    return rows


def _kwstr(extra):
    return ", ".join(f"{k}={v:.0e}" if isinstance(v, float) else f"{k}={v}" for k, v in extra.items())


def twist_continuation(quick, log):
    """Twist beyond pi: a rotation by a > pi is the pose of a - 2 pi, so from the default start the
    solver finds the opposite, smaller twist.  Continuation in steps of pi/8 (js.path) follows the
    twist to 2 pi; every step's solution is compared with the default-start solve of its pose."""
    base = scene("twisting", 0.3, 0.0)
    top = 1.5 if quick else 2.0
    angles = np.arange(1, int(round(top * 8)) + 1) * math.pi / 8
    poses = [end_clamp("twisting", 0.3, a) for a in angles]
    t = time.perf_counter()
    p = js.path(base, poses, model=js.Model())
    wall = time.perf_counter() - t
    rows = []
    for a, sol in zip(angles, p.solutions):
        if a < math.pi - 1e-9 or abs(a / math.pi * 4 - round(a / math.pi * 4)) > 1e-9:
            continue  # tabulate pi, 5pi/4, 3pi/2, 7pi/4, 2pi
        cold = run(scene("twisting", 0.3, float(a)), METHODS["newton-full"])
        row = dict(case=f"twist {a / math.pi:.2f} pi by continuation (js.path, steps pi/8)", method="newton-full path",
                   note=f"path wall {wall:.1f} s", converged=sol is not None and bool(sol.converged))
        if sol is not None and sol.converged:
            r = record(sol, float("nan"))
            x = r.pop("_x")
            row.update(r)
            if cold["converged"]:
                row["cold_start_deviation"] = float(np.max(np.linalg.norm(x - cold["_x"], axis=1)))
                row["cold_start_energy"] = cold["energy"]
        else:
            row.update(code=-2, reason="path step failed", iterations=0)
        rows.append(row)
        log(f"hard {row['case']:40s} conv={row['converged']} E={row.get('energy')} cold E={row.get('cold_start_energy')}")
    return rows


def width_limit(methods, quick, log):
    """Spatial example (paper Fig. 4) and the in-plane scene s = 0.3, a = pi/2: widen the strip
    until the default solve fails; then every method at the last converged width and the first
    failed one."""
    rows = []
    widths = np.array([0.1, 0.3, 0.5, 0.7, 0.9, 1.1]) if quick else np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2])
    for name, make in (("spatial example", lambda w: examples.spatial(width=w)),
                       ("in-plane s=0.3 a=pi/2", lambda w: scene("in-plane", 0.3, math.pi / 2, width=w))):
        last_ok, first_bad = None, None
        for w in widths:
            r = run(make(float(w)), METHODS["newton-full"])
            r.pop("_x", None)
            rows.append(dict(case=f"{name}, width {w:.2f} L", method="newton-full", note="width sweep", **r))
            log(f"hard {name} width {w:.2f}: {r['converged']} margin {r.get('regularity_margin')} {r['reason'][:50]}")
            if r["converged"]:
                last_ok = float(w)
            else:
                first_bad = float(w)
                break
        for w in (last_ok, first_bad):
            if w is None:
                continue
            for m in methods:
                if m == "newton-full":
                    continue
                r = run(make(w), METHODS[m])
                r.pop("_x", None)
                rows.append(dict(case=f"{name}, width {w:.2f} L", method=m, note="at the limit", **r))
                log(f"hard {name} width {w:.2f} {m}: {r['converged']} {r['reason'][:50]}")
    return rows


# ---------------------------------------------------------------------------------------------
# output


COLOURS = {"reference": "#2ca02c", "other": "#ff7f0e", "no reference": "#9ecae1", "failed": "#d62728",
           "not run": "#eeeeee"}


def chart(data, method, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    S, A = np.array(data["shortenings"]), np.array(data["angles"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4), sharey=True)
    for ax, axis in zip(axes, AXES):
        for i, s in enumerate(S):
            for j, a in enumerate(A):
                c = data["cells"].get(f"{axis}|{s:.3f}|{a:.4f}")
                if c is None:  # a part stopped before this cell
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color=COLOURS["not run"], ec="white"))
                    continue
                r = c["methods"][method]
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color=COLOURS[r["class"]], ec="white"))
                if r["class"] == "failed":
                    ax.text(j, i, CODE_LETTER.get(r["code"], "?"), ha="center", va="center", fontsize=9, color="white",
                            weight="bold")
                elif r["converged"] and not r["stable"]:
                    ax.plot(j, i, "o", color="black", ms=5)
                if c["reference_kind"] == "stationary":
                    ax.plot(j + 0.32, i + 0.32, "s", color="black", ms=3)
        ax.set_xlim(-0.5, len(A) - 0.5)
        ax.set_ylim(-0.5, len(S) - 0.5)
        ax.set_xticks(range(len(A)))
        ax.set_xticklabels([f"{a / math.pi:.3g}" for a in A], fontsize=8)
        ax.set_yticks(range(len(S)))
        ax.set_yticklabels([f"{s:g}" for s in S])
        ax.set_xlabel("end rotation a / pi")
        ax.set_title(f"{axis}")
    axes[0].set_ylabel("end shortening s (units of L)")
    handles = [Patch(color=COLOURS[k], label={"reference": "converged: reference equilibrium",
                                              "other": "converged: another equilibrium",
                                              "no reference": "converged, no reference",
                                              "failed": "failed (letter: reason)",
                                              "not run": "not run (subgrid, or not reached)"}[k]) for k in COLOURS]
    handles.append(plt.Line2D([], [], marker="o", color="black", ls="", label="unstable (stats['stable'] False)"))
    handles.append(plt.Line2D([], [], marker="s", color="black", ls="", ms=3, label="reference from stationary=True"))
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"method: {method}   (failure letters: M iterations, N non-finite, K constraints, "
                 f"R regularity, L line search, C continuation, I IPOPT, E end pose missed, "
                 f"G edge of regression on the way, U not resolved)", fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 0.95))
    _save(fig, path)
    plt.close(fig)


def _save(fig, path):
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_figure(fig, path, dpi=100)


def tables(data, methods, hard):
    """Markdown tables: per method and axis counts, times, iterations; failures by reason;
    the reference per cell; the hard cases."""
    out = []
    cells = data["cells"]
    out.append("| method | panel | reference | other equilibrium | converged, no reference | failed | not run | "
               "unstable (of converged) | median time (ms) | max time (s) | median iterations | "
               "largest shape / energy deviation of the reference cells | converged below the bound a²/2 |")
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in methods:
        for axis in AXES + ("all",):
            every = [c["methods"][m] for c in cells.values() if axis == "all" or c["axis"] == axis]
            n = {k: sum(r["class"] == k for r in every) for k in COLOURS}
            rs = [r for r in every if r["class"] != "not run"]
            # cells a part did not reach count as not run
            n["not run"] += len(data["shortenings"]) * len(data["angles"]) * (3 if axis == "all" else 1) - len(every)
            conv = [r for r in rs if r["converged"]]
            uns = sum(1 for r in conv if not r["stable"])
            t = [r["wall_s"] for r in rs] or [float("nan")]
            it = [r["iterations"] for r in rs] or [float("nan")]
            label = f"**{axis}**" if axis == "all" else axis
            same = [r for r in rs if r["class"] == "reference"]
            devs = (f"{max(r['shape_deviation'] for r in same):.0e} / {max(r['energy_deviation'] for r in same):.0e}"
                    if same else "—")
            out.append(f"| {m} | {label} | {n['reference']} | {n['other']} | {n['no reference']} | {n['failed']} | "
                       f"{n['not run']} | {uns} / {len(conv)} | {1e3 * np.median(t):.0f} | {max(t):.1f} | {np.median(it):.0f} | {devs} | {sum(bool(r.get('below_bound')) for r in conv)} |")
    out.append("")
    out.append("Failures by reason (all panels):")
    out.append("")
    out.append("| method | reason | cells |")
    out.append("|---|---|---|")
    for m in methods:
        why = {}
        for c in cells.values():
            r = c["methods"][m]
            if r["class"] == "failed":
                k = r["reason"].split(";")[0] if r["code"] != 7 else "IPOPT: " + r.get("ipopt_message", "?")
                k = f"{CODE_LETTER.get(r['code'], '?')}: {k}"
                why.setdefault(k, []).append(f"{c['axis'][0]}({c['shortening']:g},{c['angle'] / math.pi:.3g}π)")
        for k, v in sorted(why.items(), key=lambda kv: -len(kv[1])):
            shown = ", ".join(v[:8]) + (f", … ({len(v)})" if len(v) > 8 else "")
            out.append(f"| {m} | {k[:110]} | {shown} |")
    out.append("")
    out.append("Other equilibria (converged, differs from the reference: shape deviation / L, relative energy deviation, "
               "energy, reference energy, stable):")
    out.append("")
    out.append("| method | cell | shape deviation | energy deviation | E / (B/L) | E_ref / (B/L) | stable | "
               "largest constraint violation | below the bound a²/2 (impossible) |")
    out.append("|---|---|---|---|---|---|---|---|---|")
    for m in methods:
        for c in cells.values():
            r = c["methods"][m]
            if r["class"] == "other":
                out.append(f"| {m} | {c['axis']} s={c['shortening']:g} a={c['angle'] / math.pi:.3g}π | "
                           f"{r['shape_deviation']:.1e} | {r['energy_deviation']:.1e} | {r['energy']:.6g} | "
                           f"{c['reference_energy']:.6g} | {'yes' if r['stable'] else 'no'} | "
                           f"{r.get('max_constraint_violation') or float('nan'):.1e} | "
                           f"{'**yes**' if r.get('below_bound') else 'no'} |")
    out.append("")
    out.append("References that needed `stationary=True` or do not exist, and the bending panel's check against "
               "the exact elastica:")
    out.append("")
    out.append("| cell | reference | E_ref / (B/L) | stable | elastica (shooting) relative energy difference |")
    out.append("|---|---|---|---|---|")
    for c in cells.values():
        el = c.get("elastica_error")
        if c["reference_kind"] != "newton-full" or c["axis"] == "bending":
            e = f"{c['reference_energy']:.8g}" if c["reference_kind"] != "none" else "—"
            stab = "—" if c["reference_kind"] == "none" else ("yes" if c["reference_stable"] else "no")
            els = "—" if el is None else f"{el:.1e}"
            if c["axis"] == "bending" and c["reference_kind"] != "none" and el is None:
                els = "shooting did not converge"
            out.append(f"| {c['axis']} s={c['shortening']:g} a={c['angle'] / math.pi:.3g}π | {c['reference_kind']} | "
                       f"{e} | {stab} | {els} |")
    out.append("")
    if hard:
        out.append("Hard cases:")
        out.append("")
        out.append("| case | method | converged | reason | iterations | time (s) | E / (B/L) | stable | regularity margin "
                   "| Hessian condition | note |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for h in hard:
            conv = "yes" if h["converged"] else "**no**"
            why = "" if h["converged"] else (h["reason"].split(";")[0] if h.get("code") != 7
                                             else "IPOPT: " + h.get("ipopt_message", "?"))
            e = "—" if h.get("energy") is None or not h["converged"] else f"{h['energy']:.8g}"
            st = "—" if h.get("stable") is None else ("yes" if h["stable"] else "no")
            mg = "—" if h.get("regularity_margin") is None else f"{h['regularity_margin']:.3f}"
            hc = "—" if h.get("hessian_condition") is None else f"{h['hessian_condition']:.1e}"
            note = h.get("note", "")
            if "cold_start_deviation" in h:
                note += f"; default-start solve of this pose: E = {h['cold_start_energy']:.6g}, shape differs by {h['cold_start_deviation']:.2f} L"
            t = h.get("wall_s", float("nan"))
            ts = "—" if not math.isfinite(t) else f"{t:.2f}"
            out.append(f"| {h['case']} | {h['method']} | {conv} | {why[:90]} | {h.get('iterations', '')} | {ts} | {e} | "
                       f"{st} | {mg} | {hc} | {note} |")
    return "\n".join(out)


BEGIN, END = "<!-- BEGIN GENERATED -->", "<!-- END GENERATED -->"


def write_page(path, text, header):
    """Replace the generated block of the page (between the markers), keeping the prose."""
    old = open(path).read() if os.path.exists(path) else f"# Stability maps\n\n{BEGIN}\n{END}\n"
    if BEGIN not in old:
        old += f"\n{BEGIN}\n{END}\n"
    head, rest = old.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + BEGIN + "\n" + header + "\n\n" + text + "\n" + END + tail
    fd, tmp = tempfile.mkstemp(suffix=".md", dir=os.path.dirname(os.path.abspath(path)))
    with os.fdopen(fd, "w") as f:
        f.write(new)
    os.replace(tmp, path)


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items() if not str(k).startswith("_")}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return o


def lower_bound(axis, a):
    """A solver-free lower bound on the energy (units B/L): the centre line of a strip without
    reference curvature is a geodesic, so its curvature is |kappa_n|, and a curve whose tangent
    turns by the angle a between the end tangents has int |kappa| ds >= a, hence (Cauchy-Schwarz,
    L = 1, V >= 1, (1 + d0^2)^2 >= 1)  E >= (1/2) int kappa_n^2 ds >= a^2 / 2.  The twisting
    panel's end tangents are parallel (bound 0)."""
    return 0.5 * a * a if axis in ("bending", "in-plane") else 0.0


def finalize(data):
    """Classify again with this file's tolerances (saved parts may predate them) and flag converged
    solves below the solver-free energy bound."""
    for c in data["cells"].values():
        bound = lower_bound(c["axis"], c["angle"])
        for r in c["methods"].values():
            if r.get("converged") and r.get("energy") is not None:
                r["below_bound"] = bool(r["energy"] < bound * (1.0 - 1e-6))
            if r["class"] in ("reference", "other") and "shape_deviation" in r:
                ok = r["shape_deviation"] <= SHAPE_TOL and r["energy_deviation"] <= ENERGY_TOL
                r["class"] = "reference" if ok else "other"
    return data


def merge(paths):
    """One data set from the JSONs of parts run in parallel: the cells' methods are united (the
    first file that has a method for a cell wins), the hard cases concatenated, the wall time is
    the longest part's."""
    out = dict(shortenings=[], angles=[], cells={}, compile_s={}, hard=[], total_s=0.0, methods=[])
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        if d["cells"]:
            if out["cells"] and (d["shortenings"] != out["shortenings"] or d["angles"] != out["angles"]):
                raise SystemExit(f"{p}: another grid")
            out["shortenings"], out["angles"] = d["shortenings"], d["angles"]
        for k, c in d["cells"].items():
            have = out["cells"].setdefault(k, dict(c, methods={}))
            for m, r in c["methods"].items():
                if m not in have["methods"] or have["methods"][m]["class"] == "not run":
                    have["methods"][m] = r
        for k, v in d["compile_s"].items():
            out["compile_s"].setdefault(k, v)
        out["hard"].extend(d["hard"])
        out["total_s"] = max(out["total_s"], d["total_s"])
        out["methods"] += [m for m in d["methods"] if m not in out["methods"] and (d["cells"] or not d["hard"])]
    order = list(METHODS)
    out["methods"] = sorted(out["methods"], key=order.index)
    finalize(out)
    for c in out["cells"].values():
        for m in out["methods"]:
            c["methods"].setdefault(m, {"class": "not run", "converged": False})
    return out


def main(argv=None):
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 2 x 3 grid per panel and fewer hard cases")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--no-hard", action="store_true", help="skip the hard-case table")
    ap.add_argument("--figures", default=os.path.join(here, "..", "docs", "figures"))
    ap.add_argument("--page", default=os.path.join(here, "..", "docs", "stability_map.md"))
    ap.add_argument("--json", default=os.path.join(here, "out", "stability_map.json"))
    ap.add_argument("--replot", metavar="JSON", nargs="+",
                    help="redo the figures and the page from saved JSONs (merged: parts run in parallel)")
    ap.add_argument("--axes", default=",".join(AXES), help="panels of the grid to solve (parts run in parallel)")
    ap.add_argument("--resume", metavar="JSON", nargs="+",
                    help="keep the cells of these JSONs (of an interrupted part) and solve the rest")
    ap.add_argument("--part", choices=("all", "grid", "hard"), default="all",
                    help="grid or hard cases only, written to --json (then --replot the parts)")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    for m in methods:
        if m not in METHODS:
            ap.error(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    if "newton-full" not in methods:
        methods = ["newton-full"] + methods  # the reference is solved anyway
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    if args.replot:
        data = merge(args.replot)
        hard, total, methods = data["hard"], data["total_s"], data["methods"]
    else:
        if args.part in ("all", "grid"):
            def checkpoint(d):
                with open(args.json, "w") as f:
                    json.dump(_jsonable(dict(d, hard=[], total_s=time.perf_counter() - t0, methods=methods)), f)

            resume = {}
            for p in args.resume or []:
                with open(p) as f:
                    resume.update(json.load(f)["cells"])
            data = solve_grid(methods, args.quick, log, checkpoint, args.axes.split(","), resume)
        else:
            data = dict(shortenings=[], angles=[], cells={}, compile_s={})
        with open(args.json, "w") as f:  # checkpoint: --replot can redo the output from it
            json.dump(_jsonable(dict(data, hard=[], total_s=time.perf_counter() - t0, methods=methods)), f)
        if args.part == "hard":
            warm_up([m for m in reversed(methods) if m != "lbfgs" or args.quick], log, stationary_first=True)
        hard = [] if args.no_hard or args.part == "grid" else hard_cases(methods, args.quick, log)
        total = time.perf_counter() - t0
        if args.part != "all":
            with open(args.json, "w") as f:
                json.dump(_jsonable(dict(data, hard=hard, total_s=total, methods=methods)), f)
            log(f"wrote {args.json}")
            return 0
    finalize(data)
    text = tables(data, methods, hard)
    cmd = "PYTHONPATH=$PWD python experiments/stability_map.py" + (" --quick" if args.quick else "")
    header = (f"Generated by `{cmd}` on a 2-core CPU (shared), in {total / 60:.1f} min; "
              f"warm-up (compile) per method, in s: "
              + ", ".join(f"{k} {v:.0f}" for k, v in data["compile_s"].items())
              + f". Grid: shortenings {', '.join(f'{s:g}' for s in data['shortenings'])}; angles a / π = "
              + ", ".join(f"{a / math.pi:.3g}" for a in data["angles"]) + ".")
    print(header + "\n\n" + text)
    for m in methods:
        chart(data, m, os.path.join(args.figures, f"stability_map_{m}.png"))
    write_page(args.page, text, header)
    if not args.replot:
        with open(args.json, "w") as f:
            json.dump(_jsonable(dict(data, hard=hard, total_s=total, methods=methods)), f, indent=1)
    log(f"wrote {args.page}, {args.json} and {len(methods)} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
