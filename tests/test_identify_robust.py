"""Identification that does not hang on a knife-edge: the same names when every dot moves by
a tiny amount or the dots come in another order (issue 14).

Rig 332's left view (1.8 m, f 1100 px, helmet balls 3 px wide) was identified right from
one camera placement in 78; moving every dot by 1e-6 px sent that one elsewhere (R13, on
the far side of the helmet, on a face dot; R4 lost). ``helmet_id._pruned_refit`` now frees
each placement's result of the wrong points its DLT fits through.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.capture.helmet_id import identify_view
from analysis.markers import REFERENCE_POINTS

FIXTURE = Path(__file__).parent / "data" / "rig332_left_helmet_dots.json"


@pytest.fixture(scope="module")
def rig332_left():
    data = json.loads(FIXTURE.read_text())
    return (np.array(data["dots"]), np.array(data["helmet"]), tuple(data["size"]),
            data["truth"])


def _names(found, dots: np.ndarray) -> dict[str, int]:
    """The dot row of each reference point found, by position in `dots`."""
    return {n: int(np.argmin(np.linalg.norm(dots - p, axis=1)))
            for n, p, i in zip(REFERENCE_POINTS, found.points2d, found.index) if i >= 0}


# the old code named R13 instead of R5 with (1e-6, 2), (1e-3, 0) and (1e-2, 1)
@pytest.mark.parametrize("eps, seed, permute", [(0.0, 0, False), (1e-6, 2, False),
                                                (1e-3, 0, False), (1e-2, 1, False),
                                                (0.0, 2, True)])
def test_tiny_moves_and_order_give_the_same_names(rig332_left, eps, seed, permute):
    dots, helmet, size, truth = rig332_left
    rng = np.random.default_rng([seed, 12])
    order = rng.permutation(len(dots)) if permute else np.arange(len(dots))
    angle = rng.uniform(0, 2 * np.pi, len(dots))
    r = eps * np.sqrt(rng.uniform(0, 1, len(dots)))
    moved = (dots + np.c_[r * np.cos(angle), r * np.sin(angle)])[order]
    found = identify_view(moved, helmet, view="left", size=size)
    got = {n: int(order[i]) for n, i in _names(found, moved).items()}
    assert got == truth
