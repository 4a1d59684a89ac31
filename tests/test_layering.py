"""The computational core never imports Qt: ``analysis/`` is importable alone."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ANALYSIS = Path(__file__).resolve().parents[1] / "analysis"
QT_MODULES = ("PySide6", "PyQt5", "PyQt6", "pyqtgraph", "capture_app", "shiboken6")


def test_no_qt_import_in_analysis_source():
    offenders = []
    for path in ANALYSIS.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(ANALYSIS.parent)}:{node.lineno} {n}"
                          for n in names if n.split(".")[0] in QT_MODULES]
    assert not offenders, "analysis/ imports Qt: " + ", ".join(offenders)


def test_importing_every_analysis_module_loads_no_qt():
    code = (
        "import importlib, pkgutil, sys, analysis\n"
        "for m in pkgutil.walk_packages(analysis.__path__, 'analysis.'):\n"
        "    if not m.name.endswith('__main__'):\n"
        "        importlib.import_module(m.name)\n"
        f"bad = [m for m in sys.modules if m.split('.')[0] in {QT_MODULES!r}]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"Qt modules loaded by analysis: {out.stdout}"
