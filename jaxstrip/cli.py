"""Command line.

    jaxstrip solve SCENE.toml --out RESULT.json [--plot FIG.png] [--method newton|lbfgs|ipopt]
    jaxstrip sweep SCENE.toml --width START:STOP:COUNT --out SWEEP.csv [--plot FIG.png] [--continuation]
    jaxstrip path SCENE.toml --end-position X Y Z [--end-rotation RX RY RZ] --steps N
                  --out PATH.json [--animate OUT.gif]
    jaxstrip examples [--out DIR]

Also runnable as ``python -m jaxstrip.cli`` or ``python -m jaxstrip``.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["main"]

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3

_EXAMPLE = """\
example scene file (planar.toml):

  [strip]
  length = 1.0
  width = 0.1
  thickness = 0.001
  youngs_modulus = 1.2e4
  poisson_ratio = 0.0

  [start]
  position = [0.0, 0.0, 0.0]
  tangent = [1.0, 0.0, 0.0]
  width_direction = [0.0, 1.0, 0.0]

  [end]
  position = [0.7, 0.0, 0.0]
  tangent = [0.70710678118654757, 0.0, 0.70710678118654757]
  width_direction = [0.0, 1.0, 0.0]

  [solver]                # optional: method, tolerance, constraints, n_control, degree, n_gauss,
  method = "newton"       #   test_degree, grading, kinks, jumps, extra_knots

  [model]                 # optional: width_term, clamp_ruling, formulation
  width_term = "wunderlich"

examples:

  jaxstrip solve planar.toml --out RESULT.json --plot strip.png
  jaxstrip sweep planar.toml --width 0.02:0.2:32 --out widths.csv --plot widths.png
  jaxstrip path planar.toml --end-position 0.5 0 0 --steps 20 --out path.json --animate path.gif
  jaxstrip examples --out results/

exit codes:
  0  success: every solve converged; the output files written
  2  bad input (scene file, arguments, output path): one 'error:' line on stderr, nothing written
  3  a solve did not converge: the output is still written, with converged=false and the reason
     for that solve / sweep member / path pose (no figure for a failed single solve); the
     reasons on stderr
