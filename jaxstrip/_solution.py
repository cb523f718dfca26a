"""The result of a solve: a pytree of arrays, so solves can be jitted, vmapped and differentiated."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._diagnostics import HESSIAN_STATS, SolveStats, solution_hessian_stats
from ._ipopt import IPOPT_STATUS
from ._problem import Problem, scene_data
from ._scene import Scene
from ._solver import MESSAGES, RESULTS

__all__ = ["Solution", "Reaction", "Reactions", "SolveError"]


class SolveError(RuntimeError):
    """Raised by ``solve(..., throw=True)`` when the solve did not converge."""


def _register(cls, meta=()):
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    data = [n for n in names if n not in meta]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))


@_register
class Reaction:
    """Force and moment that a clamp exerts on the strip: the derivatives of the equilibrium
    energy with respect to the clamp's position (force, N for SI input) and to a rotation of the
    clamp about its own point (moment, N m), in world axes."""

    force: jax.Array
    moment: jax.Array


@_register
class Reactions:
    """The reactions of the holds on the strip: ``start``, ``end`` (zero at a free end) and, for a
    scene with clips, one Reaction per clip in ``clips`` (the sum of its two spans' reactions)."""

    start: Reaction
    end: Reaction
    clips: tuple = ()


class _Meta:
    """Static part of a Solution (hashable): the discrete problem and the method used."""

    def __init__(self, problem: Problem, method: str, constraints: str, driver: str = "general",
                 model_reason: str | None = None):
        # driver: "general" (_solver.run_solver) or "planar" (_planar.planar_equilibrium, the
        # planar reduction's own solver); not part of the identity (same equilibria).  A batched
        # Solution from ``sweep`` may hold a tuple, one driver per member.  model_reason: why the
        # model was chosen (``_plan.choose_model``).
        self.problem, self.method, self.constraints, self.driver = problem, method, constraints, driver
        self.model_reason = model_reason

    def with_reason(self, model_reason):
        return _Meta(self.problem, self.method, self.constraints, self.driver, model_reason)

    def key(self):
        """What identifies how a Solution was solved: the problem's settings (not the problem
        object: the factories rebuild equal problems after their caches evict) and the method."""
        return (self.problem.settings, self.method, self.constraints)

    def __hash__(self):
        return hash(self.key())

    def __eq__(self, other):
        return isinstance(other, _Meta) and self.key() == other.key()


class _Equilibrium:
    """What a Solution and a ClippedSolution (``_clips``) share, from their ``result``, ``reason``,
    ``scene`` and ``sample``: whether they converged, the refusal to evaluate a failed solve, and
    the surface along the rulings."""

    @property
    def converged(self):
        r = self.result
        return bool(r == 0) if not isinstance(r, jax.core.Tracer) and jnp.ndim(r) == 0 else r == 0

    def surface(self, n_length: int = 101, n_width: int = 5, *, allow_unconverged: bool = False):
        """Surface points (n_length, n_width, 3) at the arc lengths of ``sample`` and uniform width
        coordinate v in [-b/2, b/2] along the rulings: phi(s, v) = gamma(s) + v d(s)."""
        s, x, d = self.sample(n_length, allow_unconverged=allow_unconverged)
        b = self.scene.strip.width
        v = jnp.linspace(-0.5, 0.5, n_width) * b
        return s, v, x[:, None, :] + v[None, :, None] * d[:, None, :]

    def _check(self, allow_unconverged):
        if not allow_unconverged and not isinstance(self.result, jax.core.Tracer):
            if not bool(np.all(np.asarray(self.result) == 0)):
                raise SolveError(f"no equilibrium to evaluate: {self.reason}")


@dataclasses.dataclass(frozen=True)
class Solution(_Equilibrium):
    """An equilibrium (or a failed attempt: check ``converged``).

    Batched Solutions (from ``sweep`` or ``jax.vmap``) have a leading batch axis on every array;
    ``solution[i]`` is member i.

    Attributes:
      scene: the Scene that was solved.
      energy: bending energy (units of the input: J for SI), including the faint ruling
        regularisation of the discrete functional (relative 1e-11 on the examples), so that the
        reactions are its exact derivatives.
      result: a ``RESULTS`` code; ``reason`` gives the message.
      reactions: ``.start`` and ``.end``, each a Reaction (force, moment).
      stats: the diagnostics of the solve, a ``SolveStats`` record with the same fields on every
        route (iterations, continuation stages, constraint residuals, regularity margin,
        stability, conditioning, wall time, the model and discretisation; NaN or None where a
        field does not apply), read as attributes or as a mapping (``stats["stable"]``).  The
        Hessian diagnostics (``HESSIAN_STATS``) of newton and lbfgs solves by the general driver
        are evaluated from ``hessian`` and ``constraint_jacobian`` when ``stats`` is first read
        (three dense eigenproblems in one compiled call, about 1 ms at the default
        discretisation, not in ``solve_time_s``), once per Solution; inside a JAX transformation
        where ``stats`` is read, and ``reason`` is then None.
      hessian, constraint_jacobian: the Hessian of the augmented Lagrangian in the free unknowns
        and the clamp-constraint Jacobian at the solution (not differentiated).
    """

    scene: Scene
    control: tuple  # (G, E, d0): dimensionless control values, start clamp at the origin
    multipliers: jax.Array
    penalty: jax.Array
    result: jax.Array
    energy: jax.Array
    reactions: Reactions
    diagnostics: dict
    meta: _Meta
    # Second-order data at the solution (not differentiated): the Hessian of the augmented
    # Lagrangian in the free unknowns and the clamp-constraint Jacobian; stability analysis and
    # the implicit derivatives use them.
    hessian: jax.Array = None
    constraint_jacobian: jax.Array = None
    # The same Hessian in its structure (``_structured.SpanHessian``) where the solve kept it so
    # (many control values): a warm start from this Solution starts from it.
    span_hessian: object = None

    @property
    def reason(self) -> str:
        r = np.asarray(self.result)
        if r.ndim:
            return [MESSAGES[RESULTS(int(x))] for x in r.ravel()]
        message = MESSAGES[RESULTS(int(r))]
        convexity = self.diagnostics.get("ribbon_convexity")
        if int(r) == int(RESULTS.unresolved) and convexity is not None and float(convexity) < 0:
            message += (f"; the ribbon density is not convex where this answer crosses it (at s = "
                        f"{float(self.diagnostics['ribbon_convexity_at']):.3g} L, lambda |tau_g| = "
                        f"{float(self.diagnostics['ribbon_twist_parameter']):.3g}): there the one-dimensional "
                        "models have no mesh-independent answer (the ridge has no length scale in them: the discrete "
                        "answers keep changing under refinement), so more control values will not resolve it; a "
                        "narrower or thicker strip, or a plate model, is needed")
        return message

    HESSIAN_STATS = HESSIAN_STATS

    def _hessian_stats(self) -> dict:
        """The Hessian diagnostics that the solve left to be evaluated from the stored Hessian
        and Jacobian (``_diagnostics.HESSIAN_STATS``), or nothing when it reported them."""
        if self.hessian is None or all(k in self.diagnostics for k in HESSIAN_STATS):
            return {}
        return solution_hessian_stats(self.meta.problem, self.hessian, self.constraint_jacobian,
                                      jnp.ndim(self.result) == 1)

    @property
    def stats(self) -> SolveStats:
        """The diagnostics of the solve (``SolveStats``): a typed record, also read as a mapping
        (``stats["stable"]``)."""
        problem = self.meta.problem
        out = dict(self.diagnostics)
        out.update(self._hessian_stats())
        traced = isinstance(self.result, jax.core.Tracer)
        out.update(method=self.meta.method, constraints=self.meta.constraints,
                   formulation=problem.formulation, model_reason=self.meta.model_reason,
                   driver=list(self.meta.driver) if isinstance(self.meta.driver, tuple) else self.meta.driver,
                   width_term=problem.model.width_term, clamp_ruling=problem.model.clamp_ruling,
                   load_control=bool(problem.loaded), n_control=problem.disc.n_control,
                   degree=problem.disc.degree, n_gauss=problem.disc.n_gauss, converged=self.converged,
                   # (No message inside a JAX transformation: the result code is traced there.)
                   reason=None if traced else self.reason)
        if "ipopt_status" in out and np.ndim(out["ipopt_status"]) == 0 and not traced:
            out["ipopt_message"] = IPOPT_STATUS.get(int(out["ipopt_status"]), "unknown IPOPT status")
        return SolveStats(**out)

    def __len__(self):
        if np.ndim(self.result) == 0:
            raise TypeError("a single Solution has no length; batched Solutions (sweep, vmap) do")
        return int(np.shape(self.result)[0])

    def __getitem__(self, i):
        """Member i of a batched Solution (from ``sweep`` or ``jax.vmap``) as an ordinary one."""
        if np.ndim(self.result) == 0:
            raise TypeError("only a batched Solution (from sweep or jax.vmap) can be indexed")
        n = len(self)
        if not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise IndexError(f"member index {i!r} out of range for a batch of {n}")
        member = jax.tree_util.tree_map(lambda x: x[i], self)
        if isinstance(self.meta.driver, tuple):  # one driver per member (sweep)
            m = self.meta
            member = dataclasses.replace(member, meta=_Meta(m.problem, m.method, m.constraints, m.driver[i],
                                                            m.model_reason))
        return member

    # ------------------------------------------------------------------ sampling
    def sample(self, n: int = 101, *, allow_unconverged: bool = False):
        """(s, position, director) at n uniform arc lengths s in [0, L] (world units).

        position and director have shape (n, 3); the director d = d0 t + e is the ruling
        direction, scaled so that its component normal to the tangent has unit length.  Raises
        SolveError for a failed solve unless ``allow_unconverged``.
        """
        self._check(allow_unconverged)
        out = _along(self, _fractions(n))
        return tuple(_first({k: out[k] for k in ("s", "position", "director")}, n).values())

    def fields(self, n: int = 101, *, allow_unconverged: bool = False):
        """Fields at n uniform arc lengths: dict with s (world units); kappa_n, kappa_g, tau_g
        (times L, dimensionless), d0, the Bishop angle sigma of the width direction (rad,
        sigma' = tau_g, sigma(0) = 0), the regularity variable x; the bending energy density per
        unit length (energy / length); the largest principal curvature across the width,
        ``max_curvature`` (1 / length), and the bending stress there, ``bending_stress``
        (E h kappa / (2 (1 - nu^2)), units of E); the Darboux frame: ``tangent``, ``width_direction``
        and the surface ``normal`` (n, 3), unit vectors in world axes."""
        self._check(allow_unconverged)
        out = _first(_along(self, _fractions(n)), n)
        return {k: v for k, v in out.items() if k not in ("position", "director")}



def _solution_flatten(sol):
    children = (sol.scene, sol.control, sol.multipliers, sol.penalty, sol.result, sol.energy,
                sol.reactions, sol.diagnostics, sol.hessian, sol.constraint_jacobian, sol.span_hessian)
    return children, sol.meta


def _solution_unflatten(meta, children):
    *head, H, C, HS = children
    return Solution(*head, meta, H, C, HS)


jax.tree_util.register_pytree_node(Solution, _solution_flatten, _solution_unflatten)


# ---------------------------------------------------------------------------------------------
# evaluation along the solved curve (the formulation's ``evaluate_along``)

# The fewest points one evaluation program computes: ``sample(n)`` and ``fields(n)`` evaluate
# at n points padded to the next power of two at least this large, so that one compiled
# program per formulation serves every n up to it (a program costs seconds to compile; a call
# of the compiled one, about 2 ms: experiments/after_first_solve.py).
MIN_POINTS = 128


def _fractions(n) -> np.ndarray:
    """n uniform fractions i / (n - 1) of the arc length, padded with 1.0 (zero-length
    intervals, which add nothing to the Bishop angle's integral) to ``MIN_POINTS`` or the next
    power of two above n."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the number of points must be a positive integer, got {n!r}")
    n = int(n)
    t = np.ones(max(MIN_POINTS, 1 << (n - 1).bit_length()))
    t[:n] = np.linspace(0.0, 1.0, n)
    return t


def _first(fields: dict, n: int) -> dict:
    """The first n points of the padded evaluation: on the host for concrete arrays (an eager
    slice would compile a small program for every new n), as a slice inside a transformation."""
    if any(isinstance(v, jax.core.Tracer) for v in fields.values()):
        return {k: v[:n] for k, v in fields.items()}
    return {k: jax.device_put(np.asarray(v)[:n]) for k, v in fields.items()}


@jax.jit
def _along(sol: Solution, t):
    """Positions, directors and fields at the fractions t of the arc length (world units)."""
    L = sol.scene.strip.length
    B = sol.scene.strip.bending_stiffness
    s, ev = sol.meta.problem.evaluate_along(sol.control, scene_data(sol.scene), t)
    out = dict(s=s * L, kappa_n=ev["kappa_n"], kappa_g=ev["kappa_g"], tau_g=ev["tau_g"], d0=ev["d0"],
               energy_density=ev["energy_density"] * B / L**2, regularity=ev["regularity"], sigma=ev["sigma"],
               tangent=ev["frame"][:, :, 0], width_direction=ev["frame"][:, :, 1], normal=ev["frame"][:, :, 2])
    return dict(out, **_stress(sol.scene.strip, out), position=sol.scene.start.position + L * ev["position"],
                director=ev["director"])


def _stress(strip, f):
    """Largest principal curvature across the width and the bending stress there.

    On the developable surface phi(s, v) = gamma + v d the one non-zero principal curvature is
    kappa_n (1 + d0^2) / (1 - v (d0' - kg (1 + d0^2))), largest at the edge where the rulings
    converge: kappa_max = |kappa_n| (1 + d0^2) / (1 - |x|) with the regularity variable x.  The
    surface stress of a plate in cylindrical bending is sigma = E h kappa / (2 (1 - nu^2)).
    """
    L = strip.length
    kmax = jnp.abs(f["kappa_n"]) * (1.0 + f["d0"] ** 2) / (1.0 - jnp.abs(f["regularity"])) / L
    sigma = strip.youngs_modulus * strip.thickness / (2.0 * (1.0 - strip.poisson_ratio**2)) * kmax
    return dict(max_curvature=kmax, bending_stress=sigma)


