"""The discrete problem of the local formulation: unknowns, clamp elimination, the augmented
Lagrangian, and its Hessian assembled from point Hessians.

Full control values x = (G, E, d0): centre line G (n, 3), width vector field E (n, 3), ruling
angle d0 (n,).  The clamps are eliminated, not penalised: for a clamped B-spline the end point is
the first control point and the end tangent is parallel to the second minus the first, so

    G_0 = P_start,  G_1 = P_start + alpha_0 t_start,  G_{n-2} = P_end - alpha_1 t_end,  G_{n-1} = P_end,
    E_0 = e_start,  E_{n-1} = e_end,  d0_0 = d0_{n-1} = 0 (when the clamp fixes the ruling).

The free unknowns z are the interior control values and the two tangent lengths alpha.  x is affine
in z: x = T z + b(clamps), and T is a gather with 3 entries per column (``_Layout``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import Basis, _design, evaluate_basis, make_basis
from ._input import InvalidSceneError
from ._energy import local_values, point_quantities, point_quantities_batched
from ._geometry import clamp_frame, normalise, safe_norm
from ._loads import NO_LOADS, distributed_load
from ._ribbon_energy import ribbon_params_from_strip
from ._scene import Discretisation, Model, Scene

__all__ = ["SceneData", "Problem", "make_problem", "scene_data"]

# Position in the 14 local values of each (slot, derivative order) pair, slot-major.
_SLOT_ORDER = np.array([0, 3, 1, 4, 2, 5, 6, 9, 7, 10, 8, 11, 12, 13])

# Weight of the gauge term of the width vector field, in units of B / L.  It selects one
# representative E of each width direction e (|E| = 1, E normal to t) and vanishes to
# discretisation accuracy at a solution.
GAUGE_WEIGHT = 1e2


@functools.partial(jax.tree_util.register_dataclass, data_fields=[
    "wbar", "kg0", "p0", "t0", "e0", "p1", "t1", "e1", "f1", "a1", "stretching", "nu", "q", "tip", "points", "moments"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class SceneData:
    """A scene in dimensionless form: lengths / L, start clamp at the origin, forces in B / L^2.

    ``f1`` is the dead force on the end clamp (F L^2 / B) and ``a1`` the unit direction of the
    line the end clamp slides along under load control; both are zero vectors for an ordinary
    clamp (``scene_data`` always sets them; they are only read by problems built with
    ``loaded=True``).  The continuation interpolates f1 and keeps a1 (the target's)."""

    wbar: jax.Array  # half width / L
    kg0: jax.Array  # reference geodesic curvature * L
    p0: jax.Array
    t0: jax.Array
    e0: jax.Array
    p1: jax.Array
    t1: jax.Array
    e1: jax.Array
    f1: jax.Array = None
    a1: jax.Array = None
    # The regularised ribbon model's parameters (``_ribbon_energy.RibbonParams``): lam =
    # sqrt(12 (1 - nu^2)) b^2 / (h L) and the Poisson ratio (read only by Model(formulation="ribbon")).
    stretching: jax.Array = None
    nu: jax.Array = None
    # The uniform dead load per unit length, q L^3 / B in world axes (zero without one; read only
    # by problems that carry it, ``_loads.Loads``).  (For a free end, ``Scene(end=None)``, p1, t1
    # and e1 are the unbent strip's end pose, never read as conditions.)
    q: jax.Array = None
    # The dead point force at the free end, F L^2 / B (the sum of ``Scene.point_loads``; zero without).
    tip: jax.Array = None
    # The dead point forces inside the strip, F L^2 / B (K, 3), one per arc length in increasing
    # order (``Scene.interior_point_loads``; (0, 3) without).
    points: jax.Array = None
    # The dead point moments, M L / B (Km, 3), one per arc length in increasing order
    # (``Scene.point_moments``; (0, 3) without).
    moments: jax.Array = None


def equal_by_settings(cls):
    """Problems of a class compare and hash by their ``settings``: the factories' caches may
    evict a problem and build an equal one, which must warm-start from, and share compiled
    programs with, the first."""
    cls.__eq__ = lambda self, other: type(other) is type(self) and other.settings == self.settings
    cls.__hash__ = lambda self: hash(self.settings)
    return cls


def scene_data(scene: Scene) -> SceneData:
    """Dimensionless SceneData: lengths / L with the start clamp at the origin."""
    L = jnp.asarray(scene.strip.length, dtype=float)
    ribbon = ribbon_params_from_strip(scene.strip)
    t0, e0, _ = clamp_frame(jnp.asarray(scene.start.tangent, float), jnp.asarray(scene.start.width_direction, float))
    p0 = jnp.asarray(scene.start.position, float)
    if scene.end is None:  # (a free end: the unbent strip's end pose, never a condition)
        t1, e1, p1 = t0, e0, t0
    else:
        t1, e1, _ = clamp_frame(jnp.asarray(scene.end.tangent, float), jnp.asarray(scene.end.width_direction, float))
        p1 = (jnp.asarray(scene.end.position, float) - p0) / L
    load = distributed_load(scene)
    tip = sum((jnp.asarray(pl.force, float) for pl in scene.tip_loads()), jnp.zeros(3)) * L**2 / scene.strip.bending_stiffness
    inner = scene.interior_point_loads()
    points = (jnp.stack([f for _, f in inner]) if inner else jnp.zeros((0, 3))) * L**2 / scene.strip.bending_stiffness
    mom = scene.point_moments()
    moments = (jnp.stack([m for _, m in mom]) if mom else jnp.zeros((0, 3))) * L / scene.strip.bending_stiffness
    q = jnp.zeros(3) if load is None else jnp.asarray(load, float) * L**3 / scene.strip.bending_stiffness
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
        stretching=ribbon.lam, nu=ribbon.nu, q=q, tip=tip, points=points, moments=moments,
    )


