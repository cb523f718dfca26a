"""Quasi-static paths: follow a sequence of end-clamp poses with warm starts, as an assembly
simulation does, and report folds and snap-through instead of jumping silently to another branch.

Each pose is solved from the previous equilibrium (``solve(..., init=previous)``).  The solver's
continuation refuses a corrector that lands far from its predictor (a branch jump), so past a
fold the warm-started solve fails rather than switching branch.  ``path`` then reports a *fold*
at that step: the stability eigenvalue (smallest eigenvalue of the Hessian restricted to the
constraint manifold) has been falling towards zero.  With ``snap=True`` (default) it re-solves
that pose from the default start, and if that finds an equilibrium, reports a *snap-through* to
it (the shape jumps by ``jump`` L) and continues from there.  If the previous equilibrium was not
stable, the failure is the minimiser leaving it, not a fold (its branch may continue): then only
the snap-through is reported, and says so.  A change of stability between two
consecutive converged steps is reported as a *stability change* (an equilibrium that is not a
strict minimum is never followed silently).

The stability measure a path reports is the smallest eigenvalue of the second variation on the
constraint manifold *relative to the L2 norm of the perturbed fields* (kappa_n and d0),

    lambda = min_{C dz = 0} (dz^T H dz) / (dz^T M dz),   M = int N_i N_j ds (per field),

(units B / L; 0 at a fold; in the planar reduction 1 at zero load, where the elastica's Hessian
is M itself): ``stats["stability_eigenvalue"]`` of every solve.  Why relative to M: in the
Euclidean norm of the spline control values the B-splines' high-frequency combinations have a
tiny mass, so that the quotient measured in that norm sits near the smallest eigenvalue of M,
3.5e-4 for 20 quintic control values, along a whole branch, with the same sign by Sylvester's law
of inertia.  The relative one converges under refinement to the continuous Rayleigh quotient and
falls to zero like sqrt(distance) approaching a fold
(tests/test_snap_through.py checks it against a finite-difference second variation).
"""

from __future__ import annotations

import dataclasses
import sys

import jax.numpy as jnp
import numpy as np

from ._clips import ClippedSolution
from ._geometry import clamp_frame, interpolate_pose
from ._problem import scene_data
from ._scene import Clamp, Discretisation, InvalidSceneError, Model, Scene
from ._solution import Solution
from ._solve import solve

__all__ = ["path", "Path", "PathEvent"]


@dataclasses.dataclass(frozen=True)
class PathEvent:
    """Something that happened at step ``index`` (the pose index): ``kind`` is "fold",
    "snap-through", "stability change", "branch switch" or "failed"; ``message`` says what and
    what it means."""

    index: int
    kind: str
    message: str


@dataclasses.dataclass(frozen=True)
class Path:
    """The result of ``path``: one entry per requested pose.

    solutions: Solution per pose (None where no equilibrium was found).
    energy, stability: arrays (nan where failed); energy in the units of the input (J for SI);
      stability is the smallest eigenvalue of the restricted Hessian relative to the L2 norm of
      the perturbed fields (``stability_measure``; units B / L, > 0 stable, 0 at a fold).
    events: list of PathEvent.
    completed: whether every pose has an equilibrium.
    """

    scenes: list
    solutions: list
    energy: np.ndarray
    stability: np.ndarray
    events: list

    @property
    def completed(self) -> bool:
        return all(s is not None for s in self.solutions)


def stability_measure(sol: Solution) -> float:
    """Smallest eigenvalue of the Hessian on the constraint manifold relative to the L2 norm of
    the unknown fields (units B / L; see the module docstring): ``stats["stability_eigenvalue"]``,
    which the solver computes against ``problem.metric()`` (the splines' mass matrix) for the
    Darboux formulation and its planar reduction, and against the Euclidean norm of the unknowns
    for the local formulation."""
    return float(np.asarray(sol.stats["stability_eigenvalue"]))


