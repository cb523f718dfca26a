"""Batched solves: ``sweep`` over any array field of a scene in one compiled program: vmapped
(optionally sharded across devices), or on one CPU device member after member (``jax.lax.map``;
``_batched_program`` says why).

Every member is solved by the same compiled program; a member that fails keeps its own result
code and reason and does not affect the others (vmapped, the batched while loops run until every
member has stopped, each member's state frozen once it has).

Planar sweeps (every member a planar scene, the default model and method: what ``js.solve`` would
solve with the planar reduction) run the planar reduction's own solver
(``_planar.planar_equilibrium``) over the batch, as ``js.solve`` does for one concrete planar scene; the
members it does not accept (not converged, or converged to an equilibrium that is not stable) are
solved again on the host by ``js.solve`` itself, which falls back to the general driver exactly as
for a single scene.  So every member of a sweep is the Solution a loop of ``js.solve`` calls would
give, and ``stats["driver"]`` says per member which driver produced it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._compile import jit as _jit
from ._clips import ClippedSolution
from ._plan import make_formulation, plan
from ._scene import Clamp, Discretisation, InvalidSceneError, Model, Scene, Strip
from ._solution import Solution, _Meta
from ._solve import PLANAR_FIRST_STEP, _compiled_planar, planar_placeholders, solve
from ._solver import SolverOptions

__all__ = ["sweep", "SWEEP_FIELDS"]

#: Scene fields ``sweep`` accepts as keywords: strip fields by name, clamp fields as
#: ``start_position``, ``end_tangent``, ... (arrays with a leading batch axis).
_SCALAR_FIELDS = ("length", "width", "thickness", "youngs_modulus", "poisson_ratio", "reference_curvature", "density")
SWEEP_FIELDS = _SCALAR_FIELDS + tuple(
    f"{c}_{f}" for c in ("start", "end") for f in ("position", "tangent", "width_direction")) + ("distributed_load",)


def _batched_scene(scene: Scene, fields: dict) -> tuple[Scene, Scene]:
    """(scene with the swept fields replaced by their batches, in_axes tree)."""
    def leaf(owner, name, value):
        return fields.get(name if owner == "strip" else f"{owner}_{name}", value)

    def axes(owner, name):
        key = name if owner == "strip" else f"{owner}_{name}"
        return 0 if key in fields else None

    import dataclasses

    strip = object.__new__(type(scene.strip))
    strip_axes = object.__new__(type(scene.strip))
    for f in dataclasses.fields(scene.strip):
        object.__setattr__(strip, f.name, jnp.asarray(leaf("strip", f.name, getattr(scene.strip, f.name)), float))
        object.__setattr__(strip_axes, f.name, axes("strip", f.name))
    clamps, clamp_axes = [], []
    for owner in ("start", "end"):
        c = getattr(scene, owner)
        if c is None:  # (a free end)
            clamps.append(None)
            clamp_axes.append(None)
            continue
        cl, ca = object.__new__(type(c)), object.__new__(type(c))
        for f in dataclasses.fields(c):
            object.__setattr__(cl, f.name, jnp.asarray(leaf(owner, f.name, getattr(c, f.name)), float))
            object.__setattr__(ca, f.name, axes(owner, f.name))
        clamps.append(cl)
        clamp_axes.append(ca)
    batched, in_axes = object.__new__(Scene), object.__new__(Scene)
    q = scene.distributed_load
    if "distributed_load" in fields:
        q, q_axis = fields["distributed_load"], 0
    else:
        q, q_axis = (None if q is None else jnp.asarray(q, float)), None
    g = None if scene.gravity is None else jnp.asarray(scene.gravity, float)
    points = jax.tree.map(lambda x: jnp.asarray(x, float), tuple(scene.point_loads))
    point_axes = jax.tree.map(lambda x: None, points)
    for obj, vals in ((batched, (strip, *clamps, q, g, points)), (in_axes, (strip_axes, *clamp_axes, q_axis, None, point_axes))):
        for name, v in zip(("strip", "start", "end", "distributed_load", "gravity", "point_loads"), vals):
            object.__setattr__(obj, name, v)
    return batched, in_axes


def _flatten(batched, in_axes):
    """(leaves, treedef, axes) of a batched scene: axes[i] is 0 where leaf i carries the batch."""
    leaves, tree = jax.tree_util.tree_flatten(batched)
    # (Against the batched scene's structure: a free end or an absent load is None in both.)
    return leaves, tree, tree.flatten_up_to(in_axes)


def _member(leaves, tree, axes, mapped):
    """The scene with the batched leaves replaced, in order, by ``mapped`` (one member's values,
    or a slice of the batch)."""
    it = iter(mapped)
    return jax.tree_util.tree_unflatten(tree, [next(it) if ax == 0 else x for x, ax in zip(leaves, axes)])


def _batched_program(member, in_axes, sequential: bool):
    """``member(scene, tol)`` over a batched scene (leaves with ``in_axes`` 0 carry the batch),
    jitted: ``jax.vmap`` (``sequential`` False), or ``jax.lax.map``, one member after another
    inside one compiled program (``sequential`` True).

    On a CPU (one device) the sweep maps sequentially, for three measured reasons:
      * vmap buys nothing for the full model: its Hessian, most of a solve, costs the same per
        member batched or not (7.5-8.5 ms per member for 16 to 256 members, 7 ms alone);
      * under vmap every member pays every lax.cond branch and the slowest member's iterations
        at every loop level, while a mapped member costs what it costs alone;
      * with jaxlib 0.10 on a 2-core CPU, 256- and 32-member vmapped batches of the full model hung
        (three times, gdb stacks): jaxlib's batched LAPACK kernels (an eigh and a Cholesky
        factorisation, concurrently) each wait in ``ParallelBatchMap`` for work queued on XLA's
        intra-op thread pool whose two threads they occupy.  Mapped members call LAPACK on
        single matrices.  (``--xla_cpu_multi_thread_eigen=false`` does not prevent it.)
    Elsewhere (GPUs, several devices: the batch sharded across them) vmap."""
    if not sequential:
        return _jit(jax.vmap(member, in_axes=(in_axes, None)))

    def run(batched, tol):
        leaves, tree, axes = _flatten(batched, in_axes)
        return jax.lax.map(lambda mapped: member(_member(leaves, tree, axes, mapped), tol),
                           [x for x, ax in zip(leaves, axes) if ax == 0])

    return _jit(run)


@functools.lru_cache(maxsize=None)
def _vmapped(in_axes, method, constraints, model, disc, sequential=False):
    """The jitted, batched solve for one set of swept fields (in_axes: a Scene of 0 / None leaves,
    hashable) and solver settings; cached so that a new batch of the same shape reuses it."""

    def one(scene, tol):
        return solve(scene, method, model=model, discretisation=disc, constraints=constraints, tol=tol, throw=False)

    fn = _batched_program(one, in_axes, sequential)
    _BUILT.append(fn)
    return fn


@functools.lru_cache(maxsize=None)
def _vmapped_planar(in_axes, disc, sequential=False):
    """The planar reduction's own solve from the start state (``_solve._compiled_planar``, the
    program ``js.solve`` runs for one concrete planar scene), jitted and vmapped over the swept
    fields; cached like ``_vmapped``.  Returns the batched ``_finish`` outputs and ``accept``."""
    problem = make_formulation(disc, Model(formulation="planar"))
    opts = SolverOptions()
    one = _compiled_planar(problem, opts)

    def member(scene, tol):
        # (The scene is returned so that every leaf gets the batch axis, as js.solve under vmap
        # does: ``solution[i]`` indexes them all.)
        z0, lam0, data0 = planar_placeholders(problem, scene)
        return scene, one(scene, tol, z0, lam0, data0, PLANAR_FIRST_STEP, True)

    fn = _batched_program(member, in_axes, sequential)
    _BUILT.append(fn)
    return problem, fn


@functools.lru_cache(maxsize=None)
def _continued(in_axes, method, constraints, model, disc):
    """The jitted continuation sweep: ``run(batched, tol, first)`` solves the members of the
    batched scene in order inside one ``jax.lax.scan``, each from the last converged member's
    equilibrium (``first``: a converged Solution of the same model to start from); a member that
    fails leaves the start of the next one unchanged.  Cached like ``_vmapped``."""

    def run(batched, tol, first):
        leaves, tree, axes = _flatten(batched, in_axes)

        def body(prev, mapped):
            sol = solve(_member(leaves, tree, axes, mapped), method, init=prev, model=model, discretisation=disc, constraints=constraints,
                        tol=tol, throw=False)
            ok = jnp.all(jnp.asarray(sol.result) == 0)
            return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), sol, prev), sol

        return jax.lax.scan(body, first, [x for x, ax in zip(leaves, axes) if ax == 0])[1]

    fn = _jit(run)
    _BUILT.append(fn)
    return fn


def _continued_sweep(members, batched, in_axes, method, constraints, model, disc, tol):
    """Sweep by continuation (``sweep(..., continuation=True)``): the first members on the host
    from the default start until one converges, the rest in the compiled scan (``_continued``)."""
    kw = dict(method=method, model=model, discretisation=disc, constraints=constraints, tol=tol, throw=False)
    head = []
    for scene in members:
        # (Without the host-side wall time, which a solve inside the scan does not have.)
        sol = solve(scene, **kw)
        head.append(dataclasses.replace(sol, diagnostics={k: v for k, v in sol.diagnostics.items()
                                                          if k != "solve_time_s"}))
        if sol.converged:
            break
    rest = len(members) - len(head)
    if rest == 0:  # every member solved on the host (the last one converged, or none did)
        return _stack(head)
    leaves, tree, axes = _flatten(batched, in_axes)
    tail = _member(leaves, tree, axes, [x[len(head):] for x, ax in zip(leaves, axes) if ax == 0])
    scanned = _continued(in_axes, method, constraints, model, disc)(tail, jnp.asarray(tol, float), head[-1])
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b.astype(a.dtype)]), _stack(head), scanned)


def _stack(trees):
    """One batched pytree (a Solution, ...) from pytrees of the same structure (leaves stacked)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _planar_sweep(members, batched, in_axes, disc, tol, sequential):
    """Sweep of planar members (see the module docstring): the batched planar solver, then
    ``js.solve`` on the host for the members it does not accept."""
    problem, fn = _vmapped_planar(in_axes, disc, sequential)
    scenes, (control, lam, mu, result, energy, reactions, diag, H, C, accept) = fn(batched, jnp.asarray(tol, float))
    out = [scenes, control, lam, mu, result, energy, reactions, diag, H, C]
    refused = np.flatnonzero(~np.asarray(accept))
    drivers = ["planar"] * len(members)
    if len(refused):
        # What js.solve does with a scene the planar solver refuses: the general driver on the
        # same planar reduction (same unknowns and shapes as the batch), or a failure with its
        # reason.  Their rows replace the refused ones.
        again = [solve(members[i], tol=tol, throw=False) for i in refused]
        for i, sol in zip(refused, again):
            drivers[i] = sol.meta.driver
        keys = diag.keys()
        # (From stats: the general driver leaves the Hessian diagnostics to be evaluated on access.)
        stats = [s.stats for s in again]
        rows = [(s.control, s.multipliers, s.penalty, s.result, s.energy, s.reactions,
                 {k: st[k] for k in keys}, s.hessian, s.constraint_jacobian) for s, st in zip(again, stats)]
        stacked = _stack(rows)
        idx = jnp.asarray(refused)
        out[1:] = jax.tree_util.tree_map(lambda b, r: b.at[idx].set(r.astype(b.dtype)), out[1:], list(stacked))
    return Solution(*out[:8], _Meta(problem, "newton", "augmented_lagrangian", driver=tuple(drivers)), *out[8:])


