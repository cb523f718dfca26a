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

import jax.numpy as jnp
import numpy as np

from ._basis import _design
from ._darboux import DarbouxProblem, make_darboux_problem
from ._scene import Discretisation, Model

__all__ = ["PlanarProblem", "make_planar_problem", "is_planar"]

# Gauss points per knot span of the end-position integrals (cos and sin of a polynomial of degree
# p + 1): with 10 points the end position of uniform arcs up to kappa L = 4 pi is exact to
# round-off (1e-16; checked against sin(c)/c, (1 - cos c)/c).
N_QUAD = 10
# Tolerance of the planarity test, relative (positions / L, unit vectors).
PLANAR_TOL = 1e-12


def is_planar(data) -> bool:
    """Whether a (concrete, dimensionless) scene is planar in the sense of this module."""
    e0, t0 = np.asarray(data.e0), np.asarray(data.t0)
    off = max(abs(float(np.dot(np.asarray(data.p1) - np.asarray(data.p0), e0))),
              abs(float(np.dot(np.asarray(data.t1), e0))),
              float(np.max(np.abs(np.asarray(data.e1) - e0))),
              # an end force (load control) must lie in the plane too
              0.0 if data.a1 is None else abs(float(np.dot(np.asarray(data.a1), e0))))
    return bool(off <= PLANAR_TOL and float(data.kg0) == 0.0 and np.all(np.isfinite(t0)))


@dataclasses.dataclass(frozen=True, eq=False)
class PlanarProblem(DarbouxProblem):
    """The Darboux problem restricted to planar states (d0 = 0): unknowns kappa only."""

    quad_integral: np.ndarray = None  # (Q, n): int_0^{s_q} N_i ds at the quadrature points
    quad_weight: np.ndarray = None  # (Q,)
    end_integral: np.ndarray = None  # (n,): int_0^1 N_i ds

    formulation = "planar"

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
        """-f . gamma(1), with gamma(1) = p0 + X1 t0 + Z1 eta0 (see ``DarbouxProblem``)."""
        if not self.loaded:
            return jnp.zeros((), z.dtype)
        X1, Z1, _ = self._end(z)
        eta0 = jnp.cross(data.t0, data.e0)
        return -jnp.dot(data.f1, data.p0 + X1 * data.t0 + Z1 * eta0)

    def regularisation(self, z):
        return jnp.zeros((), z.dtype)  # d0 = 0: the ruling regularisation vanishes

    def regular(self, z, data):
        return jnp.asarray(True)  # x = 0 everywhere: no edge of regression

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

    def initial_state(self, data):
        """The uniform arc (constant kappa = c, |c| >= MIN_PREBEND) whose end pose best fits the
        requested one (as the Darboux start state restricted to planar arcs), closed form."""
        from ._darboux import MIN_PREBEND

        X, Z, theta_end = self._plane(data)
        cs = np.linspace(-4.0 * np.pi, 4.0 * np.pi, 161)
        cs = jnp.asarray(cs[np.abs(cs) >= MIN_PREBEND])
        x1, z1 = jnp.sin(cs) / cs, (1.0 - jnp.cos(cs)) / cs
        cost = jnp.sin(0.5 * (cs - theta_end)) ** 2 * 4.0 + (x1 - X) ** 2 + (z1 - Z) ** 2 + 1e-9 * cs**2
        c = cs[jnp.argmin(cost)]
        k = jnp.full(self.n, 1.0) * c
        eta0 = jnp.cross(data.t0, data.e0)
        p1 = data.p0 + jnp.sin(c) / c * data.t0 + (1.0 - jnp.cos(c)) / c * eta0
        t1 = jnp.cos(c) * data.t0 + jnp.sin(c) * eta0
        return (k, jnp.zeros(self.n)), (p1, t1, data.e0)


def _integrated_basis(basis, s):
    """int_0^s N_i(u) du for every basis function at the parameters s (numpy, exact: Gauss
    quadrature of the span-wise polynomials on every span below s and on the partial span)."""
    p = basis.degree
    xg, wg = np.polynomial.legendre.leggauss(p + 1)
    edges = np.linspace(0.0, 1.0, basis.n_elem + 1)
    per_span = []
    for a, b in zip(edges[:-1], edges[1:]):
        nodes = a + (b - a) * 0.5 * (xg + 1.0)
        per_span.append(0.5 * (b - a) * (wg @ _design(basis.knots, p, nodes, 0)))
    cum = np.concatenate([np.zeros((1, basis.n)), np.cumsum(per_span, axis=0)])
    e = np.clip(np.floor(s * basis.n_elem).astype(int), 0, basis.n_elem - 1)
    out = cum[e].copy()
    for i, (si, ei) in enumerate(zip(s, e)):
        a = edges[ei]
        nodes = a + (si - a) * 0.5 * (xg + 1.0)
        out[i] += 0.5 * (si - a) * (wg @ _design(basis.knots, p, nodes, 0))
    return out


@functools.lru_cache(maxsize=32)
def make_planar_problem(disc: Discretisation, model: Model, loaded: bool = False) -> PlanarProblem:
    base = make_darboux_problem(disc, Model(width_term=model.width_term, clamp_ruling="free"))
    basis = base.basis
    xg, wg = np.polynomial.legendre.leggauss(N_QUAD)
    h = 1.0 / basis.n_elem
    s = (np.arange(basis.n_elem)[:, None] * h + h * 0.5 * (xg[None, :] + 1.0)).ravel()
    w = np.tile(0.5 * h * wg, basis.n_elem)
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(DarbouxProblem)}
    fields.update(model=model, n_free=disc.n_control, n_constraints=2 if loaded else 3,
                  groups=np.arange(disc.n_control), loaded=bool(loaded))
    return PlanarProblem(**fields, quad_integral=_integrated_basis(basis, s), quad_weight=w,
                         end_integral=_integrated_basis(basis, np.array([1.0]))[0])

