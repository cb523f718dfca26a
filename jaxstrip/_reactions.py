"""Clamp reactions as derivatives of the equilibrium's functional with respect to the clamp poses."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ._problem import SceneData

__all__ = ["reactions"]


def _rotate_frame(data: SceneData, which: str, w):
    """A clamp's frame turned by the small rotation w, to first order: (I + [w]_x) t = t + w x t.
    Only its derivative at w = 0 is used (the reactions), where it equals exp([w]_x)'s."""
    turn = lambda v: v + jnp.cross(w, v)  # noqa: E731
    if which == "start":
        return dataclasses.replace(data, t0=turn(data.t0), e0=turn(data.e0))
    return dataclasses.replace(data, t1=turn(data.t1), e1=turn(data.e1))


def reactions(problem, z, data, lam, mu):
    """Reactions as derivatives of the augmented Lagrangian with respect to the clamp poses, at
    fixed free unknowns: by the envelope theorem this is the derivative of the equilibrium energy
    (the eliminated control values move with the clamps).

    Under load control the objective is the total potential: its derivative in the end clamp's
    position is the clamp's reaction across the force (it slides freely along it), and the force on
    the strip at the end is that plus the applied force; the start clamp's force balances both."""
    at = problem.reaction_objective(z, data, lam, mu)

    def f(p0, p1, w0, w1):
        d = _rotate_frame(_rotate_frame(data, "start", w0), "end", w1)
        d = dataclasses.replace(d, p0=d.p0 + p0, p1=d.p1 + p1)
        return at(d)

    zero = jnp.zeros(3)
    f0, f1, m0, m1 = jax.grad(f, argnums=(0, 1, 2, 3))(zero, zero, zero, zero)
    if problem.loaded:
        f1 = f1 + data.f1
    if problem.loads.moments:
        # A point moment's work is -M . psi with psi the rotation of the cross-section it acts on,
        # which turns rigidly with the start frame at fixed (intrinsic) unknowns: dPi/dw0 gets -M.
        # (The planar functional keeps only its part (M . e0) theta(a) that depends on the unknowns.)
        m0 = m0 - jnp.sum(data.moments, axis=0)
    return (f0, m0), (f1, m1)
