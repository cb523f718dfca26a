"""Loads along the strip: the cantilever under its weight against independent references, the
lateral-torsional buckling of a ribbon on its edge, a flat cable hanging between two
connectors and the same cable held by a clip (the tutorial's figures), and clips against the
unclipped equilibrium.

    python experiments/loads.py [OUT_DIR]        (default: docs)

Writes OUT_DIR/loads.md (the page, with the tables below), OUT_DIR/figures/hanging_cable.png and
OUT_DIR/figures/hanging_cable_clip.png.

References, each computed without the solver:
* small loads: the linear cantilever, tip deflection q L^4 / (8 B) and rotation q L^3 / (6 B);
* large deflection: ``reference.loaded_cantilever``, shooting on B theta'' = q (L - s) cos theta
  with theta(0) = 0, theta'(L) = 0 (DOP853, rtol 1e-13);
* lateral-torsional buckling: ``reference.lateral_buckling_load``, the linearised Kirchhoff rod
  (shooting on GJ phi'' + M^2 / EI phi = 0), q_c L^3 = 12.8538 sqrt(EI GJ);
* IPOPT on the Darboux formulation for the Newton solve of the planar reduction;
* clips: a clip at an unclipped equilibrium's own pose must leave it unchanged and carry no load
  (where the energy has no derivative of the ruling angle), and the cantilever beyond a clip is
  ``reference.loaded_cantilever`` of the free span's length.
Times are medians of 5 solves from the default start with the program compiled, on this machine
(2 cores, shared).
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxstrip as js  # noqa: E402
from jaxstrip._io import _atomic_write_text  # noqa: E402
from jaxstrip.reference import lateral_buckling_load, loaded_cantilever  # noqa: E402

STRIP = js.Strip(length=1.0, width=0.03, thickness=1e-3, youngs_modulus=1e9, poisson_ratio=0.3)
B = float(STRIP.bending_stiffness)
START = js.Clamp([0, 0, 0], [1, 0, 0], [0, 1, 0])


def cantilever(qbar, model=None):
    return js.Scene(STRIP, START, None, distributed_load=[0.0, 0.0, -qbar * B])


def _median_time(f, runs=5):
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        jax.block_until_ready(f().energy)
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def _tip(sol):
    x = np.asarray(sol.sample(3)[1])[-1]
    t = np.asarray(sol.fields(3)["tangent"])[-1]
    return x, math.atan2(t[2], t[0])


def cantilever_table():
    rows = ["| q L³/B | model | tip x error / L | tip z error / L | tip angle error (rad) | potential rel. error | "
            "energy estimate | solve (ms, compiled) |", "|---|---|---|---|---|---|---|---|"]
    for qbar in (1e-4, 1.0, 3.0, 10.0, 30.0):
        ref = loaded_cantilever(qbar)
        for model in (None, js.Model()):
            if model is not None and qbar not in (1e-4, 30.0):
                continue
            sol = js.solve(cantilever(qbar), model=model)
            x, angle = _tip(sol)
            ms = 1e3 * _median_time(lambda: js.solve(cantilever(qbar), model=model))
            pot = float(sol.stats["potential"]) / B
            rows.append(f"| {qbar:g} | {sol.stats['formulation']} | {abs(x[0] - ref.tip[0]):.1e} | "
                        f"{abs(x[2] - ref.tip[1]):.1e} | {abs(angle - ref.tip_angle):.1e} | "
                        f"{abs(pot - ref.potential) / abs(ref.potential):.1e} | "
                        f"{float(sol.stats['energy_error_estimate']):.1e} | {ms:.1f} |")
    qbar = 1e-4
    sol = js.solve(cantilever(qbar))
    x, angle = _tip(sol)
    linear = (f"Against the linear cantilever at q L³/B = 1e-4: tip deflection relative error "
              f"{abs(x[2] + qbar / 8) / (qbar / 8):.1e}, tip rotation {abs(angle + qbar / 6) / (qbar / 6):.1e} "
              f"(at this load the geometric nonlinearity changes both by about 1e-9).")
    return rows, linear


def _point_force_errors(P, a, qbar, model):
    """The cantilever under a downward force P B / L^2 at arc length a L (and the weight q B / L^3)
    against the shooting solution: (solution, tip x error, tip z error, potential relative error,
    start clamp force / (P + q L))."""
    ref = loaded_cantilever(qbar, tip=P, at=a)
    scene = js.Scene(STRIP, START, None, distributed_load=[0.0, 0.0, -qbar * B] if qbar else None,
                     point_loads=[js.PointLoad(a, [0.0, 0.0, -P * B])])
    sol = js.solve(scene, model=model)
    x, _ = _tip(sol)
    pot = float(sol.stats["potential"]) / B
    fz = float(np.asarray(sol.reactions.start.force)[2]) / B
    return (sol, abs(x[0] - ref.tip[0]), abs(x[2] - ref.tip[1]), abs(pot - ref.potential) / abs(ref.potential),
            fz / (P + qbar))


def tip_rows():
    """Point forces at the free end, with and without the weight, against the shooting solution."""
    rows = ["| P L²/B | q L³/B | model | tip x error / L | tip z error / L | potential rel. error | start clamp force / (P + q L) |",
            "|---|---|---|---|---|---|---|"]
    for P, qbar in ((1e-4, 0.0), (5.0, 0.0), (5.0, 10.0)):
        for model in (None, js.Model()):
            if model is not None and (P, qbar) != (5.0, 10.0):
                continue
            sol, ex, ez, ep, fz = _point_force_errors(P, 1.0, qbar, model)
            rows.append(f"| {P:g} | {qbar:g} | {sol.stats['formulation']} | {ex:.1e} | {ez:.1e} | {ep:.1e} | {fz:.12f} |")
    return rows


def interior_rows():
    """Point forces inside the strip against the shooting solution (the force's jump integrated
    piecewise), and the small-force closed form of linear beam theory."""
    rows = ["| P L²/B at a / L | q L³/B | model | n_control | tip x error / L | tip z error / L | potential rel. error | "
            "energy error estimate | start clamp force / (P + q L) |", "|---|---|---|---|---|---|---|---|---|"]
    small = None
    for P, a, qbar in ((1e-6, 0.6, 0.0), (2.0, 0.6, 0.0), (5.0, 0.37, 10.0), (10.0, 0.5, 30.0)):
        for model in (None, js.Model()):
            sol, ex, ez, ep, fz = _point_force_errors(P, a, qbar, model)
            small = sol if small is None else small  # (the first: the small force, planar reduction)
            rows.append(f"| {P:g} at {a:g} | {qbar:g} | {sol.stats['formulation']} | {sol.stats['n_control']} | "
                        f"{ex:.1e} | {ez:.1e} | {ep:.1e} | {float(sol.stats['energy_error_estimate']):.1e} | "
                        f"{fz:.12f} |")
    P, a = 1e-6, 0.6
    x, _ = _tip(small)
    closed = P * a**2 * (3 - a) / 6
    text = (f"Small force P L²/B = {P:g} at a = {a:g} L against linear beam theory, tip deflection "
            f"P a² (3 L − a) / (6 B): relative error {abs(-x[2] / closed - 1):.1e}.")
    # Point moments (planar scenes): a circular arc of curvature m / L up to a, straight beyond.
    mrows = ["| M L/B at a / L | jumps | tip error / L | energy rel. error | start clamp moment / M |",
             "|---|---|---|---|---|"]
    for m, a in ((2.0, 0.6), (1.5, 0.37), (3.0, 1.0)):
        sol = js.solve(js.Scene(STRIP, START, None, point_loads=[js.PointLoad(a, [0.0, 0.0, 0.0],
                                                                               moment=[0.0, m * B, 0.0])]))
        th = -m * a
        tip = (np.array([math.sin(m * a) / m, 0.0, -2.0 * math.sin(0.5 * m * a) ** 2 / m])
               + (1.0 - a) * np.array([math.cos(th), 0.0, math.sin(th)]))
        x, _ = _tip(sol)
        mrows.append(f"| {m:g} at {a:g} | {sol.meta.problem.disc.jumps} | {np.abs(x - tip).max():.1e} | "
                     f"{abs(float(sol.energy) / B / (0.5 * m * m * a) - 1):.1e} | "
                     f"{float(np.asarray(sol.reactions.start.moment)[1]) / (m * B):.12f} |")
    return rows, text, mrows


def ipopt_row():
    scene = cantilever(30.0)
    newton = js.solve(scene)
    ipopt = js.solve(scene, method="ipopt")
    a, b = float(newton.stats["potential"]), float(ipopt.stats["potential"])
    return (f"IPOPT (Darboux formulation, total potential as objective) at q L³/B = 30: {ipopt.reason}; "
            f"potential differs from Newton's (planar reduction) by {abs(a - b) / abs(a):.1e} relative.")


def buckling():
    nu = float(STRIP.poisson_ratio)
    k = lateral_buckling_load()
    qc = k * math.sqrt((1 - nu**2) * 2 * (1 - nu))
    scene = js.Scene(STRIP, js.Clamp([0, 0, 0], [1, 0, 0], [0, 0, 1]), None, distributed_load=[0, 0, -qc * B])
    fs = (0.96, 0.98, 0.99, 1.01, 1.02, 1.04)
    p = js.path(scene, distributed_loads=[[0, 0, -f * qc * B] for f in fs], model=js.Model(formulation="ribbon"))
    rows = ["| q / q_c | stable | stability eigenvalue (B/L) | largest lateral displacement / L |", "|---|---|---|---|"]
    for f, sol in zip(fs, p.solutions):
        x = np.asarray(sol.sample(21)[1])
        rows.append(f"| {f:g} | {bool(sol.stats['stable'])} | {float(sol.stats['stability_eigenvalue']):+.5f} | "
                    f"{np.max(np.abs(x[:, 1])):.1e} |")
    i = next(j for j in range(len(fs) - 1) if p.stability[j] * p.stability[j + 1] < 0)
    a, b = p.stability[i], p.stability[i + 1]
    crossing = fs[i] + (fs[i + 1] - fs[i]) * a / (a - b)
    fs2 = (0.99, 1.01, 1.02, 1.05, 1.1, 1.2)
    p2 = js.path(scene, distributed_loads=[[0, 0, -f * qc * B] for f in fs2], model=js.Model(formulation="ribbon"),
                 branch_switch=True)
    rows2 = ["| q / q_c | stable | stability eigenvalue (B/L) | largest lateral displacement / L | "
             "(lateral displacement)² / (q / q_c − 1) | total potential (B/L) |", "|---|---|---|---|---|---|"]
    for f, sol in zip(fs2, p2.solutions):
        y = float(np.max(np.abs(np.asarray(sol.sample(41)[1])[:, 1])))
        ratio = f"{y * y / (f - 1):.3f}" if f > 1 else "-"
        rows2.append(f"| {f:g} | {bool(sol.stats['stable'])} | {float(sol.stats['stability_eigenvalue']):+.5f} | "
                     f"{y:.4f} | {ratio} | {float(sol.stats['potential']) / B:+.6f} |")
    rows = rows + ["", "With `branch_switch=True` the path leaves the unstable straight state along its critical mode "
                   f"({[e.kind for e in p2.events]} at step {[e.index for e in p2.events]}) and follows the "
                   "buckled branch:", ""] + rows2
    text = (f"Reference (linearised Kirchhoff rod, shooting): q_c L³ / sqrt(EI GJ) = {k:.6f}; with the ribbon "
            f"model's EI = (1 - ν²) B and GJ = 2 (1 - ν) B this is q_c L³/B = {qc:.5f}.  The stability eigenvalue "
            f"crosses zero at q = {crossing:.5f} q_c (relative error {abs(crossing - 1):.1e}); the path reports "
            f"{[e.kind for e in p.events]}.")
    return rows, text


def hanging_cable(out_dir):
    """A flexible flat cable (PET/copper laminate) 0.3 m long, 20 mm wide, 0.2 mm thick,
    E = 5 GPa, nu = 0.35, density 3000 kg/m^3, between two connectors 0.2 m apart at the same
    height, leaving the first 45 degrees down and entering the second 45 degrees up."""
    L, b, h, rho, g = 0.3, 0.02, 2e-4, 3000.0, 9.81
    strip = js.Strip(length=L, width=b, thickness=h, youngs_modulus=5e9, poisson_ratio=0.35)
    c = 1 / math.sqrt(2)
    weight = rho * g * h * b
    start = js.Clamp([0, 0, 0], [c, 0, -c], [0, 1, 0])
    end = js.Clamp([0.2, 0, 0], [c, 0, c], [0, 1, 0])
    rows = ["| load | converged | bending energy (mJ) | total potential (mJ) | centre of mass height (mm) | "
            "start clamp force (N) | start clamp moment (N mm) | largest bending stress (MPa) |",
            "|---|---|---|---|---|---|---|---|"]
    sols = {}
    for name, q in (("none", 0.0), ("own weight", weight), ("5 x own weight", 5 * weight)):
        sol = js.solve(js.Scene(strip, start, end, distributed_load=[0, 0, -q]))
        sols[name] = sol
        x = np.asarray(sol.sample(201)[1])
        f0, m0 = np.asarray(sol.reactions.start.force), np.asarray(sol.reactions.start.moment)
        stress = float(np.max(np.asarray(sol.fields(201)["bending_stress"])))
        z = x[:, 2]
        height = (z[0] + z[-1] + 4 * z[1:-1:2].sum() + 2 * z[2:-1:2].sum()) / (3 * (len(z) - 1))  # Simpson
        rows.append(f"| {name} ({q:.3g} N/m) | {sol.converged} | {1e3 * float(sol.energy):.4f} | "
                    f"{1e3 * float(sol.stats['potential']):.4f} | {1e3 * height:.3f} | "
                    f"({f0[0]:+.4f}, {f0[1]:+.4f}, {f0[2]:+.4f}) | {1e3 * m0[1]:+.3f} | {stress / 1e6:.2f} |")
    fig_path = os.path.join(out_dir, "figures", "hanging_cable.png")
    js.plot_solution(sols["5 x own weight"], fig_path)
    qbar = weight * L**3 / float(strip.bending_stiffness)
    # The same cable under five times its weight, held at mid-length by a clip 50 mm below the
    # connectors, horizontal (tangent +x, width +y).
    clip = js.Clip(0.15, js.Clamp([0.1, 0, -0.05], [1, 0, 0], [0, 1, 0]))
    held = js.solve(js.Scene(strip, start, end, distributed_load=[0, 0, -5 * weight], clips=[clip]))
    js.plot_solution(held, os.path.join(out_dir, "figures", "hanging_cable_clip.png"))
    r = held.reactions
    clip_rows = ["| hold | force (N) | moment (N mm) |", "|---|---|---|"]
    for name, x in (("start connector", r.start), ("clip at s = 0.15 m", r.clips[0]), ("end connector", r.end)):
        f, m = np.asarray(x.force), np.asarray(x.moment)
        clip_rows.append(f"| {name} | ({f[0]:+.4f}, {f[1]:+.4f}, {f[2]:+.4f}) | ({1e3 * m[0]:+.3f}, {1e3 * m[1]:+.3f}, "
                         f"{1e3 * m[2]:+.3f}) |")
    total = sum(np.asarray(x.force)[2] for x in (r.start, r.clips[0], r.end))
    clip_text = (f"converged {held.converged}, bending energy {1e3 * float(held.energy):.4f} mJ, total potential "
                 f"{1e3 * float(held.stats['potential']):.4f} mJ, largest bending stress "
                 f"{float(np.max(np.asarray(held.fields(201)['bending_stress']))) / 1e6:.2f} MPa, energy error "
                 f"estimate {float(held.stats['energy_error_estimate']):.1e}; the holds' vertical forces sum to "
                 f"{total:.6f} N against the load {5 * weight * L:.6f} N")
    return rows, qbar, clip_rows, clip_text


def clip_checks():
    """A clip at the unclipped equilibrium's own pose (centre-line point, tangent, width direction
    at s): the change of the energy and the clip's reaction force relative to the end force; and
    the cantilever beyond a clip against the shooting solution."""
    from jaxstrip import examples

    rows = ["| scene | model | clip at s / L | energy change (relative) | clip force / end force |",
            "|---|---|---|---|---|"]
    cases = (("planar example", examples.planar(), None, 400),
             ("spatial example", examples.spatial(), js.Model(width_term="sadowsky"), 500),
             ("spatial example", examples.spatial(), js.Model(formulation="ribbon"), 500),
             ("spatial example", examples.spatial(), None, 500),
             ("spatial example", examples.spatial(), None, 300))
    for name, scene, model, i in cases:
        kw = {} if model is None else {"model": model}
        sol = js.solve(scene, **kw)
        f = sol.fields(1001)
        _, x, _ = sol.sample(1001)
        clip = js.Clip(float(np.asarray(f["s"])[i]),
                       js.Clamp(np.asarray(x[i]), np.asarray(f["tangent"][i]), np.asarray(f["width_direction"][i])))
        cs = js.solve(js.Scene(scene.strip, scene.start, scene.end, clips=[clip]), **kw)
        label = ("planar reduction" if sol.stats["formulation"] == "planar" else
                 "ribbon (Audoly-Neukirch)" if sol.stats["formulation"] == "ribbon" else
                 f"developable, {sol.stats['width_term']}")
        ratio = np.linalg.norm(np.asarray(cs.reactions.clips[0].force)) / np.linalg.norm(np.asarray(sol.reactions.end.force))
        rows.append(f"| {name} | {label} | {i / 1000:.1f} | {float(cs.energy / sol.energy - 1):+.1e} | {ratio:.1e} |")
    # The cantilever beyond a clip: q L^3 / B = 10 on the whole strip, held at s = 0.4 along +x.
    q = 10.0 * B
    clip = js.Clip(0.4, js.Clamp([0.3, 0, 0.05], [1, 0, 0], [0, 1, 0]))
    cs = js.solve(js.Scene(STRIP, START, None, distributed_load=[0, 0, -q], clips=[clip]))
    ell = 0.6
    ref = loaded_cantilever(10.0 * ell**3)
    tip = (np.asarray(cs.spans[1].sample(3)[1][-1]) - np.array([0.3, 0, 0.05])) / ell
    cant = (f"The free span beyond a clip (the strip of the cantilever table below, q L³/B = 10, held at "
            f"s = 0.4 L along +x): its tip against the shooting solution of a cantilever 0.6 L long "
            f"(q l³/B = {10 * ell**3:.2f}) differs by {np.max(np.abs(tip[[0, 2]] - ref.tip)):.1e} l.")
    return rows, cant


def main(out_dir="docs"):
    os.makedirs(os.path.join(out_dir, "figures"), exist_ok=True)
    t0 = time.time()
    cant, linear = cantilever_table()
    tips = tip_rows()
    inner, inner_text, moment_rows = interior_rows()
    ltb_rows, ltb = buckling()
    cable, qbar, clip_rows, clip_text = hanging_cable(out_dir)
    checks, clip_cant = clip_checks()
    ipopt = ipopt_row()
    page = f"""# Loads: gravity, free ends, point forces and clips

