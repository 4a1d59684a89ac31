"""The GUI calls the core in one place: only capture_app/backend.py imports the analysis
computations; the rest of capture_app imports plain data types and the session's files."""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[1] / "capture_app"

ANY = None
PLAIN: dict[str, frozenset[str] | None] = {
    "analysis.errors": ANY,             # exceptions shown as messages
    "analysis.markers": ANY,            # marker names, target layout, track flags
    "analysis.progress": ANY,           # the progress type of long jobs
    "analysis.session.manifest": ANY,   # session.json and helmet.json (the session model, the dialog)
    "analysis.session.store": ANY,      # project.sqlite
    "analysis.session.labels": ANY,     # labels.json
    "analysis.session.video": frozenset({"VideoReader", "probe_video"}),   # reading the media
    "analysis.session.audio": frozenset({"has_audio"}),
    "analysis.session.stereo": frozenset({"StereoMedia", "FPS_TOLERANCE"}),
}
"""What modules of capture_app other than backend.py may import from analysis."""


def _offences(tree: ast.AST, where: str) -> list[str]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [f"{where}:{node.lineno} import {a.name}" for a in node.names
                    if a.name.split(".")[0] == "analysis"]
        elif isinstance(node, ast.ImportFrom) and node.module and \
                node.module.split(".")[0] == "analysis":
            allowed = PLAIN.get(node.module, frozenset())
            if allowed is ANY:
                continue
            out += [f"{where}:{node.lineno} from {node.module} import {a.name}"
                    for a in node.names if a.name not in allowed]
    return out


def test_only_the_backend_calls_the_analysis_core():
    offences = []
    for path in APP.rglob("*.py"):
        if path.name == "backend.py" and path.parent == APP:
            continue
        rel = str(path.relative_to(APP.parent))
        offences += _offences(ast.parse(path.read_text(encoding="utf-8")), rel)
    assert not offences, "call these through capture_app/backend.py: " + "; ".join(offences)


def test_the_check_sees_a_panel_calling_the_core():
    src = ("from analysis.markers import FIDUCIALS\n"
           "def f():\n"
           "    from analysis.visemes.targets import targets_session\n"
           "    from analysis.session.stereo import StereoMedia, estimate_start_frames\n"
           "    import analysis.capture.tracking\n")
    assert _offences(ast.parse(src), "p.py") == [
        "p.py:3 from analysis.visemes.targets import targets_session",
        "p.py:4 from analysis.session.stereo import estimate_start_frames",
        "p.py:5 import analysis.capture.tracking"]


def test_the_backend_gives_the_gaps_list_its_runs():
    import numpy as np

    from analysis.markers import FILLED, MISSING
    from capture_app import backend
    flags = np.zeros((6, 2), np.uint8)
    flags[1:3, 0] = MISSING
    flags[4, 1] = FILLED
    runs = [tuple(r) for r in backend.flag_runs(flags, ("P1", "P2"))]
    assert runs == [("P1", 1, 2, "missing"), ("P2", 4, 4, "filled")]
    assert [tuple(r) for r in backend.flag_runs(flags, ("P1", "P2"), names=("filled",))] == \
        [("P2", 4, 4, "filled")]
