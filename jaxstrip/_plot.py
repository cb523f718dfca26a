"""Figures of solved strips (matplotlib).

Figures are built with ``matplotlib.figure.Figure`` and the Agg canvas directly: nothing here
touches pyplot's state, the global backend or the rc style.  matplotlib is imported only when a
plotting function is called, so ``import jaxstrip`` does not need it.  Saving is atomic (a
temporary file in the destination's directory, then ``os.replace``).
"""

from __future__ import annotations

import os

import numpy as np

from ._clips import ClippedSolution
from ._io import atomic_path
from ._loads import distributed_load
from ._solution import Solution, SolveError

__all__ = ["plot_solution", "plot_fields", "plot_solutions", "animate_path", "COLOR_FIELDS"]

#: Fields a surface can be coloured by, with their colorbar labels.
COLOR_FIELDS = {
    "energy_density": "bending energy density [energy / length, J/m for SI input]",
    "kappa_n": r"normal curvature $\kappa_n L$ [-]",
    "kappa_g": r"geodesic curvature $\kappa_g L$ [-]",
    "tau_g": r"geodesic torsion $\tau_g L$ [-]",
    "d0": r"ruling slope $d_0$ [-]",
    "regularity": r"regularity $w\,(d_0' - \kappa_g (1 + d_0^2))$ [-], must stay in (-1, 1)",
    "sigma": r"Bishop angle $\sigma$ of the width direction [rad]",
    "bending_stress": "bending stress at the more curved edge [units of E, Pa for SI input]",
}


def _mpl():
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    return matplotlib, Figure, FigureCanvasAgg, Poly3DCollection


