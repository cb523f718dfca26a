r"""Loads along the strip: which a discrete problem carries, and the potential of a uniform dead load.

A uniform dead load q (force per unit length, world axes; dimensionless q L^3 / B in the scene
data) does the work  W = int_0^1 q . gamma(s) ds  on the centre line gamma (lengths / L), and the
equilibrium is a stationary point of the total potential  Pi = Xi - W  (with the end force's work
where the end clamp is under load control).  With the start clamp at p0,

    int_0^1 gamma ds  =  p0 + int_0^1 (1 - s) t(s) ds          (integration by parts),

which the planar reduction evaluates in closed form from theta(s); the Darboux formulation
integrates gamma itself (``load_points``: Gauss-Legendre points on every integration step,
where the frame integration's partial Magnus steps give the pose to its own order).

A free end (``Scene(end=None)``) has no end conditions: the Ritz method's natural boundary
conditions at s = 1 (no force, no moment) hold in the limit of refinement, like the free ruling
angle's at the clamps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._input import InvalidSceneError

__all__ = ["Loads", "NO_LOADS", "loads_of", "load_points", "LOAD_GAUSS", "distributed_load", "point_kinks", "moment_points"]

# Gauss-Legendre points per integration step of the distributed load's work (Darboux
# formulation): gamma is smooth within a step (a spline's Magnus integral), so 4 points
# integrate it to the frame integration's own accuracy.
LOAD_GAUSS = 4


@dataclasses.dataclass(frozen=True)
class Loads:
    """Which loads a discrete problem carries: static, part of its settings (a new value of a load
    does not recompile; a load where there was none, or a free end, does).

    free_end: the end at s = 1 is free (``Scene(end=None)``): no end conditions.
    distributed: a uniform dead load along the strip (``Scene(distributed_load=...)`` or the
      weight, ``Scene(gravity=...)``).
    tip: dead point forces at the free end (``Scene(point_loads=...)``).
    points: the arc lengths / L inside the strip that carry dead point forces, increasing (each
      also a kink of the discretisation, ``Discretisation.kinks``: a new position compiles anew).
    """

    free_end: bool = False
    distributed: bool = False
    tip: bool = False
    points: tuple = ()
    moments: tuple = ()

    @property
    def any(self) -> bool:
        return self.free_end or self.distributed or self.tip or bool(self.points) or bool(self.moments)


NO_LOADS = Loads()


def loads_of(scene) -> Loads:
    """The static load layout of a scene."""
    return Loads(free_end=scene.end is None, distributed=scene.distributed_load is not None or scene.gravity is not None,
                 tip=bool(scene.tip_loads()), points=point_kinks(scene), moments=moment_points(scene))


def moment_points(scene) -> tuple:
    """The arc lengths / L of the scene's point moments (a free end's at 1)."""
    arcs = {a for a, _ in scene.point_moments()}
    if not arcs:
        return ()
    return tuple(sorted({min(_fraction(scene, pl), 1.0) for pl in scene.point_loads
                         if pl.moment is not None and pl.arc_length in arcs}))


def _fraction(scene, pl) -> float:
    """A point load's arc length / L: as its Scene found it (concrete length), else refused."""
    if pl.fraction is not None:
        return pl.fraction
    if isinstance(scene.strip.length, jax.core.Tracer):
        raise InvalidSceneError("point loads inside the strip need a concrete strip length (their arc lengths / L place "
                                "knots); do not sweep, vmap or differentiate the length of a strip with point loads")
    return pl.arc_length / float(np.asarray(scene.strip.length))


def point_kinks(scene) -> tuple:
    """The arc lengths / L of the scene's interior point loads (the knots of multiplicity p
    that ``solve`` puts there)."""
    arcs = {a for a, _ in scene.interior_point_loads()}
    return tuple(sorted({_fraction(scene, pl) for pl in scene.point_loads
                         if not scene._at_end(pl) and pl.arc_length in arcs}))


def distributed_load(scene):
    """The scene's uniform load per unit length (3,), ``distributed_load`` plus the strip's weight
    rho h b g under ``gravity``; None without either."""
    q, g = scene.distributed_load, scene.gravity
    if g is not None:
        st = scene.strip
        w = st.density * st.thickness * st.width * jnp.asarray(g, float)
        q = w if q is None else jnp.asarray(q, float) + w
    return q


def load_points(steps, per_step: int = LOAD_GAUSS) -> tuple[np.ndarray, np.ndarray]:
    """Arc lengths (n_steps * per_step,) and weights of Gauss-Legendre quadrature on each
    integration step: ``steps`` the number of equal steps of [0, 1] (an int), or the steps' start
    points (N + 1,), the last at 1 (steps of unequal length)."""
    x, w = np.polynomial.legendre.leggauss(per_step)
    if np.ndim(steps) == 0:
        h = 1.0 / steps
        s = (np.arange(steps)[:, None] + 0.5 * (x[None, :] + 1.0)) * h
        return s.ravel(), np.broadcast_to(0.5 * h * w, (steps, per_step)).ravel().copy()
    starts = np.asarray(steps, float)
    h = np.diff(starts)
    s = starts[:-1, None] + 0.5 * h[:, None] * (x[None, :] + 1.0)
    return s.ravel(), (0.5 * h[:, None] * w[None, :]).ravel()
