r"""Kinematics of the intrinsic formulation: the Darboux frame integrated along the arc length,
and the end pose's first and second derivatives in the unknowns.

Two scalar B-spline fields (a, b) of the arc length s in [0, 1] give the Darboux vector

    \omega = (\tau_g(a, b), -\kappa_n, \kappa_g^\circ),   \kappa_n = a,

and the frame F = [t, e, \eta] and the centre line \gamma follow from the start clamp by

    F' = F [\omega]_\times,    \gamma' = t,

i.e. the pose Y = [[F, \gamma], [0, 1]] solves Y' = Y hat(\xi) with the body twist
\xi = (\omega, v), v = (1, 0, 0).  How the second field enters is one map, tau_g(a, b)
(``RulingTorsion``): with (a, b) = (kappa_n, d_0) developability det[t, d, d'] = 0 of the
director d = d_0 t + e gives \tau_g = -d_0 \kappa_n.  Another choice of fields (for example
(kappa_n, tau_g) itself) only replaces that map.

The ODE is integrated with a sixth-order Magnus method on SE(3) (``_lie.magnus6``) over
``substeps`` steps per knot span: step j of length h has the twist Omega_j from \xi at its
three Gauss nodes and the transform T_j = exp(hat(Omega_j)); the pose at s_j = j / N is
F_0 T_1 ... T_j (composed by sequential scans of element-wise 3 x 3 products,
``_lie.prefix_compose``, which XLA:CPU compiles into a few fused kernels).

The end pose G = T_1 ... T_N depends on the unknowns and the reference curvature only, not on
the clamp poses.  ``Kinematics.end_derivatives`` gives the first and second variation of a
function psi(G) of it (the end conditions and the load potential, passed in) without
differentiating through the product: each T_j depends only on the 2 (p + 1) control values of
its knot span, and the second variation is assembled from per-step blocks gathered per knot span,
prefix sums of the spans' velocities carried to the end frame and psi's own curvature in G.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._basis import Basis, _design, evaluate_basis, subdivide
from ._geometry import _SO3_GENERATORS, frame_matrix, small_einsum
from ._lie import (MAGNUS_NODES, Jet, exp_pairing_derivatives, jet_bracket, magnus6, prefix_compose, prefix_matmul,
                   product, se3_exp, small_matmul, small_matvec)

__all__ = ["Kinematics", "RulingTorsion", "RULING_TORSION", "Twist", "TWIST", "make_kinematics"]

# Generators hat(e_p) of se(3) as 4 x 4 matrices, twists ordered (omega, v): so(3)'s [e_i]_x,
# and the translations.
_SE3_GENERATORS = np.zeros((6, 4, 4))
_SE3_GENERATORS[:3, :3, :3] = np.moveaxis(_SO3_GENERATORS, -1, 0)
for _i in range(3):
    _SE3_GENERATORS[3 + _i, _i, 3] = 1.0


def _moved(G, xi):
    """G (I + hat(xi)): the pose G (4 x 4) moved by the body velocity xi (6,), to first order
    (derivatives in xi at 0 are those of G exp(hat(xi)))."""
    return G + small_matmul(G, small_einsum("p,pab->ab", xi, _SE3_GENERATORS))


def _se3_matrix(xi):
    """exp of twists (..., 6) as (..., 4, 4) matrices."""
    R, p = se3_exp(xi)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=R.dtype), R.shape[:-2] + (1, 4))
    return jnp.concatenate([jnp.concatenate([R, p[..., None]], -1), bottom], -2)


def _node_values(control, local, cols):
    """The two fields at the Magnus nodes of a set of steps, r (m, 6) = D y, from the basis
    values ``local`` (m, 3, q) at the nodes and the steps' span columns ``cols`` (m, q), with
    D (m, 6, 2q) = diag(local, local) (y: the span's q values of each field)."""
    k, a = control
    cols, BL = jnp.asarray(cols), jnp.asarray(local)
    r = jnp.concatenate([jnp.einsum("nik,nk->ni", BL, k[cols]), jnp.einsum("nik,nk->ni", BL, a[cols])], axis=1)
    zero = jnp.zeros_like(BL)
    D = jnp.concatenate([jnp.concatenate([BL, zero], axis=2), jnp.concatenate([zero, BL], axis=2)], axis=1)
    return r, D


def _body_velocities(om, D):
    """The steps' matrices T = exp(Omega) (m, 4, 4) and body velocities u = vee(T^-1 dT)
    (m, 6, 2q) in the span values y (r = D y), from the twists' jets ``om`` (forward mode along
    the 6 directions of r)."""
    T = _se3_matrix(om.x)
    dT = jax.vmap(lambda d: jax.jvp(_se3_matrix, (om.x,), (d,))[1], in_axes=1, out_axes=-1)(om.d)
    dT = small_einsum("nabr,nry->naby", dT, D)
    Rt = jnp.swapaxes(T[:, :3, :3], 1, 2)
    Ub = small_einsum("nij,njkm->nikm", Rt, dT[:, :3, :, :])  # rows of T^{-1} dT (last row 0)
    u = jnp.concatenate([jnp.stack([Ub[:, 2, 1], Ub[:, 0, 2], Ub[:, 1, 0]], axis=1), Ub[:, :, 3]], axis=1)
    return T, u


def _pairing_hessian(om, D, W):
    """Second derivatives (m, 2q, 2q) in the span values y of <W, exp(Omega(r))> (W: (m, 4, 4)):

        DOmega^T (d^2 <W, exp> / dOmega^2) DOmega + (d <W, exp> / dOmega) . d^2 Omega / dr^2,

    mapped through r = D y, the exponential's part in closed form (``exp_pairing_derivatives``)."""
    gO, HO = exp_pairing_derivatives(om.x, W)
    # (Dots, not ``small_einsum``: written element-wise, XLA fuses the long closed-form
    # expressions of HO and gO into the product and evaluates them again for every entry.)
    hr = jnp.einsum("nak,nkl,nbl->nab", om.d, HO, om.d) + jnp.einsum("nk,nabk->nab", gO, om.dd)
    return small_einsum("nry,nrs,nsx->nyx", D, hr, D)


def _spatial(P, u):
    """Body velocities u (m, 6, k) of frames at the poses P (m, 4, 4), in the base axes (the
    adjoint action: (R w, R v + p x R w))."""
    R, p = P[:, :3, :3], P[:, :3, 3]
    w = small_einsum("nij,njm->nim", R, u[:, :3])
    v = small_einsum("nij,njm->nim", R, u[:, 3:]) + jnp.cross(p[:, :, None], w, axis=1)
    return jnp.concatenate([w, v], axis=1)


def _rigid_inverse(P):
    """Inverses of rigid motions P (m, 4, 4): [[R^T, -R^T p], [0, 1]]."""
    Rt = jnp.swapaxes(P[:, :3, :3], 1, 2)
    p = -small_einsum("nij,nj->ni", Rt, P[:, :3, 3])
    return jnp.concatenate([jnp.concatenate([Rt, p[:, :, None]], 2), P[:, 3:]], 1)


# <M, hat(e_p)> and <M, hat(e_p) hat(e_q)> of a 4 x 4 M: the pairings of the first and second
# variation of a pose with the weights carried to the base axes.
_GENERATOR_PRODUCTS = np.einsum("pac,qcb->pqab", _SE3_GENERATORS, _SE3_GENERATORS)


class RulingTorsion:
    r"""The geodesic torsion of the fields (a, b) = (kappa_n, d_0): \tau_g = -d_0 \kappa_n
    (developability of the ruling d = d_0 t + e).

    The map's interface, for the kinematics: ``tau(a, b)`` at points, its gradient
    ``gradient(a, b)`` = (dtau/da, dtau/db) at the same points, and its second derivatives
    ``hessian`` = (d2/da2, d2/da db, d2/db2) as constants (the maps in use are at most
    bilinear, so the step jets' second derivatives are a constant table)."""

    hessian = (0.0, -1.0, 0.0)

    @staticmethod
    def tau(a, b):
        return -b * a

    @staticmethod
    def gradient(a, b):
        return -b, -a


    @staticmethod
    def start_field(c, eta):
        """The second field of the uniform state kappa_n = c, tau_g = -eta c (the start fit's
        grid, ``_start.py``): d_0 = eta."""
        return eta


RULING_TORSION = RulingTorsion()


class Twist:
    r"""The geodesic torsion as the second field itself, (a, b) = (kappa_n, tau_g): the
    regularised ribbon model's unknowns (``Model(formulation="ribbon")``)."""

    hessian = (0.0, 0.0, 0.0)

    @staticmethod
    def tau(a, b):
        return b

    @staticmethod
    def gradient(a, b):
        return jnp.zeros_like(b), jnp.ones_like(b)

    @staticmethod
    def start_field(c, eta):
        return -eta * c


TWIST = Twist()


@dataclasses.dataclass(frozen=True, eq=False)
class Kinematics:
    """The integration tables of the frame ODE and the integration itself (compared by identity:
    the problem that holds it compares by its settings)."""

    basis: Basis
    substeps: int
    step_basis: np.ndarray  # (N, 3, n): basis values at the Magnus nodes of every step
    step_local: np.ndarray  # (N, 3, p + 1): the non-zero entries of step_basis
    step_cols: np.ndarray  # (N, p + 1): their columns (the step's knot span's control values)
    # The diagnostics' sampling of the pose on the check grid (``sampled_poses``): for each grid
    # point its integration step, the partial step's length, and the basis at the partial step's
    # Magnus nodes (values, and their derivative in the grid point's s), dense and local.
    sample_step: np.ndarray  # (M,)
    sample_h: np.ndarray  # (M,)
    sample_basis: np.ndarray  # (2, M, 3, n)
    sample_local: np.ndarray  # (2, M, 3, p + 1)
    # Whether splines of n control values are evaluated locally (``local_basis``): the owner's
    # choice, asked at every evaluation, so that it can change after the tables are built.
    uses_local_basis: Callable[[int], bool]
    # tau_g as a function of the two fields (``RulingTorsion``).
    torsion: RulingTorsion = RULING_TORSION
    # The steps' start points s_j (N + 1,) (with s_N = 1) and lengths (N,): ``substeps`` equal
    # steps per knot span (uniform knots: j / N and 1 / N).
    step_start: np.ndarray | None = None
    step_h: np.ndarray | None = None

    @property
    def graded(self) -> bool:
        """Whether the steps are of unequal length (graded knots or kinks)."""
        return not self.basis.uniform

    def _h(self):
        """The steps' lengths, broadcastable against (N, 6) twists: 1 / N, or (N, 1) when unequal."""
        return jnp.asarray(self.step_h)[:, None] if self.graded else 1.0 / self.n_steps

    @property
    def n(self):
        return self.basis.n

    @property
    def n_steps(self):
        return self.step_basis.shape[0]

    @property
    def local_basis(self):
        """Evaluate the splines by gathering the p + 1 non-zero basis values per point (O(n)
        work) instead of contracting dense (points x n) tables (O(n^2), but fewer and faster
        operations while n is small: about 20% of a warm solve at the default n = 20)."""
        return self.uses_local_basis(self.n)

    def _at_points(self, dense, local, cols, c):
        """Spline values sum_i N_i(u) c_i at a set of points: the dense table (..., n) contracted
        with c, or (``local_basis``) the p + 1 non-zero values ``local`` (..., p + 1) with the
        control values gathered at their columns ``cols`` (broadcastable to local)."""
        if c is None:  # (a function of the control values, for several of them at the same points)
            return lambda c: self._at_points(dense, local, cols, c)
        if self.local_basis:
            return jnp.sum(jnp.asarray(local) * c[jnp.asarray(cols)], -1)
        return jnp.asarray(dense) @ c

    # ------------------------------------------------------------------ frame integration
    def _twists_of(self, kn, b, kg0):
        """Twists (..., 6) from kappa_n and the second field b at the points."""
        w = jnp.stack([self.torsion.tau(kn, b), -kn, jnp.broadcast_to(kg0, kn.shape)], axis=-1)
        v = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], dtype=w.dtype), w.shape)
        return jnp.concatenate([w, v], axis=-1)

    def _steps(self, kn, b, kg0, h):
        """(R, p) of Magnus steps of length h (broadcast against (m, 1)) from kappa_n and the
        second field at their three nodes (m, 3)."""
        xi = self._twists_of(kn, b, kg0)  # (m, 3, 6)
        return se3_exp(magnus6(xi[:, 0], xi[:, 1], xi[:, 2], h))

    def step_transforms(self, control, data):
        """(R, p) of every integration step, (N, 3, 3) and (N, 3), in the body axes at its start."""
        k, a = control
        at_nodes = self._at_points(self.step_basis, self.step_local, self.step_cols[:, None, :], None)
        return self._steps(at_nodes(k), at_nodes(a), data.kg0, self._h())

    def node_poses(self, control, data):
        """Frames (N + 1, 3, 3) and positions (N + 1, 3) at the steps' start points s_j (j / N
        on uniform knots)."""
        R, p = self.step_transforms(control, data)
        Rc, pc = prefix_compose(R, p)
        F0 = frame_matrix(data.t0, data.e0)
        F = jnp.concatenate([F0[None], small_matmul(F0, Rc)])
        x = jnp.concatenate([data.p0[None], data.p0 + small_matvec(F0, pc)])
        return F, x

    def end_transform(self, control, data):
        """The end pose (R, p) in the start clamp's axes: the product of the step transforms.
        It depends on the unknowns and the reference curvature only, not on the clamp poses."""
        return product(*self.step_transforms(control, data))

    @staticmethod
    def _placed(R, p, data):
        """A transform (R, p) in the start clamp's axes as a frame and position in the scene."""
        F0 = frame_matrix(data.t0, data.e0)
        return small_matmul(F0, R), data.p0 + small_matvec(F0, p)

    @staticmethod
    def _clamp_transform(data):
        """The end clamp's pose (R, p) in the start clamp's axes (``_placed``'s inverse): the end
        transform an equilibrium meets."""
        F0 = frame_matrix(data.t0, data.e0)
        return small_matmul(F0.T, frame_matrix(data.t1, data.e1)), small_matvec(F0.T, data.p1 - data.p0)

    def end_pose(self, control, data):
        """Frame and position at s = 1."""
        return self._placed(*self.end_transform(control, data), data)

    def poses_at(self, control, data, s):
        """Frames (m, 3, 3) and positions (m, 3) at arc lengths s (m,) in [0, 1]: the pose at the
        integration node below s, then one partial Magnus step."""
        N = self.n_steps
        if self.graded:
            starts = jnp.asarray(self.step_start)
            j = jnp.clip(jnp.searchsorted(starts, s, side="right") - 1, 0, N - 1)
            s0 = starts[j]
        else:
            j = jnp.clip(jnp.floor(s * N).astype(int), 0, N - 1)
            s0 = j / N
        hs = s - s0
        nodes = s0[:, None] + hs[:, None] * jnp.asarray(MAGNUS_NODES)[None, :]
        return self.partial_poses(control, data, j, hs, evaluate_basis(self.basis, nodes, 0))

    def partial_poses(self, control, data, j, hs, B):
        """Poses at the points s = s_j + hs (hs below step j's length): the pose at integration node j, then one
        Magnus step of length hs, from the basis values B (m, 3, n) at its Magnus nodes (a static
        table where the points are fixed)."""
        k, a = control
        F, x = self.node_poses(control, data)
        R, p = self._steps(B @ k, B @ a, data.kg0, hs[:, None])
        Fj = F[j]
        return small_matmul(Fj, R), x[j] + small_matvec(Fj, p)

    def sampled_poses(self, control, data):
        """Frames and positions (M, 3, 3), (M, 3) on the check grid (16 points per span), and their
        derivatives in s: ``poses_at`` at the grid and its forward-mode derivative along s, with
        the grid's basis tables computed once (``make_kinematics``).  The derivatives are
        those of the integrated poses (the partial Magnus step differentiated in its length and
        nodes), not the ODE's right-hand side, so the pointwise residuals built from them measure
        the integration error.  Also returns the node poses (``node_poses``)."""
        k, a = control
        F, x = self.node_poses(control, data)
        j = jnp.asarray(self.sample_step)
        cols = jnp.asarray(self.step_cols)[j][:, None, :]
        B, dB = (self._at_points(self.sample_basis[i], self.sample_local[i], cols, None) for i in range(2))
        partial = lambda kn, b, hs: self._steps(kn, b, data.kg0, hs[:, None])  # noqa: E731
        (R, p), (dR, dp) = jax.jvp(partial, (B(k), B(a), jnp.asarray(self.sample_h)),
                                   (dB(k), dB(a), jnp.ones(j.shape[0], k.dtype)))
        Fj = F[j]
        rot = lambda A: small_matmul(Fj, A)  # noqa: E731
        move = lambda v: small_matvec(Fj, v)  # noqa: E731
        return (rot(R), x[j] + move(p)), (rot(dR), move(dp)), (F, x)

    # ------------------------------------------------------------------ end pose derivatives
    def _step_jets(self, r, kg0, h=None):
        """The steps' Magnus twists (N, 6) with their derivatives (N, 6, 6) and second
        derivatives (N, 6, 6, 6) in r = (kappa_n, b) at the step's three Magnus nodes: the
        nodes' twists (tau_g(kappa_n, b), -kappa_n, kg0, 1, 0, 0) have the first derivatives
        of ``torsion`` and its constant second ones (bilinear in r for the ruling fields), and
        the Magnus formula on jets carries both derivatives exactly (``_lie.Jet``).  ``h``: the
        steps' lengths (N,) (default: the integration steps'; partial steps for the loads)."""
        kn, b = r[:, :3], r[:, 3:]
        xi = self._twists_of(kn, b, kg0)  # (N, 3, 6)
        ga, gb = self.torsion.gradient(kn, b)  # (N, 3) each
        haa, hab, hbb = self.torsion.hessian
        eye = np.eye(6)

        def node(i):
            d_tau = ga[:, i, None] * eye[i] + gb[:, i, None] * eye[3 + i]  # (N, 6 directions)
            d_kappa = jnp.broadcast_to(-eye[i], d_tau.shape)
            z6 = jnp.zeros_like(d_tau)
            d = jnp.stack([d_tau, d_kappa, z6, z6, z6, z6], -1)
            dd = np.zeros((6, 6, 6))
            dd[i, i, 0] = haa
            dd[i, 3 + i, 0] = dd[3 + i, i, 0] = hab
            dd[3 + i, 3 + i, 0] = hbb
            return Jet(xi[:, i], d, jnp.asarray(dd))

        if h is None and not self.graded:
            return magnus6(node(0), node(1), node(2), 1.0 / self.n_steps, bracket=jet_bracket)
        # Each Magnus term is linear in h xi (the brackets of h-scaled terms): the step of length
        # h_j from the nodes' jets scaled by h_j, with h = 1.
        h = jnp.asarray(self.step_h if h is None else h)

        def scaled(jet):
            return Jet(h[:, None] * jet.x, h[:, None, None] * jet.d, h[:, None, None, None] * jet.dd)

        return magnus6(scaled(node(0)), scaled(node(1)), scaled(node(2)), 1.0, bracket=jet_bracket)

    def step_selection(self, free_full):
        """One-hot (N, 2q, n_free): row a of step j selects its control y_j[a] (the span's q
        kappa_n values, then its q values of the second field, as in ``_end_pieces``) among the
        free unknowns, whose indices in the full controls are ``free_full`` (a zero row for a
        clamped value)."""
        n, N = self.n, self.step_cols.shape[0]
        ycols = np.concatenate([self.step_cols, self.step_cols + n], axis=1)
        S = np.zeros((N, ycols.shape[1], 2 * n))
        S[np.arange(N)[:, None], np.arange(ycols.shape[1])[None, :], ycols] = 1.0
        return S[:, :, np.asarray(free_full)]

    def span_selection(self, free_full):
        """``step_selection`` of each knot span's steps (N_s, 2q, n_free): the steps of a span
        share their controls."""
        return self.step_selection(free_full)[:: self.substeps]

    def assemble(self, blocks, free_full):
        """The dense matrix (n_free, n_free) sum_J S_J^T L_J S_J of per-span blocks L_J
        (N_s, 2q, 2q) in the spans' controls y_J ([kappa_n (q), second field (q)] order), S_J the
        span's one-hot selection (``span_selection``): two contractions (dots), not scatter-adds
        (slow on CPU), of N_s 2q rows (not one per step or quadrature point)."""
        S = jnp.asarray(self.span_selection(free_full))
        return jnp.einsum("jam,jak->mk", S, jnp.einsum("jab,jbk->jak", blocks, S))

    def end_derivatives(self, control, data, psi, free_full, lam, mu=None, span_blocks=None):
        r"""The end conditions c (m,), their Jacobian C (m, n_free) and the Hessian of
        lam . c + load potential (n_free, n_free), without differentiating through the product
        of the N step transforms.  ``psi(G, data) -> (c, load)``: the end conditions and the
        load potential as functions of the end pose G (4 x 4, in the start clamp's axes);
        ``free_full``: the free unknowns' indices in the full controls (``step_selection``);
        ``span_blocks``: further per-span Hessian blocks (N_s, 2q, 2q) added to the result (the
        energy's, ``assemble``' order), assembled with the end conditions' own.

        The end pose is G = T_1 ... T_N, each T_j = exp(Omega_j) depending only on the 2 (p + 1)
        control values y_j of its knot span.  With the body velocities u_j = vee(T_j^{-1} dT_j)
        (6 x 2(p+1)) carried to the end frame, eta_j = Ad(S_{j+1}^{-1}) u_j (S_j = T_j ... T_N),
        the first variation is G^{-1} dG = hat(sum_j eta_j dy_j), and for psi = lam . c + load
        potential, with W = dpsi/dG at G and S_pq = d^2 psi(G (I + hat(xi))) / dxi_p dxi_q,

            d^2 psi = sum_j d^2_{y_j} <W_j, T_j>  +  2 sum_{j<k} <G^T W, hat(eta_j dy_j) hat(eta_k dy_k)>
                      + (J dy)^T S (J dy),

        W_j = (T_1..T_{j-1})^T W S_{j+1}^T, J = sum_j eta_j (scattered into the unknowns).  The
        first two terms are psi's first derivative along the second variation of G: one small
        autodiff Hessian per step, and the pairs j < k through Q_pq = <G^T W, hat(e_p) hat(e_q)>
        (6 x 6).  The steps of a knot span share its controls, so both are gathered per span
        first: the span's own blocks sum_j d^2 <W_j, T_j> plus its pairs of substeps, and for
        pairs in different spans J < K the span velocities E_J = sum_{j in J} eta_j with their
        prefix sums P_K = sum_{J<K} E_J (``_structured``'s form, written out).  The last term is
        psi's own curvature in the end pose (the rotational conditions are not affine in G).
        O(N n) work instead of n passes of forward mode over the whole integrator.  With mu also
        the gradient of the end part of the augmented Lagrangian (``_end_pieces``' g_twist) in
        the unknowns."""
        e = self._end_pieces(control, data, psi, lam, mu)
        local, E, QE = self.end_span_pieces(e)
        if span_blocks is not None:
            local = local + span_blocks
        H, Js = self.assemble_pairs(local, E, QE, free_full)
        J = jnp.sum(Js, axis=0)  # the Jacobian of G in end axes
        C = e["A"] @ J
        H = H + J.T @ e["Sg"] @ J
        if mu is None:
            return e["c"], C, H
        return e["c"], C, H, e["g_twist"] @ J

    def end_span_pieces(self, e):
        """``span_pieces`` of ``_end_pieces``' second variation ``e``: the steps' end-frame
        velocities eta_j paired with the later ones through Q."""
        return self.span_pieces(e["eta"], small_einsum("pq,nqa->npa", e["Q"], e["eta"]), e["hj"])

    def span_pieces(self, vel, Z, h):
        """The per-span form of a second variation  sum_j y_j^T h_j y_j + 2 sum_{j<k} (vel_j y_j) . (Z_k y_k)
        over the steps (vel, Z (N, 6, 2q): the steps' velocities and their pairing with a later
        factor; h (N, 2q, 2q)): each span's own blocks (N_s, 2q, 2q), its steps' h_j and the pairs
        of its substeps a < b, and the spans' sums of vel and Z (N_s, 6, 2q), in the span's
        [kappa_n (q), second field (q)] order (``assemble_pairs``)."""
        sub, q2 = self.substeps, vel.shape[-1]
        v, z = vel.reshape(-1, sub, 6, q2), Z.reshape(-1, sub, 6, q2)
        pre = jnp.cumsum(v, axis=1) - v
        within = small_einsum("jbpa,jbpc->jac", pre, z)
        local = jnp.sum(h.reshape(-1, sub, q2, q2), axis=1) + within + jnp.swapaxes(within, 1, 2)
        return local, jnp.sum(v, axis=1), jnp.sum(z, axis=1)

    def assemble_pairs(self, local, E, Z, free_full):
        """The dense matrix (n_free, n_free) of ``span_pieces``' second variation, and the spans'
        velocities in the unknowns Js (N_s, 6, n_free).  Each span's controls among the free
        unknowns are a constant one-hot S_J (2q, n_free), so that scattering and assembling are
        contractions (dots), not scatter-adds (slow on CPU); with the prefix sums P_J of Js over
        the spans before J, sum_J S_J^T L_J S_J + X + X^T (X = sum_J P_J^T Z_J S_J, the pairs in
        different spans) is Z + Z^T with Z = sum_J S_J^T (L_J S_J / 2 + Z_J^T P_J): one
        contraction (the blocks L_J are symmetric)."""
        S = jnp.asarray(self.span_selection(free_full))
        Js = jnp.einsum("jpa,jam->jpm", E, S)
        P = jnp.cumsum(Js, axis=0) - Js
        M = jnp.einsum("jpa,jpm->jam", Z, P)
        Zm = jnp.einsum("jam,jak->mk", S, 0.5 * jnp.einsum("jab,jbk->jak", local, S) + M)
        return Zm + Zm.T, Js

    def _end_pieces(self, control, data, psi, lam, mu):
        """The per-step pieces of ``end_derivatives`` (its docstring has the formulas) for the end
        function ``psi(G, data) -> (c, load)``: the end conditions c, their derivative A (m, 6) in
        the end pose's body velocity, the end-frame velocities eta (N, 6, 2q) and per-step second
        derivatives hj (N, 2q, 2q) in each step's controls y_j ([kappa_n, b] order:
        ``step_selection``), the 6 x 6 matrices Q (cross terms) and Sg (psi's curvature in the end
        pose), and the gradient of the end part in the end pose's body velocity, g_twist (6,)
        (with mu)."""
        # Each step depends on y_j only through the two fields at its three nodes, r_j = D_j y_j
        # (D_j = diag(BL_j, BL_j)): per-step derivatives in r (6 directions, not 2 (p + 1)).
        r, D = _node_values(control, self.step_local, self.step_cols)
        # The steps' twists with their first and second derivatives in r (``_step_jets``), the
        # step matrices, and their derivatives along the twist's (forward mode, 6 directions).
        om = self._step_jets(r, data.kg0)
        T, u = _body_velocities(om, D)
        P = prefix_matmul(T)  # T_1 .. T_j
        G = P[-1]
        eye = jnp.eye(4, dtype=T.dtype)[None]
        before = jnp.concatenate([eye, P[:-1]])  # T_1 .. T_{j-1}
        # T_{j+1} .. T_N = (T_1 .. T_j)^-1 G (rigid motions: the inverse is a transpose; one
        # scan instead of a second one in reverse).
        Rp, pp = P[:, :3, :3], P[:, :3, 3]
        Rs = small_einsum("nji,jk->nik", Rp, G[:3, :3])
        ps = small_einsum("nji,nj->ni", Rp, G[None, :3, 3] - pp)
        after = jnp.concatenate([jnp.concatenate([Rs, ps[:, :, None]], 2),
                                 jnp.broadcast_to(G[3:], (T.shape[0], 1, 4))], 1)

        # The end conditions and the load in the end pose: value and pull-backs of the weights
        # (lam, 1) and (lam + mu c, 1) from one linearisation.
        (c, _), pull = jax.vjp(lambda G: psi(G, data), G)
        W = pull((lam, jnp.ones((), T.dtype)))[0]
        # Body velocities of each step, carried to the end frame.
        Ra, pa = after[:, :3, :3], after[:, :3, 3]
        w_, v_ = u[:, :3], u[:, 3:]  # (N, 3, 2q)
        eta = jnp.concatenate([small_einsum("nji,njm->nim", Ra, w_),
                               small_einsum("nji,njm->nim", Ra, v_ - jnp.cross(pa[:, :, None], w_, axis=1))], axis=1)

        xi0 = jnp.zeros(6, T.dtype)

        def slopes(xi):  # first derivatives in the end pose's body velocity (twice: value and aux)
            j = jax.jacfwd(lambda xi: psi(_moved(G, xi), data))(xi)
            return j, j

        # First and second derivatives of (c, load) in the body velocity, in one forward-over-forward pass.
        (Hc, Hl), (A, _) = jax.jacfwd(slopes, has_aux=True)(xi0)  # (m, 6, 6), (6, 6); A (m, 6)
        # Per-step second derivatives, at the transported weights W_j.
        Wj = small_einsum("nba,bc,ndc->nad", before, W, after)  # before^T W after^T
        # d^2 <W_j, exp(Omega(r))> / dr^2 = DOmega^T (d^2 <W_j, exp> / dOmega^2) DOmega
        #                                     + (d <W_j, exp> / dOmega) . d^2 Omega / dr^2,
        # the exponential's part in closed form (``exp_pairing_derivatives``).
        hj = _pairing_hessian(om, D, Wj)
        Wt = small_matmul(G.T, W)
        Q = small_einsum("ab,pqab->pq", Wt, _GENERATOR_PRODUCTS)
        Sg = small_einsum("m,mpq->pq", lam, Hc) + Hl
        out = dict(c=c, A=A, eta=eta, hj=hj, Q=Q, Sg=Sg)
        if mu is not None:
            # The gradient of (lam + mu c) . c + load potential, whose value is the augmented
            # Lagrangian's end part up to mu/2 |c|^2: d psi = <W', G hat(J dz)>.
            W2 = pull((lam + mu * c, jnp.ones((), T.dtype)))[0]
            out["g_twist"] = small_einsum("ab,pab->p", small_matmul(G.T, W2), _SE3_GENERATORS)
        return out


    def chain_derivatives(self, control, kg0, node_weights, leaves, free_full):
        r"""Gradient (n_free,) and Hessian (n_free, n_free) in the free unknowns of a functional
        linear in the poses along the strip,

            V = sum_j <A_j, P_j> + sum_k <W_k, P_{m_k} E_k>,

        P_j = T_0 .. T_{j-1} the pose at integration node j (P_0 = I, in the start clamp's axes),
        A (N + 1, 4, 4) the weights of the node poses (``node_weights``, or None), and ``leaves``
        = (m, h, local, W), or None: points inside step m_k (m (K,) static), reached from node
        m_k by a partial Magnus step E_k of length h_k with the basis values ``local`` (K, 3, q)
        at its nodes (the span's columns: those of step m_k), with weights W (K, 4, 4).  The
        loads along the strip are of this form (their potential is -f . gamma at points).

        Without differentiating through the prefix products.  With the spatial velocities
        zeta_i = Ad(P_{i+1}) u_i of the steps (u_i = vee(T_i^-1 dT_i)) and zeta_k = Ad(G_k) u_k of
        the partial steps (G_k = P_{m_k} E_k), a pose's variation is dG = (sum_{i in G} hat(zeta_i) dy_i) G,
        so with M_i = sum of W G^T over the points beyond step i (a suffix sum, in base axes),

            dV  = sum_i <M_i, hat(zeta_i dy_i)> + sum_k <W_k G_k^T, hat(zeta_k dy_k)>,
            d^2 V = sum_i d^2_{y_i} <Wt_i, T_i> + sum_k d^2_{y_k} <P_{m_k}^T W_k, E_k>
                    + 2 sum_{i < l} zeta_i^T Q_l zeta_l  (l a step or a partial step beyond i),

        Wt_i = P_i^T M_i P_{i+1}^-T and Q_pq = <M, hat(e_p) hat(e_q)> at the later factor (the
        product rule on the ordered factors of each pose).  O(N n) work: prefix sums of the
        scattered zeta_i, as in ``end_derivatives``."""
        r, D = _node_values(control, self.step_local, self.step_cols)
        om = self._step_jets(r, kg0)
        T, u = _body_velocities(om, D)
        P = prefix_matmul(T)  # P[i] = T_0 .. T_i: the pose at node i + 1
        eye = jnp.broadcast_to(jnp.eye(4, dtype=T.dtype), (1, 4, 4))
        nodes = jnp.concatenate([eye, P])  # (N + 1, 4, 4): node poses
        N = T.shape[0]
        zeta = _spatial(P, u)  # (N, 6, 2q)
        # W G^T of the points at each node (N + 1, 4, 4), and the partial steps' pieces.
        at_node = jnp.zeros((N + 1, 4, 4), T.dtype)
        if node_weights is not None:
            at_node = at_node + small_einsum("jab,jcb->jac", node_weights, nodes)
        gy = hy = Z = 0.0
        if leaves is not None:
            m, h, local, W = leaves
            m = np.asarray(m)
            r_k, D_k = _node_values(control, local, np.asarray(self.step_cols)[m])
            om_k = self._step_jets(r_k, kg0, h)
            E, u_k = _body_velocities(om_k, D_k)
            base = nodes[m]
            G = small_einsum("kab,kbc->kac", base, E)
            zeta_k = _spatial(G, u_k)
            WG = small_einsum("kab,kcb->kac", W, G)
            # (Per step: the partial steps inside it, summed by a constant one-hot matrix.)
            onehot = jnp.asarray((np.arange(N)[:, None] == m[None, :]).astype(float))
            at_node = at_node + jnp.einsum("jk,kab->jab", jnp.asarray((np.arange(N + 1)[:, None] == m[None, :]).astype(float)), WG)
            gy = jnp.einsum("jk,kpa,kp->ja", onehot, zeta_k, small_einsum("kab,pab->kp", WG, _SE3_GENERATORS))
            hy = jnp.einsum("jk,kab->jab", onehot, _pairing_hessian(om_k, D_k, small_einsum("kba,kbc->kac", base, W)))
            Z = jnp.einsum("jk,kpq,kqa->jpa", onehot,
                           small_einsum("kab,pqab->kpq", WG, _GENERATOR_PRODUCTS), zeta_k)
        # M_i: the points beyond step i (at nodes i + 1 .. N), a suffix sum.
        M = jnp.cumsum(at_node[::-1], axis=0)[::-1][1:]
        gy = gy + small_einsum("npa,np->na", zeta, small_einsum("nab,pab->np", M, _SE3_GENERATORS))
        Wt = small_einsum("nba,nbc,ndc->nad", nodes[:-1], M, _rigid_inverse(P))
        hy = hy + _pairing_hessian(om, D, Wt)
        Z = Z + small_einsum("npq,nqa->npa", small_einsum("nab,pqab->npq", M, _GENERATOR_PRODUCTS), zeta)
        # Gathered per knot span (its steps share its controls, as in ``end_derivatives``).
        H, _ = self.assemble_pairs(*self.span_pieces(zeta, Z, hy), free_full)
        S = jnp.asarray(self.span_selection(free_full))
        g = jnp.einsum("ja,jam->m", jnp.sum(gy.reshape(-1, self.substeps, gy.shape[-1]), axis=1), S)
        return g, H


