r"""Scenes with clips: the strip solved span by span.

A clip (``Clip``) holds the centre-line point, the tangent and the width direction at an interior
arc length, i.e. all six degrees of freedom of the strip's cross-section there.  The admissible
states of the clipped strip are then the products of the admissible states of its spans (each a
strip clamped at both ends, the last one free with ``end=None``), and its total potential is the
sum of theirs:

    Pi[strip] = sum_k Pi_k[span k],

so its equilibria are exactly the tuples of the spans' equilibria, its second variation is block
diagonal (stable if and only if every span is), and the clip's reaction on the strip is the sum of
the reactions of span k's end clamp and span k + 1's start clamp at the clip.  Each span is an
ordinary ``solve``: its own model choice, continuation, resolution estimate and implicit
derivatives; the derivatives in a clip's pose and arc length pass through the spans' clamps and
lengths.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._diagnostics import SolveStats
from ._geometry import normalise
from ._loads import distributed_load
from ._scene import Scene
from ._solution import Reaction, Reactions, SolveError, _Equilibrium
from ._solver import MESSAGES, RESULTS

__all__ = ["ClippedSolution", "solve_spans"]

# How the per-span diagnostics combine into the strip's: summed, smallest, largest, all / any.
_SUM = ("iterations", "continuation_stages", "homotopy_snaps", "solve_time_s", "potential", "refined_energy", "model_solves",
        "function_evaluations")
_MIN = ("regularity_margin", "stability_eigenvalue", "hessian_min_eigenvalue", "ribbon_convexity")
_MAX = ("max_constraint_violation", "developability", "geodesic_curvature", "stretch", "speed_deviation",
        "clamp_closure", "end_pose_error", "width_gauge", "reaction_error_estimate", "isometry_residual",
        "hessian_condition", "reduced_condition", "clamp_jacobian_condition", "discretisation_error_estimate",
        "width_term_estimate", "penalised_violation", "accuracy", "ribbon_twist_parameter")
_ALL = ("converged", "stable", "model_tol_met")
_ANY = ("singular",)


@dataclasses.dataclass(frozen=True)
class ClippedSolution(_Equilibrium):
    """The equilibrium of a scene with clips: one ``Solution`` per span (``spans``), read like a
    Solution of the whole strip.

    Attributes:
      scene: the scene that was solved; ``spans[k].scene`` is span k's (``Scene.spans()``).
      spans: the spans' Solutions, in order of arc length.
      energy: the bending energy of the strip (the sum over the spans).
      result, converged, reason: the first span's that failed, or success.
      reactions: ``start`` (span 0's), ``end`` (the last span's) and ``clips[i]``: the force and
        the moment (about the clip's point) that clip i exerts on the strip, the sum of the
        reactions of its two spans there.
      stats: the spans' diagnostics combined (a ``SolveStats``): iterations, times and the
        potential summed; residuals, error estimates and conditions the largest; the regularity
        margin and the stability eigenvalue the smallest (each span's in its own units B / l_k);
        ``stable`` when every span is; ``energy_error_estimate`` relative to the total energy;
        text fields the common value, or a list with one entry per span.
    """

    scene: Scene
    spans: tuple

    @property
    def energy(self):
        return sum(sol.energy for sol in self.spans)

    @property
    def result(self):
        r = self.spans[-1].result
        for sol in reversed(self.spans[:-1]):
            r = jnp.where(sol.result != 0, sol.result, r)
        return r

    @property
    def reason(self) -> str:
        r = np.asarray(self.result)
        if r.ndim:
            return [MESSAGES[RESULTS(int(x))] for x in r.ravel()]
        for k, sol in enumerate(self.spans):
            if np.any(np.asarray(sol.result) != 0):
                return f"span {k}: {sol.reason}"
        return MESSAGES[RESULTS(0)]

    @property
    def reactions(self) -> Reactions:
        sp = self.spans
        clips = tuple(Reaction(a.reactions.end.force + b.reactions.start.force,
                               a.reactions.end.moment + b.reactions.start.moment) for a, b in zip(sp[:-1], sp[1:]))
        return Reactions(sp[0].reactions.start, sp[-1].reactions.end, clips)

    @property
    def stats(self) -> SolveStats:
        per = [dict(sol.stats) for sol in self.spans]
        out = {}
        for name in per[0]:
            values = [p[name] for p in per]
            if name in _SUM:
                out[name] = sum(values)
            elif name in _MIN:
                out[name] = np.min(np.stack(values), axis=0)
            elif name in _MAX:
                out[name] = np.max(np.stack(values), axis=0)
            elif name in _ALL:
                out[name] = None if any(v is None for v in values) else np.all(np.stack(values), axis=0)
            elif name in _ANY:
                out[name] = None if any(v is None for v in values) else np.any(np.stack(values), axis=0)
            elif name == "energy_error_estimate":
                energies = np.stack([np.abs(np.asarray(sol.energy)) for sol in self.spans])
                # (An unstressed strip has zero energy on every span: then the largest estimate.)
                total = np.sum(energies, axis=0)
                weighted = np.sum(np.stack(values) * energies, axis=0) / np.where(total > 0, total, 1.0)
                out[name] = np.where(total > 0, weighted, np.max(np.stack(values), axis=0))
            else:
                same = all(_equal(v, values[0]) for v in values)
                out[name] = values[0] if same else list(values)
        out["potential"] = self._potential(out["potential"])
        out["converged"] = self.converged
        out["reason"] = None if isinstance(self.result, jax.core.Tracer) else self.reason
        return SolveStats(**out)

    def _potential(self, summed):
        """The strip's total potential from the spans': each span's loads do work relative to its
        own start point, the strip's relative to the strip's start (``Scene``), so the sum is
        corrected by the loads' resultants times the spans' start offsets."""
        start = self.scene.start
        p0, t0, e0 = start.position, normalise(start.tangent), normalise(start.width_direction)
        q = distributed_load(self.spans[0].scene)
        total = summed
        for sol in self.spans:
            sc = sol.scene
            force = jnp.zeros(3) if q is None else q * sc.strip.length
            if sc.end_force is not None:
                force = force + sc.end_force
            for pl in sc.point_loads:  # (inside the span, or at a free end)
                force = force + pl.force
                if pl.moment is not None:
                    # A moment's work -(M . e0) theta in a planar scene counts theta from the span's
                    # start tangent: add the turn phi of that tangent from the strip's start.
                    tk = normalise(sc.start.tangent)
                    phi = jnp.arctan2(-jnp.sum(jnp.cross(t0, tk) * e0, axis=-1), jnp.sum(t0 * tk, axis=-1))
                    total = total + jnp.sum(pl.moment * e0, axis=-1) * phi
            total = total - jnp.sum(force * (sc.start.position - p0), axis=-1)
        return total

    # ------------------------------------------------------------------ batches (sweep, vmap)
    def __len__(self):
        if np.ndim(self.result) == 0:
            raise TypeError("a single ClippedSolution has no length; batched ones (sweep, vmap) do")
        return int(np.shape(self.result)[0])

    def __getitem__(self, i):
        """Member i of a batched ClippedSolution (from ``sweep``) as an ordinary one: each span's
        member i, and the scene rebuilt from them (the member's strip and clamps)."""
        if np.ndim(self.result) == 0:
            raise TypeError("only a batched ClippedSolution (from sweep or jax.vmap) can be indexed")
        spans = tuple(sol[i] for sol in self.spans)
        first, last = spans[0].scene, spans[-1].scene
        scene = dataclasses.replace(self.scene, strip=dataclasses.replace(first.strip, length=self.scene.strip.length),
                                    start=first.start, end=last.end, distributed_load=first.distributed_load)
        return ClippedSolution(scene, spans)

    # ------------------------------------------------------------------ sampling
    def _shares(self, n):
        """How many of n samples each span takes (the clip points shared by neighbouring spans),
        in proportion to the spans' lengths, at least 2 each."""
        lengths = np.array([float(np.asarray(sol.scene.strip.length)) for sol in self.spans])
        K = len(lengths)
        if n < K + 1:
            raise ValueError(f"n = {n} samples cannot cover {K} spans: give n >= {K + 1}")
        inner = n - 1  # intervals between samples
        share = np.maximum(1, np.floor(inner * lengths / lengths.sum()).astype(int))
        while share.sum() < inner:
            share[np.argmax(lengths / share)] += 1
        while share.sum() > inner:
            share[np.argmax(np.where(share > 1, share / lengths, -np.inf))] -= 1
        return share + 1

    def _joined(self, per_span):
        """Concatenate the spans' sampled arrays, each span's first sample dropped after span 0
        (the clip's point, shared with the previous span)."""
        return [jnp.concatenate([a if k == 0 else a[1:] for k, a in enumerate(parts)]) for parts in zip(*per_span)]

    def _offsets(self):
        cuts = [0.0] + [c.arc_length for c in self.scene.clips]
        return cuts

    def sample(self, n: int = 101, *, allow_unconverged: bool = False):
        """(s, position, director) at n arc lengths along the whole strip (world units): each span
        sampled uniformly with a share of n in proportion to its length, the clips' points
        included (``Solution.sample`` on each span)."""
        self._check(allow_unconverged)
        per = []
        for sol, m, s0 in zip(self.spans, self._shares(n), self._offsets()):
            s, x, d = sol.sample(int(m), allow_unconverged=True)
            per.append((s + s0, x, d))
        return tuple(self._joined(per))

    def fields(self, n: int = 101, *, allow_unconverged: bool = False):
        """The fields of ``Solution.fields`` along the whole strip (the spans' samples joined as in
        ``sample``; the curvatures and the Bishop angle of each span are those of its own
        parametrisation: times l_k, sigma from 0 at each span's start)."""
        self._check(allow_unconverged)
        out = None
        for k, (sol, m, s0) in enumerate(zip(self.spans, self._shares(n), self._offsets())):
            f = dict(sol.fields(int(m), allow_unconverged=True))
            f["s"] = f["s"] + s0
            f = {key: (v if k == 0 else v[1:]) for key, v in f.items()}
            out = f if out is None else {key: jnp.concatenate([out[key], f[key]]) for key in out}
        return out


def _equal(a, b):
    try:
        return bool(np.all(np.asarray(a) == np.asarray(b)))
    except Exception:  # noqa: BLE001  (unlike values: not equal)
        return False


jax.tree_util.register_pytree_node(
    ClippedSolution, lambda c: ((c.scene, c.spans), None), lambda _, ch: ClippedSolution(*ch))


def solve_spans(scene: Scene, solve_one, init=None, throw: bool = True, **options) -> ClippedSolution:
    """Solve each span of a scene with clips by ``solve_one`` (``jaxstrip.solve``) with the same
    options; ``init`` a ClippedSolution with as many spans (each span warm-started from its own)."""
    spans = scene.spans()
    if init is not None:
        if not isinstance(init, ClippedSolution) or len(init.spans) != len(spans):
            raise ValueError(f"init must be the solution of a scene with the same clips ({len(spans) - 1}); got "
                             + (f"one with {len(init.spans) - 1} clips" if isinstance(init, ClippedSolution)
                                else "a Solution without clips"))
        inits = init.spans
    else:
        inits = (None,) * len(spans)
    sols = tuple(solve_one(sp, init=i, throw=False, **options) for sp, i in zip(spans, inits))
    out = ClippedSolution(scene, sols)
    if throw and not isinstance(out.result, jax.core.Tracer) and not out.converged:
        raise SolveError(out.reason)
    return out