*Generated by `python experiments/loads.py` ({time.time() - t0:.0f} s on this machine); every number
on this page comes from that script.*

A scene carries a uniform dead load per unit length along the whole strip,
`js.Scene(strip, start, end, distributed_load=[qx, qy, qz])` (world axes, N/m for SI input), or
its own weight: `js.Strip(..., density=rho)` with `js.Scene(..., gravity=[0, 0, -9.81])` is the
load ρ h b g (the two add where both are given).  Its end may be free: `end=None` makes a
cantilever.  Dead point forces act inside the strip or at a free end,
`point_loads=[js.PointLoad(arc_length=a, force=[fx, fy, fz])]`: at an interior arc length the
internal force jumps by the load and the curvature's slope with it, so `solve` puts a knot of
multiplicity p there (`Discretisation.kinks`: the fields are continuous at the load, their slopes
free), and the discretisation converges at its full rate on either side.  The arc length is static
(a new value places a new knot and compiles anew; solves are not differentiable in it); the force
is an array like every other field.  Point moments act in planar scenes (below).  The equilibrium
is then a stationary point of the total potential

    Π = E_bending − ∫₀ᴸ q · (γ(s) − start.position) ds − Σᵢ Fᵢ · (γ(aᵢ) − start.position),

reported as `sol.stats["potential"]`; `sol.energy` stays the bending energy.  The load is an
array like every other scene field: solves are differentiable in it (`jax.grad`, `jax.jacfwd`),
vmap over it and sweep it (`js.sweep(scene, distributed_load=...)`), and `js.path(scene,
distributed_loads=[...])` follows a loading path and reports where the stability eigenvalue
changes sign.  In a scene file:

