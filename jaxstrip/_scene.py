"""Scene description: the strip, its two clamps, and the static modelling choices.

``Strip``, ``Clamp`` and ``Scene`` are frozen dataclasses registered as JAX pytrees whose fields are
all array leaves, so a scene can be passed to jitted, vmapped and differentiated code and changing
a value never triggers recompilation.  ``Model`` and ``Discretisation`` are static (hashable)
choices: changing them compiles a new solver.

Units are the user's (SI recommended); jaxstrip only assumes they are consistent.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from ._geometry import rotation_matrix
from ._input import InvalidSceneError

# The solvers and each one's treatments of the clamp constraints (the first is the default).
METHODS = ("newton", "lbfgs", "ipopt")
CONSTRAINTS = {"newton": ("augmented_lagrangian", "penalty"), "lbfgs": ("augmented_lagrangian", "penalty"),
               "ipopt": ("exact", "penalty")}

__all__ = ["Strip", "Clamp", "Clip", "Scene", "Model", "Discretisation", "InvalidSceneError"]


# Clamps closer than (1 - TAUT_TOLERANCE) L: a strip that is (nearly) pulled taut is refused.
TAUT_TOLERANCE = 1e-9
# The smallest distance between two clips, relative to the strip's length.
CLIP_GAP = 1e-3


def _as_float(value, name, shape=()):
    """Convert Python/NumPy input to float64 NumPy; leave JAX arrays and tracers untouched."""
    if isinstance(value, jax.Array) or isinstance(value, jax.core.Tracer):
        return value
    if isinstance(value, (bool, np.bool_)):
        raise InvalidSceneError(f"{name} must be a number, got a boolean")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidSceneError(f"{name} must be a number, got {value!r}") from None
    if arr.shape != shape:
        raise InvalidSceneError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _scene_vector(value, name, hint=None):
    """A scene's 3-vector field as float64 (``_as_float``), refused in one line where it is not
    finite (concrete values only); ``hint`` says what the field is."""
    v = _as_float(value, f"scene {name}", (3,))
    if _concrete(v) and not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
        raise InvalidSceneError(f"scene {name} must be finite, got {np.asarray(v).tolist()}"
                                + (f" ({hint})" if hint else ""))
    return v


def _concrete(*values):
    """True when every value is a concrete numeric array we can validate on the host."""
    for v in values:
        if isinstance(v, jax.core.Tracer):
            return False
        if not isinstance(v, (np.ndarray, jax.Array, float, int)):
            return False
    return True


def _pytree_dataclass(cls):
    """Frozen dataclass registered as a pytree of its fields.

    Unflattening bypasses ``__init__`` so that JAX transformations (which rebuild the object with
    tracers, ``None`` or axis specs as leaves) never run the user-facing validation.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    static = tuple(getattr(cls, "_static_fields", ()))  # (fields kept as auxiliary data, not leaves)
    names = tuple(f.name for f in dataclasses.fields(cls) if f.name not in static)

    def flatten(obj):
        return tuple(getattr(obj, n) for n in names), tuple(getattr(obj, n) for n in static)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children):
            object.__setattr__(obj, n, c)
        for n, c in zip(static, aux or (None,) * len(static)):
            object.__setattr__(obj, n, c)
        return obj

    def flatten_with_keys(obj):
        return (tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in names),
                tuple(getattr(obj, n) for n in static))

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


