"""The marker set, the 12-D target layout and the track flags: one home (analysis/markers.py)."""

import ast
from pathlib import Path

import pytest

from analysis import markers
from analysis.markers import (AXES, FACE_MARKERS, FIDUCIALS, REFERENCE_POINTS, TARGET_COLUMNS,
                              TARGET_SIZE, target_component, target_index)

ROOT = Path(__file__).resolve().parents[1]


def test_the_marker_sets():
    assert FIDUCIALS == FACE_MARKERS[:4] and "P2b" in FACE_MARKERS and "P2b" not in FIDUCIALS
    assert REFERENCE_POINTS[0] == "R1" and REFERENCE_POINTS[-1] == "R15" and len(REFERENCE_POINTS) == 15
    assert markers.DEFAULT_MARKERS == FACE_MARKERS + REFERENCE_POINTS


def test_target_layout_round_trip():
    assert TARGET_SIZE == 12 and len(TARGET_COLUMNS) == 12
    for i, column in enumerate(TARGET_COLUMNS):
        m, a = target_component(i)
        assert column == f"{m}_{a}"
        assert target_index(m, a) == i == target_index(m, AXES.index(a))
    assert target_index("P4", "z") == 11 and target_index("P2", 0) == 3


@pytest.mark.parametrize("marker, axis", [("P2b", "x"), ("R1", 0), ("P1", "w"), ("P1", 3)])
def test_target_index_refuses(marker, axis):
    with pytest.raises(ValueError, match=repr(axis) if marker == "P1" else marker):
        target_index(marker, axis)


def test_target_component_refuses():
    with pytest.raises(ValueError, match="12"):
        target_component(12)


def test_track_flags_are_distinct_bits():
    bits = list(markers.TRACK_FLAGS.values())
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)
    assert (markers.MISSING, markers.FILLED, markers.MANUAL, markers.UNCERTAIN) == (1, 2, 4, 8)


def test_the_stores_and_the_manifests_names_are_the_markers_ones():
    from analysis.session import manifest, store
    from analysis.visemes import targets
    assert store.TRACK_FLAGS is markers.TRACK_FLAGS
    assert manifest.REFERENCE_POINTS is REFERENCE_POINTS
    assert not hasattr(manifest, "FIDUCIALS")
    assert targets.CSV_COLUMNS[9:21] == list(TARGET_COLUMNS)


def _copies(tree: ast.AST) -> list[int]:
    """Lines of literals that spell out the marker set or the flags: a tuple or list of the
    fiducials, the face markers, the reference points or all of them, ``f"R{i}" for i in range(1, 16)``, a dict with the key "missing"."""
    sets = {FIDUCIALS, FACE_MARKERS, REFERENCE_POINTS, markers.DEFAULT_MARKERS}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Tuple, ast.List)) and all(
                isinstance(e, ast.Constant) for e in node.elts) and tuple(
                e.value for e in node.elts) in sets:
            out.append(node.lineno)
        elif isinstance(node, (ast.GeneratorExp, ast.ListComp, ast.SetComp)) and isinstance(
                node.elt, ast.JoinedStr) and "range(1, 16)" in ast.unparse(node.generators[0].iter):
            out.append(node.lineno)
        elif isinstance(node, ast.Dict) and any(
                isinstance(k, ast.Constant) and k.value == "missing" for k in node.keys):
            out.append(node.lineno)
    return out


def test_no_other_module_defines_the_marker_set_again():
    """No copy of the marker lists, the target layout or the flags in the core, the GUI, the
    test helpers or the benchmarks (tests may spell out the answers they expect)."""
    paths = [p for folder in ("analysis", "capture_app", "benchmarks")
             for p in (ROOT / folder).rglob("*.py")] + list((ROOT / "tests").glob("_*.py"))
    found = [f"{path.relative_to(ROOT)}:{line}" for path in paths if path.name != "markers.py"
             for line in _copies(ast.parse(path.read_text(encoding="utf-8")))]
    assert not found, found
