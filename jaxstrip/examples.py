"""The paper's three examples, with the dimensions and end displacements jaxstrip chose (the paper
gives none).  All three are in one place so that tests, experiments and the CLI agree.

Material: a polyester (PET) flat cable, E = 4 GPa, nu = 0.38, thickness 0.1 mm; lengths in metres.
Start clamp at the origin, tangent +x, width direction +y (the flat strip lies in the x-y plane).
"""

from __future__ import annotations

import math

from ._scene import Clamp, Scene, Strip

__all__ = ["planar", "spatial", "curved", "EXAMPLES"]

E_PET = 4.0e9
NU_PET = 0.38
THICKNESS = 1.0e-4


def planar(length=1.0, width=0.1, shortening=0.3, tilt=math.pi / 4) -> Scene:
    """Example 1 (paper Fig. 3): the end is pushed towards the start by ``shortening`` L and its
    tangent tilted up by ``tilt`` about the width axis.  A planar elastica (B = D b); the branch
    reached from the straight strip bulges below the chord."""
    strip = Strip(length, width, THICKNESS, E_PET, NU_PET)
    start = Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    end = Clamp([(1.0 - shortening) * length, 0.0, 0.0], [math.cos(tilt), 0.0, math.sin(tilt)], [0.0, 1.0, 0.0])
    return Scene(strip, start, end)


def spatial(length=1.0, width=0.1) -> Scene:
    """Example 2 (paper Fig. 4): the end is moved by -0.3 L along x and +0.25 L along y (across
    the width, which the strip cannot follow by bending in its plane), its tangent stays +x, and
    its width direction is turned by 30 degrees about the tangent (the paper's boundary condition
    on the director at the second end).  The centre line becomes a space curve."""
    strip = Strip(length, width, THICKNESS, E_PET, NU_PET)
    start = Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    a = math.pi / 6
    end = Clamp([0.7 * length, 0.25 * length, 0.0], [1.0, 0.0, 0.0], [0.0, math.cos(a), math.sin(a)])
    return Scene(strip, start, end)


def curved(radius=4.0, width=1.0, lift=1.5, pull=1.0) -> Scene:
    """Example 3 (paper Fig. 5): a quarter annulus with centre-line radius 4 (length 2 pi,
    reference geodesic curvature 1/4) whose end is lifted by ``lift`` (+z) and pulled back by
    ``pull`` against its unstressed tangent (+y at the end)."""
    L = 0.5 * math.pi * radius
    strip = Strip(L, width, 4.0e-3, E_PET, NU_PET, reference_curvature=1.0 / radius)
    start = Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    end = Clamp([radius, radius - pull, lift], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0])
    return Scene(strip, start, end)


EXAMPLES = {"planar": planar, "spatial": spatial, "curved": curved}