def _fold_estimate(stab, i):
    """Where the stability measure extrapolates to zero, in pose indices, from the last two
    converged poses before ``i`` (near a fold lambda^2 is linear in the load parameter; the pose
    index stands for it, so the estimate assumes evenly spaced poses), or None."""
    if i < 2 or not (np.isfinite(stab[i - 1]) and np.isfinite(stab[i - 2])):
        return None
    a, b = stab[i - 2], stab[i - 1]
    if not (0 < b < a):
        return None
    return (i - 1) + b * b / (a * a - b * b)


def critical_mode(sol: Solution) -> np.ndarray:
    """The critical mode of an equilibrium: the eigenvector dz (free unknowns) of the smallest
    eigenvalue of the second variation on the constraint manifold relative to the fields' L2
    metric, min (dz^T H dz) / (dz^T M dz) over C dz = 0 (``stats["stability_eigenvalue"]``),
    computed on the host from the Solution's Hessian and clamp Jacobian."""
    import scipy.linalg

    problem = sol.meta.problem
    H = np.asarray(sol.hessian, float)
    C = np.asarray(sol.constraint_jacobian, float)
    M = np.asarray(problem.metric(), float)
    Z = scipy.linalg.null_space(C) if C.shape[0] else np.eye(H.shape[0])
    A = Z.T @ (0.5 * (H + H.T)) @ Z
    _, V = scipy.linalg.eigh(A, Z.T @ M @ Z)
    return Z @ V[:, 0]


# The displacement (units L) along the critical mode from which ``path(..., branch_switch=True)``
# solves again.
SWITCH_DISPLACEMENT = 1e-2


def _switched(sol: Solution, kw) -> Solution | None:
    """A stable equilibrium reached from the unstable ``sol`` displaced along its critical mode
    (either sign: the first that converges to a stable state), or None."""
    if sol.hessian is None or sol.constraint_jacobian is None:
        return None
    problem = sol.meta.problem
    data = scene_data(sol.scene)
    z = problem.compress(sol.control, data)
    dz = critical_mode(sol)
    move = float(problem.shape_change(z, jnp.asarray(dz), data))
    if not move > 0:
        return None
    for sign in (1.0, -1.0):
        zz = z + sign * SWITCH_DISPLACEMENT / move * jnp.asarray(dz)
        start = dataclasses.replace(sol, control=problem.expand(zz, data), hessian=None, constraint_jacobian=None,
                                    span_hessian=None)
        other = solve(sol.scene, init=start, **kw)
        if other.converged and bool(other.stats["stable"]):
            return other
    return None


def _crossing(prev: Solution, sol: Solution, i: int):
    """The stability measures (a, b) at step i - 1 and step i and, where they differ in sign, the
    step where their linear interpolation crosses zero (None otherwise, or at the first step)."""
    a, b = stability_measure(prev), stability_measure(sol)
    return a, b, (i - 1 + a / (a - b) if i > 0 and a * b < 0 else None)


def _shape_jump(a: Solution, b: Solution, n=101):
    L = float(np.asarray(a.scene.strip.length))
    xa = np.asarray(a.sample(n)[1])
    xb = np.asarray(b.sample(n)[1])
    return float(np.max(np.linalg.norm(xa - xb, axis=1))) / L


