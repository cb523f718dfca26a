r"""The intrinsic (Darboux) formulation: developable and isometric by construction.

Unknowns are two scalar B-spline fields of the arc length s in [0, 1] (lengths / L):

    \kappa_n(s)   normal curvature of the centre line on the surface,
    d_0(s)        the ruling angle (director d = d_0 t + e).

The geodesic curvature is the reference one, \kappa_g = \kappa_g^\circ, and developability
det[t, d, d'] = \tau_g + d_0 \kappa_n = 0 fixes the geodesic torsion \tau_g = -d_0 \kappa_n.  The
Darboux frame F = [t, e, \eta] and the centre line then follow from the clamp at s = 0 by

    F' = F [\omega]_\times,  \omega = (\tau_g, -\kappa_n, \kappa_g^\circ),    \gamma' = t,

so every state of the unknowns is an inextensible, developable strip with the preserved geodesic
curvature: the paper's constraints (5), (11) hold exactly (to the integration error, 1e-12 on
default settings), and the strip is an isometric image of the flat one.  What is left are the
six conditions of the second clamp,

    c = ( F_1^T (\gamma(1) - p_1),   2 vee(skew(R)) / sqrt(1 + tr R) )  = 0,   R = F_1^T F(1),

imposed as equality constraints with multipliers (the multipliers are the clamp's force and
moment).  Under load control (``loaded``: ``Scene(end_force=F)``, f = F L^2 / B) the end slides
along the line through p_1 parallel to f: the two position conditions across f replace the three
(five in all), and the functional is the total potential Xi - f . \gamma(1).  The energy density
depends only on \kappa_n, d_0, d_0' at its quadrature point, so the energy Hessian is banded; the
constraints couple all unknowns but there are only six of them.

The frame ODE is integrated with a sixth-order Magnus method on SE(3) (``_lie.py``) over
``substeps`` steps per knot span; the step transforms are composed by sequential scans of
element-wise 3 x 3 products (``_lie.prefix_compose``), which XLA:CPU compiles into a few fused
kernels (an associative scan of depth log N made about 35).

The pieces: the integration and the end pose's derivatives (``_kinematics.Kinematics``, which the
problem holds), the second clamp's conditions (``_clamps.py``) and the start state's fit
(``_start.py``).  This module keeps the problem: the unknowns' layout, the functional, the
assembly of its derivatives, the diagnostics and the evaluation.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import Basis, _design, evaluate_basis, make_basis, subdivide
from ._clamps import end_pose_error, end_terms, merit_scale
from ._geometry import frame_matrix
from ._energy import bending_density, regularity_variable
from ._kinematics import TWIST, Kinematics, _moved, make_kinematics
from ._lie import MAGNUS_NODES
from ._loads import LOAD_GAUSS, NO_LOADS, Loads, load_points
from ._ribbon_energy import RibbonParams, ribbon_density
from ._problem import equal_by_settings
from ._resolution import ISOMETRY_TOLERANCE
from ._scene import Discretisation, InvalidSceneError, Model
from ._start import initial_state as _initial_state
from ._structured import SpanHessian, make_layout

# Names of the pieces that other modules (and tests) import from here.
from ._clamps import across_axes, rotation_condition  # noqa: F401, E402
from ._kinematics import _SE3_GENERATORS, _se3_matrix  # noqa: F401, E402
from ._start import LOOP_PENALTY, MIN_PREBEND, loop_penalty  # noqa: F401, E402

__all__ = ["DarbouxProblem", "make_darboux_problem"]

# Faint regularisation  eps \int (d0'^2 + d0^2) ds  (units B / L).  Where the strip is flat
# (kappa_n = 0) the ruling is undetermined (every d0 describes the same flat surface) and the
# Hessian would be singular; this picks the smoothest, least oblique rulings there.  It is part
# of the functional that is minimised and reported (``energy``), so that the reactions are exact
# derivatives of the reported energy; it changes the energy by a relative amount of order 1e-11
# (the examples) and the Hessian's smallest eigenvalue on a flat part to about eps (condition
# 1e10, inside what the implicit derivatives resolve).
RULING_REGULARISATION = 1e-10
# From this many control values per field on, the splines are evaluated locally
# (``DarbouxProblem.local_basis``); the same threshold as the structured Hessian's.
LOCAL_BASIS_MIN_CONTROL = 48


def _uses_local_basis(n):
    """Whether splines of n control values are evaluated locally (``Kinematics.local_basis``):
    the threshold is read at each call, so that a test can lower it for built problems."""
    return n >= LOCAL_BASIS_MIN_CONTROL


def augmented_objective(energy, load, lam, mu, c, regular):
    """The augmented Lagrangian  Phi = energy + load + lam . c + mu/2 |c|^2, +inf where the
    state is not ``regular`` (an edge of regression)."""
    phi = energy + load + jnp.dot(lam, c) + 0.5 * mu * jnp.dot(c, c)
    return jnp.where(regular, phi, jnp.inf)


def _regularity_variable(data, d0, d0p):
    """x = w (d0' - kg (1 + d0^2)) with kg = kg0 (``_energy.regularity_variable``)."""
    return regularity_variable(data.wbar, data.kg0, d0, d0p)


def intrinsic_ipopt_nlp(problem, constraints: str, hessian, reverse: bool):
    """The NLP that IPOPT solves (``_ipopt.py``) for a formulation that is isometric by
    construction: objective f(z, data, mu) (+inf past the edge of regression: IPOPT's line search
    cuts the step back), the end conditions g(z, data) (all the constraints), the Hessian of the
    Lagrangian sigma f + lam . g (None: autodiff) and whether to take the constraint Jacobian in
    reverse mode.  There are no isometry conditions to penalise."""
    if constraints == "penalty":
        raise InvalidSceneError(
            f"the {problem.formulation} formulation has no isometry constraints to penalise (they hold by "
            "construction); use constraints='exact', or Model(formulation='local') for the paper's penalties")

    def f(z, data, mu):
        # (The total potential: the bending energy less the work of the loads along the strip.)
        return jnp.where(problem.regular(z, data), problem.energy(z, data) + problem.load_potential(z, data), jnp.inf)

    return f, problem.constraints, hessian, reverse


@equal_by_settings
@dataclasses.dataclass(frozen=True, eq=False)
class DarbouxProblem:
    """Static description of the discrete intrinsic problem (equal and hashable by its settings)."""

    disc: Discretisation
    model: Model
    # The frame integration, its tables (basis, substeps, steps, the check grid's sampling) and
    # the end pose's derivatives: the problem delegates to it.
    kinematics: Kinematics
    n_free: int
    n_constraints: int
    groups: np.ndarray
    check_basis: np.ndarray  # (2, M, n): values and derivatives on the regularity check grid
    check_local: np.ndarray  # (2, M, p + 1): the non-zero entries of check_basis
    check_cols: np.ndarray  # (M, p + 1): their columns
    free_full: np.ndarray  # (n_free,): index of each free unknown in the full controls (kappa_n, d0)
    # Load control of the end clamp (``Scene(end_force=...)``): five end conditions (orientation,
    # and position across the force) and the dead load's potential -f . gamma(1) in the functional.
    loaded: bool = False
    # The loads along the strip and a free end (``_loads.Loads``): the distributed load's
    # potential -q . int gamma ds in the functional (by quadrature at the points ``load_s`` with
    # weights ``load_w``; its derivatives from the steps' pieces, ``_load_derivatives``), and no
    # end conditions at a free end.
    loads: Loads = NO_LOADS
    load_s: np.ndarray | None = None
    load_w: np.ndarray | None = None
    # The load points' integration steps (m,), partial step lengths (m,) and the basis values at
    # their partial steps' Magnus nodes (m, 3, n): static tables, as for the check grid.
    load_step: np.ndarray | None = None
    load_h: np.ndarray | None = None
    load_basis: np.ndarray | None = None
    # The integration nodes of the interior point loads (K,): the steps' start points at the
    # discretisation's kinks, where the loads act.
    point_nodes: np.ndarray | None = None

    @property
    def formulation(self):
        """``"darboux"`` (unknowns kappa_n, d0: developable by construction) or ``"ribbon"``
        (unknowns kappa_n, tau_g, the regularised ribbon model's energy: ``_ribbon_energy.py``)."""
        return self.model.formulation

    @property
    def ribbon(self):
        return self.model.formulation == "ribbon"
    # The start state is a regular equilibrium (or close to one): solve it properly at h = 0.
    solve_start = True
    # What the planning step (``_plan.py``) may choose: the Hessian kept in its span structure
    # (O(n) factorisation) for many control values.
    @property
    def supports_structured(self):
        # (The loads' second variation couples the steps through the suffix sums of their
        # weights, a coupling that varies along the strip, where SpanHessian's is one matrix.
        # SpanHessian's layout has span J start at control value J: a kink or a jump, a knot of
        # multiplicity p or p + 1, makes the spans' starts skip values.)
        return not (self.loads.distributed or self.loads.tip or self.loads.points or self.disc.kinks
                    or self.disc.jumps)
    # Intrinsic unknowns (kappa_n, d0): isometric by construction, the end clamp's conditions are
    # all the constraints.
    intrinsic = True
    # The residuals of the returned surface are the frame integration's error: a resolved answer
    # keeps them below this (``_resolution.ISOMETRY_TOLERANCE``).
    isometry_tolerance = ISOMETRY_TOLERANCE
    # The predictor's gradients in the clamp poses without integrating (``pose_gradients``), and
    # the merit function from the end conditions the derivatives pass has integrated
    # (``objective_from``).
    @property
    def supports_pose_predictor(self):
        return not self.loads.any  # (the predictor is for the clamp's conditions alone)

    @property
    def evaluates_from_constraints(self):
        return not (self.loads.distributed or self.loads.tip or self.loads.points)  # (the loads' work needs its own terms)

    @property
    def supports_exact_start(self):
        """Whether a Solution of this problem can start it exactly (its Hessian and Jacobian are
        the first stage's): the unknowns are intrinsic, so they do not change when a warm start
        places the old shape at a new start position.  Not under load control: there the start
        data carry init's end reaction on the new force's line, whose end conditions and load
        term differ from the ones init's Hessian and Jacobian belong to."""
        return not (self.loaded or self.loads.any)

    @property
    def settings(self):
        """What identifies this discrete problem: two problems with equal settings are the same
        problem (a Solution of one warm-starts the other)."""
        return (self.formulation, self.disc, self.model, self.loaded, self.substeps, self.loads)
    @property
    def merit_scale(self):
        return merit_scale(self.loaded)
    # Six end conditions with a full-rank Jacobian (the start state is pre-bent): the KKT step's
    # multiplier update is trustworthy.
    dual_safeguard = False

    @property
    def n(self):
        return self.disc.n_control

    @property
    def local_basis(self):
        """Whether the splines are evaluated locally (``Kinematics.local_basis``: from
        ``LOCAL_BASIS_MIN_CONTROL`` control values per field on)."""
        return self.kinematics.local_basis

    def _at_points(self, dense, local, cols, c):
        """Spline values at a set of points (``Kinematics._at_points``)."""
        return self.kinematics._at_points(dense, local, cols, c)

    # The integration tables (``Kinematics``).
    @property
    def basis(self) -> Basis:
        return self.kinematics.basis

    @property
    def substeps(self):
        return self.kinematics.substeps

    @property
    def step_basis(self):
        return self.kinematics.step_basis

    @property
    def step_local(self):
        return self.kinematics.step_local

    @property
    def step_cols(self):
        return self.kinematics.step_cols

    @property
    def sample_step(self):
        return self.kinematics.sample_step

    @property
    def sample_h(self):
        return self.kinematics.sample_h

    @property
    def sample_basis(self):
        return self.kinematics.sample_basis

    @property
    def sample_local(self):
        return self.kinematics.sample_local

    def layout(self):
        """Index maps of the structured Hessian (``_structured.Layout``)."""
        return make_layout(self.n, self.disc.degree, self.model.clamp_ruling == "fixed")

    @property
    def n_steps(self):
        return self.kinematics.n_steps

    def metric(self):
        """The L2 metric of the unknown fields, int (dkappa_n^2 + dd0^2) ds = dz^T M dz: the spline
        mass matrix per field (pinned d0 ends removed).  Stability eigenvalues are measured
        against it (``stats["stability_eigenvalue"]``), so that they approximate the continuous
        Rayleigh quotient (units B / L) instead of depending on the spline basis' scaling."""
        b = self.basis
        V, w = np.asarray(b.values[0]), np.asarray(b.weight)
        G = V.T @ (w[:, None] * V)
        Ga = G[1:-1, 1:-1] if self.model.clamp_ruling == "fixed" else G
        n1, n2 = G.shape[0], Ga.shape[0]
        M = np.zeros((n1 + n2, n1 + n2))
        M[:n1, :n1], M[n1:, n1:] = G, Ga
        return M

    # ------------------------------------------------------------------ unknowns
    def expand(self, z, data=None):
        """Full control values (kappa_n (n,), d0 (n,)) from the free unknowns."""
        n = self.n
        k = z[:n]
        a = z[n:]
        if self.model.clamp_ruling == "fixed":
            a = jnp.concatenate([jnp.zeros(1, z.dtype), a, jnp.zeros(1, z.dtype)])
        return k, a

    def compress(self, control, data=None):
        k, a = control
        if self.model.clamp_ruling == "fixed":
            a = a[1:-1]
        return jnp.concatenate([k, a])

    # ------------------------------------------------------------------ frame integration
    # (``Kinematics``: the Darboux vector (tau_g, -kappa_n, kappa_g0) with tau_g = -d0 kappa_n.)
    def _twists_of(self, kn, d0, kg0):
        """Twists (..., 6) from kappa_n and d0 at the points."""
        return self.kinematics._twists_of(kn, d0, kg0)

    def _steps(self, kn, d0, kg0, h):
        """(R, p) of Magnus steps of length h from kappa_n and d0 at their three nodes."""
        return self.kinematics._steps(kn, d0, kg0, h)

    def step_transforms(self, control, data):
        """(R, p) of every integration step, (N, 3, 3) and (N, 3), in the body axes at its start."""
        return self.kinematics.step_transforms(control, data)

    def node_poses(self, control, data):
        """Frames (N + 1, 3, 3) and positions (N + 1, 3) at s_j = j / N."""
        return self.kinematics.node_poses(control, data)

    def end_transform(self, control, data):
        """The end pose (R, p) in the start clamp's axes (``Kinematics.end_transform``)."""
        return self.kinematics.end_transform(control, data)

    def _placed(self, R, p, data):
        """A transform (R, p) in the start clamp's axes as a frame and position in the scene."""
        return self.kinematics._placed(R, p, data)

    def _clamp_transform(self, data):
        """The end clamp's pose (R, p) in the start clamp's axes (``Kinematics._clamp_transform``)."""
        return self.kinematics._clamp_transform(data)

    def end_pose(self, control, data):
        """Frame and position at s = 1."""
        return self.kinematics.end_pose(control, data)

    def poses_at(self, control, data, s):
        """Frames (m, 3, 3) and positions (m, 3) at arc lengths s (m,) in [0, 1]
        (``Kinematics.poses_at``)."""
        return self.kinematics.poses_at(control, data, s)

    def sampled_poses(self, control, data):
        """Poses on the check grid, their derivatives in s, and the node poses
        (``Kinematics.sampled_poses``)."""
        return self.kinematics.sampled_poses(control, data)

    def pose_objective(self, z, data, lam, mu):
        """The part of ``objective`` that depends on the clamp poses, as a function of the scene
        data at the unknowns z: lam . c + mu/2 |c|^2 + the load potential (the energy and the
        regularity test depend on the width and the reference curvature only).  The end
        transform is integrated once, outside the returned function, so that derivatives in the
        poses (the reactions) do not differentiate through the integrator."""
        control = self.expand(z)
        R, p = self.end_transform(control, data)
        # (The distributed load's points in the start clamp's axes, placed by each scene.)
        X = self._load_positions_local(control, data) if self.loads.distributed else None
        Xp = self._point_positions_local(control, data) if self.loads.points else None

        def f(d):
            c, load = self._end_terms(*self._placed(R, p, d), d)
            if X is not None:
                load = load + self._distributed_work(X, d)
            if Xp is not None:
                load = load + self._point_work(Xp, d)
            return load + jnp.dot(lam, c) + 0.5 * mu * jnp.dot(c, c)

        return f

    def reaction_objective(self, z, data, lam, mu):
        """The objective as a function of the scene data at fixed unknowns (its derivatives in
        the clamp poses are the reactions): ``pose_objective``."""
        return self.pose_objective(z, data, lam, mu)

    def diagnostics(self, z, data):
        """Pointwise isometry residuals of the returned surface, measured on 16 points per span
        by differentiating the sampled pose in s (they vanish by construction up to the
        integration error), the second clamp's closure error, the end pose error and the
        regularity margin."""
        control = self.expand(z)
        (F, x), (dF, dx), (Fn, xn) = self.sampled_poses(control, data)
        t, e, dt, de = F[:, :, 0], F[:, :, 1], dF[:, :, 0], dF[:, :, 1]
        speed = jnp.linalg.norm(dx, axis=1)
        kg = jnp.einsum("mi,mi->m", dt, e) / speed
        # (The end conditions at the last integration node: the solver's c, composed in another order.)
        c = self._end_terms(Fn[-1], xn[-1], data)[0]
        out = dict(
            stretch=jnp.asarray(0.0),  # arc length is the integration variable: s(1) = 1 exactly
            speed_deviation=jnp.max(jnp.abs(speed - 1.0)),
            geodesic_curvature=jnp.max(jnp.abs(kg - data.kg0)),
            clamp_closure=jnp.max(jnp.abs(c), initial=0.0),
            end_pose_error=self.sampled_end_pose_error(F[-1], x[-1], data),
        )
        if self.ribbon:
            # (Not developable: the ribbon stretches a little across its width; no rulings and
            # no edge of regression.)
            return dict(out, regularity_margin=jnp.ones((), z.dtype), **self._ribbon_convexity(control, data))
        d0, d0p = self.check_fields(control[1])
        d = d0[:, None] * t + e
        dd = d0p[:, None] * t + d0[:, None] * dt + de
        dev = jnp.abs(jnp.einsum("mi,mi->m", t, jnp.cross(d, dd)))
        regularity = _regularity_variable(data, d0, d0p)
        return dict(out, developability=jnp.max(dev), regularity_margin=1.0 - jnp.max(jnp.abs(regularity)))

    def _ribbon_convexity(self, control, data):
        """The smallest eigenvalue of the ribbon density's Hessian in (kappa_n, tau_g) on the
        check grid (units B L: W in B / L per unit s / L, the strains in 1 / L), where along the
        strip (s / L) it is smallest, and lambda |tau_g| there.  Negative where a solution crosses
        the density's non-convex ridge (near kappa_n = 0 at lambda |tau_g| above about 25): there the
        one-dimensional model has no length scale that fixes the shape, and its discrete answers
        keep changing under refinement."""
        kn = self._at_points(self.check_basis[0], self.check_local[0], self.check_cols, control[0])
        tg = self.check_fields(control[1])[0]
        params = RibbonParams(data.stretching, data.nu)
        H = jax.vmap(jax.hessian(lambda v: ribbon_density(v[0], v[1], data.kg0, params)))(jnp.stack([kn, tg], 1))
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        low = 0.5 * (a + c) - jnp.sqrt(0.25 * (a - c) ** 2 + b * b)
        i = jnp.argmin(low)
        k = self.kinematics
        grid = np.asarray(k.step_start)[k.sample_step] + np.asarray(k.sample_h)  # (the check grid, s / L)
        return dict(ribbon_convexity=low[i], ribbon_convexity_at=jnp.asarray(grid)[i],
                    ribbon_twist_parameter=jnp.abs(tg[i]) * data.stretching)

    def sampled_end_pose_error(self, F_end, x_end, data):
        """How far the sampled end (F_end, x_end) is from the end clamp (``_clamps.end_pose_error``):
        independent of the end conditions, it measures the sampled pose with its own integration
        (zero at a free end)."""
        if self.loads.free_end:
            return jnp.zeros((), x_end.dtype)
        return end_pose_error(F_end, x_end, data, self.loaded)

    def warm_start_state(self, init, data, old, shift, ratio):
        """Unknowns and start poses of a continuation from the Solution ``init``: the old
        dimensionless shape (the unknowns are intrinsic), placed at the new start.  Under load
        control the end force starts at init's end reaction (init is an equilibrium under it, on
        the line along the new force; dimensionless with init's own length and stiffness) and is
        ramped to the new one.  The width and reference curvature start at init's as well (the
        continuation ramps them with the poses), so that init's shape is an equilibrium of
        the start data."""
        control = init.control
        f_start = init.reactions.end.force * init.scene.strip.length**2 / init.scene.strip.bending_stiffness
        data0 = dataclasses.replace(data, wbar=old.wbar, kg0=old.kg0, p0=shift, t0=old.t0, e0=old.e0,
                                    p1=shift + old.p1, t1=old.t1, e1=old.e1, f1=f_start,
                                    q=old.q if old.q is not None else data.q,
                                    tip=old.tip if old.tip is not None else data.tip,
                                    points=(old.points if old.points is not None and old.points.shape == data.points.shape
                                            else data.points),
                                    moments=(old.moments if old.moments is not None
                                             and old.moments.shape == data.moments.shape else data.moments))
        return control, data0

    # ------------------------------------------------------------------ functional
    def constraints(self, z, data):
        """The second clamp's six conditions (dimensionless), in the clamp's own axes; under load
        control five: the position only across the force (``across_axes``), the full frame."""
        return self._end_terms(*self.end_pose(self.expand(z), data), data)[0]

    def _end_terms(self, F1, x1, data):
        """The end conditions and the load potential of the end pose (F1, x1) in the scene's axes
        (``_clamps.end_terms``); at a free end no conditions, and the point forces' -F . x1."""
        if self.loads.free_end:
            load = -jnp.dot(data.tip, x1) if self.loads.tip else jnp.zeros((), x1.dtype)
            return jnp.zeros((0,), x1.dtype), load
        return end_terms(F1, x1, data, self.loaded)

    def load_potential(self, z, data):
        """Potential of the loads (units B / L): the dead end force's -f . gamma(1) under load
        control or the point forces' at a free end, and the distributed load's
        -q . int_0^1 gamma ds (zero without loads).

        gamma in the scene's axes, so that a translation of the start clamp moves it (the start
        clamp's reaction then balances the load)."""
        out = jnp.zeros((), z.dtype)
        if self.loaded or self.loads.tip:
            out = out + self._end_terms(*self.end_pose(self.expand(z), data), data)[1]
        return out + self.distributed_potential(z, data)

    def distributed_potential(self, z, data):
        """The potential of the loads along the strip (units B / L): -q . int_0^1 gamma ds, by
        Gauss-Legendre quadrature on every integration step (``_loads.load_points``), and the
        interior point forces' -sum_k F_k . gamma(s_k) at their integration nodes (knots of
        multiplicity p, ``Discretisation.kinks``); zero without either."""
        out = jnp.zeros((), z.dtype)
        control = self.expand(z)
        if self.loads.distributed:
            out = out + self._distributed_work(self._load_positions_local(control, data), data)
        if self.loads.points:
            out = out + self._point_work(self._point_positions_local(control, data), data)
        return out

    def _point_positions_local(self, control, data):
        """The centre line at the interior point loads, in the start clamp's axes (K, 3)."""
        return self.node_poses(control, self._at_origin(data))[1][np.asarray(self.point_nodes)]

    def _point_work(self, X, d):
        """-sum_k F_k . gamma(s_k), the local points X placed by the scene d's start clamp (in the
        scene's axes, so that the start clamp's reaction balances the forces)."""
        return -jnp.sum(d.points * (d.p0 + X @ frame_matrix(d.t0, d.e0).T))

    def _load_positions_local(self, control, data):
        """The centre line at the load's quadrature points, in the start clamp's axes (its frame
        integrated from the identity at the origin): the node below each point, then a partial
        Magnus step (``Kinematics.partial_poses``, with the basis tables built once)."""
        return self.kinematics.partial_poses(control, self._at_origin(data), np.asarray(self.load_step),
                                             jnp.asarray(self.load_h), jnp.asarray(self.load_basis))[1]

    @staticmethod
    def _at_origin(data):
        """The scene data with the start clamp at the origin with the identity frame (the
        integration then runs in the start clamp's axes)."""
        eye = jnp.eye(3, dtype=data.t0.dtype)
        return dataclasses.replace(data, p0=jnp.zeros_like(data.p0), t0=eye[0], e0=eye[1])

    def _distributed_work(self, X, d):
        """-q . sum_k w_k gamma(s_k) with the local points X placed by the scene d's start clamp."""
        centroid = jnp.asarray(self.load_w) @ X  # int gamma ds in the start clamp's axes
        return -jnp.dot(d.q, d.p0 + frame_matrix(d.t0, d.e0) @ centroid)

    def constraint_weights(self):
        return jnp.ones(self.n_constraints)

    def densities(self, control, data, B0, B1):
        """Energy density and regularity variable x = w (d0' - kg (1 + d0^2)) at basis rows."""
        k, a = control
        return self._density(data, B0 @ k, B0 @ a, B1 @ a)

    def _density(self, data, kn, d0, d0p):
        # (kg = kg0: the geodesic curvature is the reference one by construction.)
        if self.ribbon:  # (the second field is tau_g; no regularity variable)
            f = ribbon_density(kn, d0, data.kg0, RibbonParams(data.stretching, data.nu))
            return f, jnp.zeros_like(f), kn, d0, d0p
        f, x = bending_density(kn, data.kg0, d0, d0p, data.wbar, self.model.width_term)
        return f, x, kn, d0, d0p

    def _gauss_fields(self, control):
        """kappa_n, d0, d0' at the Gauss points."""
        k, a = control
        b = self.basis
        cols = b.element[:, None] + np.arange(b.degree + 1)[None, :]
        return (self._at_points(b.values[0], b.local[0], cols, k), self._at_points(b.values[0], b.local[0], cols, a),
                self._at_points(b.values[1], b.local[1], cols, a))

    def bending_energy(self, z, data):
        """The Wunderlich (or Sadowsky) bending energy alone, units B / L."""
        f, *_ = self._density(data, *self._gauss_fields(self.expand(z)))
        return jnp.dot(jnp.asarray(self.basis.weight), f)

    def energy(self, z, data):
        """The minimised functional: bending energy plus the faint ruling regularisation."""
        return self.bending_energy(z, data) + self.regularisation(z)

    def regularisation(self, z):
        _, d0, d0p = self._gauss_fields(self.expand(z))
        return RULING_REGULARISATION * jnp.dot(jnp.asarray(self.basis.weight), d0p * d0p + d0 * d0)

    def regular(self, z, data):
        """Whether |x| < 1 on a grid of 16 points per span (not only at the Gauss points, so that
        the line search never steps across an edge of regression between them)."""
        if self.ribbon:
            return jnp.asarray(True)
        d0, d0p = self.check_fields(self.expand(z)[1])
        x = _regularity_variable(data, d0, d0p)
        return jnp.max(jnp.abs(x)) < 1.0

    def check_fields(self, a):
        """d0 and d0' on the check grid (16 points per span) from the ruling control values a."""
        return tuple(self._at_points(self.check_basis[i], self.check_local[i], self.check_cols, a) for i in range(2))

    def objective(self, z, data, lam, mu):
        """Augmented Lagrangian  Phi = Xi + regularisation (- f . gamma(1) under load control)
        + lam . c + mu/2 |c|^2  (+inf where the strip has an edge of regression)."""
        return self.objective_and_constraints(z, data, lam, mu)[0]

    def objective_and_constraints(self, z, data, lam, mu):
        """``objective`` and the end conditions c from one integration."""
        c, load = self.end_values(z, data)
        return self.objective_from(z, data, lam, mu, c, load), c

    def end_values(self, z, data):
        """The end conditions and the load potential (``constraints``, ``load_potential``)."""
        c, load = self._end_terms(*self.end_pose(self.expand(z), data), data)
        return c, load + self.distributed_potential(z, data)

    def objective_from(self, z, data, lam, mu, c, load=None):
        """``objective`` from the end conditions c (and the load potential) of z, without
        integrating; ``load=None``: no load (a clamped end)."""
        load = jnp.zeros((), z.dtype) if load is None else load
        return augmented_objective(self.energy(z, data), load, lam, mu, c, self.regular(z, data))

    def lagrangian(self, z, data, lam):
        return self.energy(z, data) + self.load_potential(z, data) + jnp.dot(lam, self.constraints(z, data))

    def hessian_and_jacobian(self, z, data, lam, mu):
        """Hessian of the Lagrangian at the multipliers lam, plus the convex part mu C^T C of the
        penalty (dense: the constraints couple every unknown), and the constraint Jacobian C.

        This is not the full Hessian of ``objective``: that one carries the curvature of the
        constraints weighted by lam + mu c, and far from the constraint manifold (c = 1e-2 at
        mu = 1e4) that term swamps the physics and makes the matrix indefinite.  With this matrix
        the KKT step is the SQP step at lam, quadratically convergent as lam -> lam*.

        The end conditions' part comes from ``end_derivatives`` (the second variation of the
        product of step transforms, assembled from per-span blocks; a third of the cost of autodiff
        through the integrator, experiments/hessian_benchmark.py); the energy's from autodiff of
        its local density, in the same span blocks."""
        _, C, H = self.end_derivatives(z, data, lam, span_blocks=self._energy_blocks(z, data, interleaved=False))
        return H + self._load_derivatives(z, data)[1] + mu * (C.T @ C), C

    def autodiff_hessian_and_jacobian(self, z, data, lam, mu):
        """``hessian_and_jacobian`` by plain autodiff through the integrator (the reference the
        structured one is tested against)."""
        H = jax.hessian(self.lagrangian)(z, data, lam)
        C = jax.jacrev(self.constraints)(z, data)
        return H + mu * (C.T @ C), C

    # ------------------------------------------------------------------ structured derivatives
    def _end_conditions(self, G, data):
        """The end conditions and the load potential as functions of the end pose G (4 x 4, in
        the start clamp's axes): the load potential and the position conditions are affine in
        G's entries, the rotational conditions (``rotation_condition``) are not."""
        return self._end_terms(*self._placed(G[:3, :3], G[:3, 3], data), data)

    def _step_jets(self, r, kg0):
        """The steps' Magnus twists with their first and second derivatives in r = (kappa_n, d0)
        at the steps' Magnus nodes (``Kinematics._step_jets``)."""
        return self.kinematics._step_jets(r, kg0)

    @property
    def step_selection(self):
        """One-hot (N, 2q, n_free): row a of step j selects its control y_j[a] (the span's q
        kappa_n values, then its q d0 values, as in ``_end_pieces``) among the free unknowns
        (a zero row for a clamped value)."""
        return self.kinematics.step_selection(self.free_full)

    def end_derivatives(self, z, data, lam, mu=None, span_blocks=None):
        """The end conditions c (m,), their Jacobian C (m, n_free) and the Hessian of
        lam . c + load potential (n_free, n_free) (with mu also the end part's gradient), from the
        second variation of the product of step transforms (``Kinematics.end_derivatives``, with
        the end conditions in the end pose, ``_end_conditions``); ``span_blocks``: per-span
        blocks added to the Hessian (``Kinematics.assemble``)."""
        if self.loads.free_end and not self.loads.tip:  # (no end conditions, no load on the end pose)
            N = self.n_free
            H = (jnp.zeros((N, N), z.dtype) if span_blocks is None
                 else self.kinematics.assemble(span_blocks, self.free_full))
            out = (jnp.zeros((0,), z.dtype), jnp.zeros((0, N), z.dtype), H)
            return out if mu is None else out + (jnp.zeros((N,), z.dtype),)
        return self.kinematics.end_derivatives(self.expand(z), data, self._end_conditions, self.free_full, lam, mu,
                                               span_blocks)

    def _end_pieces(self, z, data, lam, mu):
        """The per-step pieces of ``end_derivatives`` (``Kinematics._end_pieces``)."""
        return self.kinematics._end_pieces(self.expand(z), data, self._end_conditions, lam, mu)

    def pose_gradients(self, z, lam, mu, C, scenes):
        """``grad_and_constraints`` at the unknowns z for stacked scenes near the last one, the
        scene z was solved for with constraint Jacobian C: without integrating, for the
        continuation's predictor (its difference quotient in h) where the homotopy moves the
        clamps and the width but not the reference curvature.

        At fixed z the end transform G is fixed (it depends on z and kg0 only), so the scene
        changes c = c(G, d) and C = A(G, d) J (A: c's derivative in the end pose's body velocity,
        6 x 6 for a clamped end; J: G's in z) only through the end conditions in the end pose:
        C(d) = A(d) A(d_ref)^-1 C, and grad Phi(d) = grad Xi(z, d) + C(d)^T (lam + mu c(d)).  G is
        taken as the reference scene's end clamp pose, which the converged stage meets to its
        constraint tolerance (an error of that order in the predictor).  Clamped ends only (under
        load control A has five rows)."""
        R, p = self._clamp_transform(jax.tree.map(lambda x: x[-1], scenes))
        G = jnp.concatenate([jnp.concatenate([R, p[:, None]], 1), jnp.eye(4, dtype=R.dtype)[3:]], 0)

        def conditions(d):
            at = lambda xi: self._end_conditions(_moved(G, xi), d)[0]  # noqa: E731
            xi0 = jnp.zeros(6, R.dtype)
            return at(xi0), jax.jacfwd(at)(xi0)

        cs, As = jax.vmap(conditions)(scenes)
        Cs = As @ jnp.linalg.solve(As[-1], C)
        gE = jax.vmap(lambda d: jax.grad(self.energy)(z, d))(scenes)
        return gE + jnp.einsum("kmn,km->kn", Cs, lam + mu * cs), cs

    def structured_derivatives(self, z, data, lam, mu):
        """``derivatives`` with the Hessian kept in its structure (``_structured.SpanHessian``:
        span blocks, the prefix-sum coupling Q, the end curvature T = Sg + mu A^T A), so that a
        Newton iteration costs O(n): nothing of size n x n is formed.  Same g, c, C; the
        SpanHessian equals ``derivatives``' H (tests/test_structured.py)."""
        q = self.disc.degree + 1
        e = self._end_pieces(z, data, lam, mu)
        local, E, _ = self.kinematics.end_span_pieces(e)
        # Problem-local [kappa_n (q), d0 (q)] -> interleaved (2 r + field) within a span.
        perm = np.ravel(np.stack([np.arange(q), q + np.arange(q)], axis=1))
        local = local[:, perm][:, :, perm] + self._energy_blocks(z, data)
        lay = self.layout()
        H = SpanHessian.build(lay, local, E[:, :, perm], e["Q"], e["Sg"] + mu * (e["A"].T @ e["A"]))
        J = H.end_jacobian()  # (6, 2n) interleaved
        C = lay.to_free((e["A"] @ J).T).T
        g = jax.grad(self.energy)(z, data) + lay.to_free(e["g_twist"] @ J)
        return g, e["c"], H, C

    def _energy_blocks(self, z, data, interleaved=True, hp=None):
        """Per-span Hessian blocks (N_s, 2q, 2q) of the energy and the ruling regularisation: per
        Gauss point 3 x 3 Hessians in (kappa_n, d0, d0') (``hp``, computed when not given)
        through the local basis values (element assembly).  In each span's values interleaved
        (2 r + field, ``_structured``) or, with ``interleaved=False``, [kappa_n (q), d0 (q)]
        (``Kinematics.assemble``)."""
        b = self.basis
        q = b.degree + 1
        if hp is None:
            hp = self._point_derivatives(z, data)[1]  # (Q, 3, 3)
        B0, B1 = jnp.asarray(b.local[0]), jnp.asarray(b.local[1])
        zq = jnp.zeros_like(B0)
        if interleaved:
            pair = lambda u, v: jnp.stack([u, v], axis=2).reshape(u.shape[0], 2 * q)  # noqa: E731
        else:
            pair = lambda u, v: jnp.concatenate([u, v], axis=1)  # noqa: E731
        M = jnp.stack([pair(B0, zq), pair(zq, B0), pair(zq, B1)], axis=1)  # (Q, 3, 2q)
        # (A dot, not ``_geometry.small_einsum``: element-wise, XLA would fuse the density's point
        # Hessians hp into the product and evaluate them again for every entry.)
        blocks = jnp.einsum("g,gia,gij,gjb->gab", jnp.asarray(b.weight), M, hp, M)
        return blocks.reshape(b.n_elem, b.n_gauss, 2 * q, 2 * q).sum(axis=1)

    def derivatives(self, z, data, lam, mu):
        """What a Newton iteration needs in one pass: the gradient of ``objective`` (where the
        strip is regular), the end conditions c, ``hessian_and_jacobian``'s H and C.  The end
        conditions' gradient comes from their Jacobian, so nothing is differentiated through
        the integrator; the energy's Hessian is assembled per knot span together with the end
        conditions' span blocks (``Kinematics.end_derivatives``)."""
        gE, blocks = self._energy_gradient_and_blocks(z, data)
        c, C, H, g_end = self.end_derivatives(z, data, lam, mu, span_blocks=blocks)
        gL, HL = self._load_derivatives(z, data)
        return gE + g_end + gL, c, H + HL + mu * (C.T @ C), C

    def _load_derivatives(self, z, data):
        """Gradient and Hessian of ``distributed_potential`` (zeros without loads along the
        strip): a functional linear in the poses at the load points (``_load_weights``), whose
        derivatives come from the steps' per-step pieces and prefix sums
        (``Kinematics.chain_derivatives``), not from autodiff through the integration."""
        if not (self.loads.distributed or self.loads.points):
            N = self.n_free
            return jnp.zeros((N,), z.dtype), jnp.zeros((N, N), z.dtype)
        nodes, leaves = self._load_weights(data)
        return self.kinematics.chain_derivatives(self.expand(z), data.kg0, nodes, leaves, self.free_full)

    def autodiff_load_derivatives(self, z, data):
        """``_load_derivatives`` by plain autodiff through the integration (the reference the
        structured one is tested against, ``experiments/load_derivatives.py``)."""
        return jax.grad(self.distributed_potential)(z, data), jax.hessian(self.distributed_potential)(z, data)

    def _load_weights(self, data):
        """``distributed_potential`` as sum_j <A_j, P_j> + sum_k <W_k, P_{m_k} E_k> (the poses in
        the start clamp's axes, ``Kinematics.chain_derivatives``): the weights pair with the
        position column only, A_j = -F0^T F_j for a point force at node j and W_k = -w_k F0^T q
        for the distributed load's quadrature point k."""
        F0 = frame_matrix(data.t0, data.e0)

        def position_weights(f):  # (m, 3) -> (m, 4, 4), f in the start clamp's axes
            return jnp.zeros(f.shape[:1] + (4, 4), f.dtype).at[:, :3, 3].set(f)

        nodes = leaves = None
        if self.loads.points:
            hits = (np.arange(self.kinematics.n_steps + 1)[:, None] == np.asarray(self.point_nodes)[None, :])
            nodes = position_weights(-jnp.asarray(hits.astype(float)) @ (data.points @ F0))
        if self.loads.distributed:
            m = np.asarray(self.load_step)
            cols = np.asarray(self.kinematics.step_cols)[m]
            local = np.take_along_axis(np.asarray(self.load_basis), np.broadcast_to(cols[:, None, :], cols.shape[:1] + (3, cols.shape[1])), axis=2)
            w = jnp.asarray(self.load_w)
            leaves = (m, jnp.asarray(self.load_h), local, position_weights(-w[:, None] * (F0.T @ data.q)[None, :]))
        return nodes, leaves

    def _energy_derivatives(self, z, data):
        """Gradient and (dense) Hessian of ``energy`` in the free unknowns
        (``_energy_gradient_and_blocks``, the blocks assembled)."""
        g, blocks = self._energy_gradient_and_blocks(z, data)
        return g, self.kinematics.assemble(blocks, self.free_full)

    def _energy_gradient_and_blocks(self, z, data):
        """Gradient of ``energy`` in the free unknowns and its Hessian as per-span blocks
        (``_energy_blocks`` in [kappa_n, d0] order), from the per-Gauss-point gradients and 3 x 3
        Hessians in (kappa_n, d0, d0'): g = sum_g w_g M_g^T grad f_g through the dense basis rows
        M_g (3, n_free) (with the local basis, large n, reverse mode, which stays O(n))."""
        gp, hp = self._point_derivatives(z, data)
        blocks = self._energy_blocks(z, data, interleaved=False, hp=hp)
        if self.local_basis:
            return jax.grad(self.energy)(z, data), blocks
        b = self.basis
        n = self.n
        B0, B1 = np.asarray(b.values[0]), np.asarray(b.values[1])
        Q = B0.shape[0]
        M = np.zeros((Q, 3, 2 * n))
        M[:, 0, :n], M[:, 1, n:], M[:, 2, n:] = B0, B0, B1
        M = jnp.asarray(M[:, :, np.asarray(self.free_full)].reshape(3 * Q, -1))
        w = jnp.asarray(b.weight)
        return M.T @ (w[:, None] * gp).reshape(-1), blocks

    def _point_derivatives(self, z, data):
        """Gradients (Q, 3) and Hessians (Q, 3, 3) of the energy density plus the ruling
        regularisation at the Gauss points, in (kappa_n, d0, d0')."""
        kn, d0, d0p = self._gauss_fields(self.expand(z))

        def point(v):
            f = self._density(data, v[0], v[1], v[2])[0]
            return f + RULING_REGULARISATION * (v[1] * v[1] + v[2] * v[2])

        def gradient(v):  # (twice: the Hessian pass below returns it as its aux)
            g = jax.grad(point)(v)
            return g, g

        V = jnp.stack([kn, d0, d0p], axis=1)
        hp, gp = jax.vmap(jax.jacfwd(gradient, has_aux=True))(V)  # forward over reverse, one trace
        return gp, hp

    def hessian(self, z, data, lam, mu):
        return self.hessian_and_jacobian(z, data, lam, mu)[0]


    # ------------------------------------------------------------------ IPOPT's NLP
    def ipopt_nlp(self, constraints: str):
        """IPOPT's NLP (``intrinsic_ipopt_nlp``), with the structured Hessian of the end conditions
        and the Jacobian of the six end conditions in reverse mode."""
        return intrinsic_ipopt_nlp(self, constraints, self._ipopt_hessian, True)

    def ipopt_start(self, data, init_control, default_start, uniform_start):
        """IPOPT's start: init's unknowns, or the Newton solver's start state (``default_start``)."""
        return default_start(data)[0] if init_control is None else self.compress(init_control, data)

    def ipopt_solution(self, x, mult, data, constraints):
        """The unknowns and the multipliers (the solver's convention) of IPOPT's end point."""
        return x, mult / self.constraint_weights()

    def _ipopt_hessian(self, z, data, mu, lam, sigma):
        # The Newton solver's structured second variation of the end conditions (per-span blocks
        # and prefix sums) instead of autodiff through the integrator: the same matrix, 3x cheaper.
        return (sigma * (jax.hessian(self.energy)(z, data) + self._load_derivatives(z, data)[1])
                + self.end_derivatives(z, data, lam)[2])

    # ------------------------------------------------------------------ shape measures
    def _nodes(self, z, data):
        return self.node_poses(self.expand(z), data)[1]

    def shape_change(self, z, dz, data):
        """Largest first-order displacement (units L) of the centre line's integration nodes
        along a change dz of the unknowns: a bending of the whole strip moves its end by
        about the curvature change, and this measures it in length, like the branch check."""
        _, dx = jax.jvp(lambda zz: self._nodes(zz, data), (z,), (dz,))
        return jnp.max(jnp.linalg.norm(dx, axis=1))

    def shape_distance(self, za, zb, data):
        """Largest distance (units L) between the centre lines of two states."""
        xa, xb = jax.vmap(self._nodes, (0, None))(jnp.stack([za, zb]), data)  # (one integration site)
        return jnp.max(jnp.linalg.norm(xa - xb, axis=1))

    # ------------------------------------------------------------------ start state
    def initial_state(self, data):
        """Start state of the continuation and the end clamp pose it has: the uniform state
        (kappa_n = c, d0 = eta) whose end pose fits the clamp best (``_start.initial_state``)."""
        if self.loads.free_end:  # the unbent strip: an equilibrium without loads
            zero = jnp.zeros(self.n, data.wbar.dtype)
            return (zero, zero), (data.p1, data.t1, data.e1)
        return _initial_state(self.kinematics, self.model.clamp_ruling, data)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, control, data, s):
        """Everything along the strip at arc lengths s (m,) in [0, 1]: positions, frames, the
        director, curvature fields, energy density (per unit length, B / L^2) and regularity x."""
        F, x = self.poses_at(control, data, s)
        B0 = evaluate_basis(self.basis, s, 0)
        B1 = evaluate_basis(self.basis, s, 1)
        f, xr, kn, b, bp = self.densities(control, data, B0, B1)
        tau = self.kinematics.torsion.tau(kn, b)
        # (The ribbon has no rulings: its cross-sections, drawn as the surface, lie along e.)
        d0, d0p = (jnp.zeros_like(b), jnp.zeros_like(b)) if self.ribbon else (b, bp)
        t, e = F[:, :, 0], F[:, :, 1]
        director = d0[:, None] * t + e
        return dict(position=x, frame=F, director=director, kappa_n=kn, kappa_g=jnp.full_like(kn, data.kg0),
                    tau_g=tau, d0=d0, d0_prime=d0p, energy_density=f, regularity=xr)

    def evaluate_along(self, control, data, t):
        """``evaluate`` at the fractions t (m,) of the arc length (increasing, in [0, 1]; arc
        length is the parameter, so s = t), with the Bishop angle ``sigma``: (s, fields)."""
        s = jnp.asarray(t)
        return s, dict(self.evaluate(control, data, s), sigma=self.bishop_angle(control, s))

    def bishop_angle(self, control, s):
        """sigma(s) = int_0^s tau_g: the angle of the width direction in the relatively parallel
        (Bishop) frame started with m2(0) = e(0) (e = -sin sigma m1 + cos sigma m2, sigma' = tau_g).
        tau_g = -d0 kappa_n is a product of splines: 8-point Gauss-Legendre on each sample interval
        (exact to round-off for the default degree)."""
        k, a = control
        xg, wg = np.polynomial.legendre.leggauss(8)
        h = jnp.diff(s)
        nodes = s[:-1, None] + 0.5 * h[:, None] * (jnp.asarray(xg)[None, :] + 1.0)
        B0 = evaluate_basis(self.basis, nodes.ravel(), 0)
        tg = self.kinematics.torsion.tau(B0 @ k, B0 @ a).reshape(nodes.shape)
        per = 0.5 * h * (tg @ jnp.asarray(wg))
        return jnp.concatenate([jnp.zeros(1), jnp.cumsum(per)])


