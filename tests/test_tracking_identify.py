"""Marker identities from the fiducials' layout (analysis.capture.identify)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture.identify import fiducials_by_layout, relabel_fiducials
from analysis.errors import WorkbenchError


def test_mouth_dots_named_by_their_layout():
    # image of a face seen from the front: the speaker's left (+x) is image -u
    p1, p2, p3, p4, p2b = (100, 50), (70, 70), (101, 80), (99, 120), (130, 71)
    dots = np.array([p3, p2b, p4, p1, p2], float)
    named = fiducials_by_layout(dots, lateral=np.array([-1.0, 0.0]))
    assert {k: tuple(v) for k, v in named.items()} == {
        "P1": p1, "P2": p2, "P3": p3, "P4": p4, "P2b": p2b}
    # mirrored lateral direction swaps the corners only
    swapped = fiducials_by_layout(dots, lateral=np.array([1.0, 0.0]))
    assert tuple(swapped["P2"]) == p2b and tuple(swapped["P2b"]) == p2
    assert tuple(swapped["P3"]) == p3


def test_too_few_mouth_dots_is_a_clear_error():
    with pytest.raises(WorkbenchError, match="expected 3 to 5 mouth dots.*found 2"):
        fiducials_by_layout(np.zeros((2, 2)), np.array([1.0, 0.0]))


def test_a_mouth_dot_taken_for_a_helmet_point_is_handed_back_to_the_fiducials():
    p1, p2, p3, p4, p2b = (100, 50), (70, 70), (101, 80), (99, 120), (130, 71)
    markers = ("P1", "P2", "P3", "P4", "P2b", "R1")
    first = np.array([p1, p2, p3, p4, (np.nan, np.nan), p2b], float)   # R1 took P2b's dot
    wrong = np.array([False] * 5 + [True])
    out = relabel_fiducials(first, wrong, markers, np.array([-1.0, 0.0]))
    assert np.isnan(out[5]).all()
    assert [tuple(p) for p in out[:5]] == [p1, p2, p3, p4, p2b]
    assert np.isnan(first[4]).all()                                   # input untouched