"""


class _Exit(Exception):
    def __init__(self, status):
        self.status = status


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one 'error:' line and returns instead of exiting."""

    def error(self, message):
        print(f"error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise _Exit(EXIT_BAD_INPUT)

    def exit(self, status=0, message=None):
        if message:
            print(message.rstrip("\n"), file=sys.stderr)
        raise _Exit(status)


def _parser():
    p = _Parser(prog="jaxstrip", description="Static equilibria of thin developable elastic strips.",
                epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    from ._version import __version__

    p.add_argument("--version", action="version", version=f"jaxstrip {__version__}")
    p.add_argument("--no-compilation-cache", action="store_true",
                   help="do not use the persistent compilation cache (on by default, in "
                   "~/.cache/jaxstrip/jax; the environment variable JAXSTRIP_COMPILATION_CACHE names "
                   "another folder, or 'off')")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    s = sub.add_parser("solve", help="solve a scene file and write RESULT.json",
                       description="Solve the scene in SCENE.toml and write the equilibrium to RESULT.json.",
                       epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scene", metavar="SCENE.toml", help="scene file (TOML)")
    s.add_argument("--out", required=True, metavar="RESULT.json", help="result file to write (JSON)")
    s.add_argument("--plot", metavar="FIG.png", help="also draw the solved strip to this image file")
    s.add_argument("--method", choices=("newton", "lbfgs", "ipopt"),
                   help="minimiser (overrides [solver] method; default newton; ipopt needs the "
                        "[ipopt] extra and is a cross-check)")
    s.add_argument("--samples", type=int, default=101, metavar="N",
                   help="arc-length samples in RESULT.json (>= 101, default 101)")

    w = sub.add_parser("sweep", help="solve a scene for many widths in one batched (vmapped) solve",
                       description="Solve SCENE.toml for COUNT widths from START to STOP (one compiled, "
                       "vmapped solve) and write a table: width, converged, reason, energy, reactions.",
                       epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    w.add_argument("scene", metavar="SCENE.toml", help="scene file (TOML)")
    w.add_argument("--width", required=True, metavar="START:STOP:COUNT",
                   help="widths (scene units): COUNT values from START to STOP inclusive")
    w.add_argument("--out", required=True, metavar="SWEEP.csv", help="table to write (.csv or .json)")
    w.add_argument("--plot", metavar="FIG.png", help="also plot energy and end force against width")
    w.add_argument("--continuation", action="store_true",
                   help="solve the widths in order, each from the previous width's equilibrium (full model; "
                   "fewer iterations per member, one branch followed)")

    q = sub.add_parser("path", help="follow the end clamp along a straight path of poses (assembly)",
                       description="Move the end clamp of SCENE.toml in STEPS steps to a new position "
                       "(and rotation), solving each pose from the previous equilibrium; reports folds "
                       "and snap-through.  A progress bar goes to stderr.",
                       epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("scene", metavar="SCENE.toml", help="scene file (TOML)")
    q.add_argument("--end-position", required=True, nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="final end-clamp position (scene units)")
    q.add_argument("--end-rotation", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("RX", "RY", "RZ"),
                   help="final rotation of the end clamp about its point, a rotation vector in rad "
                   "(world axes; default none)")
    q.add_argument("--steps", required=True, type=int, metavar="N", help="number of poses (>= 1)")
    q.add_argument("--out", required=True, metavar="PATH.json", help="path result to write (JSON)")
    q.add_argument("--animate", metavar="OUT.gif", help="also write an animated GIF of the path")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")

    e = sub.add_parser("examples", help="solve and draw the paper's three examples",
                       description="Solve the paper's three examples (jaxstrip/examples.py), write their "
                       "figures to DIR/figures/example_*.png and a results table to DIR/results.md.",
                       epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    return p


def _one_line(e) -> str:
    return " ".join(str(e).split())


def _bad(message) -> int:
    print(f"error: {_one_line(message)}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _same(a, b):
    return os.path.abspath(a) == os.path.abspath(b)


def _check_output(path, what):
    """Problems with an output path that can be found before solving (None when fine)."""
    directory = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        return f"{what} {path} is a directory; give a file name"
    if not os.path.isdir(directory):
        return f"cannot write {what} {path}: directory {directory} does not exist"
    if not os.access(directory, os.W_OK | os.X_OK):
        return f"cannot write {what} {path}: directory {directory} is not writable"
    return None


def _plot_formats():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return FigureCanvasAgg(Figure()).get_supported_filetypes()


def _solve(args) -> int:
    # Argument errors first: they are answered before JAX is loaded.
    from ._input import MIN_SAMPLES

    if args.samples < MIN_SAMPLES:
        return _bad(f"--samples must be at least {MIN_SAMPLES}, got {args.samples}")
    for path, what in [(args.out, "result file")] + ([(args.plot, "figure")] if args.plot else []):
        problem = _check_output(path, what)
        if problem:
            return _bad(problem)
        if _same(path, args.scene):
            return _bad(f"{what} {path} is the scene file itself; choose another name")
    if args.plot:
        if _same(args.plot, args.out):
            return _bad("--plot and --out name the same file")
        ext = os.path.splitext(args.plot)[1].lstrip(".").lower()
        formats = _plot_formats()
        if ext not in formats:
            return _bad(f"--plot {args.plot}: unknown image format '.{ext}'; use one of "
                        f"{', '.join('.' + f for f in sorted(formats))}")
    loaded, err = _load(args.scene)
    if err:
        return _bad(err)
    from ._io import write_result
    from ._scene import InvalidSceneError
    from ._solve import solve

    scene, options = loaded
    if args.method:
        options["method"] = args.method
    try:
        sol = solve(scene, throw=False, **options)
    except (InvalidSceneError, ImportError) as e:  # ImportError: --method ipopt without cyipopt
        return _bad(e)
    try:
        write_result(sol, args.out, n_samples=args.samples)
    except OSError as e:
        return _bad(f"cannot write result file {args.out}: {e.strerror or e}")
    if not sol.converged:
        print(f"error: the solve did not converge: {sol.reason}; wrote {args.out} with "
              "converged=false" + (" (no figure)" if args.plot else ""), file=sys.stderr)
        return EXIT_NOT_CONVERGED
    if args.plot:
        from ._plot import plot_solution

        try:
            plot_solution(sol, args.plot)
        except OSError as e:
            return _bad(f"cannot write figure {args.plot}: {e.strerror or e}")
    E = float(sol.energy)
    B_over_L = float(scene.strip.bending_stiffness) / float(scene.strip.length)
    print(f"converged: energy {E:.10g} (E L / B = {E / B_over_L:.8g}); wrote {args.out}"
          + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


def _load(path):
    """(scene, options) or an error message."""
    # A missing file or bad TOML is reported before JAX is loaded.
    from ._input import InvalidSceneError, read_scene_document

    try:
        doc = read_scene_document(path)
    except FileNotFoundError:
        return None, f"scene file {path} not found"
    except IsADirectoryError:
        return None, f"scene file {path} is a directory"
    except InvalidSceneError as e:
        return None, _one_line(e)
    except OSError as e:
        return None, f"cannot read scene file {path}: {e.strerror or e}"
    from ._io import scene_from_document

    try:
        return scene_from_document(doc, path), None
    except InvalidSceneError as e:
        return None, _one_line(e)


def _outputs_ok(args, pairs):
    for path, what in pairs:
        if path is None:
            continue
        problem = _check_output(path, what)
        if problem:
            return problem
        if _same(path, args.scene):
            return f"{what} {path} is the scene file itself; choose another name"
    paths = [os.path.abspath(p) for p, _ in pairs if p is not None]
    if len(set(paths)) != len(paths):
        return "two outputs name the same file"
    return None


def _scene_and_outputs(args, outputs):
    """(scene, options, None) when every output path is writable and the scene file loads;
    otherwise (None, None, exit status) after printing the one-line error."""
    problem = _outputs_ok(args, outputs)
    if problem:
        return None, None, _bad(problem)
    loaded, err = _load(args.scene)
    if err:
        return None, None, _bad(err)
    return (*loaded, None)


def _parse_range(text):
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"--width must be START:STOP:COUNT, got {text!r}")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ValueError(f"--width must be START:STOP:COUNT with numbers and an integer count, got {text!r}") from None
    if n < 1:
        raise ValueError(f"--width COUNT must be at least 1, got {n}")
    return a, b, n


def _sweep(args) -> int:
    try:
        a, b, n = _parse_range(args.width)
    except ValueError as e:
        return _bad(e)
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".csv", ".json"):
        return _bad(f"--out {args.out}: the sweep table must be .csv or .json")
    scene, options, status = _scene_and_outputs(args, [(args.out, "table"), (args.plot, "figure")])
    if status is not None:
        return status
    import json

    import numpy as np

    from ._io import _atomic_write_text
    from ._scene import InvalidSceneError
    from ._sweep import sweep

    widths = np.linspace(a, b, n)
    try:
        sol = sweep(scene, width=widths, continuation=args.continuation, **options)
    except InvalidSceneError as e:
        return _bad(e)
    conv = np.asarray(sol.converged)
    reasons = sol.reason
    energy = np.where(conv, np.asarray(sol.energy), np.nan)
    F = np.where(conv[:, None], np.asarray(sol.reactions.end.force), np.nan)
    M = np.where(conv[:, None], np.asarray(sol.reactions.end.moment), np.nan)
    cols = ["width", "converged", "energy", "end_force_x", "end_force_y", "end_force_z",
            "end_moment_x", "end_moment_y", "end_moment_z", "reason"]
    rows = [[widths[i], bool(conv[i]), energy[i], *F[i], *M[i], reasons[i]] for i in range(n)]
    try:
        if ext == ".csv":
            import csv
            import io

            buf = io.StringIO()
            wr = csv.writer(buf, lineterminator="\n")
            wr.writerow(cols)
            for r in rows:
                wr.writerow([f"{v:.17g}" if isinstance(v, float) else v for v in r])
            _atomic_write_text(args.out, buf.getvalue())
        else:
            doc = [{c: (None if isinstance(v, float) and not np.isfinite(v) else (float(v) if isinstance(v, (float, np.floating)) else v))
                    for c, v in zip(cols, r)} for r in rows]
            _atomic_write_text(args.out, json.dumps(doc, indent=1) + "\n")
    except OSError as e:
        return _bad(f"cannot write table {args.out}: {e.strerror or e}")
    if args.plot:
        from ._plot import _new_figure, _save

        fig = _new_figure((6.5, 5.0))
        ax1, ax2 = fig.subplots(2, 1, sharex=True)
        ax1.plot(widths[conv], energy[conv], "o-")
        ax1.set_ylabel("energy")
        ax2.plot(widths[conv], np.linalg.norm(F[conv], axis=1), "o-")
        ax2.set_ylabel("|end force|")
        ax2.set_xlabel("width")
        for ax in (ax1, ax2):
            ax.grid(alpha=0.4)
        _save(fig, args.plot)
    failed = int(np.sum(~conv))
    print(f"{n - failed} of {n} widths converged; wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    if failed:
        for i in np.flatnonzero(~conv):
            print(f"error: width {widths[i]:.6g} did not converge: {reasons[i]}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return EXIT_OK


def _path(args) -> int:
    if args.steps < 1:
        return _bad(f"--steps must be at least 1, got {args.steps}")
    if args.animate and os.path.splitext(args.animate)[1].lower() != ".gif":
        return _bad(f"--animate {args.animate}: the animation is written as .gif")
    scene, options, status = _scene_and_outputs(args, [(args.out, "path result"), (args.animate, "animation")])
    if status is not None:
        return status
    import json

    import numpy as np

    from ._io import _atomic_write_text
    from ._path import interpolate_poses, path, text_progress
    from ._scene import InvalidSceneError

    if scene.end is None:
        return _bad(f"{args.scene}: the end is free ([end] free = true): a path moves the end clamp; give the scene an "
                    "end clamp")
    try:
        target = scene.end.moved(np.asarray(args.end_position) - np.asarray(scene.end.position),
                                 np.asarray(args.end_rotation))
        poses = interpolate_poses(scene.end, target, args.steps)
        kw = {k: v for k, v in options.items() if k in ("model", "discretisation", "tol")}
        progress = None if args.no_progress else text_progress(sys.stderr)
        result = path(scene, poses, progress=progress, **kw)
    except InvalidSceneError as e:
        return _bad(e)
    steps = []
    for i, (sc, sol) in enumerate(zip(result.scenes, result.solutions)):
        ok = sol is not None
        steps.append(dict(index=i, end_position=[float(v) for v in np.asarray(sc.end.position)],
                          end_tangent=[float(v) for v in np.asarray(sc.end.tangent)],
                          end_width_direction=[float(v) for v in np.asarray(sc.end.width_direction)],
                          converged=ok, energy=float(result.energy[i]) if ok else None,
                          stability_eigenvalue=float(result.stability[i]) if ok else None,
                          stable=bool(sol.stats["stable"]) if ok else None,
                          end_force=[float(v) for v in np.asarray(sol.reactions.end.force)] if ok else None))
    doc = dict(completed=result.completed, steps=steps,
               events=[dict(index=e.index, kind=e.kind, message=e.message) for e in result.events])
    try:
        _atomic_write_text(args.out, json.dumps(doc, indent=1) + "\n")
    except OSError as e:
        return _bad(f"cannot write path result {args.out}: {e.strerror or e}")
    if args.animate:
        from ._plot import animate_path

        try:
            animate_path(result, args.animate)
        except Exception as e:  # no equilibrium at all: nothing to draw
            return _bad(f"cannot animate the path: {e}")
    for e in result.events:
        print(f"{e.kind}: {e.message}", file=sys.stderr)
    print(f"{sum(s is not None for s in result.solutions)} of {args.steps} poses solved; wrote {args.out}"
          + (f" and {args.animate}" if args.animate else ""))
    return EXIT_OK if result.completed else EXIT_NOT_CONVERGED


def _examples(args) -> int:
    from .examples import run_examples

    if not os.path.isdir(args.out):
        return _bad(f"output directory {args.out} does not exist")
    rows = run_examples(args.out)
    for r in rows:
        print(f"{r['name']:8s} converged={r['converged']} E/(B/L)={r['energy'] / r['unit']:.10g} "
              f"iterations={r['iterations']}  {r['reason']}")
    return EXIT_OK if all(r["converged"] for r in rows) else EXIT_NOT_CONVERGED


def _compilation_cache(disabled: bool):
    """Turn on JAX's persistent compilation cache (``_cache``) unless it is disabled by the flag or
    by JAXSTRIP_COMPILATION_CACHE=off; JAX's own JAX_COMPILATION_CACHE_DIR, where set, names the
    folder.  Returns an exit code for a bad cache folder, else None."""
    from ._cache import CACHE_ENV, enable_compilation_cache, quiet_xla_log

    setting = os.environ.get(CACHE_ENV, "").strip()
    if disabled or setting.lower() in ("off", "0", "false", "no"):
        return None
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        quiet_xla_log()
        return None
    try:
        enable_compilation_cache(setting or None)
    except ValueError as e:
        return _bad(f"{e} (or set {CACHE_ENV}=off)")
    return None


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except _Exit as e:
        return e.status
    status = _compilation_cache(args.no_compilation_cache)
    if status is not None:
        return status
    commands = {"solve": _solve, "sweep": _sweep, "path": _path, "examples": _examples}
    if args.command in commands:
        return commands[args.command](args)
    return _bad(f"unknown command {args.command!r}")  # pragma: no cover (argparse checks choices)


if __name__ == "__main__":
    sys.exit(main())