@equal_by_settings
@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """Static description of the discrete problem (equal and hashable by its settings)."""

    disc: Discretisation
    model: Model
    basis: Basis
    n_free: int
    n_constraints: int
    gather_idx: np.ndarray  # (n_free, 3) full indices of each free unknown's column of T
    interior_gamma: np.ndarray
    interior_E: np.ndarray
    interior_d0: np.ndarray
    slot_basis: np.ndarray  # (Q, 7, 2, p+1) basis value of each (slot, order) local value
    test_values: np.ndarray  # (Q, n_test) constraint test functions M_i at the points
    test_integral: np.ndarray  # (n_test,) m_i = int M_i du
    test_local: np.ndarray  # (Q, q+1) normalised test functions M_{e+a} / m_{e+a} at the points
    groups: np.ndarray  # (n_free,) index of the 3-vector (or scalar) each free unknown belongs to
    # (No load control in this formulation: ``make_formulation`` refuses it.)
    loaded: bool = False

    formulation = "local"
    loads = NO_LOADS  # (clamped ends only, no loads along the strip)
    # What the planning step (``_plan.py``) may choose for this formulation: the dense Hessian,
    # starts from the default state or from a Solution's values only.
    supports_structured = False
    supports_exact_start = False
    supports_pose_predictor = False
    # Extrinsic unknowns (G, E, d0): the isometry conditions are constraints of their own.
    intrinsic = False
    # The isometry holds weakly (the averaged conditions c_i = 0): the pointwise residuals are
    # the discretisation's error between the quadrature points and are reported, not required.
    isometry_tolerance = float("inf")
    evaluates_from_constraints = False
    # The start state (a fitted flat strip) meets the weak constraints only to discretisation
    # accuracy and is a degenerate point of them: the h = 0 stage only evaluates the Hessian.
    solve_start = False
    merit_scale = 1.0  # penalty of the line search's merit function / the Hessian's mu
    dual_safeguard = True  # reject multiplier steps far larger than the multipliers

    @property
    def n(self):
        return self.disc.n_control

    @property
    def settings(self):
        """What identifies this discrete problem: two problems with equal settings are the same
        problem (a Solution of one warm-starts the other)."""
        return (self.formulation, self.disc, self.model, self.loaded)

    @property
    def n_full(self):
        return 7 * self.n

    # ------------------------------------------------------------------ unknowns
    def expand(self, z, data: SceneData):
        """Full control values (G, E, d0) from the free unknowns z."""
        n = self.n
        ng = 3 * len(self.interior_gamma)
        nE = 3 * len(self.interior_E)
        Gi = z[:ng].reshape(-1, 3)
        a0, a1 = z[ng], z[ng + 1]
        Ei = z[ng + 2 : ng + 2 + nE].reshape(-1, 3)
        di = z[ng + 2 + nE :]
        G = jnp.concatenate(
            [data.p0[None], (data.p0 + a0 * data.t0)[None], Gi,
             (data.p1 - a1 * data.t1)[None], data.p1[None]]
        )
        E = jnp.concatenate([data.e0[None], Ei, data.e1[None]])
        if self.model.clamp_ruling == "fixed":
            d0 = jnp.concatenate([jnp.zeros(1), di, jnp.zeros(1)])
        else:
            d0 = di
        assert G.shape == (n, 3) and E.shape == (n, 3) and d0.shape == (n,)
        return G, E, d0

    def compress(self, control, data: SceneData):
        """Free unknowns z of full control values (G, E, d0) (the clamped entries are dropped)."""
        G, E, d0 = control
        a0 = jnp.dot(G[1] - data.p0, data.t0)
        a1 = jnp.dot(data.p1 - G[-2], data.t1)
        parts = [G[2:-2].ravel(), jnp.stack([a0, a1]), E[1:-1].ravel()]
        parts.append(d0[1:-1] if self.model.clamp_ruling == "fixed" else d0)
        return jnp.concatenate(parts)

    def tangent_columns(self, data: SceneData):
        """Coefficients (n_free, 3) of T: the column of z_j is sum_k coef[j,k] e_{gather_idx[j,k]}."""
        coef = np.zeros((self.n_free, 3))
        coef[:, 0] = 1.0
        coef = jnp.asarray(coef)
        ng = 3 * len(self.interior_gamma)
        coef = coef.at[ng].set(data.t0).at[ng + 1].set(-data.t1)
        return coef

    # ------------------------------------------------------------------ functional
    def values(self, z, data):
        G, E, d0 = self.expand(z, data)
        return local_values(self.basis.values, G, E, d0)

    def point_data(self, z, data):
        return point_quantities_batched(self.values(z, data), data.wbar, data.kg0, self.model.width_term)

    def constraints_from_points(self, pq):
        """Constraint vector c = [developability (n), geodesic (n), speed (n)].

        The pointwise constraints are imposed weakly, as local averages against the B-spline
        basis M_i of the d0 field: c_i = (1 / m_i) int M_i g du with m_i = int M_i du.  Imposing
        them at every quadrature point would be more conditions than unknowns (locking).  The
        speed condition |gamma_u| = 1 (the paper's (11d)) fixes the parametrisation to arc length
        in the same weak sense; its averages sum to the total length, so s(1) = 1 holds exactly.
        Arc length itself is always measured along the curve, so the strip never stretches.
        """
        b = self.basis
        W = jnp.asarray(self.test_values * b.weight[:, None])  # (Q, n_test)
        m = jnp.asarray(self.test_integral)
        g = jnp.stack([pq["dev"], pq["geo"], pq["length"] - 1.0], axis=1)  # (Q, 3)
        return ((W.T @ g) / m[:, None]).T.ravel()

    def constraint_weights(self):
        m = self.test_integral
        return jnp.asarray(np.concatenate([m, m, m]))

    def constraints(self, z, data):
        return self.constraints_from_points(self.point_data(z, data))

    def energy(self, z, data):
        pq = self.point_data(z, data)
        return jnp.dot(jnp.asarray(self.basis.weight), pq["energy"])

    def objective(self, z, data, lam, mu):
        """Augmented Lagrangian  Phi = Xi + gauge + sum_i m_i (lam_i c_i + mu/2 c_i^2)."""
        pq = self.point_data(z, data)
        w = jnp.asarray(self.basis.weight)
        base = jnp.dot(w, pq["energy"] + GAUGE_WEIGHT * pq["gauge"])
        c = self.constraints_from_points(pq)
        m = self.constraint_weights()
        return base + jnp.sum(m * (lam * c + 0.5 * mu * c * c))

    def bending_energy(self, z, data):
        """The bending energy (the minimised functional less its gauge term), units B / L."""
        return self.energy(z, data)

    def regular(self, z, data):
        """Whether |x| < 1 at the quadrature points (no edge of regression there)."""
        return jnp.max(jnp.abs(self.point_data(z, data)["x"])) < 1.0

    def load_potential(self, z, data):
        """The work of the loads (none in this formulation)."""
        return jnp.zeros((), z.dtype)

    def objective_and_constraints(self, z, data, lam, mu):
        return self.objective(z, data, lam, mu), self.constraints(z, data)

    def derivatives(self, z, data, lam, mu):
        """Gradient of the objective, constraints, Hessian and constraint Jacobian."""
        g = jax.grad(self.objective)(z, data, lam, mu)
        H, C = self.hessian_and_jacobian(z, data, lam, mu)
        return g, self.constraints(z, data), H, C

    def reaction_objective(self, z, data, lam, mu):
        """The objective as a function of the scene data at fixed unknowns: its derivatives in
        the clamp poses are the reactions (envelope theorem)."""
        return lambda d: self.objective(z, d, lam, mu)

    def metric(self):
        """No metric of the unknown fields: stability eigenvalues are Euclidean."""
        return None

    def diagnostics(self, z, data):
        """Residuals of the weak isometry conditions between the quadrature points (16 points
        per span), the width gauge and the regularity margin."""
        b = self.basis
        fine = make_basis(b.n, b.degree, 16)
        G, E, d0 = self.expand(z, data)
        v = local_values(fine.values, G, E, d0)
        pq = point_quantities_batched(v, data.wbar, data.kg0, self.model.width_term)
        s = pq["speed"]
        return dict(
            stretch=jnp.abs(jnp.dot(jnp.asarray(fine.weight), s) - 1.0),
            speed_deviation=jnp.max(jnp.abs(s - 1.0)),
            developability=jnp.max(jnp.abs(pq["dev"] / s)),
            geodesic_curvature=jnp.max(jnp.abs(pq["geo"] / s)),
            regularity_margin=1.0 - jnp.max(jnp.abs(pq["x"])),
            width_gauge=jnp.max(pq["gauge"]),
        )

    # ------------------------------------------------------------------ evaluation
    def evaluate_along(self, control, data, t):
        """Everything along the strip at the parameters u_i where the arc length is the fraction
        t_i (m,) of the centre line's (``_uniform``): (s, fields) with s the arc lengths (units L,
        s(1) the centre line's length) and the fields of ``DarbouxProblem.evaluate`` (energy
        density per unit length, B / L^2).  The Bishop angle sigma (sigma' = tau_g) by the
        cumulative trapezoid rule on the samples."""
        u, s = self._uniform(control, t)
        G, E, d0 = control
        B = [evaluate_basis(self.basis, u, k) for k in range(3)]
        v = local_values(B, G, E, d0)
        t = normalise(v[:, 0:3])
        Ev = v[:, 6:9]
        e = normalise(Ev - jnp.sum(Ev * t, 1, keepdims=True) * t)
        pq = point_quantities_batched(v, data.wbar, data.kg0, self.model.width_term)
        tg = pq["tg"]
        sigma = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (tg[1:] + tg[:-1]) * jnp.diff(s / s[-1]))])
        return s, dict(position=B[0] @ G, director=v[:, 12:13] * t + e, kappa_n=pq["kn"], kappa_g=pq["kg"],
                       tau_g=tg, d0=v[:, 12], energy_density=pq["energy"] / pq["speed"], regularity=pq["x"],
                       sigma=sigma, frame=jnp.stack([t, e, jnp.cross(t, e)], axis=2))

    def _arc_length_table(self, control):
        """Cumulative arc length at the knots (element boundaries), 16-point Gauss per element."""
        b = self.basis
        fine = make_basis(b.n, b.degree, 16)
        speed = safe_norm(jnp.asarray(fine.values[1]) @ control[0])
        per_elem = (jnp.asarray(fine.weight) * speed).reshape(b.n_elem, 16).sum(axis=1)
        return jnp.concatenate([jnp.zeros(1), jnp.cumsum(per_elem)])

    def _arc_length(self, control, table, u):
        b = self.basis
        h = 1.0 / b.n_elem
        e = jnp.clip(jnp.floor(u / h).astype(int), 0, b.n_elem - 1)
        left = e * h
        xg, wg = np.polynomial.legendre.leggauss(16)
        nodes = left[:, None] + (u - left)[:, None] * 0.5 * (jnp.asarray(xg)[None, :] + 1.0)
        speed = safe_norm(evaluate_basis(b, nodes, 1) @ control[0])
        return table[e] + 0.5 * (u - left) * (speed @ jnp.asarray(wg))

    def _uniform(self, control, t):
        """Parameters u_i with arc length s(u_i) = t_i s(1) (Newton on s(u)), and s."""
        table = self._arc_length_table(control)
        u = jnp.asarray(t)
        target = u * table[-1]
        for _ in range(4):
            s = self._arc_length(control, table, u)
            speed = safe_norm(evaluate_basis(self.basis, u, 1) @ control[0])
            u = jnp.clip(u - (s - target) / speed, 0.0, 1.0)
        return u, target

    def warm_start_state(self, init, data, old, shift, ratio):
        """Unknowns and start poses of a continuation from the Solution ``init``: its centre
        line rescaled to this scene's length and placed at the new start clamp."""
        G0, E, d0 = init.control
        control = (shift[None] + ratio * G0, E, d0)
        data0 = dataclasses.replace(data, p0=shift, t0=old.t0, e0=old.e0, p1=shift + ratio * old.p1,
                                    t1=old.t1, e1=old.e1)
        return control, data0

    # ------------------------------------------------------------------ Hessian by assembly
    def hessian_and_jacobian(self, z, data, lam, mu):
        """Exact Hessian of ``objective`` in z, assembled from 14 x 14 point Hessians, and the
        constraint Jacobian dc/dz.

        Phi = sum_q w_q h(v_q) + sum_i m_i (lam_i c_i + mu/2 c_i^2) with v_q = J_q x linear, so
        Hess = sum_q w_q J_q^T [d2h + lt_q . d2g] J_q + mu C^T diag(m) C, where lt_q are the
        multipliers lam + mu c interpolated to the points and C = dc/dx (banded rows).
        """
        b = self.basis
        wbar, kg0, wt = data.wbar, data.kg0, self.model.width_term
        v = self.values(z, data)
        pq = point_quantities_batched(v, wbar, kg0, wt)
        c = self.constraints_from_points(pq)
        mult = lam + mu * c
        M = jnp.asarray(self.test_values)
        nt = M.shape[1]
        lt = M @ mult.reshape(3, nt).T  # (Q, 3) multipliers at the points

        def h(vq, l):
            q = point_quantities(vq, wbar, kg0, wt)
            return (q["energy"] + GAUGE_WEIGHT * q["gauge"]
                    + l[0] * q["dev"] + l[1] * q["geo"] + l[2] * q["length"])

        def g(vq):
            q = point_quantities(vq, wbar, kg0, wt)
            return jnp.stack([q["dev"], q["geo"], q["length"]])

        Hv = jax.vmap(jax.hessian(h))(v, lt)  # (Q, 14, 14)
        Gv = jax.vmap(jax.jacfwd(g))(v)  # (Q, 3, 14)
        p1 = b.degree + 1
        ne, ng = b.n_elem, b.n_gauss
        k = 7 * p1
        perm = jnp.asarray(_SLOT_ORDER)
        w = jnp.asarray(b.weight)
        Nb = jnp.asarray(self.slot_basis)  # (Q, 7, 2, p+1)
        # Local values are (slot s, derivative order o) pairs of the 7 control slots
        # (G_xyz, E_xyz, d0), so the element matrix is a small contraction over o.
        Hso = Hv[:, perm][:, :, perm].reshape(-1, 7, 2, 7, 2) * w[:, None, None, None, None]
        T1 = jnp.einsum("qsoa,qsotp->qastp", Nb, Hso)
        He = jnp.einsum("qastp,qtpb->qasbt", T1, Nb).reshape(ne, ng, k, k).sum(axis=1)
        Gso = Gv[:, :, perm].reshape(-1, 3, 7, 2) * w[:, None, None, None]
        gl = jnp.einsum("qksoa,qsoa->qkas", Gso[..., None], Nb)  # (Q, 3, p+1, 7)
        Mw = jnp.asarray(self.test_local)  # (Q, q+1): M_{e+a}(u_q) / m_{e+a}
        q1 = Mw.shape[1]
        Ce = jnp.einsum("qa,qkbs->qkabs", Mw, gl).reshape(ne, ng, 3, q1, k).sum(axis=1)

        def add_element(e, HC):
            Hx, C = HC
            Hx = jax.lax.dynamic_update_slice(
                Hx, jax.lax.dynamic_slice(Hx, (7 * e, 7 * e), (k, k)) + He[e], (7 * e, 7 * e))
            for kk in range(3):
                r0 = kk * nt + e
                C = jax.lax.dynamic_update_slice(
                    C, jax.lax.dynamic_slice(C, (r0, 7 * e), (q1, k)) + Ce[e, kk], (r0, 7 * e))
            return Hx, C

        Hx, C = jax.lax.fori_loop(
            0, ne, add_element, (jnp.zeros((self.n_full, self.n_full)), jnp.zeros((3 * nt, self.n_full))))
        mw = self.constraint_weights()
        Hx = Hx + mu * (C.T * mw[None, :]) @ C
        return self.reduce_hessian(Hx, data), self.reduce_rows(C, data)

    def hessian(self, z, data, lam, mu):
        """Exact Hessian of ``objective`` in z (see ``hessian_and_jacobian``)."""
        return self.hessian_and_jacobian(z, data, lam, mu)[0]

    def reduce_rows(self, C, data):
        """C T: constraint Jacobian rows in the free unknowns."""
        idx = jnp.asarray(self.gather_idx)
        coef = self.tangent_columns(data)
        return jnp.einsum("ijk,jk->ij", C[:, idx], coef)

    def reduce_hessian(self, Hx, data):
        """T^T Hx T for the affine elimination x = T z + b."""
        idx = jnp.asarray(self.gather_idx)
        coef = self.tangent_columns(data)
        HT = jnp.einsum("ijk,jk->ij", Hx[:, idx], coef)  # (N, n_free)
        return jnp.einsum("jki,jk->ji", HT[idx, :], coef)

    # ------------------------------------------------------------------ shape measures
    def shape_change(self, z, dz, data):
        """Size of a change dz of the unknowns for the continuation's predictor cap (units L)."""
        return jnp.linalg.norm(dz)

    def shape_distance(self, za, zb, data):
        """Distance of two states for the continuation's branch check: the largest change of a
        control value (units L for the centre line)."""
        return jnp.max(jnp.abs(za - zb))

    # ------------------------------------------------------------------ IPOPT's NLP
    # IPOPT works on the full control values x = (G, E, d0), with the clamps as linear conditions
    # on them: the same functional as the Newton solver's (which eliminates the clamped values).
    def _split(self, x):
        """Full control values (G, E, d0) from IPOPT's flat vector."""
        n = self.n
        return x[: 3 * n].reshape(n, 3), x[3 * n: 6 * n].reshape(n, 3), x[6 * n:]

    @staticmethod
    def _join(control):
        G, E, d0 = control
        return jnp.concatenate([G.ravel(), E.ravel(), d0])

    def _clamp_conditions(self, x, data: SceneData):
        """The clamps as equality constraints on the control values: end points, tangent
        directions (the first and last control legs normal to the clamp's width direction and
        normal), width vectors, and d0 = 0 at both ends when the clamps fix the rulings."""
        G, E, d0 = self._split(x)
        n0, n1 = jnp.cross(data.t0, data.e0), jnp.cross(data.t1, data.e1)
        leg0, leg1 = G[1] - G[0], G[-1] - G[-2]
        parts = [G[0] - data.p0, G[-1] - data.p1,
                 jnp.stack([leg0 @ data.e0, leg0 @ n0, leg1 @ data.e1, leg1 @ n1]),
                 E[0] - data.e0, E[-1] - data.e1]
        if self.model.clamp_ruling == "fixed":
            parts.append(jnp.stack([d0[0], d0[-1]]))
        return jnp.concatenate(parts)

    def _local_pieces(self, x, data: SceneData):
        """Energy + width gauge, and the weak isometry conditions c_i, in full control values."""
        G, E, d0 = self._split(x)
        pq = point_quantities_batched(local_values(self.basis.values, G, E, d0), data.wbar, data.kg0,
                                      self.model.width_term)
        base = jnp.dot(jnp.asarray(self.basis.weight), pq["energy"] + GAUGE_WEIGHT * pq["gauge"])
        return base, self.constraints_from_points(pq)

    def ipopt_nlp(self, constraints: str):
        """The NLP that IPOPT solves (``_ipopt.py``): objective f(x, data, mu), constraints
        g(x, data) (the clamps; with ``"exact"`` also the weak isometry conditions, with
        ``"penalty"`` those as one fixed penalty mu/2 sum m_i c_i^2 in f), no hand-written
        Hessian (autodiff), and the constraint Jacobian in forward mode (many conditions)."""
        m = self.constraint_weights()
        if constraints == "penalty":
            def f(x, data, mu):
                base, c = self._local_pieces(x, data)
                return base + 0.5 * mu * jnp.sum(m * c * c)

            return f, self._clamp_conditions, None, False

        def f(x, data, mu):
            return self._local_pieces(x, data)[0]

        def g(x, data):
            return jnp.concatenate([self._clamp_conditions(x, data), self._local_pieces(x, data)[1]])

        return f, g, None, False

    def ipopt_start(self, data, init_control, default_start, uniform_start):
        """IPOPT's start: init's control values, or the Newton solver's start state (the
        best-fitting uniform state of the Darboux formulation, ``uniform_start``) fitted onto the
        B-splines, with the clamp conditions left to IPOPT."""
        return self._join(init_control if init_control is not None else uniform_start(data))

    def ipopt_solution(self, x, mult, data, constraints):
        """The unknowns and the isometry multipliers of IPOPT's end point: at a point that meets
        the (linear) clamp conditions, eliminating them again gives back the same control values."""
        z = self.compress(self._split(x), data)
        n_bc = int(self._clamp_conditions(x, data).shape[0])
        lam = (mult[n_bc:] / self.constraint_weights() if constraints == "exact" else jnp.zeros(self.n_constraints))
        return z, lam

    # ------------------------------------------------------------------ initial state
    def initial_state(self, data: SceneData):
        return self.stress_free(data)

    def stress_free(self, data: SceneData):
        """Control values of the flat, unstressed strip attached to the start clamp, and the end
        clamp pose (position, tangent, width direction) it has there.

        A straight strip for kg0 = 0, otherwise a circular arc turning towards the width
        direction; fitted by least squares at the quadrature points (the clamped end values are
        then exact by construction).
        """
        b = self.basis
        k = data.kg0
        u = jnp.asarray(b.u)
        small = jnp.abs(k) < 1e-8
        ks = jnp.where(small, 1.0, k)
        ang = k * u
        # Series for small curvature: sin(k u)/k ~ u, (1 - cos(k u))/k ~ k u^2 / 2.
        xs = jnp.where(small, u - k**2 * u**3 / 6.0, jnp.sin(ang) / ks)
        ys = jnp.where(small, 0.5 * k * u**2, (1.0 - jnp.cos(ang)) / ks)
        t0, e0 = data.t0, data.e0
        pts = data.p0[None] + xs[:, None] * t0[None] + ys[:, None] * e0[None]
        wdir = -jnp.sin(ang)[:, None] * t0[None] + jnp.cos(ang)[:, None] * e0[None]
        B0 = jnp.asarray(b.values[0])
        G = jnp.linalg.lstsq(B0, pts)[0]
        E = jnp.linalg.lstsq(B0, wdir)[0]
        ang1 = k
        x1 = jnp.where(small, 1.0 - k**2 / 6.0, jnp.sin(ang1) / ks)
        y1 = jnp.where(small, 0.5 * k, (1.0 - jnp.cos(ang1)) / ks)
        p1 = data.p0 + x1 * t0 + y1 * e0
        t1 = jnp.cos(ang1) * t0 + jnp.sin(ang1) * e0
        e1 = -jnp.sin(ang1) * t0 + jnp.cos(ang1) * e0
        G = G.at[0].set(data.p0).at[-1].set(p1)
        E = E.at[0].set(data.e0).at[-1].set(e1)
        d0 = jnp.zeros(self.n)
        return (G, E, d0), (p1, t1, e1)


