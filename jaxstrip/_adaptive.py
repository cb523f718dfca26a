r"""No more model than the scene needs: ``solve(scene, model_tol=...)`` picks the width term and the
number of control points for a requested accuracy of the energy.

``model_tol`` is a relative accuracy of the equilibrium energy (the modelling and discretisation
error, not the solver's tolerance ``tol``).  Half of it goes to each choice:

* **Number of control points**, from an a-posteriori estimate: on the ladder ``LADDER`` the
  solve at n and at the next rung n' give  est(n) = |E_n - E_n'| / |E_n'|.  B-splines of degree
  5 converge fast (docs/convergence.md), so E_n' is much closer to the limit than E_n and
  est(n) estimates the error of E_n.  The smallest n with est(n) <= model_tol / 2 is chosen.
* **Width term**: the Sadowsky limit (V = 1) is solved first: it is the cheaper functional (no
  artanh, no regularity barrier).  At its equilibrium z_S the Wunderlich functional is evaluated
  on the same unknowns; by the envelope theorem the equilibrium energies differ by
  E_W(z_S) - E_S(z_S) to second order in the change of shape, so
  est_w = |E_W(z_S) - E_S(z_S)| / E_S.  If est_w <= model_tol / 2 the Sadowsky model is adequate;
  otherwise the n-ladder is climbed again with the Wunderlich term (starting at the chosen n).
  Where the Sadowsky shape has an edge of regression inside the strip, E_W(z_S) is infinite and
  the Wunderlich term is used.
* **Planar scenes** use the planar reduction (exactly the elastica; both width terms coincide
  there since x = 0), as every default solve does.

The choices are reported in ``stats``: ``n_control``, ``width_term``, ``formulation`` (as for
every solve) and ``model_tol``, ``discretisation_error_estimate``, ``width_term_estimate`` (NaN
where not needed), ``model_tol_met``.  Forcing: ``model=`` fixes the width term (and formulation),
``discretisation=`` fixes n; whatever is not forced is chosen.

Costs: every rung is a separate discrete problem (one compilation each, 10 s planar and 35 s for
the full model on a 2-core CPU) and the selection runs two to four solves; the saving is in the
solves that follow (paths, sweeps, design loops warm-started from the returned Solution use its
smaller discretisation).  experiments/model_selection.py measures both.  Concrete scenes only: the
selection takes decisions on values, which a traced scene does not have.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from ._plan import is_planar, make_formulation, reduction
from ._problem import scene_data
from ._scene import Discretisation, InvalidSceneError, Model
from ._solution import SolveError

__all__ = ["LADDER", "solve_adaptive"]

# Control values per field tried, coarse to fine (ratio about 1.4).
LADDER = (10, 14, 20, 28, 40, 56)


def _width_estimate(sol):
    """|E_W(z) - E_S(z)| / E_S(z) at a Sadowsky equilibrium's unknowns z (inf past the edge of
    regression)."""
    problem = sol.meta.problem
    wunderlich = make_formulation(problem.disc, dataclasses.replace(problem.model, width_term="wunderlich"),
                                  problem.loaded, problem.loads)
    data = scene_data(sol.scene)
    z = problem.compress(sol.control, data)
    e_s = float(problem.bending_energy(z, data))
    e_w = float(wunderlich.bending_energy(z, data)) if bool(wunderlich.regular(z, data)) else np.inf
    if not np.isfinite(e_w):
        return np.inf
    return abs(e_w - e_s) / max(abs(e_s), 1e-300)


def _climb(solve, scene, model, base, rungs, budget, kw, forced=False):
    """Solve on the rungs until two consecutive energies agree to ``budget``; returns
    (the coarser of the two solutions, its error estimate, every solve tried).  With ``forced``
    (two rungs: the user's n and one refinement) the first rung is returned whatever the
    estimate."""
    tried, prev = [], None
    for n in rungs:
        # (The ladder is its own estimate, between rungs: each rung's solve skips the built-in one,
        # which would refuse the coarse rungs the selection has to compare.)
        sol = solve(scene, model=model, discretisation=dataclasses.replace(base, n_control=n), throw=False,
                    accuracy=None, **kw)
        tried.append(sol)
        if not sol.converged:
            prev = None  # no estimate across a failed rung
            continue
        if prev is not None:
            est = abs(float(prev.energy) - float(sol.energy)) / max(abs(float(sol.energy)), 1e-300)
            if est <= budget or forced:
                return prev, est, tried
        prev = sol
    return None, np.nan, tried


def solve_adaptive(solve, scene, model_tol, *, model, discretisation, throw, **kw):
    """``solve(scene, model_tol=...)``: see the module docstring.  ``solve`` is ``jaxstrip.solve``."""
    try:
        model_tol = float(model_tol)
    except (TypeError, ValueError):
        model_tol = np.nan
    if not (np.isfinite(model_tol) and model_tol > 0):
        raise InvalidSceneError("model_tol must be a positive relative energy accuracy (for example 1e-6)")
    if model is None:
        model = reduction(is_planar(scene))
    choose_width = model is None
    budget = 0.5 * model_tol if choose_width else model_tol
    forced = discretisation is not None
    base = discretisation or Discretisation()
    rungs = (base.n_control, int(round(1.4 * base.n_control))) if forced else LADDER

    width_est = np.nan
    if choose_width:
        chosen, est, tried = _climb(solve, scene, Model(width_term="sadowsky"), base, rungs, budget, kw, forced)
        if chosen is not None:
            width_est = _width_estimate(chosen)
            if width_est > budget:
                start = tuple(r for r in rungs if r >= chosen.meta.problem.disc.n_control)
                chosen, est, more = _climb(solve, scene, Model(), base, start, budget, kw, forced)
                tried += more
    else:
        chosen, est, tried = _climb(solve, scene, model, base, rungs, budget, kw, forced)
    if chosen is None:
        converged = [s for s in tried if s.converged]
        if not converged:
            if throw:
                raise SolveError(f"solve failed: {tried[-1].reason}")
            return tried[-1]
        chosen = converged[-1]
    met = bool(est <= budget) and (not choose_width or width_est <= budget or chosen.meta.problem.model.width_term == "wunderlich")
    if not met:
        warnings.warn(f"model_tol={model_tol:g} not met (discretisation estimate {est:.2g}, width term "
                      f"estimate {width_est:.2g}) with n_control = {chosen.meta.problem.disc.n_control}; pass a "
                      "larger model_tol or a finer discretisation=", stacklevel=3)
    diag = dict(chosen.diagnostics, model_tol=jnp.asarray(model_tol),
                discretisation_error_estimate=jnp.asarray(est), width_term_estimate=jnp.asarray(width_est),
                model_tol_met=jnp.asarray(met), model_solves=jnp.asarray(len(tried)))
    return dataclasses.replace(chosen, diagnostics=diag)