@_pytree_dataclass
class Strip:
    """A flat, unstressed strip of uniform width and thickness.

    Args:
      length: centre-line length L (> 0).
      width: full width b = 2 w (> 0).  The Wunderlich model needs |w (d0' - kg (1 + d0^2))| < 1
        along the strip; for a curved band that means b |reference_curvature| < 2.
      thickness: full thickness h (> 0).
      youngs_modulus: E (> 0).
      poisson_ratio: nu in (-1, 0.5].
      reference_curvature: geodesic curvature kg0 of the flat centre line (1/length).  Positive
        means the flat centre line turns towards the width direction; 0 is a straight strip.
      density: mass per unit volume rho (>= 0; kg/m^3 for SI input), read only by
        ``Scene(gravity=...)``: the strip's weight per unit length is rho h b g.  0 (default): no
        mass.

    The plate bending stiffness is D = E h^3 / (12 (1 - nu^2)) and the strip's bending stiffness
    about its width axis B = D b.
    """

    length: np.ndarray
    width: np.ndarray
    thickness: np.ndarray
    youngs_modulus: np.ndarray
    poisson_ratio: np.ndarray
    reference_curvature: np.ndarray = 0.0
    density: np.ndarray = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _as_float(getattr(self, f.name), f.name))
        vals = [getattr(self, f.name) for f in dataclasses.fields(self)]
        if _concrete(*vals):
            self.validate()

    def validate(self):
        L, b, h, E, nu, k, rho = (float(np.asarray(getattr(self, f.name))) for f in dataclasses.fields(self))
        for name, v in zip(
            ["length", "width", "thickness", "youngs_modulus", "poisson_ratio", "reference_curvature", "density"],
            [L, b, h, E, nu, k, rho],
        ):
            if not np.isfinite(v):
                raise InvalidSceneError(f"strip {name} must be finite, got {v}")
        for name, v in [("length", L), ("width", b), ("thickness", h), ("youngs_modulus", E)]:
            if v <= 0:
                raise InvalidSceneError(f"strip {name} must be positive, got {v}")
        if rho < 0:
            raise InvalidSceneError(f"strip density must be >= 0 (mass per unit volume), got {rho}")
        if not (-1.0 < nu <= 0.5):
            raise InvalidSceneError(f"strip poisson_ratio must lie in (-1, 0.5], got {nu}")
        if 0.5 * b * abs(k) >= 1.0:
            raise InvalidSceneError(
                f"strip width {b} is beyond the regularity limit 2/|reference_curvature| = "
                f"{2.0 / abs(k):.6g} of the curved band (the flat annulus would reach its centre); "
                "use a narrower strip"
            )

    @property
    def bending_stiffness(self):
        """B = D b with D = E h^3 / (12 (1 - nu^2)) (force x length^2)."""
        D = self.youngs_modulus * self.thickness**3 / (12.0 * (1.0 - self.poisson_ratio**2))
        return D * self.width


@_pytree_dataclass
class Clamp:
    """A clamp at one end of the strip: it fixes the end point, the tangent and the width direction
    (hence the surface normal n = tangent x width_direction).

    ``tangent`` points along the strip from start to end at both clamps.  Both vectors are
    normalised; they must be orthogonal to within 1e-6 (cosine of their angle), after which the
    width direction is re-orthogonalised exactly against the tangent.  jaxstrip does not silently
    orthonormalise vectors that are not orthogonal: that would hide a wrong clamp.
    """

    position: np.ndarray
    tangent: np.ndarray
    width_direction: np.ndarray

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _as_float(getattr(self, f.name), f"clamp {f.name}", (3,)))
        vals = [getattr(self, f.name) for f in dataclasses.fields(self)]
        if _concrete(*vals):
            self.validate()

    def validate(self):
        p, t, e = (np.asarray(getattr(self, f.name), dtype=np.float64) for f in dataclasses.fields(self))
        for name, v in [("position", p), ("tangent", t), ("width_direction", e)]:
            if not np.all(np.isfinite(v)):
                raise InvalidSceneError(f"clamp {name} must be finite, got {v.tolist()}")
        for name, v in [("tangent", t), ("width_direction", e)]:
            if np.linalg.norm(v) < 1e-12:
                raise InvalidSceneError(f"clamp {name} has zero length; give a direction vector")
        c = abs(t @ e) / (np.linalg.norm(t) * np.linalg.norm(e))
        if c > 1e-6:
            raise InvalidSceneError(
                f"clamp tangent and width_direction are not orthogonal (cos angle = {c:.3g}); "
                "the width direction must be perpendicular to the tangent"
            )

    def moved(self, translation=None, rotation=None) -> "Clamp":
        """This clamp translated by ``translation`` (length units) and rotated about its own point
        by the rotation vector ``rotation`` (rad, world axes: the axis times the angle).

        Both may be traced arrays: design loops differentiate through this (the rotation is the
        exponential map, smooth at zero)."""
        p = jnp.asarray(self.position, float)
        t = jnp.asarray(self.tangent, float)
        e = jnp.asarray(self.width_direction, float)
        if translation is not None:
            p = p + jnp.asarray(translation, float)
        if rotation is not None:
            R = rotation_matrix(jnp.asarray(rotation, float))
            t, e = R @ t, R @ e
        return Clamp(p, t, e)


