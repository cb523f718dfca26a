"""Inverse design of boundary conditions through ``js.solve`` (implicit derivatives).

    python experiments/inverse_design.py [--out docs]

Three designs on the paper's spatial example (jaxstrip/examples.py), each step warm-started from
the previous equilibrium (``init=``) and differentiated by the implicit function theorem:

  (a) target: the end clamp's position that puts the strip's midpoint at a target point; Newton on
      the three design variables with the 3 x 3 Jacobian from forward mode.
  (b) fit: recover the end clamp's pose (6) and the strip width from a noisy sample of a known
      solution's centre line (101 points, noise 1e-3 L); Levenberg-Marquardt with the Jacobian
      from forward mode; 1-sigma uncertainties from the Gauss-Newton covariance.
  (c) bounded: the end position inside a box that minimises the largest bending stress (a
      smooth maximum over the strip); optax Adam with a projection onto the box.

Writes docs/figures/inverse_objective.png, docs/figures/inverse_shapes.png and the tables in
docs/inverse_design.md (between the markers), and prints them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxstrip as js
from jaxstrip import examples

HERE = os.path.dirname(os.path.abspath(__file__))


def arrays(tree):
    return jax.tree_util.tree_map(jnp.asarray, tree)


# ------------------------------------------------------------------------------------- (a)
def design_target(base, target, steps=12):
    """Newton on the end translation u (3) for midpoint(u) = target."""

    def midpoint(u, init):
        sol = js.solve(js.Scene(base.strip, base.start, base.end.moved(u)), init=init)
        _, x, _ = sol.sample(3)
        return x[1], (x[1], sol)

    step_fn = jax.jit(jax.jacfwd(midpoint, has_aux=True))
    u = jnp.zeros(3)
    sol = js.solve(base)
    hist, times = [], []
    for k in range(steps):
        t0 = time.perf_counter()
        J, (x, new) = step_fn(u, sol)
        jax.block_until_ready(J)
        times.append(time.perf_counter() - t0)
        if not new.converged:
            raise RuntimeError(f"(a) step {k}: {new.reason}")
        sol = new
        r = np.asarray(x - target)
        hist.append(float(np.linalg.norm(r)))
        if hist[-1] < 1e-11:
            break
        u = u - jnp.linalg.solve(J, jnp.asarray(r))
    return dict(u=np.asarray(u), solution=sol, history=hist, times=times)


# ------------------------------------------------------------------------------------- (b)
def fit_scene(base, truth, noise, guess, steps=20, n_samples=101, seed=0):
    """Levenberg-Marquardt on theta = (end translation, end rotation, log width ratio)."""
    rng = np.random.default_rng(seed)
    true_sol = js.solve(truth)
    _, x_true, _ = true_sol.sample(n_samples)
    data = np.asarray(x_true) + noise * rng.standard_normal(np.shape(x_true))

    def scene_of(theta):
        strip = base.strip
        strip = js.Strip(strip.length, strip.width * jnp.exp(theta[6]), strip.thickness,
                         strip.youngs_modulus, strip.poisson_ratio, strip.reference_curvature)
        return js.Scene(strip, base.start, base.end.moved(theta[0:3], theta[3:6]))

    def residual(theta, init):
        sol = js.solve(scene_of(theta), init=init)
        _, x, _ = sol.sample(n_samples)
        r = ((x - data) / noise).ravel()
        return r, (r, sol)

    step_fn = jax.jit(jax.jacfwd(residual, has_aux=True))
    theta = jnp.asarray(guess, float)
    sol = js.solve(scene_of(theta))
    damping = 1e-3
    hist, times = [], []
    J, (r, new) = step_fn(theta, sol)
    sol = new
    chi2 = float(r @ r)
    hist.append(chi2)
    for k in range(steps):
        Jn, rn = np.asarray(J), np.asarray(r)
        A = Jn.T @ Jn
        g = Jn.T @ rn
        delta = -np.linalg.solve(A + damping * np.diag(np.diag(A)), g)
        t0 = time.perf_counter()
        Jt, (rt, trial) = step_fn(theta + delta, sol)
        jax.block_until_ready(Jt)
        times.append(time.perf_counter() - t0)
        chi2_t = float(rt @ rt) if trial.converged else np.inf
        if chi2_t < chi2:
            theta, J, r, sol = theta + delta, Jt, rt, trial
            improvement = (chi2 - chi2_t) / chi2
            chi2 = chi2_t
            damping = max(damping / 10.0, 1e-9)
            hist.append(chi2)
            if improvement < 1e-12:
                break
        else:
            damping *= 10.0
    Jn = np.asarray(J)
    dof = Jn.shape[0] - Jn.shape[1]
    cov = np.linalg.inv(Jn.T @ Jn) * (chi2 / dof)  # residuals are already divided by the noise
    return dict(theta=np.asarray(theta), sigma=np.sqrt(np.diag(cov)), chi2=chi2, dof=dof,
                solution=sol, true_solution=true_sol, data=data, history=hist, times=times)


# ------------------------------------------------------------------------------------- (c)
def minimise_stress(base, lower, upper, steps=80, lr=0.01, beta=40.0):
    """Projected Adam on the end translation u in the box [lower, upper] (relative to the base
    end position) for the smooth maximum of the bending stress along the strip."""
    sigma_ref = None

    def objective(u, init, ref):
        sol = js.solve(js.Scene(base.strip, base.start, base.end.moved(u)), init=init)
        s = sol.fields(201)["bending_stress"] / ref
        smooth_max = jax.scipy.special.logsumexp(beta * s) / beta
        return smooth_max, (jnp.max(s), sol)

    vg = jax.jit(jax.value_and_grad(objective, has_aux=True))
    sol = js.solve(base)
    sigma_ref = jnp.max(sol.fields(201)["bending_stress"])
    u = jnp.zeros(3)
    opt = optax.adam(lr)
    state = opt.init(u)
    lower, upper = jnp.asarray(lower), jnp.asarray(upper)
    hist, times, u_hist = [], [], []
    best = (np.inf, None, None)
    for k in range(steps):
        t0 = time.perf_counter()
        (val, (smax, new)), g = vg(u, sol, sigma_ref)
        jax.block_until_ready(g)
        times.append(time.perf_counter() - t0)
        if not new.converged:
            raise RuntimeError(f"(c) step {k}: {new.reason}")
        sol = new
        hist.append(float(smax))
        u_hist.append(np.asarray(u))
        if hist[-1] < best[0]:
            best = (hist[-1], np.asarray(u), sol)
        updates, state = opt.update(g, state, u)
        u = optax.projections.projection_box(optax.apply_updates(u, updates), lower, upper)
    return dict(u=best[1], solution=best[2], history=hist, times=times, sigma_ref=float(sigma_ref),
                lower=np.asarray(lower), upper=np.asarray(upper), initial=js.solve(base))


# ------------------------------------------------------------------------------------- output
def plot(a, b, c, target, figdir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6), layout="constrained")
    ax[0].semilogy(np.arange(len(a["history"])), a["history"], "o-")
    ax[0].set(title="(a) midpoint to target", xlabel="Newton step", ylabel="|x_mid - target| / L")
    ax[1].semilogy(np.arange(len(b["history"])), np.asarray(b["history"]) / b["dof"], "o-")
    ax[1].set(title="(b) fit to a noisy centre line", xlabel="accepted LM step", ylabel="chi^2 / dof")
    ax[2].plot(np.arange(len(c["history"])), c["history"], "-")
    ax[2].set(title="(c) largest bending stress, end in a box", xlabel="Adam step",
              ylabel="max stress / initial max stress")
    for x in ax:
        x.grid(alpha=0.3)
    fig.savefig(os.path.join(figdir, "inverse_objective.png"), dpi=130)
    plt.close(fig)

    fig = plt.figure(figsize=(13, 4.4), layout="constrained")
    cases = [("(a) target", [(js.solve(examples.spatial()), "start design", "0.6"), (a["solution"], "designed", "C0")],
              [(target[None], "target", "r")]),
             ("(b) fit", [(b["true_solution"], "true scene", "0.6"), (b["solution"], "fitted", "C1")],
              [(b["data"][::4], "noisy data (every 4th)", "k")]),
             ("(c) min stress", [(c["initial"], "start design", "0.6"), (c["solution"], "designed", "C2")], [])]
    for i, (title, sols, pts) in enumerate(cases):
        axs = fig.add_subplot(1, 3, i + 1, projection="3d")
        for sol, label, col in sols:
            _, x, _ = sol.sample(201)
            x = np.asarray(x)
            axs.plot(x[:, 0], x[:, 1], x[:, 2], color=col, label=label, lw=2)
            axs.plot([x[-1, 0]], [x[-1, 1]], [x[-1, 2]], "s", color=col)
        for p, label, col in pts:
            axs.scatter(p[:, 0], p[:, 1], p[:, 2], color=col, s=8, label=label)
        axs.set_title(title)
        axs.set_box_aspect((1, 1, 1))
        lim = np.array([axs.get_xlim3d(), axs.get_ylim3d(), axs.get_zlim3d()])
        centre, half = lim.mean(1), (lim[:, 1] - lim[:, 0]).max() / 2
        axs.set_xlim3d(centre[0] - half, centre[0] + half)
        axs.set_ylim3d(centre[1] - half, centre[1] + half)
        axs.set_zlim3d(centre[2] - half, centre[2] + half)
        axs.legend(fontsize=7, loc="upper left")
    fig.savefig(os.path.join(figdir, "inverse_shapes.png"), dpi=130)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs"))
    args = ap.parse_args(argv)
    figdir = os.path.join(args.out, "figures")
    os.makedirs(figdir, exist_ok=True)
    base = arrays(examples.spatial())
    lines = []

    mid0 = np.asarray(js.solve(base).sample(3)[1][1])
    target = mid0 + np.array([0.03, -0.04, 0.05])
    a = design_target(base, target)
    lines += ["(a) midpoint to target: start midpoint " + np.array2string(mid0, precision=4)
              + ", target " + np.array2string(target, precision=4),
              f"    Newton steps {len(a['history'])}, residual history " + ", ".join(f"{h:.1e}" for h in a["history"]),
              "    end translation found " + np.array2string(a["u"], precision=6)
              + f"; warm step (solve + 3-column Jacobian) median {1e3 * np.median(a['times'][1:]):.0f} ms"]

    truth_theta = np.zeros(7)
    truth = base
    guess = np.array([0.03, -0.02, 0.02, 0.05, -0.05, 0.05, np.log(0.7)])
    b = fit_scene(base, truth, noise=1e-3, guess=guess)
    names = ["dx", "dy", "dz", "rx", "ry", "rz", "log(b/b_true)"]
    lines += [f"(b) fit to 101 noisy points (noise 1e-3 L): chi^2/dof = {b['chi2'] / b['dof']:.3f} after "
              f"{len(b['history']) - 1} accepted LM steps; warm step median {1e3 * np.median(b['times']):.0f} ms",
              "    | parameter | start | true | fitted | 1-sigma | error / sigma |", "    |---|---|---|---|---|---|"]
    for i, n in enumerate(names):
        err = b["theta"][i] - truth_theta[i]
        lines.append(f"    | {n} | {guess[i]:+.4f} | {truth_theta[i]:+.4f} | {b['theta'][i]:+.6f} | "
                     f"{b['sigma'][i]:.1e} | {err / b['sigma'][i]:+.2f} |")

    c = minimise_stress(base, lower=[-0.1, -0.1, -0.1], upper=[0.15, 0.05, 0.1])
    lines += [f"(c) end translation in the box [-0.1, 0.15] x [-0.1, 0.05] x [-0.1, 0.1] (L = 1): largest bending "
              f"stress {c['sigma_ref'] / 1e6:.2f} MPa -> {c['history'][-1] * c['sigma_ref'] / 1e6:.2f} MPa "
              f"(best {min(c['history']) * c['sigma_ref'] / 1e6:.2f} MPa) in {len(c['history'])} Adam steps",
              "    best end translation " + np.array2string(c["u"], precision=4)
              + f"; active bounds: {[names[i] + ('=upper' if np.isclose(c['u'][i], c['upper'][i]) else '=lower') for i in range(3) if np.isclose(c['u'][i], c['upper'][i]) or np.isclose(c['u'][i], c['lower'][i])]}",
              f"    warm step (solve + gradient) median {1e3 * np.median(c['times'][1:]):.0f} ms"]
    print("\n".join(lines))
    plot(a, b, c, target, figdir)

    doc = os.path.join(args.out, "inverse_design.md")
    if os.path.exists(doc):
        text = open(doc).read()
        start, end = "<!-- results -->", "<!-- /results -->"
        if start in text and end in text:
            head, rest = text.split(start, 1)
            _, tail = rest.split(end, 1)
            body = "\n".join(l[4:] if l.startswith("    |") else l for l in lines)
            with open(doc + ".tmp", "w") as f:
                f.write(head + start + "\n```\n" + body + "\n```\n" + end + tail)
            os.replace(doc + ".tmp", doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
