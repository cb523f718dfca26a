r"""The planar reduction: a straight strip bent in its own normal plane is exactly the elastica.

When both clamps lie in the plane spanned by the start tangent t_0 and the start normal
eta_0 = t_0 x e_0, both width directions equal e_0 and the strip is straight when flat
(kappa_g^o = 0), the strip can stay in that plane: d_0 = 0, tau_g = 0, kappa_g = 0, the regularity
variable x = w (d_0' - kappa_g (1 + d_0^2)) vanishes, V(0) = 1 for either width term, and the
Darboux functional reduces to the Euler elastica

    Xi = (1/2) \int_0^1 kappa^2 ds   (units B / L),   t(s) = cos(theta) t_0 + sin(theta) eta_0,
    theta(s) = \int_0^s kappa,

with the three end conditions (in units of L and rad)

    \int_0^1 cos(theta) ds = X,   \int_0^1 sin(theta) ds = Z,   sin(theta(1) - theta_end) = 0,

X, Z the end position in the start clamp's (t_0, eta_0) axes and theta_end the end tangent's angle.
Under load control (an in-plane end force f, ``loaded``) the two position conditions become the
one across f, and the functional is Xi - f . gamma(1).
The last condition is the in-plane component of the Darboux formulation's rotational end condition
(the vee of the rotation mismatch is sin of the angle about the width axis), so both formulations
have the same discrete equilibria on the same spline space of kappa = kappa_n.

The unknowns are the n control values of kappa (the Darboux kappa_n; d0 = 0 is not an unknown), and
theta and the end position are evaluated in closed form from an integrated-basis table instead of
the Magnus integration of the frame: the problem has n unknowns and three constraints, against 2n
and six.  The class reuses the Darboux problem for everything else (energy, sampling, fields,
diagnostics), so a Solution of the planar reduction is an ordinary Darboux Solution with d0 = 0.

Only in-plane perturbations are represented: the stability eigenvalue of a planar-reduction
solve says nothing about out-of-plane (twisting) instabilities; solve with ``Model()`` (the full
model) for those.  ``js.solve`` selects the reduction automatically only for concrete (not
traced) planar scenes with the default method, so that derivatives with respect to out-of-plane
scene parameters always come from the full model.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import _design, gauss_rule
from ._darboux import (MIN_PREBEND, DarbouxProblem, augmented_objective, intrinsic_ipopt_nlp, loop_penalty,
                       make_darboux_problem, merit_scale)
from ._loads import NO_LOADS, Loads
from ._problem import equal_by_settings
from ._resolution import ISOMETRY_TOLERANCE
from ._linalg import kkt_dense_solve
from ._solver import RESULTS, Root, Stepper, follow, interpolate_data, kkt_root_iteration
from ._scene import Discretisation, Model

__all__ = ["PlanarProblem", "make_planar_problem", "is_planar", "planar_equilibrium"]

# Gauss points per knot span of the end-position integrals (cos and sin of a polynomial of degree
# p + 1): with 10 points the end position of uniform arcs up to kappa L = 4 pi is exact to
# round-off (1e-16; checked against sin(c)/c, (1 - cos c)/c).
N_QUAD = 10
# ... and of the independent check of the end pose (``end_pose_error``).
N_CHECK = 30
# Tolerance of the planarity test, relative (positions / L, unit vectors).
PLANAR_TOL = 1e-12


def is_planar(scene) -> bool:
    """Whether a concrete scene is planar in the sense of this module (host-side NumPy: it decides
    which model a solve uses, before anything is compiled or dispatched)."""

    def frame(clamp):  # as _geometry.clamp_frame
        t = np.asarray(clamp.tangent, float)
        t = t / np.linalg.norm(t)
        e = np.asarray(clamp.width_direction, float)
        e = e - np.dot(e, t) * t
        return t, e / np.linalg.norm(e)

    t0, e0 = frame(scene.start)
    off = 0.0
    if scene.end is not None:  # (a free end leaves the plane only under an out-of-plane load)
        t1, e1 = frame(scene.end)
        d = (np.asarray(scene.end.position, float) - np.asarray(scene.start.position, float)) / float(scene.strip.length)
        off = max(abs(float(np.dot(d, e0))), abs(float(np.dot(t1, e0))), float(np.max(np.abs(e1 - e0))))
    # Every load must lie in the plane too: an end force (load control), a distributed load, the
    # weight, point forces.
    forces = [scene.end_force, scene.distributed_load, scene.gravity] + [pl.force for pl in scene.point_loads]
    for force in forces:
        if force is not None and np.linalg.norm(np.asarray(force, float)) > 0:
            force = np.asarray(force, float)
            off = max(off, abs(float(np.dot(force, e0))) / float(np.linalg.norm(force)))
    # Point moments along the width direction (the plane's normal) only.
    for pl in scene.point_loads:
        if pl.moment is not None and np.linalg.norm(np.asarray(pl.moment, float)) > 0:
            m = np.asarray(pl.moment, float)
            off = max(off, float(np.linalg.norm(m - np.dot(m, e0) * e0)) / float(np.linalg.norm(m)))
    return bool(off <= PLANAR_TOL and float(scene.strip.reference_curvature) == 0.0 and np.all(np.isfinite(t0)))


@equal_by_settings
@dataclasses.dataclass(frozen=True, eq=False)
class PlanarProblem:
    """The Darboux problem restricted to planar states (d0 = 0): unknowns kappa only, end
    conditions and their derivatives in closed form.  What planar states share with spatial ones
    (the bending energy, the evaluation along the arc length, a warm start's placement) comes
    from the Darboux problem of the same discretisation, ``darboux``."""

    darboux: DarbouxProblem  # the full model of the same discretisation (clamp_ruling "free")
    disc: Discretisation
    model: Model
    n_free: int
    n_constraints: int
    groups: np.ndarray
    loaded: bool
    quad_integral: np.ndarray  # (Q, n): int_0^{s_q} N_i ds at the quadrature points
    quad_weight: np.ndarray  # (Q,)
    end_integral: np.ndarray  # (n,): int_0^1 N_i ds
    mass: np.ndarray  # (n, n): int_0^1 N_i N_j ds (Gauss, exact): Xi = z^T M z / 2
    check_integral: np.ndarray  # as quad_integral on N_CHECK points per span (end_pose_error)
    check_weight: np.ndarray
    # The loads along the strip and a free end (``_loads.Loads``); the distributed load's work
    # uses the quadrature weights times (1 - s_q): int_0^1 gamma = p0 + int_0^1 (1 - s) t ds.
    loads: Loads = NO_LOADS
    load_weight: np.ndarray | None = None
    # The interior point loads' positions gamma(s_k) = p0 + int_0^{s_k} t ds: the quadrature
    # weights of the points below each load's arc length (K, Q) (a kink: a knot span boundary).
    point_weight: np.ndarray | None = None
    # The point moments' tangent angles theta(a_k) = int_0^{a_k} kappa ds: (Km, n) (a_k a jump of the
    # knots, or the free end).
    moment_integral: np.ndarray | None = None

    formulation = "planar"
    solve_start = True  # the start arc is an exact equilibrium
    dual_safeguard = False  # (three end conditions with a full-rank Jacobian)
    supports_structured = False
    supports_exact_start = False
    # (Nor the predictor's gradients without integrating: they are for the six spatial conditions.)
    supports_pose_predictor = False

    @property
    def evaluates_from_constraints(self):
        return not (self.loads.distributed or self.loads.tip or self.loads.points or self.loads.moments)  # (the loads' work)
    intrinsic = True
    # (Isometric exactly: the sampled surface is the Darboux one with d0 = 0.)
    isometry_tolerance = ISOMETRY_TOLERANCE

    @property
    def settings(self):
        return (self.formulation, self.disc, self.model, self.loaded, self.loads)

    @property
    def n(self):
        return self.disc.n_control

    @property
    def basis(self):
        return self.darboux.basis

    @property
    def merit_scale(self):
        return merit_scale(self.loaded)

    def constraint_weights(self):
        return jnp.ones(self.n_constraints)

    def metric(self):
        return self.mass  # unknowns: kappa only

    def reaction_objective(self, z, data, lam, mu):
        """The objective as a function of the scene data at fixed unknowns: the reduction's end
        conditions are closed forms, differentiated directly."""
        return lambda d: self.objective(z, d, lam, mu)

    def diagnostics(self, z, data):
        """The planar reduction's state is isometric and developable by construction: d0 = 0 (a
        cylinder with rulings along the width direction), kappa_g = 0 and t = (cos theta, sin
        theta) of unit length, so the pointwise residuals vanish identically and only the end
        conditions are left to report.  (``Solution.sample`` integrates the same theta with the
        Darboux formulation's Magnus method, to 1e-12.)"""
        zero = jnp.zeros((), z.dtype)
        return dict(stretch=zero, speed_deviation=zero, developability=zero, geodesic_curvature=zero,
                    clamp_closure=jnp.max(jnp.abs(self.constraints(z, data)), initial=0.0),
                    end_pose_error=self.end_pose_error(z, data),
                    regularity_margin=jnp.ones((), z.dtype))

    # ------------------------------------------------------------------ the functional
    def _full(self, z):
        """The Darboux problem's unknowns of the planar state z: (kappa, d0 = 0)."""
        return self.darboux.compress(self.expand(z))

    def bending_energy(self, z, data):
        """The bending energy of the planar state (the Darboux problem's at d0 = 0), units B / L."""
        return self.darboux.bending_energy(self._full(z), data)

    def energy(self, z, data):
        # (d0 = 0: the ruling regularisation of the full model vanishes.)
        return self.bending_energy(z, data) + jnp.zeros((), z.dtype)

    def regular(self, z, data):
        return jnp.asarray(True)  # x = 0 everywhere: no edge of regression

    def objective(self, z, data, lam, mu):
        return self.objective_and_constraints(z, data, lam, mu)[0]

    def objective_and_constraints(self, z, data, lam, mu):
        c, load = self.end_values(z, data)
        return self.objective_from(z, data, lam, mu, c, load), c

    def objective_from(self, z, data, lam, mu, c, load=None):
        load = jnp.zeros((), z.dtype) if load is None else load
        return augmented_objective(self.energy(z, data), load, lam, mu, c, self.regular(z, data))

    def lagrangian(self, z, data, lam):
        return self.energy(z, data) + self.load_potential(z, data) + jnp.dot(lam, self.constraints(z, data))

    def hessian_and_jacobian(self, z, data, lam, mu):
        """For the general driver: autodiff of the reduction's own small functional."""
        H = jax.hessian(self.lagrangian)(z, data, lam)
        C = jax.jacrev(self.constraints)(z, data)
        return H + mu * (C.T @ C), C

    def hessian(self, z, data, lam, mu):
        return self.hessian_and_jacobian(z, data, lam, mu)[0]

    def derivatives(self, z, data, lam, mu):
        """Gradient, constraints, Hessian and Jacobian by autodiff of the reduction's own small
        functional."""
        g = jax.grad(self.objective)(z, data, lam, mu)
        H, C = self.hessian_and_jacobian(z, data, lam, mu)
        return g, self.constraints(z, data), H, C


    # ------------------------------------------------------------------ IPOPT's NLP
    def ipopt_nlp(self, constraints: str):
        """IPOPT's NLP (``_darboux.intrinsic_ipopt_nlp``), with autodiff second derivatives of the
        closed-form end conditions (three: forward mode)."""
        return intrinsic_ipopt_nlp(self, constraints, None, False)

    def ipopt_start(self, data, init_control, default_start, uniform_start):
        """IPOPT's start: init's unknowns, or the Newton solver's start state (``default_start``)."""
        return default_start(data)[0] if init_control is None else self.compress(init_control, data)

    def ipopt_solution(self, x, mult, data, constraints):
        """The unknowns and the multipliers (the solver's convention) of IPOPT's end point."""
        return x, mult / self.constraint_weights()

    # ------------------------------------------------------------------ evaluation and warm starts
    def evaluate_along(self, control, data, t):
        return self.darboux.evaluate_along(control, data, t)

    def warm_start_state(self, init, data, old, shift, ratio):
        return self.darboux.warm_start_state(init, data, old, shift, ratio)

    def end_values(self, z, data):
        return self.constraints(z, data), self.load_potential(z, data)

    def expand(self, z, data=None):
        return z, jnp.zeros_like(z)

    def compress(self, control, data=None):
        return control[0]

    def _plane(self, data):
        eta0 = jnp.cross(data.t0, data.e0)
        d = data.p1 - data.p0
        X, Z = jnp.dot(d, data.t0), jnp.dot(d, eta0)
        theta_end = jnp.arctan2(jnp.dot(data.t1, eta0), jnp.dot(data.t1, data.t0))
        return X, Z, theta_end

    def _end(self, z):
        """End position (X1, Z1) in the start clamp's (t0, eta0) axes and end angle theta(1)."""
        theta = jnp.asarray(self.quad_integral) @ z
        w = jnp.asarray(self.quad_weight)
        return jnp.dot(w, jnp.cos(theta)), jnp.dot(w, jnp.sin(theta)), jnp.dot(jnp.asarray(self.end_integral), z)

    def constraints(self, z, data):
        if self.loads.free_end:  # (no end conditions)
            return jnp.zeros((0,), z.dtype)
        X, Z, theta_end = self._plane(data)
        X1, Z1, theta1 = self._end(z)
        if self.loaded:
            # Load control: the end stays on the line through (X, Z) along the force's in-plane
            # direction (ax, az): one position condition, across it.
            eta0 = jnp.cross(data.t0, data.e0)
            ax, az = jnp.dot(data.a1, data.t0), jnp.dot(data.a1, eta0)
            return jnp.stack([ax * (Z1 - Z) - az * (X1 - X), jnp.sin(theta1 - theta_end)])
        return jnp.stack([X1 - X, Z1 - Z, jnp.sin(theta1 - theta_end)])

    def load_potential(self, z, data):
        """-f . gamma(1), with gamma(1) = p0 + X1 t0 + Z1 eta0 (see ``DarbouxProblem``), of the end
        force under load control or of the point forces at a free end, and the distributed load's
        -q . int_0^1 gamma ds (``_loads.py``: closed form in theta, int gamma = p0 + int (1 - s) t ds)."""
        out = jnp.zeros((), z.dtype)
        eta0 = jnp.cross(data.t0, data.e0)
        if self.loaded or self.loads.tip:  # (one or the other: a clamped end or a free one)
            X1, Z1, _ = self._end(z)
            out = out - jnp.dot(data.f1 if self.loaded else data.tip, data.p0 + X1 * data.t0 + Z1 * eta0)
        if self.loads.distributed:
            theta = jnp.asarray(self.quad_integral) @ z
            v = jnp.asarray(self.load_weight)
            centroid = data.p0 + jnp.dot(v, jnp.cos(theta)) * data.t0 + jnp.dot(v, jnp.sin(theta)) * eta0
            out = out - jnp.dot(data.q, centroid)
        if self.loads.points:
            theta = jnp.asarray(self.quad_integral) @ z
            W = jnp.asarray(self.point_weight)
            X, Z = W @ jnp.cos(theta), W @ jnp.sin(theta)  # (K,): gamma(s_k) - p0 in (t0, eta0)
            out = out - jnp.sum(data.points * (data.p0 + X[:, None] * data.t0 + Z[:, None] * eta0))
        if self.loads.moments:
            # theta turns t0 towards eta0 = t0 x e0, a rotation about -e0: a moment M does the work
            # -(M . e0) theta(a).
            theta_at = jnp.asarray(self.moment_integral) @ z  # (Km,)
            out = out + jnp.sum((data.moments @ data.e0) * theta_at)
        return out

    def kkt_terms(self, z, lam, data, hessian=True):
        """Closed forms of what the KKT Newton step needs, O(Q n^2) with Q quadrature points:
        the gradient of the Lagrangian  g = M z + C^T lam,  the end conditions c, their Jacobian C
        (3, n) and (if ``hessian``) the Hessian of the Lagrangian  H = M + sum_i lam_i c_i''.

        With theta = I z (I: the integrated basis at the quadrature points, w the weights, e the
        integrated basis at s = 1, a = e . z - theta_end):
          c = (w . cos theta - X, w . sin theta - Z, sin a),
          C = (-(w sin theta)^T I, (w cos theta)^T I, cos(a) e),
          H = M - I^T diag(w (lam_1 cos theta + lam_2 sin theta)) I - lam_3 sin(a) e e^T.
        (Checked against autodiff of ``energy`` and ``constraints`` in tests/test_planar_reduction.py.)"""
        X, Z, theta_end = self._plane(data)
        Iq, w = jnp.asarray(self.quad_integral), jnp.asarray(self.quad_weight)
        e, M = jnp.asarray(self.end_integral), jnp.asarray(self.mass)
        theta = Iq @ z
        cs, sn = jnp.cos(theta), jnp.sin(theta)
        a = jnp.dot(e, z) - theta_end
        c = jnp.stack([jnp.dot(w, cs) - X, jnp.dot(w, sn) - Z, jnp.sin(a)])
        # (One product for both rows: on CPU each small dot has a fixed cost of about 20 us.)
        C = jnp.concatenate([(jnp.stack([-(w * sn), w * cs]) @ Iq), (jnp.cos(a) * e)[None]])
        g = M @ z + C.T @ lam
        if not hessian:
            return g, c, C
        # (Written I^T (v I), not (I^T v) I: XLA on a CPU fuses cos and sin into the transposed
        # operand of the second form and recomputes them for every output entry, 3x slower.)
        v = w * (lam[0] * cs + lam[1] * sn)
        H = M - Iq.T @ (v[:, None] * Iq) - lam[2] * jnp.sin(a) * jnp.outer(e, e)
        return g, c, C, H

    def end_pose_error(self, z, data):
        """How far the strip's end is from the end clamp, independently of the end conditions:
        the position by a quadrature N_CHECK / N_QUAD times finer (units L; across the force line
        under load control) and the end tangent's angle to the clamp's without the sine (rad).
        It catches a quadrature too coarse for the curvature and an end tangent turned by pi, both
        of which satisfy the end conditions."""
        if self.loads.free_end:
            return jnp.zeros((), z.dtype)
        X, Z, theta_end = self._plane(data)
        theta = jnp.asarray(self.check_integral) @ z
        w = jnp.asarray(self.check_weight)
        dX, dZ = jnp.dot(w, jnp.cos(theta)) - X, jnp.dot(w, jnp.sin(theta)) - Z
        if self.loaded:
            eta0 = jnp.cross(data.t0, data.e0)
            pos = jnp.abs(jnp.dot(data.a1, data.t0) * dZ - jnp.dot(data.a1, eta0) * dX)
        else:
            pos = jnp.sqrt(dX * dX + dZ * dZ)
        a = jnp.dot(jnp.asarray(self.end_integral), z) - theta_end
        return jnp.maximum(pos, jnp.abs(jnp.arctan2(jnp.sin(a), jnp.cos(a))))

    def _span_sums(self, values):
        """Cumulative quadrature over whole spans: (n_elem + 1, ...) integrals from 0 to each knot."""
        w = jnp.asarray(self.quad_weight)
        per = (w[:, None] * values).reshape(self.basis.n_elem, N_QUAD, -1).sum(axis=1)
        return jnp.concatenate([jnp.zeros((1, per.shape[1]), per.dtype), jnp.cumsum(per, axis=0)])

    def _knot_positions(self, z):
        """Centre line at the knots in the start clamp's (t0, eta0) axes (units L)."""
        theta = jnp.asarray(self.quad_integral) @ z
        return self._span_sums(jnp.stack([jnp.cos(theta), jnp.sin(theta)], axis=1))

    def shape_change(self, z, dz, data):
        """Largest first-order displacement of the knots along dz (units L), as the Darboux
        problem measures it on its integration nodes."""
        Iq = jnp.asarray(self.quad_integral)
        theta, dtheta = Iq @ z, Iq @ dz
        dx = self._span_sums(jnp.stack([-jnp.sin(theta) * dtheta, jnp.cos(theta) * dtheta], axis=1))
        return jnp.max(jnp.linalg.norm(dx, axis=1))

    def shape_distance(self, za, zb, data):
        """Largest distance (units L) between the knots of two states."""
        return jnp.max(jnp.linalg.norm(self._knot_positions(za) - self._knot_positions(zb), axis=1))

    def start_multipliers(self, z0):
        """The end conditions' multipliers of the start arc kappa = c (``initial_state``): an arc
        carries no end force and the constant moment c, so M z + C^T lam = 0 exactly for
        lam = (0, 0, -c) (M z = c e, C's third row e at the arc's own end pose)."""
        return jnp.stack([jnp.zeros((), z0.dtype), jnp.zeros((), z0.dtype), -z0[0]])

    def initial_state(self, data):
        """The uniform arc (constant kappa = c, |c| >= MIN_PREBEND) whose end pose best fits the
        requested one (as the Darboux start state restricted to planar arcs), closed form; the
        unbent strip for a free end."""
        if self.loads.free_end:
            zero = jnp.zeros(self.n, data.wbar.dtype)
            return (zero, zero), (data.p1, data.t1, data.e1)

        X, Z, theta_end = self._plane(data)
        cs = np.linspace(-4.0 * np.pi, 4.0 * np.pi, 161)
        cs = jnp.asarray(cs[np.abs(cs) >= MIN_PREBEND])
        x1, z1 = jnp.sin(cs) / cs, (1.0 - jnp.cos(cs)) / cs
        cost = jnp.sin(0.5 * (cs - theta_end)) ** 2 * 4.0 + (x1 - X) ** 2 + (z1 - Z) ** 2 + 1e-9 * cs**2
        cost = cost + loop_penalty(cs)  # as the Darboux start state (see _darboux.LOOP_PENALTY)
        if self.loads.distributed:
            # Of two arcs that fit equally well (a symmetric scene: bent up or down), the one that
            # sags along the load: the load's work on the arc, int (1 - s) t ds in closed form,
            # breaks the tie (an arch bent against its load snaps through on the way).
            eta0 = jnp.cross(data.t0, data.e0)
            qx, qz = jnp.dot(data.q, data.t0), jnp.dot(data.q, eta0)
            work = (qx * (1.0 - jnp.cos(cs)) + qz * (cs - jnp.sin(cs))) / cs**2
            cost = cost - 1e-6 * jnp.tanh(work)
        c = cs[jnp.argmin(cost)]
        k = jnp.full(self.n, 1.0) * c
        eta0 = jnp.cross(data.t0, data.e0)
        p1 = data.p0 + jnp.sin(c) / c * data.t0 + (1.0 - jnp.cos(c)) / c * eta0
        t1 = jnp.cos(c) * data.t0 + jnp.sin(c) * eta0
        return (k, jnp.zeros(self.n)), (p1, t1, data.e0)


# ---------------------------------------------------------------------------------------------
# A dedicated solver for the reduction: the continuation of the general driver (_solver.run_solver)
# with Newton's method on the KKT conditions as corrector, on the closed forms above.  The general
# driver's safeguards (merit function, second-order correction, shifted factorisations, saddle
# escape) cost more than the reduction's whole solve; this one keeps the same homotopy (clamp poses
# from the start state's to the requested ones, adaptive steps, tangent predictor, branch check)
# and leaves the hard cases to the general driver: ``solve`` falls back to it when this one fails
# or ends on an equilibrium that is not stable.


def _correct(problem: PlanarProblem, z, lam, data, gtol, ctol, max_steps):
    """The KKT Newton corrector (``_solver.kkt_root_iteration``) on the reduction's closed-form
    KKT terms (``kkt_terms``): converged when |g| <= gtol max(1, Xi) and |c| <= ctol (the general
    driver's test), any failure a failed stage.

    Every trial point of the line search is evaluated with its Hessian: nearly every trial is
    accepted (full steps near a solution), and then the next iteration, the tangent predictor of
    the next stage and the caller's polishing step need no evaluation of their own (each costs
    about 0.1 ms on a CPU, a third of an iteration)."""
    M = jnp.asarray(problem.mass)
    r = kkt_root_iteration(lambda z, lam: problem.kkt_terms(z, lam, data), lambda z: 0.5 * jnp.dot(z, M @ z),
                           problem.constraint_weights(), z, lam, gtol, ctol, max_steps, 30)
    return r._replace(result=jnp.where(r.result == 0, 0, int(RESULTS.continuation_failed)))


INTERMEDIATE_TOL = 1e-4


def planar_equilibrium(problem: PlanarProblem, opts, z0, lam0, data0, data, tols, first_step, exact_start=False):
    """Follow the clamp poses from ``data0`` (where z0 is an equilibrium) to ``data`` with the
    continuation driver (``_solver.follow``: same steps, predictor cap and branch check as the
    general driver) and the reduction's closed-form KKT Newton corrector (``_correct``).

    ``exact_start`` (a bool, may be traced): (z0, lam0) is an exact equilibrium at ``data0`` (the start arc with its
    multipliers, ``start_multipliers``), so the first stage, a re-solve at h = 0, is skipped:
    the continuation starts from the Hessian and Jacobian there.

    Returns (z, lam, Hessian of the Lagrangian, constraint Jacobian, result, iterations, stages);
    result 0 (converged) or RESULTS.continuation_failed."""
    eps = 1e-7

    def scenes(h_try, h):
        return interpolate_data(data0, data, h_try), h  # exactly data in the last stage

    def tolerances(final, started):
        # Intermediate stages only have to stay on the branch (the branch check measures shapes
        # to 0.1 L): 1e-4 is plenty and saves a Newton step per stage.
        return (jnp.where(final, tols.gradient, jnp.maximum(tols.loose_gradient, INTERMEDIATE_TOL)),
                jnp.where(final, tols.constraint, jnp.maximum(tols.loose_constraint, INTERMEDIATE_TOL)))

    def predict(st, h):
        # Tangent predictor: [H C^T; C 0] (dz, dlam) = -(0, dc/dh); only the end conditions depend
        # on h (forward difference, as in the general driver: the rotation log is not smooth at
        # equal poses).
        constraints_at = lambda h: problem.constraints(st.z, interpolate_data(data0, data, h))  # noqa: E731
        dc = (constraints_at(h + eps) - constraints_at(h)) / eps
        return kkt_dense_solve(st.hessian, st.jacobian, jnp.zeros_like(st.z), dc)

    def correct(z, lam, st, d, gtol, ctol):
        return _correct(problem, z, lam, d, gtol, ctol, opts.max_newton)

    # (Evaluated either way, a few closed-form products: where the start is not exact the first
    # stage re-solves at h = 0 and does not read them.  ``exact_start`` may be traced.)
    terms0 = problem.kkt_terms(z0, lam0, data0)
    stage0 = Root(z0, lam0, *terms0, jnp.asarray(0), jnp.asarray(-1))
    s, steps, stages, _ = follow(problem, opts, Stepper(scenes, tolerances, predict, correct), stage0, exact_start,
                              first_step, data)
    result = s.result
    # One more Newton step at the converged point (quadratic convergence: residual 1e-10 -> 1e-20),
    # so that equilibria reached along different paths (warm starts, a cold solve) agree to
    # round-off rather than to the tolerance; kept only if it lowers the KKT residual.  (On
    # success the last stage's KKT terms are those at (s.z, s.lam, data).)
    g, c, C, H = s.g, s.c, s.jacobian, s.hessian
    dz, dlam = kkt_dense_solve(H, C, g, c)
    z1, lam1 = s.z + dz, s.lam + dlam
    g1, c1, C1, H1 = problem.kkt_terms(z1, lam1, data)
    better = (result == 0) & (jnp.dot(g1, g1) + jnp.dot(c1, c1) < jnp.dot(g, g) + jnp.dot(c, c))
    pick = lambda a, b: jnp.where(better, a, b)  # noqa: E731
    return pick(z1, s.z), pick(lam1, s.lam), pick(H1, H), pick(C1, C), result, steps, stages


def _integrated_basis(basis, s):
    """int_0^s N_i(u) du for every basis function at the parameters s (numpy, exact: Gauss
    quadrature of the span-wise polynomials on every span below s and on the partial span)."""
    p = basis.degree
    xg, wg = np.polynomial.legendre.leggauss(p + 1)
    edges = basis.bounds
    per_span = []
    for a, b in zip(edges[:-1], edges[1:]):
        nodes = a + (b - a) * 0.5 * (xg + 1.0)
        per_span.append(0.5 * (b - a) * (wg @ _design(basis.knots, p, nodes, 0)))
    cum = np.concatenate([np.zeros((1, basis.n)), np.cumsum(per_span, axis=0)])
    if basis.uniform:
        e = np.clip(np.floor(s * basis.n_elem).astype(int), 0, basis.n_elem - 1)
    else:
        e = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, basis.n_elem - 1)
    out = cum[e].copy()
    for i, (si, ei) in enumerate(zip(s, e)):
        a = edges[ei]
        nodes = a + (si - a) * 0.5 * (xg + 1.0)
        out[i] += 0.5 * (si - a) * (wg @ _design(basis.knots, p, nodes, 0))
    return out