@_pytree_dataclass
class PointLoad:
    """A dead point force at arc length ``arc_length`` along the strip (force units, world axes).

    At a free end (``arc_length`` equal to the strip's length, with ``Scene(end=None)``) it is a
    load on the end pose.  Inside the strip (0 < arc_length < L) the internal force jumps by the
    load there and the curvature's slope with it: ``solve`` puts a knot of multiplicity
    ``degree`` at the load's arc length (``Discretisation.kinks``), so the fields may have a
    corner there, and adds the load's work F . (gamma(a) - start.position) to the total potential.
    Loads at one arc length add.  At a clamped end the clamp carries the load (refused), and so
    does a clip.  The arc length is static (it places a knot: a new value compiles anew, and
    solves are not differentiable in it); the force is an array leaf.

    ``moment`` (optional, a 3-vector, moment units: N m for SI input) adds a dead point moment at
    the same arc length: supported in planar scenes with the moment along the start clamp's width
    direction (normal to the bending plane), where it is conservative (its work is M . e theta(a)
    with theta the tangent's angle in the plane) and the planar reduction solves it; the curvature
    jumps at the moment, so the knot there has multiplicity ``degree + 1``
    (``Discretisation.jumps``).  A dead moment in 3D has no potential and is refused."""

    arc_length: float
    force: np.ndarray
    moment: np.ndarray | None = None
    # Whether the load acts at the free end rather than inside the strip, and its arc length as a
    # fraction of the strip's length: set by the Scene that holds it (None until then).
    at_end: bool | None = None
    fraction: float | None = None
    # The arc length, ``at_end`` and ``fraction`` are static (Python values, not pytree leaves):
    # they decide where the strip carries the load (a knot there, or the free end) inside jit and
    # vmap too.
    _static_fields = ("arc_length", "at_end", "fraction")

    def __post_init__(self):
        if isinstance(self.arc_length, jax.core.Tracer):
            raise InvalidSceneError("a point load's arc_length must be a concrete number (it places a knot); "
                                    "differentiate and vmap with respect to its force instead")
        a = np.asarray(self.arc_length, dtype=float)
        if a.shape != ():
            raise InvalidSceneError(f"point load arc_length must be a number, got shape {a.shape}")
        object.__setattr__(self, "arc_length", float(a))
        object.__setattr__(self, "force", _as_float(self.force, "point load force", (3,)))
        if self.moment is not None:
            object.__setattr__(self, "moment", _as_float(self.moment, "point load moment", (3,)))
            if _concrete(self.moment) and not np.all(np.isfinite(np.asarray(self.moment))):
                raise InvalidSceneError(f"point load moment must be finite, got {np.asarray(self.moment).tolist()}")
        if _concrete(self.force):
            if not np.isfinite(float(self.arc_length)) or not np.all(np.isfinite(np.asarray(self.force))):
                raise InvalidSceneError(f"point load arc_length and force must be finite, got "
                                        f"{float(self.arc_length)} and {np.asarray(self.force).tolist()}")


@_pytree_dataclass
class Clip:
    """An interior clamp at arc length ``arc_length`` (length units, 0 < arc_length < L): it holds
    the strip's centre-line point, tangent and width direction at that arc length to ``clamp``'s.

    A clip holds all six degrees of freedom, so the strip on either side of it is a strip clamped at
    both ends, and the spans are solved as such (``Scene.spans``); the clip's reaction is the sum
    of the two spans' reactions at it (``Solution.reactions.clips``).  ``arc_length`` is an array
    leaf: solves are differentiable in it (it sets the spans' lengths)."""

    arc_length: np.ndarray
    clamp: Clamp

    def __post_init__(self):
        object.__setattr__(self, "arc_length", _as_float(self.arc_length, "clip arc_length"))
        if not isinstance(self.clamp, Clamp):
            raise InvalidSceneError(f"a clip's clamp must be a jaxstrip.Clamp, got {type(self.clamp).__name__}")
        if _concrete(self.arc_length) and not np.isfinite(float(self.arc_length)):
            raise InvalidSceneError(f"clip arc_length must be finite, got {float(self.arc_length)}")