def make_kinematics(basis: Basis, substeps: int, grid: np.ndarray, uses_local_basis) -> Kinematics:
    """The integration tables for ``substeps`` Magnus steps per knot span of ``basis``, and the
    diagnostics' sampling at the arc lengths ``grid`` (the problem's check grid)."""
    n, p = basis.n, basis.degree
    n_steps = basis.n_elem * substeps
    graded = not basis.uniform
    if graded:
        step_start = np.concatenate([subdivide(basis.bounds, substeps), [1.0]])
        step_h = np.diff(step_start)
        nodes = step_start[:-1, None] + step_h[:, None] * MAGNUS_NODES[None, :]
    else:
        step_start, step_h = np.arange(n_steps + 1) / n_steps, np.full(n_steps, 1.0 / n_steps)
        nodes = (np.arange(n_steps)[:, None] + MAGNUS_NODES[None, :]) / n_steps
    step_basis = _design(basis.knots, p, nodes.ravel(), 0).reshape(n_steps, 3, n)
    span = np.repeat(np.arange(basis.n_elem), substeps)
    step_cols = basis.first[span][:, None] + np.arange(p + 1)[None, :]
    step_local = np.take_along_axis(step_basis, np.broadcast_to(step_cols[:, None, :], (n_steps, 3, p + 1)), axis=2)
    assert np.allclose(np.abs(step_basis).sum(axis=2), np.abs(step_local).sum(axis=2))
    # The diagnostics' sampling (``sampled_poses``): grid point s = s_j + h, nodes s_j + h c_k,
    # whose s-derivative is c_k.
    if graded:
        sample_step = np.clip(np.searchsorted(step_start, grid, side="right") - 1, 0, n_steps - 1)
        sample_h = grid - step_start[sample_step]
        sample_nodes = step_start[sample_step][:, None] + sample_h[:, None] * MAGNUS_NODES[None, :]
    else:
        sample_step = np.clip(np.floor(grid * n_steps).astype(int), 0, n_steps - 1)
        sample_h = grid - sample_step / n_steps
        sample_nodes = sample_step[:, None] / n_steps + sample_h[:, None] * MAGNUS_NODES[None, :]
    sample_basis = np.stack([_design(basis.knots, p, sample_nodes.ravel(), 0).reshape(len(grid), 3, n),
                             _design(basis.knots, p, sample_nodes.ravel(), 1).reshape(len(grid), 3, n)
                             * MAGNUS_NODES[None, :, None]])
    sample_cols = step_cols[sample_step]
    sample_local = np.take_along_axis(
        sample_basis, np.broadcast_to(sample_cols[None, :, None, :], (2, len(grid), 3, p + 1)), axis=3)
    assert np.allclose(np.abs(sample_basis).sum(axis=3), np.abs(sample_local).sum(axis=3))
    return Kinematics(basis=basis, substeps=substeps, step_basis=step_basis, step_local=step_local, step_cols=step_cols,
                      sample_step=sample_step, sample_h=sample_h, sample_basis=sample_basis, sample_local=sample_local,
                      uses_local_basis=uses_local_basis, step_start=step_start, step_h=step_h)
