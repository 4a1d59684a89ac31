"""The corpus report: one row per session and per speaker's viseme, as text and CSV."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from analysis.session.files import atomic_text

__all__ = ["SESSION_COLUMNS", "SPEAKER_COLUMNS", "session_rows", "speaker_rows", "format_rows",
           "write_csv"]

SESSION_COLUMNS = ("session", "speaker", "status", "tracked_share", "doubtful_runs",
                   "calibration_rms_px", "words", "doubtful_boundaries", "targets", "ran",
                   "seconds", "error")
SPEAKER_COLUMNS = ("speaker", "sessions", "viseme", "phoneme", "members", "spread_mm", "error")


def _cell(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.3f}" if abs(x) < 10 else f"{x:.1f}"
    return str(x)


def _worst_first(s: dict[str, Any]) -> tuple:
    share = s.get("tracked_share")
    return (s["status"] == "ok", 1.0 if share is None else share,
            -(s.get("doubtful_boundaries") or 0), -(s.get("doubtful_runs") or 0))


def session_rows(sessions: Sequence[dict[str, Any]]) -> list[dict[str, str]]:
    """One row per session (:data:`SESSION_COLUMNS`), the ones to look at first on top:
    failed, then the lowest tracked share, then the most doubtful boundaries and runs."""
    rows = []
    for s in sorted(sessions, key=_worst_first):
        rows.append({"session": s["name"], "speaker": s.get("speaker", ""), "status": s["status"],
                     **{k: _cell(s.get(k)) for k in SESSION_COLUMNS[3:9]},
                     "ran": ",".join(s.get("ran", [])) or "-",
                     "seconds": _cell(sum(s.get("seconds", {}).values())),
                     "error": s.get("error") or ""})
    return rows


def speaker_rows(speakers: Sequence[dict[str, Any]]) -> list[dict[str, str]]:
    """One row per viseme of each speaker's database (:data:`SPEAKER_COLUMNS`); a speaker
    without a database is one row with the error."""
    rows = []
    for sp in speakers:
        n = str(len(sp.get("sessions", [])))
        if sp["status"] != "ok":
            rows.append({"speaker": sp["speaker"], "sessions": n, "viseme": "", "phoneme": "",
                         "members": "", "spread_mm": "", "error": sp.get("error") or ""})
        for v in sp.get("visemes", []):
            rows.append({"speaker": sp["speaker"], "sessions": n, "viseme": v["name"],
                         "phoneme": v["phoneme"], "members": str(v["members"]),
                         "spread_mm": _cell(v["spread_mm"]), "error": ""})
    return rows


def format_rows(rows: Sequence[dict[str, str]], columns: Sequence[str]) -> str:
    """The rows as an aligned text table (the error column last, not padded)."""
    widths = {c: max([len(c)] + [len(r[c]) for r in rows]) for c in columns}
    lines = ["  ".join(c.ljust(widths[c]) for c in columns).rstrip()]
    for r in rows:
        lines.append("  ".join(r[c].ljust(widths[c]) for c in columns).rstrip())
    return "\n".join(lines)


def write_csv(path: str | Path, rows: Sequence[dict[str, str]], columns: Sequence[str]) -> Path:
    """Write the rows as CSV with a header, atomically."""
    path = Path(path)
    with atomic_text(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)
    return path