@_pytree_dataclass
class Scene:
    """A strip held by a clamp at each end: ``start`` at arc length 0, ``end`` at arc length L.

    ``end=None`` leaves the end at arc length L free (a cantilever): no end conditions, the
    natural boundary conditions there (no force, no moment), and the start clamp's reactions
    balance the loads.

    ``distributed_load`` (optional, a 3-vector, force per unit length: N/m for SI input) is a
    uniform dead load in world axes along the whole strip, for instance its weight
    rho g h b times the downward unit vector.  ``gravity`` (optional, a 3-vector, acceleration:
    m/s^2 for SI input, e.g. [0, 0, -9.81]) adds the strip's weight rho h b g from
    ``Strip(density=rho)``; with both, the loads add.  ``point_loads`` (optional, a sequence of
    ``PointLoad``) puts dead point forces inside the strip or at a free end (``end=None``); their
    work F . (gamma(a) - start.position) enters Pi.  The equilibrium is a stationary point of the total
    potential  Pi = E_bending - int_0^L q . (gamma(s) - start.position) ds  (with the end force's
    work below where both are given); ``sol.energy`` stays the bending energy and
    ``sol.stats["potential"]`` is Pi.  Like the clamps it is an array leaf: a new value does not
    recompile, and solves are differentiable in it and can be vmapped over it (whether there is
    a load at all, and whether the end is free, are static choices).

    ``clips`` (optional, a sequence of ``Clip`` at increasing interior arc lengths) hold the strip
    at interior points: the strip between consecutive holds (start, clips, end) is a span clamped
    at both ends (the last one free with ``end=None``), solved on its own (``spans()``).

    ``end_force`` (optional, a 3-vector, force units: N for SI input) puts the end clamp under load
    control: the clamp keeps its orientation (tangent and width direction) and its position across
    the force, i.e. it stays on the line through ``end.position`` along the force, and slides
    freely along that line under the dead force F.  The equilibrium is then a stationary point of
    the total potential  Pi = E_bending - F . (gamma(L) - start.position)  on the remaining
    conditions (five instead of six), and ``end.position``'s component along F is only the start
    guess.  ``None`` (default) is the ordinary clamp.  The force is an array leaf like every other
    field: changing its value (or its direction) does not recompile, and solves are
    differentiable in it and can be vmapped over it.
    """

    strip: Strip
    start: Clamp
    end: Clamp | None
    end_force: np.ndarray | None = None
    distributed_load: np.ndarray | None = None
    gravity: np.ndarray | None = None
    point_loads: tuple = ()
    clips: tuple = ()

    def __post_init__(self):
        loads = tuple(self.point_loads or ())
        object.__setattr__(self, "point_loads", loads)
        object.__setattr__(self, "clips", tuple(self.clips or ()))
        for i, pl in enumerate(loads):
            if not isinstance(pl, PointLoad):
                raise InvalidSceneError(f"point_loads[{i}] must be a jaxstrip.PointLoad, got {type(pl).__name__}")
        if loads and isinstance(self.strip, Strip):
            self._check_point_loads()
            if _concrete(self.strip.length):  # (where each load acts, fixed here for every transformation)
                L = float(np.asarray(self.strip.length))
                object.__setattr__(self, "point_loads", tuple(
                    dataclasses.replace(pl, at_end=(self.end is None and abs(pl.arc_length - L) <= 1e-12 * L
                                                    if pl.at_end is None else pl.at_end), fraction=pl.arc_length / L)
                    for pl in loads))
        if self.end is None and self.end_force is not None:
            raise InvalidSceneError("end_force puts an end clamp under load control and needs end=Clamp(...); a free end "
                                    "(end=None) takes no end_force")
        if self.distributed_load is not None:
            object.__setattr__(self, "distributed_load", _scene_vector(
                self.distributed_load, "distributed_load", "a force per unit length in world axes, e.g. [0, 0, -rho g h b]"))
        if self.gravity is not None:
            object.__setattr__(self, "gravity", _scene_vector(
                self.gravity, "gravity", "an acceleration in world axes, e.g. [0, 0, -9.81]"))
            if isinstance(self.strip, Strip) and _concrete(self.strip.density) and not float(self.strip.density) > 0:
                raise InvalidSceneError("scene gravity needs the strip's mass: give Strip(density=...) (mass per unit "
                                        "volume), or a load per unit length as distributed_load=")
        if self.end_force is not None:  # (with an end clamp: refused above at a free end)
            force = _scene_vector(self.end_force, "end_force")
            object.__setattr__(self, "end_force", force)
            if _concrete(force) and not np.linalg.norm(np.asarray(force, dtype=np.float64)) > 0:
                raise InvalidSceneError(
                    "scene end_force is zero: give a nonzero force (its direction is the line the "
                    "end clamp slides along), or end_force=None for an ordinary clamp")
        if self.clips:
            self._check_clips()
            return  # (each span is checked as a scene of its own: its clamps' distance)
        if self.end is None:
            return  # (a free end: nothing to reach)
        leaves = [self.strip.length, self.start.position, self.end.position]
        if self.end_force is not None:
            leaves.append(self.end_force)
        if isinstance(self.strip, Strip) and isinstance(self.start, Clamp) and isinstance(self.end, Clamp) and _concrete(*leaves):
            gap = np.asarray(self.end.position) - np.asarray(self.start.position)
            if self.end_force is not None:
                # Under load control only the distance across the force is prescribed: the end
                # slides along the line through end.position parallel to the force.
                a = np.asarray(self.end_force) / np.linalg.norm(np.asarray(self.end_force))
                gap = gap - (gap @ a) * a
            d = float(np.linalg.norm(gap))
            L = float(np.asarray(self.strip.length))
            apart = "apart" if self.end_force is None else "apart across the end force"
            if d > L * (1.0 + 1e-12):
                raise InvalidSceneError(
                    f"clamps are {d:.6g} {apart} but the strip is only {L:.6g} long; move them closer"
                )
            if d >= L * (1.0 - TAUT_TOLERANCE):
                # An inextensible strip one length long between points one length apart can only
                # be the straight segment: with other tangents there is no admissible strip, and
                # with tangents along the chord the tension is undetermined (any tension balances).
                raise InvalidSceneError(
                    f"clamps are {d:.6g} {apart} and the strip is {L:.6g} long: it would be pulled taut "
                    "(only the straight segment fits, with an undetermined tension); move the clamps closer"
                )

    def _check_point_loads(self):
        """Where the point loads may act: inside the strip, or at a free end (one line each)."""
        if not _concrete(self.strip.length):
            return  # (a traced length: checked where the scene is concrete)
        L = float(np.asarray(self.strip.length))
        clips = [float(np.asarray(c.arc_length)) for c in self.clips if isinstance(c, Clip) and _concrete(c.arc_length)]
        seen = []
        for i, pl in enumerate(self.point_loads):
            s = pl.arc_length
            if abs(s - L) <= 1e-12 * L:
                if self.end is not None:
                    raise InvalidSceneError(f"point_loads[{i}] is at the clamped end (arc length {s:.6g}): the clamp "
                                            "carries it; put it inside the strip, free the end (end=None), or use "
                                            "end_force for a clamp under load control")
                continue
            if not 0.0 < s < L:
                raise InvalidSceneError(f"point_loads[{i}] is at arc length {s:.6g}: a point load must lie inside the "
                                        f"strip (0 < arc_length < length = {L:.6g}) or at a free end")
            for j, c in enumerate(clips):
                if abs(s - c) <= CLIP_GAP * L:
                    raise InvalidSceneError(f"point_loads[{i}] at arc length {s:.6g} is at clips[{j}] ({c:.6g}): the "
                                            f"clip carries it; move the load at least {CLIP_GAP:g} L away from the clip")
            for j, t in seen:
                if s != t and abs(s - t) <= CLIP_GAP * L:
                    raise InvalidSceneError(f"point_loads[{j}] and point_loads[{i}] are {abs(s - t):.3g} apart (arc "
                                            f"lengths {t:.6g} and {s:.6g}): give loads at one point the same arc length "
                                            f"(they add), or put them at least {CLIP_GAP:g} L apart")
            seen.append((i, s))

    def _at_end(self, pl) -> bool:
        """Whether a point load acts at the free end (as its Scene found it)."""
        if self.end is not None:
            return False
        if pl.at_end is None:  # (a free-ended scene built on a traced length: where the load is is unknown)
            raise InvalidSceneError("point loads on a strip with a free end need a concrete strip length when the "
                                    "Scene is built (to tell the end from the inside); build the Scene outside "
                                    "jax.jit / jax.vmap, or differentiate with respect to other fields")
        return pl.at_end

    def tip_loads(self) -> tuple:
        """The point loads at the free end (``Scene(end=None)``)."""
        return tuple(pl for pl in self.point_loads if self._at_end(pl))

    def interior_point_loads(self) -> tuple:
        """The point loads inside the strip grouped by arc length, in increasing arc length:
        ((arc_length, force), ...) with the arc length a float and the forces of a group summed."""
        inner = [pl for pl in self.point_loads if not self._at_end(pl)]
        groups = {}
        for pl in inner:
            groups[pl.arc_length] = groups.get(pl.arc_length, 0.0) + jnp.asarray(pl.force, float)
        return tuple((s, groups[s]) for s in sorted(groups))

    def point_moments(self) -> tuple:
        """The point moments grouped by arc length, in increasing arc length: ((arc_length, moment),
        ...), a free end's at the strip's length."""
        groups = {}
        for pl in self.point_loads:
            if pl.moment is not None:
                groups[pl.arc_length] = groups.get(pl.arc_length, 0.0) + jnp.asarray(pl.moment, float)
        return tuple((s, groups[s]) for s in sorted(groups))

    def _check_clips(self):
        for i, c in enumerate(self.clips):
            if not isinstance(c, Clip):
                raise InvalidSceneError(f"clips[{i}] must be a jaxstrip.Clip, got {type(c).__name__}")
        if not (isinstance(self.strip, Strip) and _concrete(self.strip.length, *(c.arc_length for c in self.clips))):
            return
        L = float(np.asarray(self.strip.length))
        s = [float(np.asarray(c.arc_length)) for c in self.clips]
        for i, si in enumerate(s):
            if not 0.0 < si < L:
                raise InvalidSceneError(f"clips[{i}] is at arc length {si:.6g}: a clip must lie inside the strip, "
                                        f"0 < arc_length < length = {L:.6g} (the ends are start and end)")
            if i and abs(si - s[i - 1]) <= CLIP_GAP * L:
                raise InvalidSceneError(f"clips[{i - 1}] and clips[{i}] are at the same arc length ({s[i - 1]:.6g} and "
                                        f"{si:.6g}): give one clip per arc length, at least {CLIP_GAP:g} L apart")
            if i and si < s[i - 1]:
                raise InvalidSceneError(f"clips[{i - 1}] and clips[{i}] are at arc lengths {s[i - 1]:.6g} and {si:.6g}: "
                                        "give the clips in increasing order of arc length")
        self.spans()  # (each span must be a valid scene: clamps closer than its length)

    def spans(self) -> tuple:
        """The spans between the holds (start, clips in order, end) as scenes of their own: span k
        runs from the k-th hold to the next, with a strip of the same section and material whose
        length is the span's; the distributed load and gravity act on every span; the end force
        and the point loads at a free end on the last.  A scene without clips is its own one span.
        A span whose clamps cannot hold it (too far apart, taut) is refused with its arc lengths."""
        if not self.clips:
            return (self,)
        holds = [self.start] + [c.clamp for c in self.clips] + [self.end]
        cuts = [0.0] + [c.arc_length for c in self.clips] + [self.strip.length]
        inner = [pl for pl in self.point_loads if not self._at_end(pl)]
        if inner and not _concrete(*cuts):
            raise InvalidSceneError("interior point loads with clips need concrete arc lengths (they decide which span "
                                    "carries each load)")
        out = []
        for k in range(len(holds) - 1):
            length = cuts[k + 1] - cuts[k]
            last = k == len(holds) - 2
            a, b = (float(np.asarray(c)) for c in (cuts[k], cuts[k + 1])) if inner else (0.0, 0.0)
            mine = [PointLoad(pl.arc_length - a, pl.force, pl.moment, at_end=False) for pl in inner if a < pl.arc_length < b]
            if last:  # (the free end's loads: at the span's end, the span's length where it is concrete)
                end = float(np.asarray(length)) if _concrete(length) else None
                mine += [PointLoad(pl.arc_length if end is None else end, pl.force, pl.moment, at_end=True)
                         for pl in self.tip_loads()]
            try:
                strip = dataclasses.replace(self.strip, length=length)
                out.append(Scene(strip, holds[k], holds[k + 1], end_force=self.end_force if last else None,
                                 distributed_load=self.distributed_load, gravity=self.gravity,
                                 point_loads=tuple(mine)))
            except InvalidSceneError as e:
                if not _concrete(length):
                    raise
                a, b = (float(np.asarray(x)) for x in (cuts[k], cuts[k + 1]))
                raise InvalidSceneError(f"span {k} between arc lengths {a:.6g} and {b:.6g} "
                                        f"({'start' if k == 0 else f'clips[{k - 1}]'} to "
                                        f"{'end' if last else f'clips[{k}]'}): {e}") from None
        return tuple(out)


