"""Command line: ``jaxstrip solve SCENE.toml --out RESULT.json [--plot FIG.png]``.

Also runnable as ``python -m jaxstrip.cli`` or ``python -m jaxstrip``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib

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

  [solver]                # optional: method, tolerance, constraints, n_control, degree, n_gauss
  method = "newton"

  [model]                 # optional: width_term, clamp_ruling
  width_term = "wunderlich"

example:

  jaxstrip solve planar.toml --out RESULT.json --plot strip.png

exit codes:
  0  the solve converged; RESULT.json (and the figure) written
  2  bad input (scene file, arguments, output path): one 'error:' line on stderr, nothing written
  3  the solve did not converge: RESULT.json written with converged=false and the reason
     (energy, samples and reactions null), no figure; the reason on stderr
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
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    s = sub.add_parser("solve", help="solve a scene file and write RESULT.json",
                       description="Solve the scene in SCENE.toml and write the equilibrium to RESULT.json.",
                       epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scene", metavar="SCENE.toml", help="scene file (TOML)")
    s.add_argument("--out", required=True, metavar="RESULT.json", help="result file to write (JSON)")
    s.add_argument("--plot", metavar="FIG.png", help="also draw the solved strip to this image file")
    s.add_argument("--method", choices=("newton", "lbfgs"),
                   help="minimiser (overrides [solver] method; default newton)")
    s.add_argument("--samples", type=int, default=101, metavar="N",
                   help="arc-length samples in RESULT.json (>= 101, default 101)")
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
    from ._io import MIN_SAMPLES, load_scene, write_result
    from ._scene import InvalidSceneError
    from ._solve import solve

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
    try:
        scene, options = load_scene(args.scene)
    except FileNotFoundError:
        return _bad(f"scene file {args.scene} not found")
    except IsADirectoryError:
        return _bad(f"scene file {args.scene} is a directory")
    except (InvalidSceneError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        return _bad(e)
    except OSError as e:
        return _bad(f"cannot read scene file {args.scene}: {e.strerror or e}")
    if args.method:
        options["method"] = args.method
    try:
        sol = solve(scene, throw=False, **options)
    except InvalidSceneError as e:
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


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except _Exit as e:
        return e.status
    if args.command == "solve":
        return _solve(args)
    return _bad(f"unknown command {args.command!r}")  # pragma: no cover (argparse checks choices)


if __name__ == "__main__":
    sys.exit(main())