@functools.lru_cache(maxsize=32)
def make_problem(disc: Discretisation, model: Model) -> Problem:
    if disc.grading != 0.0 or disc.kinks or disc.jumps or disc.extra_knots:
        raise InvalidSceneError("the local formulation runs on uniform knots: it takes no graded or extra knots and no "
                                "interior point loads; use the default (Darboux) formulation")
    n, p = disc.n_control, disc.degree
    basis = make_basis(n, p, disc.n_gauss)
    interior_gamma = np.arange(2, n - 2)
    interior_E = np.arange(1, n - 1)
    interior_d0 = np.arange(1, n - 1) if model.clamp_ruling == "fixed" else np.arange(n)
    # Full index layout, interleaved so that every element's control values are one contiguous
    # block: control point i holds G_i at 7i + (0, 1, 2), E_i at 7i + (3, 4, 5), d0_i at 7i + 6.
    cols = []
    for i in interior_gamma:
        for c in range(3):
            cols.append([7 * i + c] * 3)
    cols.append([7 * 1 + 0, 7 * 1 + 1, 7 * 1 + 2])  # alpha_0 moves G_1 along t_start
    cols.append([7 * (n - 2) + 0, 7 * (n - 2) + 1, 7 * (n - 2) + 2])  # alpha_1 moves G_{n-2}
    for i in interior_E:
        for c in range(3):
            cols.append([7 * i + 3 + c] * 3)
    for i in interior_d0:
        cols.append([7 * i + 6] * 3)
    gather_idx = np.array(cols, dtype=np.int32)
    # Free unknowns that are components of one 3-vector (G_i or E_i) share a group.
    _, groups = np.unique(np.where(gather_idx[:, 0] % 7 < 6, gather_idx[:, 0] // 7 * 7 + gather_idx[:, 0] % 7 // 3 * 3,
                                   gather_idx[:, 0]) + 1000000 * (np.arange(len(cols)) == len(interior_gamma) * 3)
                          + 2000000 * (np.arange(len(cols)) == len(interior_gamma) * 3 + 1), return_inverse=True)
    n_free = len(cols)
    # Basis value of each (slot, derivative order) pair: G slots carry orders (1, 2), E and d0
    # slots orders (0, 1), matching the local values [G_u, G_uu, E, E_u, d0, d0_u].
    N = basis.local  # (3, Q, p+1)
    orders = [(1, 2)] * 3 + [(0, 1)] * 4
    slot_basis = np.stack([np.stack([N[o] for o in orders[sl]], axis=1) for sl in range(7)], axis=1)
    # Constraint test functions: B-splines of degree q on the same spans.
    q = p if disc.test_degree is None else disc.test_degree
    n_test = basis.n_elem + q
    tknots = np.concatenate([np.zeros(q), np.linspace(0.0, 1.0, basis.n_elem + 1), np.ones(q)])
    test_values = _design(tknots, q, basis.u, 0)
    test_integral = test_values.T @ basis.weight
    cols = basis.element[:, None] + np.arange(q + 1)[None, :]
    test_local = np.take_along_axis(test_values, cols, axis=1) / test_integral[cols]
    return Problem(
        disc=disc, model=model, basis=basis, n_free=n_free, n_constraints=3 * n_test,
        gather_idx=gather_idx, interior_gamma=interior_gamma, interior_E=interior_E,
        interior_d0=interior_d0, slot_basis=slot_basis, test_values=test_values,
        test_integral=test_integral, test_local=test_local,
        groups=groups,
    )