@dataclasses.dataclass(frozen=True)
class Model:
    """Static modelling choices.

    width_term: ``"wunderlich"`` uses V(x) = artanh(x)/x with x = w (d0' - kg (1 + d0^2)) (the
      exact integral across the width); ``"sadowsky"`` sets V = 1, the narrow-strip limit.
    clamp_ruling: ``"free"`` (default) leaves the ruling angle d0 free at the clamps (the natural
      boundary condition of the 1D Sadowsky and Wunderlich theory: the clamp holds the centre
      line's position and frame).  ``"fixed"`` pins d0 = 0 there, so that the clamped end edge is
      a ruling, as for a strip held across its whole width.  With d0 pinned, a twisted strip's
      equilibrium has a conical corner singularity at each clamp (the rulings fan out until they
      meet at the strip's edge, |w d0'| -> 1) that smooth splines do not resolve; 3D solves with
      ``"fixed"`` then fail or converge slowly (docs/choosing.md, Limitations).  Planar states
      have d0 = 0, so both give the same planar equilibria.
    formulation: ``"darboux"`` (default) takes the normal curvature and the ruling angle as the
      unknowns and integrates the Darboux frame, so every state is developable, isometric and
      inextensible by construction and only the second clamp is a constraint (``_darboux.py``);
      ``"planar"`` is the Darboux formulation restricted to planar states (d0 = 0, unknowns
      kappa_n only, closed-form end conditions: exactly the Euler elastica, ``_planar.py``); it
      needs a planar scene, and ``solve`` picks it by itself for concrete planar scenes when no
      model is given;
      ``"local"`` takes the centre line and a width vector field as unknowns with the isometry
      conditions as weak constraints (``_problem.py``; planar scenes only: its weak
      developability constraint is not stable in 3D, see docs/choosing.md, Limitations);
      ``"ribbon"`` is the regularised ribbon model of Audoly & Neukirch (2021): the normal
      curvature and the geodesic torsion are the unknowns (the Darboux frame integrated as for
      ``"darboux"``), the strip may stretch a little across its width, and the energy depends on
      the thickness and the Poisson ratio (``_ribbon_energy.py``).  It has no edge of regression
      and no singularity at a twisted inflection point (normal curvature zero under twist), where
      the developable model's rulings blow up; ``width_term`` does not apply, and the ruling
      condition at the clamps must be ``"free"`` (the clamp holds the frame, not the strain).
    """

    width_term: Literal["wunderlich", "sadowsky"] = "wunderlich"
    clamp_ruling: Literal["fixed", "free"] = "free"
    formulation: Literal["darboux", "planar", "local", "ribbon"] = "darboux"

    def __post_init__(self):
        if self.width_term not in ("wunderlich", "sadowsky"):
            raise InvalidSceneError(f"width_term must be 'wunderlich' or 'sadowsky', got {self.width_term!r}")
        if self.clamp_ruling not in ("fixed", "free"):
            raise InvalidSceneError(f"clamp_ruling must be 'fixed' or 'free', got {self.clamp_ruling!r}")
        if self.formulation not in ("darboux", "planar", "local", "ribbon"):
            raise InvalidSceneError(f"formulation must be 'darboux', 'planar', 'local' or 'ribbon', got {self.formulation!r}")
        if self.formulation == "ribbon" and self.clamp_ruling != "free":
            raise InvalidSceneError("the ribbon formulation has no rulings to pin at the clamps; use clamp_ruling='free'")