```toml
[end]
free = true                  # a cantilever (or the end clamp's position, tangent, width_direction)

[loads]
distributed = [0.0, 0.0, -0.1177]   # N/m, world axes
# or: gravity = [0.0, 0.0, -9.81] with  density = 3000.0  in [strip]
```

## A flat cable hanging between two connectors

![A flat cable under five times its weight](figures/hanging_cable.png)

A flexible flat cable, 0.3 m × 20 mm × 0.2 mm, E = 5 GPa, ν = 0.35, 3000 kg/m³ (its weight
ρ g h b = 0.118 N/m, q L³/B = {qbar:.1f}), between two connectors 0.2 m apart at the same height, the
first pointing 45° down and the second 45° up.  The default solve (the planar reduction: the load
lies in the bending plane) with its resolution check:

{chr(10).join(cable)}

The reactions are the forces and moments the clamps exert on the cable; the two vertical
forces carry its weight.  The load lowers the centre of mass while the U's bottom rises slightly:
the inextensible sides bulge outwards.

```python
import math, jaxstrip as js
strip = js.Strip(length=0.3, width=0.02, thickness=2e-4, youngs_modulus=5e9, poisson_ratio=0.35)
c = 1 / math.sqrt(2)
weight = 3000 * 9.81 * 2e-4 * 0.02                      # rho g h b, N/m
scene = js.Scene(strip, js.Clamp([0, 0, 0], [c, 0, -c], [0, 1, 0]),
                 js.Clamp([0.2, 0, 0], [c, 0, c], [0, 1, 0]), distributed_load=[0, 0, -weight])
sol = js.solve(scene)
print(sol.stats["potential"], sol.reactions.start.force)
```