@functools.lru_cache(maxsize=32)
def make_darboux_problem(disc: Discretisation, model: Model, substeps: int = 4, loaded: bool = False,
                         loads: Loads = NO_LOADS) -> DarbouxProblem:
    n, p = disc.n_control, disc.degree
    basis = make_basis(n, p, disc.n_gauss, disc.grading, disc.kinks, disc.jumps, disc.extra_knots)
    interior_d0 = np.arange(1, n - 1) if model.clamp_ruling == "fixed" else np.arange(n)
    n_free = n + len(interior_d0)
    # The regularity check grid (16 points per span), where the diagnostics sample the pose too.
    if basis.uniform:
        grid = np.linspace(0.0, 1.0, 16 * basis.n_elem + 1)
        check_span = np.minimum(np.floor(grid * basis.n_elem).astype(int), basis.n_elem - 1)
    else:
        grid = np.concatenate([subdivide(basis.bounds, 16), [1.0]])
        check_span = np.minimum(np.arange(len(grid)) // 16, basis.n_elem - 1)
    check_basis = np.stack([_design(basis.knots, p, grid, k) for k in range(2)])
    check_cols = basis.first[check_span][:, None] + np.arange(p + 1)[None, :]
    check_local = np.take_along_axis(check_basis, np.broadcast_to(check_cols[None], (2,) + check_cols.shape), axis=2)
    assert np.allclose(np.abs(check_basis).sum(axis=2), np.abs(check_local).sum(axis=2))
    free_full = np.concatenate([np.arange(n), n + interior_d0])
    kinematics = make_kinematics(basis, substeps, grid, _uses_local_basis)
    if model.formulation == "ribbon":
        kinematics = dataclasses.replace(kinematics, torsion=TWIST)
    load_s = load_w = load_step = load_h = load_basis = None
    if loads.distributed:
        N = kinematics.n_steps
        load_s, load_w = load_points(N if basis.uniform else kinematics.step_start)
        load_step = np.repeat(np.arange(N), LOAD_GAUSS)
        start = kinematics.step_start[load_step]
        load_h = load_s - start
        nodes = start[:, None] + load_h[:, None] * MAGNUS_NODES[None, :]
        load_basis = _design(basis.knots, p, nodes.ravel(), 0).reshape(len(load_s), len(MAGNUS_NODES), n)
    point_nodes = None
    if loads.points:
        if not set(loads.points) <= set(disc.kinks) | set(disc.jumps):
            raise ValueError(f"interior point loads at {loads.points} need their arc lengths among the discretisation's "
                             f"kinks, got {disc.kinks}")
        point_nodes = np.array([int(np.argmin(np.abs(kinematics.step_start - k))) for k in loads.points])
    return DarbouxProblem(disc=disc, model=model, kinematics=kinematics, n_free=n_free,
                          n_constraints=0 if loads.free_end else (5 if loaded else 6), groups=np.arange(n_free),
                          check_basis=check_basis, check_local=check_local, check_cols=check_cols, free_full=free_full,
                          loaded=bool(loaded), loads=loads, load_s=load_s, load_w=load_w, load_step=load_step,
                          load_h=load_h, load_basis=load_basis, point_nodes=point_nodes)
