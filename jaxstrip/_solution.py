"""The result of a solve: a pytree of arrays, so solves can be jitted, vmapped and differentiated."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import evaluate_basis, make_basis
from ._energy import local_values, point_quantities_batched
from ._geometry import normalise, safe_norm
from ._problem import Problem, SceneData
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
    start: Reaction
    end: Reaction


class _Meta:
    """Static part of a Solution (hashable): the discrete problem and the method used."""

    def __init__(self, problem: Problem, method: str, constraints: str, driver: str = "general"):
        # driver: "general" (_solver.run_solver) or "planar" (_planar.planar_equilibrium, the
        # planar reduction's own solver); not part of the identity (same equilibria).  A batched
        # Solution from ``sweep`` may hold a tuple, one driver per member.
        self.problem, self.method, self.constraints, self.driver = problem, method, constraints, driver

    def __hash__(self):
        return hash((id(self.problem), self.method, self.constraints))

    def __eq__(self, other):
        return isinstance(other, _Meta) and (self.problem, self.method, self.constraints) == (
            other.problem, other.method, other.constraints)


@dataclasses.dataclass(frozen=True)
class Solution:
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
      stats: dict of diagnostics: iterations, continuation stages, constraint violations
        (dimensionless), regularity margin, Hessian condition number, smallest Hessian
        eigenvalue, stability (``stability_eigenvalue``, ``stable``, ``singular``), wall time
        (``solve_time_s``), the model and discretisation.  The Hessian diagnostics
        (``HESSIAN_STATS``) of newton and lbfgs solves by the general driver are evaluated from
        ``hessian`` and ``constraint_jacobian`` when ``stats`` is first read (three dense
        eigenproblems in one compiled call, about 1 ms at the default discretisation, not in
        ``solve_time_s``; inside a JAX transformation where ``stats`` is read, and ``reason``
        is then None).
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
    def converged(self):
        r = self.result
        return bool(r == 0) if not isinstance(r, jax.core.Tracer) and jnp.ndim(r) == 0 else r == 0

    @property
    def reason(self) -> str:
        r = np.asarray(self.result)
        if r.ndim:
            return [MESSAGES[RESULTS(int(x))] for x in r.ravel()]
        return MESSAGES[RESULTS(int(r))]

    # The Hessian diagnostics (three dense eigenproblems and an SVD of the stored Hessian and
    # Jacobian): the general driver (newton, lbfgs) leaves them out of its compiled program,
    # where they took about half of the end-of-solve time of an incremental solve, and ``stats``
    # evaluates them on first access (the same function of the same matrices: the same numbers).
    HESSIAN_STATS = ("hessian_condition", "hessian_min_eigenvalue", "stability_eigenvalue", "reduced_condition",
                     "clamp_jacobian_condition", "stable", "singular")

    def _hessian_stats(self) -> dict:
        if any(k not in self.diagnostics for k in self.HESSIAN_STATS) and self.hessian is not None:
            cached = self.__dict__.get("_hessian_stats_cache")
            if cached is None:
                from ._solve import solution_hessian_stats

                cached = solution_hessian_stats(self)
                # (Kept unless traced: a Solution that outlives a trace must not hold its tracers.)
                if not any(isinstance(v, jax.core.Tracer) for v in cached.values()):
                    object.__setattr__(self, "_hessian_stats_cache", cached)
            return cached
        return {}

    @property
    def stats(self) -> dict:
        out = {k: v for k, v in self.diagnostics.items()}
        out.update(self._hessian_stats())
        out.update(method=self.meta.method, constraints=self.meta.constraints,
                   formulation=self.meta.problem.formulation,
                   driver=list(self.meta.driver) if isinstance(self.meta.driver, tuple) else self.meta.driver,
                   width_term=self.meta.problem.model.width_term,
                   clamp_ruling=self.meta.problem.model.clamp_ruling,
                   load_control=bool(getattr(self.meta.problem, "loaded", False)),
                   n_control=self.meta.problem.disc.n_control, degree=self.meta.problem.disc.degree,
                   n_gauss=self.meta.problem.disc.n_gauss, converged=self.converged,
                   # (No message inside a JAX transformation: the result code is traced there.)
                   reason=None if isinstance(self.result, jax.core.Tracer) else self.reason)
        if "ipopt_status" in out and np.ndim(out["ipopt_status"]) == 0:
            from ._ipopt import IPOPT_STATUS

            out["ipopt_message"] = IPOPT_STATUS.get(int(out["ipopt_status"]), "unknown IPOPT status")
        return out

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
            member = dataclasses.replace(member, meta=_Meta(m.problem, m.method, m.constraints, m.driver[i]))
        return member

    # ------------------------------------------------------------------ sampling
    def sample(self, n: int = 101, *, allow_unconverged: bool = False):
        """(s, position, director) at n uniform arc lengths s in [0, L] (world units).

        position and director have shape (n, 3); the director d = d0 t + e is the ruling
        direction, scaled so that its component normal to the tangent has unit length.  Raises
        SolveError for a failed solve unless ``allow_unconverged``.
        """
        self._check(allow_unconverged)
        return _sample(self, n)

    def surface(self, n_length: int = 101, n_width: int = 5, *, allow_unconverged: bool = False):
        """Surface points (n_length, n_width, 3) at uniform arc length and uniform width
        coordinate v in [-b/2, b/2] along the rulings: phi(s, v) = gamma(s) + v d(s)."""
        s, x, d = self.sample(n_length, allow_unconverged=allow_unconverged)
        b = self.scene.strip.width
        v = jnp.linspace(-0.5, 0.5, n_width) * b
        return s, v, x[:, None, :] + v[None, :, None] * d[:, None, :]

    def fields(self, n: int = 101, *, allow_unconverged: bool = False):
        """Fields at n uniform arc lengths: dict with s (world units); kappa_n, kappa_g, tau_g
        (times L, dimensionless), d0, the Bishop angle sigma of the width direction (rad,
        sigma' = tau_g, sigma(0) = 0), the regularity variable x; the bending energy density per
        unit length (energy / length); the largest principal curvature across the width,
        ``max_curvature`` (1 / length), and the bending stress there, ``bending_stress``
        (E h kappa / (2 (1 - nu^2)), units of E)."""
        self._check(allow_unconverged)
        return _fields(self, n)

    def _check(self, allow_unconverged):
        if not allow_unconverged and not isinstance(self.result, jax.core.Tracer):
            if not bool(np.all(np.asarray(self.result) == 0)):
                raise SolveError(f"no equilibrium to evaluate: {self.reason}")


def _solution_flatten(sol):
    children = (sol.scene, sol.control, sol.multipliers, sol.penalty, sol.result, sol.energy,
                sol.reactions, sol.diagnostics, sol.hessian, sol.constraint_jacobian, sol.span_hessian)
    return children, sol.meta


def _solution_unflatten(meta, children):
    *head, H, C, HS = children
    return Solution(*head, meta, H, C, HS)


jax.tree_util.register_pytree_node(Solution, _solution_flatten, _solution_unflatten)


# ---------------------------------------------------------------------------------------------
# evaluation along the solved curve


def _curve_eval(problem: Problem, control, u):
    """Local values (len(u), 14) and positions at traced parameters u."""
    G, E, d0 = control
    B0 = evaluate_basis(problem.basis, u, 0)
    B1 = evaluate_basis(problem.basis, u, 1)
    B2 = evaluate_basis(problem.basis, u, 2)
    return local_values((B0, B1, B2), G, E, d0), B0 @ G


def _arc_length_table(problem: Problem, control):
    """Cumulative arc length at the knots (element boundaries), 16-point Gauss per element."""
    b = problem.basis
    fine = make_basis(b.n, b.degree, 16)
    G = control[0]
    speed = safe_norm(jnp.asarray(fine.values[1]) @ G)
    per_elem = (jnp.asarray(fine.weight) * speed).reshape(b.n_elem, 16).sum(axis=1)
    return jnp.concatenate([jnp.zeros(1), jnp.cumsum(per_elem)])


def _arc_length(problem: Problem, control, table, u):
    b = problem.basis
    G = control[0]
    h = 1.0 / b.n_elem
    e = jnp.clip(jnp.floor(u / h).astype(int), 0, b.n_elem - 1)
    left = e * h
    xg, wg = np.polynomial.legendre.leggauss(16)
    nodes = left[:, None] + (u - left)[:, None] * 0.5 * (jnp.asarray(xg)[None, :] + 1.0)
    B1 = evaluate_basis(b, nodes, 1)  # (m, 16, n)
    speed = safe_norm(B1 @ G)
    return table[e] + 0.5 * (u - left) * (speed @ jnp.asarray(wg))


def _uniform_parameters(problem: Problem, control, n):
    """Parameters u_i with arc length s(u_i) = i / (n - 1) * s(1) (Newton on s(u))."""
    table = _arc_length_table(problem, control)
    total = table[-1]
    target = jnp.linspace(0.0, 1.0, n) * total
    G = control[0]
    u = jnp.linspace(0.0, 1.0, n)
    for _ in range(4):
        s = _arc_length(problem, control, table, u)
        speed = safe_norm(evaluate_basis(problem.basis, u, 1) @ G)
        u = jnp.clip(u - (s - target) / speed, 0.0, 1.0)
    return u, target


def _darboux_eval(sol: Solution, n: int):
    problem = sol.meta.problem
    data = scene_data(sol.scene)
    s = jnp.linspace(0.0, 1.0, n)
    return s, problem.evaluate(sol.control, data, s)


@functools.partial(jax.jit, static_argnums=1)
def _sample(sol: Solution, n: int):
    problem = sol.meta.problem
    L = sol.scene.strip.length
    if problem.formulation in ("darboux", "planar"):
        s, ev = _darboux_eval(sol, n)
        return s * L, sol.scene.start.position + L * ev["position"], ev["director"]
    u, s = _uniform_parameters(problem, sol.control, n)
    v, x = _curve_eval(problem, sol.control, u)
    t = normalise(v[:, 0:3])
    E = v[:, 6:9]
    e = normalise(E - jnp.sum(E * t, 1, keepdims=True) * t)
    d = v[:, 12:13] * t + e
    return s * L, sol.scene.start.position + L * x, d


@functools.partial(jax.jit, static_argnums=1)
def _fields(sol: Solution, n: int):
    problem = sol.meta.problem
    L = sol.scene.strip.length
    data = scene_data(sol.scene)
    B = sol.scene.strip.bending_stiffness
    if problem.formulation in ("darboux", "planar"):
        s, ev = _darboux_eval(sol, n)
        out = dict(s=s * L, kappa_n=ev["kappa_n"], kappa_g=ev["kappa_g"], tau_g=ev["tau_g"], d0=ev["d0"],
                   energy_density=ev["energy_density"] * B / L**2, regularity=ev["regularity"],
                   sigma=_bishop_angle(problem, sol.control, s))
        return dict(out, **_stress(sol.scene.strip, out))
    u, s = _uniform_parameters(problem, sol.control, n)
    v, _ = _curve_eval(problem, sol.control, u)
    pq = point_quantities_batched(v, data.wbar, data.kg0, problem.model.width_term)
    B = sol.scene.strip.bending_stiffness
    # energy per unit u -> per unit arc length: divide by the speed; B / L^2 per unit length.
    # sigma' = tau_g: cumulative trapezoid on the sample grid for the local formulation.
    tg = pq["tg"]
    sigma = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (tg[1:] + tg[:-1]) * jnp.diff(s / s[-1]))])
    out = dict(s=s * L, kappa_n=pq["kn"], kappa_g=pq["kg"], tau_g=pq["tg"], d0=v[:, 12],
               energy_density=pq["energy"] / pq["speed"] * B / L**2, regularity=pq["x"], sigma=sigma)
    return dict(out, **_stress(sol.scene.strip, out))


def _bishop_angle(problem, control, s):
    """sigma(s) = int_0^s tau_g: the angle of the width direction in the relatively parallel
    (Bishop) frame started with m2(0) = e(0) (e = -sin sigma m1 + cos sigma m2, sigma' = tau_g).
    tau_g = -d0 kappa_n is a product of splines: 8-point Gauss-Legendre on each sample interval
    (exact to round-off for the default degree)."""
    from ._basis import evaluate_basis

    k, a = control
    xg, wg = np.polynomial.legendre.leggauss(8)
    h = jnp.diff(s)
    nodes = s[:-1, None] + 0.5 * h[:, None] * (jnp.asarray(xg)[None, :] + 1.0)
    B0 = evaluate_basis(problem.basis, nodes.ravel(), 0)
    tg = (-(B0 @ a) * (B0 @ k)).reshape(nodes.shape)
    per = 0.5 * h * (tg @ jnp.asarray(wg))
    return jnp.concatenate([jnp.zeros(1), jnp.cumsum(per)])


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


def scene_data(scene: Scene) -> SceneData:
    """Dimensionless SceneData: lengths / L with the start clamp at the origin."""
    from ._geometry import clamp_frame

    L = jnp.asarray(scene.strip.length, dtype=float)
    t0, e0, _ = clamp_frame(jnp.asarray(scene.start.tangent, float), jnp.asarray(scene.start.width_direction, float))
    t1, e1, _ = clamp_frame(jnp.asarray(scene.end.tangent, float), jnp.asarray(scene.end.width_direction, float))
    p0 = jnp.asarray(scene.start.position, float)
    p1 = (jnp.asarray(scene.end.position, float) - p0) / L
    if scene.end_force is None:
        f1 = a1 = jnp.zeros(3)
    else:
        force = jnp.asarray(scene.end_force, float)
        f1 = force * L**2 / scene.strip.bending_stiffness
        a1 = normalise(force)
    return SceneData(
        wbar=0.5 * jnp.asarray(scene.strip.width, float) / L,
        kg0=jnp.asarray(scene.strip.reference_curvature, float) * L,
        p0=jnp.zeros(3), t0=t0, e0=e0, p1=p1, t1=t1, e1=e1, f1=f1, a1=a1,
    )