# Every compiled sweep built so far (the compilation-count test reads their cache sizes).
_BUILT: list = []


def sweep(scene: Scene, *, method: str = "newton", model: Model | None = None,
          discretisation: Discretisation | None = None, constraints: str = "augmented_lagrangian",
          tol=1e-10, devices=None, continuation: bool = False, **fields) -> Solution:
    """Solve ``scene`` for a batch of values of one or more of its fields, in one compiled
    program.

    Example: ``js.sweep(scene, width=np.linspace(0.02, 0.2, 64))``.  Keywords are the strip's
    field names (``width``, ``thickness``, ...) and ``start_position``, ``end_position``,
    ``end_tangent``, ``end_width_direction`` etc. for the clamps, and ``distributed_load`` (m, 3),
    each an array whose leading axis is the batch (all of one length).  Fields not named keep the
    scene's value.  A scene with clips is swept span by span and gives a batched
    ``ClippedSolution`` (the strip's fields on every span, the clamps' on the first and last).

    ``devices``: ``None`` (default) shards the batch over all local devices when there are
    several and the batch divides evenly among them (``jax.sharding``: each device solves its
    slice), else runs on the default device; pass a list of devices to choose.

    Returns one Solution whose arrays have the batch as leading axis: ``converged`` is a boolean
    array, ``reason`` a list; ``solution[i]`` is member i as an ordinary Solution.  Members that
    fail say so and leave the others untouched.  Every member is validated like a Scene (one
    clear error names the first bad member).  A new batch of the same size and fields reuses the
    compiled program.

    Model: as ``js.solve`` chooses for each member.  When every member is a planar scene and
    ``model`` is None (with the default method and constraints), the batch runs the planar
    reduction's own solver, vmapped; members it does not accept (not converged, or an
    equilibrium that is not stable) are solved again on the host by ``js.solve``, which falls back
    to the general driver as it does for one scene, so every member equals the loop's Solution
    (``stats["driver"]``: one entry per member, ``"planar"`` or ``"general"``).  Otherwise the
    full model (``model`` or ``Model()``) is vmapped.

    On one CPU device the members are solved one after another inside the compiled program
    (``jax.lax.map``), elsewhere vmapped; ``_batched_program`` says why (measurements, and a
    deadlock of jaxlib's batched LAPACK kernels under vmap on a CPU).

    ``continuation=True``: the members are solved in the order given, each from the previous
    converged member's equilibrium (what a loop of ``js.solve(member, init=previous)`` or
    ``js.path`` does), one after another inside one compiled ``jax.lax.scan`` on the default
    device (``devices`` is ignored).  Order the members so that neighbours are close (a monotone
    sweep): each solve then travels only the step between them, a few Newton iterations instead
    of the whole continuation from the start state.  A member that fails does not move the start
    of the next one.  Members follow one branch of equilibria, which may differ from the one the
    default start reaches (as with ``js.path``).  The full model solves every member (the planar
    reduction's own solver is not continued: a planar sweep with ``continuation=True`` runs
    ``Model()`` unless ``model`` says otherwise).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a jaxstrip.Scene, got {type(scene).__name__}")
    if not fields:
        raise InvalidSceneError(f"sweep needs at least one field to sweep; one of {', '.join(SWEEP_FIELDS)}")
    if "length" in fields and any(not scene._at_end(pl) or pl.moment is not None for pl in scene.point_loads):
        raise InvalidSceneError("sweep over length with point loads inside the strip (or moments): their arc lengths / "
                                "L place knots; sweep another field, or solve each length on its own")
    if scene.clips:
        return _clipped_sweep(scene, fields, method=method, model=model, discretisation=discretisation,
                              constraints=constraints, tol=tol, devices=devices, continuation=continuation)
    if scene.end_force is not None:
        raise InvalidSceneError("sweep does not take a scene under load control (end_force); vmap js.solve over "
                                "the scene yourself (jax.vmap(lambda F: js.solve(dataclasses.replace(scene, "
                                "end_force=F), throw=False)))")
    unknown = sorted(set(fields) - set(SWEEP_FIELDS))
    if unknown:
        raise InvalidSceneError(f"cannot sweep {', '.join(unknown)}: choose from {', '.join(SWEEP_FIELDS)}")
    arrays = {}
    for k, v in fields.items():
        a = np.asarray(v, dtype=float)
        want = 1 if k in _SCALAR_FIELDS else 2
        if a.ndim != want or (want == 2 and a.shape[1] != 3):
            shape = "(m,)" if want == 1 else "(m, 3)"
            raise InvalidSceneError(f"sweep field {k} must have shape {shape}, got {a.shape}")
        arrays[k] = a
    sizes = {k: a.shape[0] for k, a in arrays.items()}
    if len(set(sizes.values())) != 1:
        raise InvalidSceneError(f"swept fields must have the same length, got {sizes}")
    m = next(iter(sizes.values()))
    if m == 0:
        raise InvalidSceneError("sweep got an empty batch")
    members = _validate_members(scene, arrays, m)
    batched, in_axes = _batched_scene(scene, {k: jnp.asarray(a) for k, a in arrays.items()})
    if continuation:
        if model is not None and model.formulation == "planar":
            raise InvalidSceneError("continuation=True solves the members with the full model (the planar reduction's "
                                    "own solver is not continued); drop model= or continuation=True")
        return _continued_sweep(members, batched, in_axes, method, constraints, model or Model(),
                                discretisation or Discretisation(), tol)
    # The model js.solve would choose for each member: the planar reduction for planar scenes with
    # the default model and method (decided on the host, as js.solve does).
    # (Width and material do not change planarity (is_planar does not read them): then the base
    # scene decides, without testing every member.)
    keeps_plane = set(arrays) <= {"width", "thickness", "youngs_modulus", "poisson_ratio"}
    plans = [plan(s, method, model=model, discretisation=discretisation, constraints=constraints)
             for s in ([scene] if keeps_plane else members)] if model is None else []
    planar = model is None and all(p.driver == "planar" for p in plans)
    if model is None and not planar and all(p.problem.formulation == "planar" for p in plans):
        # Planar members that the reduction's own solver does not take (loads, a free end): the
        # general driver on the planar reduction, as js.solve runs them.
        model = Model(formulation="planar")
    model = model or Model()
    disc = discretisation or Discretisation()
    devs = list(devices) if devices is not None else jax.local_devices()
    sharded = len(devs) > 1 and m % len(devs) == 0
    if sharded:
        mesh = Mesh(np.array(devs), ("batch",))
        shard = NamedSharding(mesh, PartitionSpec("batch"))
        batched = jax.tree_util.tree_map(
            lambda x, ax: jax.device_put(x, shard) if ax == 0 else x, batched, in_axes,
            is_leaf=lambda x: x is None)
    # One device of a CPU: members one after another in one compiled program (_batched_program).
    sequential = not sharded and devs[0].platform == "cpu"
    if planar:
        return _planar_sweep(members, batched, in_axes, disc, tol, sequential)
    fn = _vmapped(in_axes, method, constraints, model, disc, sequential)
    return fn(batched, jnp.asarray(tol, float))


def _clipped_sweep(scene: Scene, fields: dict, **options) -> ClippedSolution:
    """``sweep`` of a scene with clips, span by span (``Scene.spans``): the strip's fields and the
    distributed load act on every span, the start clamp's on the first, the end clamp's on the
    last; a span that none of the swept fields reaches is swept over a constant width (the same
    member repeated, so that every span has the batch axis).  The length is not swept (it would
    move the clips' spans)."""
    if "length" in fields:
        raise InvalidSceneError("sweep over length with clips: the clips' arc lengths fix the spans; sweep the clips' "
                                "scenes yourself (jax.vmap of js.solve)")
    spans = scene.spans()
    m = len(np.asarray(next(iter(fields.values()))))
    out = []
    for k, span in enumerate(spans):
        own = {name: v for name, v in fields.items()
               if not (name.startswith("start_") and k > 0) and not (name.startswith("end_") and k < len(spans) - 1)}
        if not own:
            own = {"width": np.full(m, float(np.asarray(span.strip.width)))}
        out.append(sweep(span, **options, **own))
    return ClippedSolution(scene, tuple(out))


def _validate_members(scene: Scene, arrays: dict, m: int) -> list[Scene]:
    """Build (and so validate) every member's Scene on the host; the first bad member raises.
    Returns the members."""
    members = []
    for i in range(m):
        sv = {f.name: arrays.get(f.name, [getattr(scene.strip, f.name)] * m)[i] for f in dataclasses.fields(scene.strip)}
        try:
            strip = Strip(**{k: np.asarray(v, float) for k, v in sv.items()})
            clamps = []
            for owner in ("start", "end"):
                c = getattr(scene, owner)
                if c is None:  # (a free end)
                    if any(k.startswith(f"{owner}_") for k in arrays):
                        raise InvalidSceneError(f"the scene's {owner} is free (None): there is no clamp pose to sweep")
                    clamps.append(None)
                    continue
                cv = {f.name: arrays.get(f"{owner}_{f.name}", [getattr(c, f.name)] * m)[i] for f in dataclasses.fields(c)}
                clamps.append(Clamp(**{k: np.asarray(v, float) for k, v in cv.items()}))
            q = arrays["distributed_load"][i] if "distributed_load" in arrays else scene.distributed_load
            members.append(Scene(strip, *clamps, distributed_load=q, gravity=scene.gravity, point_loads=scene.point_loads))
        except InvalidSceneError as e:
            raise InvalidSceneError(f"sweep member {i}: {e}") from None
    return members
