"""The clamped Euler column under load control (Scene(end_force=...)) against closed forms.

Prints, for the planar reduction (default) and the full model: the errors of the buckled first
mode's chord, mid-height and bending energy against the inflectional elastica (elliptic
integrals), the stability verdicts, and P_cr from the Hessians of two straight solves (see
tests/test_buckling.py for the derivations).  Run: ``PYTHONPATH=. python experiments/buckling.py``.
"""

import sys

import numpy as np

sys.path.insert(0, "tests")
import jaxstrip as js  # noqa: E402
from test_buckling import P_CR, column, closed_form, critical_load  # noqa: E402


def main():
    for name, model in (("planar reduction", None), ("full model", js.Model())):
        sols = {r: js.solve(column(r), model=model) for r in (0.5, 0.9, 1.2, 1.5)}
        p_cr = critical_load(sols[0.5], sols[0.9], 0.5, 0.9)
        print(f"{name}: P_cr from two straight Hessians / 4 pi^2 B / L^2 - 1 = {p_cr / P_CR - 1:.2e}")
        for r, sol in sols.items():
            line = f"  P = {r} P_cr: stable={bool(sol.stats['stable'])} singular={bool(sol.stats['singular'])}"
            if r > 1:
                ref = closed_form(r * P_CR)
                _, x, _ = sol.sample(201)
                x = np.asarray(x)
                line += (f" chord {x[-1, 0] / ref['chord'] - 1:+.1e} height {abs(x[100, 2]) / ref['height'] - 1:+.1e}"
                         f" energy {float(sol.energy) / ref['energy'] - 1:+.1e}")
            else:
                line += f" energy {float(sol.energy):.1e} J"
            print(line)


if __name__ == "__main__":
    main()
