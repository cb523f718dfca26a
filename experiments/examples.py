"""The main job: solve the paper's three examples, draw them, and write a results table.

    python experiments/examples.py [--out docs]

Writes docs/figures/example_<name>.png for each converged example and docs/results.md (the work
is ``jaxstrip.examples.run_examples``, which ``jaxstrip examples --out DIR`` also runs).  A
failed example is reported as failed with its reason (never drawn as if it were an
equilibrium).  Dimensions and end displacements are in jaxstrip/examples.py (the paper gives
none).
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxstrip.examples import run_examples


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs"))
    args = ap.parse_args(argv)
    rows = run_examples(args.out)
    for r in rows:
        print(f"{r['name']:8s} converged={r['converged']} E/(B/L)={r['energy'] / r['unit']:.10g} "
              f"iterations={r['iterations']} wall={r['wall']:.2f}s  {r['reason']}", flush=True)
    return 0 if all(r["converged"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
