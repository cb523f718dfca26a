"""The formulation protocol: what every discrete problem implements.

Three formulations implement it completely: the Darboux formulation (``_darboux.DarbouxProblem``,
the default), its planar reduction (``_planar.PlanarProblem``, which holds the Darboux problem of
its discretisation for what planar and spatial states share) and the paper's local formulation
(``_problem.Problem``).  The planning step (``_plan.plan``) reads the declared capabilities below
to choose the driver and its options; nothing else asks a problem what it can do.

Unknowns z are dimensionless (lengths / L, start clamp at the origin); ``data`` is a
``SceneData``; energies are in units B / L.
"""

from __future__ import annotations

from typing import Protocol

__all__ = ["Formulation", "MEMBERS"]


class Formulation(Protocol):
    # ------------------------------------------------------------------ identity and layout
    formulation: str  # "darboux" | "planar" | "local"
    disc: object  # Discretisation
    model: object  # Model
    loaded: bool  # the end clamp under load control (Scene(end_force=...))
    loads: object  # the loads along the strip and a free end (_loads.Loads; static)
    n_free: int  # free unknowns
    n_constraints: int
    groups: object  # (n_free,) the 3-vector (or scalar) each unknown belongs to (Jacobi scaling)
    settings: tuple  # equal settings, equal problem (equality and hash)

    # ------------------------------------------------------------------ declared capabilities
    intrinsic: bool  # isometric by construction: the end clamp's conditions are all the constraints
    isometry_tolerance: float  # the largest isometry residual of the returned surface of an answer
    solve_start: bool  # the start state is a regular equilibrium: re-solve it properly at h = 0
    supports_structured: bool  # Hessian in span structure, O(n) Riccati factorisation
    supports_exact_start: bool  # a Solution's Hessian and Jacobian start a warm start exactly
    supports_pose_predictor: bool  # predictor gradients in the clamp poses without integrating
    evaluates_from_constraints: bool  # the merit function from the integrated end conditions
    merit_scale: float  # merit penalty / Hessian penalty
    dual_safeguard: bool  # reject multiplier steps far larger than the multipliers

    # ------------------------------------------------------------------ state
    def expand(self, z, data=None): """Control values from the free unknowns."""
    def compress(self, control, data=None): """Free unknowns from control values."""
    def initial_state(self, data): """(control, end pose) of the start state of the continuation."""
    def warm_start_state(self, init, data, old, shift, ratio): """(control, start data) from a Solution."""

    # ------------------------------------------------------------------ functional
    def energy(self, z, data): """The minimised functional's energy (B / L)."""
    def bending_energy(self, z, data): """The bending energy alone (B / L)."""
    def load_potential(self, z, data): """The potential of the loads (minus their work)."""
    def constraints(self, z, data): """The constraint values c(z)."""
    def constraint_weights(self): """Weights m of the constraints in the augmented Lagrangian."""
    def objective(self, z, data, lam, mu): """Augmented Lagrangian Phi."""
    def objective_and_constraints(self, z, data, lam, mu): """(Phi, c) from one evaluation."""
    def regular(self, z, data): """Whether the state has no edge of regression."""

    # ------------------------------------------------------------------ derivatives
    def derivatives(self, z, data, lam, mu): """(grad Phi, c, H, C)."""
    def hessian_and_jacobian(self, z, data, lam, mu): """(H, C): Hessian of the Lagrangian + mu C^T M C."""
    def hessian(self, z, data, lam, mu): """H alone."""
    def reaction_objective(self, z, data, lam, mu): """Phi as a function of the scene data (reactions)."""
    def metric(self): """The L2 metric of the unknown fields for stability eigenvalues, or None."""

    # ------------------------------------------------------------------ measures and diagnostics
    def shape_change(self, z, dz, data): """Size of a change dz (the predictor's cap, units L)."""
    def shape_distance(self, za, zb, data): """Distance of two states (the branch check, units L)."""
    def diagnostics(self, z, data): """Isometry residuals, closure, end pose error, regularity margin."""

    # ------------------------------------------------------------------ evaluation along the strip
    def evaluate_along(self, control, data, t): """(s, fields) at the fractions t (m,) of the arc length."""

    # ------------------------------------------------------------------ IPOPT's NLP (_ipopt.py)
    def ipopt_nlp(self, constraints): """(f, g, Hessian of the Lagrangian or None, Jacobian in reverse mode)."""
    def ipopt_start(self, data, init_control, default_start, uniform_start): """IPOPT's start vector."""
    def ipopt_solution(self, x, mult, data, constraints): """(z, lam) of IPOPT's end point."""


MEMBERS = tuple(name for name in Formulation.__dict__.get("__annotations__", {})) + tuple(
    name for name, v in vars(Formulation).items() if callable(v) and not name.startswith("_"))