def path(scene: Scene, end_poses=None, *, distributed_loads=None, init: Solution | None = None, snap: bool = True,
         branch_switch: bool = False, model: Model | None = None, discretisation: Discretisation | None = None,
         tol=1e-10, progress=None) -> Path:
    """Follow the end clamp through ``end_poses`` (a sequence of Clamps) from ``scene``, or the
    distributed load through ``distributed_loads`` (a sequence of 3-vectors, force per unit
    length: a loading path); one of the two.

    The first step is solved from ``init`` (or from the default start); every later one from the
    previous equilibrium.  Where the stability eigenvalue changes sign between two converged
    steps (a bifurcation, or a fold passed on an unstable branch), a "stability change" event
    says so with the interpolated crossing.  ``branch_switch=True``: where the equilibrium loses
    its stability there (a bifurcation: the followed branch goes on, unstable), the strip is
    displaced along the critical mode (``critical_mode``, by 1e-2 L) and solved again from there;
    if that finds a stable equilibrium the path continues on it, with a "branch switch" event
    (its energy and its distance from the unstable one).  ``progress``: optional callable ``progress(i, n)``
    after each step (the CLI draws a progress bar with it).  Returns a ``Path``; never raises for
    a failed step (its entry is None and an event says why).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    if (end_poses is None) == (distributed_loads is None):
        raise InvalidSceneError("path follows either end_poses or distributed_loads; give one of the two")
    if scene.clips:
        return _clipped_path(scene, end_poses, distributed_loads, init=init, snap=snap, branch_switch=branch_switch,
                             model=model, discretisation=discretisation, tol=tol, progress=progress)
    if end_poses is not None:
        poses = list(end_poses)
        if not poses:
            raise InvalidSceneError("path needs at least one end pose")
        for i, p in enumerate(poses):
            if not isinstance(p, Clamp):
                raise TypeError(f"end pose {i} must be a jaxstrip.Clamp, got {type(p).__name__}")
        what, change = "end pose", lambda p: dict(end=p)  # noqa: E731  (keeps end_force: load control)
    else:
        poses = list(distributed_loads)
        if not poses:
            raise InvalidSceneError("path needs at least one distributed load")
        what, change = "distributed load", lambda q: dict(distributed_load=q)  # noqa: E731
    kw = dict(model=model, discretisation=discretisation, tol=tol, throw=False)
    scenes, sols, energy, stab, events = [], [], [], [], []
    prev = init
    for i, pose in enumerate(poses):
        try:
            sc = dataclasses.replace(scene, **change(pose))
        except InvalidSceneError as e:
            raise InvalidSceneError(f"{what} {i}: {e}") from None
        scenes.append(sc)
        sol = solve(sc, init=prev, **kw)
        if not sol.converged and prev is not None:
            lam = stability_measure(prev)
            before = "the start (init)" if i == 0 else f"pose {i - 1}"
            prev_stable = bool(prev.stats["stable"])
            if prev_stable:
                est = _fold_estimate(stab, i)
                where = "" if est is None else f" (its decrease extrapolates to zero at pose {est:.2f})"
                events.append(PathEvent(i, "fold", (
                    f"no equilibrium near the previous one at pose {i} ({sol.reason}); the stability "
                    f"eigenvalue was {lam:.3g} B/L at {before}{where}: the branch ends in a fold "
                    f"between {before} and pose {i}")))
            # A minimiser cannot follow an unstable equilibrium: leaving it is not a fold (its
            # branch may well continue) but the strip's own instability.
            why = ("" if prev_stable else f"; the equilibrium at {before} was not stable (stability "
                   f"eigenvalue {lam:.3g} B/L) and the minimiser leaves it")
            if snap:
                fresh = solve(sc, **kw)
                if fresh.converged:
                    jump = _shape_jump(prev, fresh)
                    events.append(PathEvent(i, "snap-through", (
                        f"snap-through at pose {i}: the strip jumps to another equilibrium "
                        f"(largest displacement {jump:.3g} L, energy {float(prev.energy):.6g} -> "
                        f"{float(fresh.energy):.6g}, units of the input){why}")))
                    sol = fresh
        if sol.converged and branch_switch and prev is not None and bool(prev.stats["stable"]) \
                and not bool(sol.stats["stable"]):
            other = _switched(sol, kw)
            if other is not None:
                a, b, x = _crossing(prev, sol, i)
                at = "" if x is None else f", crossing zero near step {x:.3f}"
                events.append(PathEvent(i, "branch switch", (
                    f"step {i}: the equilibrium followed from step {i - 1 if i else 'init'} is not stable (stability "
                    f"eigenvalue {a:.3g} -> {b:.3g} B/L{at}); displaced along its critical mode it settles on a "
                    f"stable branch (energy {float(sol.energy):.6g} -> {float(other.energy):.6g}, units of the input; "
                    f"largest displacement {_shape_jump(sol, other):.3g} L)")))
                sol = other
        if sol.converged:
            if prev is not None and bool(prev.stats["stable"]) != bool(sol.stats["stable"]):
                a, b, x = _crossing(prev, sol, i)
                at = "" if x is None else f"; it crosses zero near step {x:.3f} (linear interpolation)"
                events.append(PathEvent(i, "stability change", (
                    f"the equilibrium is {'stable' if bool(sol.stats['stable']) else 'not stable'} at "
                    f"step {i} and was {'stable' if bool(prev.stats['stable']) else 'not stable'} at "
                    f"{'the start (init)' if i == 0 else f'step {i - 1}'} (stability eigenvalue {a:.3g} -> "
                    f"{b:.3g} B/L{at})")))
            sols.append(sol)
            energy.append(float(np.asarray(sol.energy)))
            stab.append(stability_measure(sol))
            prev = sol
        else:
            events.append(PathEvent(i, "failed", f"pose {i}: {sol.reason}"))
            sols.append(None)
            energy.append(np.nan)
            stab.append(np.nan)
        if progress is not None:
            progress(i + 1, len(poses))
    return Path(scenes, sols, np.asarray(energy), np.asarray(stab), events)


def _clipped_path(scene, end_poses, distributed_loads, init=None, progress=None, **options) -> Path:
    """``path`` of a scene with clips, span by span: the end poses move the last span's end clamp
    (the other spans keep theirs: each is followed through its own unchanged pose), the
    distributed loads act on every span.  Step i's solution is the ClippedSolution of the spans'
    step-i equilibria (None where a span has none); its stability is the smallest of the spans';
    the spans' events are reported with their span."""
    if init is not None and (not isinstance(init, ClippedSolution) or len(init.spans) != len(scene.clips) + 1):
        raise InvalidSceneError(f"init must be the solution of a scene with the same clips ({len(scene.clips)})")
    spans = scene.spans()
    n = len(end_poses) if end_poses is not None else len(distributed_loads)
    paths = []
    for k, span in enumerate(spans):
        last = k == len(spans) - 1
        # (The progress is the last span's steps: the others are followed first.)
        kw = dict(options, init=None if init is None else init.spans[k], progress=progress if last else None)
        if end_poses is not None:
            paths.append(path(span, list(end_poses) if last else [span.end] * n, **kw))
        else:
            paths.append(path(span, distributed_loads=distributed_loads, **kw))
    scenes, sols, energy, stab = [], [], [], []
    for i in range(n):
        members = [p.solutions[i] for p in paths]
        sc = dataclasses.replace(scene, end=paths[-1].scenes[i].end, distributed_load=paths[0].scenes[i].distributed_load)
        scenes.append(sc)
        ok = all(m is not None for m in members)
        sols.append(ClippedSolution(sc, tuple(members)) if ok else None)
        energy.append(sum(float(np.asarray(m.energy)) for m in members) if ok else np.nan)
        stab.append(min(p.stability[i] for p in paths) if ok else np.nan)
    events = [PathEvent(e.index, e.kind, f"span {k}: {e.message}") for k, p in enumerate(paths) for e in p.events]
    return Path(scenes, sols, np.asarray(energy), np.asarray(stab), sorted(events, key=lambda e: e.index))


def interpolate_poses(start: Clamp, end: Clamp, steps: int):
    """``steps`` clamp poses from ``start`` (excluded) to ``end`` (included): positions linearly,
    frames along the rotation geodesic."""
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InvalidSceneError(f"steps must be a positive integer, got {steps!r}")
    ta, ea, _ = clamp_frame(jnp.asarray(start.tangent, float), jnp.asarray(start.width_direction, float))
    tb, eb, _ = clamp_frame(jnp.asarray(end.tangent, float), jnp.asarray(end.width_direction, float))
    pa, pb = jnp.asarray(start.position, float), jnp.asarray(end.position, float)
    out = []
    for k in range(1, steps + 1):
        p, t, e = interpolate_pose(pa, ta, ea, pb, tb, eb, k / steps)
        out.append(Clamp(np.asarray(p), np.asarray(t), np.asarray(e)))
    return out


def text_progress(stream=sys.stderr, width=30):
    """A progress callback drawing ``[#####.....] i/n`` on ``stream`` (one line, redrawn)."""
    def draw(i, n):
        k = int(round(width * i / n))
        stream.write(f"\r[{'#' * k}{'.' * (width - k)}] {i}/{n}")
        if i == n:
            stream.write("\n")
        stream.flush()
    return draw