def _new_figure(figsize):
    _, Figure, FigureCanvasAgg, _ = _mpl()
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi=150):
    """Save atomically; the format comes from the extension of ``path`` (default png)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lstrip(".").lower() or "png"
    supported = fig.canvas.get_supported_filetypes()
    if ext not in supported:
        raise ValueError(f"cannot save a figure as .{ext}; supported: {', '.join(sorted(supported))}")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=ext, dpi=dpi)


def _require_converged(solution, allow_unconverged):
    if not isinstance(solution, (Solution, ClippedSolution)):
        raise TypeError(f"expected a jaxstrip Solution, got {type(solution).__name__}")
    if np.ndim(solution.result) != 0:
        raise ValueError("plotting takes a single Solution, not a batch (vmap) of solutions")
    if not allow_unconverged and not solution.converged:
        raise SolveError(f"no equilibrium to plot: {solution.reason}")


def _energy_scale(solution):
    strip = solution.scene.strip
    return float(np.asarray(strip.bending_stiffness)) / float(np.asarray(strip.length))


def _clamp_frames(solution):
    """[(position, tangent, width direction, normal)] for the clamps (one for a free end) and the
    clips, orthonormalised."""
    out = []
    for c in (solution.scene.start, solution.scene.end) + tuple(c.clamp for c in solution.scene.clips):
        if c is None:  # (a free end)
            continue
        p = np.asarray(c.position, float)
        t = np.asarray(c.tangent, float)
        t = t / np.linalg.norm(t)
        e = np.asarray(c.width_direction, float)
        e = e - (e @ t) * t
        e = e / np.linalg.norm(e)
        out.append((p, t, e, np.cross(t, e)))
    return out


def _surface_data(solution, color_by, n_length, n_width, allow_unconverged):
    if color_by not in COLOR_FIELDS:
        raise ValueError(f"color_by must be one of {', '.join(COLOR_FIELDS)}, got {color_by!r}")
    if n_length < 2 or n_width < 2:
        raise ValueError("n_length and n_width must be at least 2")
    _require_converged(solution, allow_unconverged)
    _, _, X = solution.surface(n_length, n_width, allow_unconverged=allow_unconverged)
    X = np.asarray(X, float)
    values = np.asarray(solution.fields(n_length)[color_by], float)
    face_values = 0.5 * (values[:-1] + values[1:])  # one value per arc-length segment
    return X, face_values


def _draw(ax, solution, X, face_values, color_by, norm, cmap, title, allow_unconverged):
    _, _, _, Poly3DCollection = _mpl()
    quads = np.stack([X[:-1, :-1], X[1:, :-1], X[1:, 1:], X[:-1, 1:]], axis=2)  # (nl-1, nw-1, 4, 3)
    n_faces = quads.shape[0] * quads.shape[1]
    coll = Poly3DCollection(quads.reshape(n_faces, 4, 3), cmap=cmap, norm=norm, linewidths=0.0,
                            edgecolors="none")
    coll.set_array(np.repeat(face_values, quads.shape[1]))
    coll.set_gid("jaxstrip-surface")
    coll.set_zorder(1)
    # Draw in zorder (surface, its edges, then the clamp frames): the clamp tangent lies in the
    # surface, and depth sorting between artists would hide it behind the strip.
    ax.computed_zorder = False
    ax.add_collection3d(coll)
    for edge in (X[:, 0], X[:, -1]):
        ax.plot(edge[:, 0], edge[:, 1], edge[:, 2], color="0.25", linewidth=0.6, zorder=2)

    L = float(np.asarray(solution.scene.strip.length))
    a = 0.12 * L
    points = [X.reshape(-1, 3)]
    labels = ("tangent", "width direction", "normal")
    colors = ("tab:red", "tab:green", "tab:blue")
    for k, (p, t, e, n) in enumerate(_clamp_frames(solution)):
        for v, lab, col in zip((t, e, n), labels, colors):
            ax.quiver(*p, *(a * v), color=col, linewidth=1.5, arrow_length_ratio=0.25,
                      label=lab if k == 0 else None, zorder=3)
            points.append((p + a * v)[None])
        ax.scatter(*p, color="k", s=12, depthshade=False, zorder=4)
    q = distributed_load(solution.scene)
    if q is not None and np.linalg.norm(np.asarray(q, float)) > 0:
        # The distributed load: arrows of one length (0.1 L) along q, ending on the centre line at
        # nine points, the head at the strip (the load acts there).
        u = np.asarray(q, float) / np.linalg.norm(np.asarray(q, float))
        centre = X[:, X.shape[1] // 2]
        at = centre[np.linspace(0, len(centre) - 1, 9).round().astype(int)]
        tails = at - 0.1 * L * u
        for i, (tail, head) in enumerate(zip(tails, at)):
            ax.quiver(*tail, *(head - tail), color="tab:purple", linewidth=1.0, arrow_length_ratio=0.3, zorder=3,
                      label=f"load {np.linalg.norm(np.asarray(q, float)):.3g} per length" if i == 0 else None)
        points.append(tails)
    for i, pl in enumerate(solution.scene.point_loads):
        # A point force: one arrow ending at its point of the centre line (the nearest sample),
        # 0.2 L long.
        F = np.asarray(pl.force, float)
        if np.linalg.norm(F) > 0:
            j = int(round(min(max(pl.arc_length / L, 0.0), 1.0) * (X.shape[0] - 1)))
            head = X[j, X.shape[1] // 2]
            tail = head - 0.2 * L * F / np.linalg.norm(F)
            ax.quiver(*tail, *(head - tail), color="tab:orange", linewidth=1.8, arrow_length_ratio=0.25, zorder=3,
                      label=f"point force {np.linalg.norm(F):.3g}" if i == 0 else None)
            points.append(tail[None])
    P = np.concatenate(points)
    lo, hi = P.min(0), P.max(0)
    pad = 0.05 * max(float(np.max(hi - lo)), 1e-12)
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))  # true aspect ratio: equal length per unit on every axis
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize="small",
              title="clamp and clip frames, loads" if solution.scene.clips else "clamp frames and loads")
    ax.set_title(title, fontsize="medium")
    # The plotted geometry, for checks and post-processing: (n_length, n_width, 3) points.
    ax.jaxstrip_surface = X
    return coll


def _title(solution):
    if not solution.converged:
        return f"NOT CONVERGED (last iterate, not an equilibrium)\n{solution.reason}"
    E = float(np.asarray(solution.energy))
    method = solution.spans[0].meta.method if isinstance(solution, ClippedSolution) else solution.meta.method
    clips = f", {len(solution.scene.clips)} clip{'s' if len(solution.scene.clips) > 1 else ''}" if solution.scene.clips else ""
    return f"bending energy {E:.6g}  (E L / B = {E / _energy_scale(solution):.6g})\nmethod {method}{clips}"


def plot_solution(solution, path=None, ax=None, color_by: str = "energy_density", n_length: int = 201,
                  n_width: int = 9, *, cmap: str = "viridis", norm=None, colorbar: bool = True,
                  title: str | None = None, allow_unconverged: bool = False):
    """The strip surface in 3D at true aspect ratio, faces coloured by ``color_by`` (one of
    ``COLOR_FIELDS``: the bending energy density by default), with both clamp frames (tangent,
    width direction, normal) drawn as short arrows and the energy in the title.

    Draws into ``ax`` (a 3D Axes) when given, else into a new Figure; saves to ``path`` when given
    (atomically; the format follows the extension).  Returns the Figure.  The plotted points are
    kept on the axes as ``ax.jaxstrip_surface`` (shape (n_length, n_width, 3)).  Raises SolveError
    for a solve that did not converge unless ``allow_unconverged``.
    """
    matplotlib, _, _, _ = _mpl()
    X, face_values = _surface_data(solution, color_by, n_length, n_width, allow_unconverged)
    if ax is None:
        fig = _new_figure((7.5, 6.0))
        ax = fig.add_subplot(projection="3d")
    else:
        if getattr(ax, "name", None) != "3d":
            raise ValueError("ax must be a 3D Axes (add_subplot(projection='3d'))")
        fig = ax.get_figure(root=True)
    if norm is None:
        lo, hi = float(np.min(face_values)), float(np.max(face_values))
        if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
            lo, hi = lo - 0.5 * max(abs(lo), 1e-12), hi + 0.5 * max(abs(hi), 1e-12)
        norm = matplotlib.colors.Normalize(lo, hi)
    coll = _draw(ax, solution, X, face_values, color_by, norm, cmap,
                 _title(solution) if title is None else title, allow_unconverged)
    if colorbar:
        fig.colorbar(coll, ax=ax, shrink=0.7, pad=0.08, label=COLOR_FIELDS[color_by])
    if path is not None:
        _save(fig, path)
    return fig


def plot_solutions(solutions, path=None, color_by: str = "energy_density", n_length: int = 201,
                   n_width: int = 9, *, titles=None, cmap: str = "viridis"):
    """Several solutions side by side, one 3D panel each, sharing one colour scale and colorbar.
    ``titles`` (optional) replaces the per-panel titles.  Returns the Figure."""
    matplotlib, _, _, _ = _mpl()
    solutions = list(solutions)
    if not solutions:
        raise ValueError("plot_solutions needs at least one Solution")
    if titles is not None and len(titles) != len(solutions):
        raise ValueError(f"got {len(titles)} titles for {len(solutions)} solutions")
    data = [_surface_data(s, color_by, n_length, n_width, False) for s in solutions]
    lo = min(float(np.min(v)) for _, v in data)
    hi = max(float(np.max(v)) for _, v in data)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        lo, hi = lo - 0.5 * max(abs(lo), 1e-12), hi + 0.5 * max(abs(hi), 1e-12)
    norm = matplotlib.colors.Normalize(lo, hi)
    n = len(solutions)
    fig = _new_figure((5.0 * n + 1.5, 5.5))
    axes = []
    coll = None
    for i, (sol, (X, v)) in enumerate(zip(solutions, data)):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        t = _title(sol) if titles is None else titles[i]
        coll = _draw(ax, sol, X, v, color_by, norm, cmap, t, False)
        axes.append(ax)
    fig.colorbar(coll, ax=axes, shrink=0.7, label=COLOR_FIELDS[color_by])
    if path is not None:
        _save(fig, path)
    return fig


def plot_fields(solution, path=None, n: int = 201):
    """Curvatures (kappa_n L, kappa_g L, tau_g L), the ruling slope d0 and the Bishop angle sigma
    of the width direction, the regularity variable
    (must stay inside (-1, 1)) and the bending energy density along arc length.  Returns the
    Figure; saves to ``path`` when given (atomically)."""
    _require_converged(solution, False)
    f = {k: np.asarray(v, float) for k, v in solution.fields(n).items()}
    s = f["s"]
    fig = _new_figure((7.5, 8.5))
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    ax.plot(s, f["kappa_n"], label=r"$\kappa_n L$")
    ax.plot(s, f["kappa_g"], label=r"$\kappa_g L$")
    ax.plot(s, f["tau_g"], label=r"$\tau_g L$")
    ax.set_ylabel("curvature × L [-]")
    ax.legend(fontsize="small")
    axes[1].plot(s, f["d0"], color="tab:purple", label=r"ruling slope $d_0$ [-]")
    axes[1].plot(s, f["sigma"], color="tab:orange", label=r"Bishop angle $\sigma$ [rad]")
    axes[1].set_ylabel(r"$d_0$, $\sigma$")
    axes[1].legend(fontsize="small")
    ax = axes[2]
    ax.plot(s, f["regularity"], color="tab:brown")
    for y in (-1.0, 1.0):
        ax.axhline(y, color="tab:red", linestyle="--", linewidth=0.8)
    ax.set_ylabel("regularity [-]\n" r"$w(d_0' - \kappa_g(1+d_0^2))$")
    axes[3].plot(s, f["energy_density"], color="tab:green")
    axes[3].set_ylabel("energy density\n[energy / length]")
    axes[3].set_xlabel("arc length s")
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.6)
    fig.suptitle(_title(solution), fontsize="medium")
    if path is not None:
        _save(fig, path)
    return fig


def animate_path(path_result, out, *, color_by: str = "energy_density", fps: int = 8,
                 n_length: int = 101, n_width: int = 5):
    """Animated GIF of a quasi-static ``path`` (one frame per pose with an equilibrium, same axes
    and colour scale throughout; poses without one are skipped and named in the frame title).
    Written atomically.  Returns the number of frames."""
    matplotlib, _, _, _ = _mpl()
    from PIL import Image

    sols = [(i, s) for i, s in enumerate(path_result.solutions) if s is not None]
    if not sols:
        raise SolveError("no equilibrium on this path to animate")
    data = [(i, s, *_surface_data(s, color_by, n_length, n_width, False)) for i, s in sols]
    lo = min(float(np.min(v)) for *_, v in data)
    hi = max(float(np.max(v)) for *_, v in data)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        lo, hi = lo - 0.5 * max(abs(lo), 1e-12), hi + 0.5 * max(abs(hi), 1e-12)
    norm = matplotlib.colors.Normalize(lo, hi)
    P = np.concatenate([X.reshape(-1, 3) for _, _, X, _ in data])
    L = float(np.asarray(sols[0][1].scene.strip.length))
    lo3, hi3 = P.min(0) - 0.15 * L, P.max(0) + 0.15 * L
    events = {e.index: e.kind for e in path_result.events}
    frames = []
    for i, s, X, v in data:
        fig = _new_figure((6.4, 5.2))
        ax = fig.add_subplot(projection="3d")
        label = f"pose {i + 1}/{len(path_result.solutions)}  E = {float(np.asarray(s.energy)):.4g}"
        if i in events:
            label += f"  [{events[i]}]"
        _draw(ax, s, X, v, color_by, norm, "viridis", label, False)
        ax.set_xlim(lo3[0], hi3[0])
        ax.set_ylim(lo3[1], hi3[1])
        ax.set_zlim(lo3[2], hi3[2])
        ax.set_box_aspect(tuple(hi3 - lo3))
        fig.canvas.draw()
        frames.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())).convert("P", palette=Image.ADAPTIVE))
    with atomic_path(out) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 / max(fps, 1)), loop=0)
    return len(frames)