@dataclasses.dataclass(frozen=True)
class Discretisation:
    """Clamped B-splines with ``n_control`` control values per field, of degree ``degree``,
    integrated with ``n_gauss`` Gauss points per knot span.  Defaults come from the convergence
    study in docs/convergence.md.

    ``grading`` (0 <= g < 1; default 0: uniform knots) grades the knots towards both ends: the knot
    spans shrink to (1 - g) times the uniform span at the clamps and grow to (1 + g) times it in
    the middle (a smooth map: refinements stay nested and the B-spline convergence rate is kept),
    for a scene with a boundary layer at a clamp; on the examples uniform knots converge faster
    (docs/graded_knots.md).  ``kinks``: arc lengths / L where the knot has multiplicity
    ``degree``, so that the fields may have a corner there (``solve`` adds one at every interior
    point force); ``jumps``: multiplicity ``degree + 1``, so that they may jump (at every interior
    point moment).  ``extra_knots``: arc lengths / L of extra simple knots (the fields keep their
    full smoothness there), for local refinement where a solution varies fast at a known place;
    each takes one of the n_control - degree spans (add one control value per knot to keep the
    spans elsewhere).  Graded, extra knots and kinks: Darboux, ribbon and planar formulations.
    """

    n_control: int = 24
    degree: int = 5
    n_gauss: int = 6
    test_degree: int | None = None  # degree of the constraint test functions (None: degree)
    grading: float = 0.0
    kinks: tuple = ()
    jumps: tuple = ()
    extra_knots: tuple = ()

    def __post_init__(self):
        for name in ("n_control", "degree", "n_gauss") + (() if self.test_degree is None else ("test_degree",)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise InvalidSceneError(f"discretisation {name} must be an integer, got {v!r}")
        if self.degree < 3:
            raise InvalidSceneError(f"discretisation degree must be >= 3, got {self.degree}")
        if self.n_control < self.degree + 4:
            raise InvalidSceneError(
                f"discretisation n_control must be >= degree + 4 = {self.degree + 4}, got {self.n_control}"
            )
        if self.n_gauss < 2:
            raise InvalidSceneError(f"discretisation n_gauss must be >= 2, got {self.n_gauss}")
        g = self.grading
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) or not 0.0 <= float(g) < 1.0:
            raise InvalidSceneError(f"discretisation grading must be a number in [0, 1) (0: uniform knots), got {g!r}")
        object.__setattr__(self, "grading", float(g))
        for name in ("kinks", "jumps", "extra_knots"):
            v = tuple(float(k) for k in getattr(self, name))
            if any(not 0.0 < k < 1.0 for k in v) or any(b <= a for a, b in zip(v, v[1:])):
                raise InvalidSceneError(f"discretisation {name} must be increasing arc lengths / L in (0, 1), got {list(v)}")
            object.__setattr__(self, name, v)
        if set(self.kinks) & set(self.jumps):
            raise InvalidSceneError("discretisation kinks and jumps must be at different arc lengths (a jump is a kink too)")
        if set(self.extra_knots) & (set(self.kinks) | set(self.jumps)):
            raise InvalidSceneError("discretisation extra_knots must be at other arc lengths than its kinks and jumps "
                                    "(which are knots already)")
        K, J, X = len(self.kinks), len(self.jumps), len(self.extra_knots)
        need = self.degree + (self.degree - 1) * K + self.degree * J + K + J + X + 1
        if (K or J or X) and self.n_control < need:
            raise InvalidSceneError(f"discretisation n_control must be >= {need} for {K + J + X} break"
                                    f"{'s' if K + J + X > 1 else ''} in the knots (interior point loads, extra knots) "
                                    f"at degree {self.degree}, got {self.n_control}")