@functools.lru_cache(maxsize=32)
def make_planar_problem(disc: Discretisation, model: Model, loaded: bool = False, loads: Loads = NO_LOADS) -> PlanarProblem:
    base = make_darboux_problem(disc, Model(width_term=model.width_term, clamp_ruling="free"))
    basis = base.basis
    s, w = gauss_rule(basis.bounds, N_QUAD, basis.uniform)
    s_check, w_check = gauss_rule(basis.bounds, N_CHECK, basis.uniform)
    B0, wq = np.asarray(basis.values[0]), np.asarray(basis.weight)
    return PlanarProblem(darboux=base, disc=disc, model=model, n_free=disc.n_control,
                         n_constraints=0 if loads.free_end else (2 if loaded else 3), groups=np.arange(disc.n_control),
                         loaded=bool(loaded), loads=loads, load_weight=w * (1.0 - s),
                         point_weight=(np.stack([w * (s < k) for k in loads.points]) if loads.points else None),
                         moment_integral=(_integrated_basis(basis, np.array(loads.moments)) if loads.moments else None),
                         quad_integral=_integrated_basis(basis, s), quad_weight=w,
                         end_integral=_integrated_basis(basis, np.array([1.0]))[0],
                         mass=B0.T @ (wq[:, None] * B0), check_integral=_integrated_basis(basis, s_check),
                         check_weight=w_check)