The default start ramps the load first, with the clamps at the start state's poses, and then moves
the clamps: the strip sags along its load before the clamps buckle it.  A scene with two
horizontal connectors at the same height has two stable equilibria under a moderate load, arched
up and sagging; the continuation from the default start can reach the arched one.  Choosing the
branch is not yet an option (see docs/choosing.md, Limitations).

## The same cable held by a clip

![The cable under five times its weight, held at mid-length by a clip](figures/hanging_cable_clip.png)

A clip, `js.Clip(arc_length, clamp)`, holds the strip's centre-line point, tangent and width
direction at an interior arc length, like a clamp.  Here the cable above, under five times its
weight, is held at mid-length (s = 0.15 m) by a horizontal clip 50 mm below the connectors:

{chr(10).join(clip_rows)}

{clip_text}.

```python
clip = js.Clip(0.15, js.Clamp([0.1, 0, -0.05], [1, 0, 0], [0, 1, 0]))
sol = js.solve(js.Scene(strip, start, end, distributed_load=[0, 0, -5 * weight], clips=[clip]))
print(sol.reactions.clips[0].force, [span.energy for span in sol.spans])
```

A clip holds every degree of freedom of the cross-section's centre line, so the strip on either
side of it is a strip clamped at both ends, and `solve` solves the spans one by one
(`scene.spans()`, each with the options given and its own model choice, start and resolution
check) and returns a `js.ClippedSolution`: `energy` and the iterations are the sums over the
spans, `stats["potential"]` is the strip's total potential (the loads' work measured from the
strip's start, as without clips), `converged` means every span converged, `reactions.clips[i]` is the force
and moment clip i exerts on the strip (the sum of its two spans' reactions), `sample` and `fields`
run along the whole strip, `spans[k]` is span k's Solution.  Solves are differentiable in a clip's
pose and in its arc length (which sets the spans' lengths), and vmap over them; `init=` a
ClippedSolution warm-starts each span from its own.  `js.sweep` sweeps the spans (the strip's fields
and the load on every span, the clamps' on the first and last; a batched ClippedSolution) and
`js.path` moves the last span's end clamp (or the load on every span).  In a scene file,
`[[clips]]` tables with `arc_length`, `position`, `tangent` and `width_direction`.

Each span starts from its own unstressed state, so it reaches the equilibrium connected to it: where
a span has several stable equilibria it can be another than the one the unclipped strip passes
through (the last row of the table below: a clip at s = 0.3 L of the spatial example in that
example's own pose).  A clip at an unclipped equilibrium's own pose leaves that equilibrium unchanged
and carries no load where the energy has no derivative of the rulings' angle (the planar reduction,
the Sadowsky term, the ribbon model); with the Wunderlich term the rulings may turn at the clip (as
at two clamps, each span's ruling angle is free at the clip), which lowers the energy slightly:

{chr(10).join(checks)}

{clip_cant}

## The cantilever under its weight

The strip (L = 1, b = 0.03, h = 1e-3, E = 1e9, ν = 0.3) clamped at the origin along +x with its
width along +y, free at s = L, under a load along −z.  Errors against the shooting solution of
B θ'' = q (L − s) cos θ, θ(0) = 0, θ'(L) = 0; the planar reduction is the default, the Darboux
formulation (`model=js.Model()`) integrates its load along the frame:

{chr(10).join(cant)}

{linear}

With point forces at the free end (`point_loads`), against the same shooting with
B θ'' = (q (L − s) + P) cos θ:

{chr(10).join(tips)}

With point forces inside the strip, against the shooting solution of
B θ'' = (q (L − s) + P [s < a]) cos θ integrated piecewise on [0, a] and [a, L]
(`jaxstrip.reference.loaded_cantilever(q, P, at=a)`), at the default discretisation (24 control
values, with the kink at a):

{chr(10).join(inner)}

{inner_text}

Point moments `PointLoad(a, force, moment=M)` act in planar scenes with M along the width
direction (normal to the bending plane), where a dead moment is conservative: its work is
−(M · e) θ(a) with θ the tangent's angle in the plane, and the planar reduction solves it (a dead
moment in 3D has no potential: refused).  The curvature jumps at an interior moment, so the knot
there has multiplicity p + 1 (`Discretisation.jumps`).  A moment m B/L about +y bends the
cantilever into a circular arc of curvature m/L up to a and leaves it straight beyond, exactly:

{chr(10).join(moment_rows)}

{ipopt}

## Lateral–torsional buckling of a ribbon on its edge

The same cantilever turned on its edge (width direction +z, the load along it).  It cannot bend in
its own plane (the geodesic curvature is held at zero), so it stays exactly straight until it
buckles sideways.  Followed with `js.path(..., distributed_loads=...)` in the regularised ribbon
model (`Model(formulation="ribbon")`), whose second variation at the straight state is that of
the Kirchhoff rod with EI = (1 − ν²) B and GJ = 2 (1 − ν) B for any width and thickness; the
straight branch:

{chr(10).join(ltb_rows)}

{ltb}

The developable model cannot show this instability: in its unknowns (κ_n, d₀) the twist
τ_g = −d₀ κ_n of a flat strip is of second order, so the straight state's second variation has no
twisting mode, and its Sadowsky buckling load (q_c L³/B = 21.4907, Audoly & Neukirch 2021) is not
found from the stability eigenvalue.

## What is not there yet

Point moments in 3D are not implemented: a dead moment there has no potential (its work depends on
the path of the rotation), and a follower or quasi-follower moment would be a modelling choice.
Clips hold all six degrees of freedom; a clip that holds only the position, or lets the strip
slide through it, is not implemented.
"""
    _atomic_write_text(os.path.join(out_dir, "loads.md"), page)
    print(page)


if __name__ == "__main__":
    main(*sys.argv[1:])
