"""The exports of a session: one registry of the public files, what each needs, who writes it.

Each exporter sits beside its algorithm (``export_markers2d`` with the tracking, ...) and is
registered here once, as an :class:`Export`: its name, the files it writes, the function that
writes them (named ``"module:function"``, imported only when used) and the project results it
needs. :func:`export_results` (``visemes export``, the end of ``visemes pipeline``) writes
every file whose results exist and says which it skipped and why. The formats are
``docs/formats.md``.

Adding an export is one call::

    register(Export("visemes", ("visemes.json",), "analysis.visemes.database:export_database",
                    needs=("visemes",)))
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from analysis.errors import WorkbenchError

__all__ = ["Export", "ExportReport", "EXPORTS", "NEEDS", "MADE_FROM", "register", "export_results",
           "export_session"]

Writer = Callable[..., list[Path]]

NEEDS: dict[str, str] = {
    "tracks": "no tracks (run `visemes track`)",
    "calibration": "the cameras are not calibrated (run `visemes calibrate`)",
    "trajectories": "no 3D trajectories (run `visemes reconstruct`)",
    "segmentation": "no segmentation (run `visemes segment`)",
    "targets": "no articulatory targets (run `visemes targets`)",
    "visemes": "no viseme database yet",
    "clustering": "no viseme clustering (run `visemes cluster`)",
}
"""Project results (store kinds) an export may need, each with what a person reads when it
is missing; a kind not listed here reads "no KIND in the project"."""

MADE_FROM: dict[str, tuple[str, ...]] = {
    "calibration": ("tracks",), "trajectories": ("calibration",),
    "targets": ("trajectories", "segmentation"), "clustering": ("targets",),
}
"""What the pipeline makes a result from: where a result is missing, the reason given is the
earliest missing one of these (trajectories may also be imported without a calibration)."""


@dataclass(frozen=True)
class Export:
    """One export of a session.

    Attributes
    ----------
    name : str
        Short name, e.g. ``"markers2d"``.
    files : tuple of str
        The file names it writes into the export folder.
    writer : str or callable
        ``f(session, store, out_dir) -> list[Path]`` (the files written; empty when there is
        nothing to write), or its ``"module:function"`` name.
    needs : tuple of str
        The project results (store kinds, :data:`NEEDS`) that must exist, in the order the
        pipeline makes them: the first missing one is the reason the export is skipped.
    """

    name: str
    files: tuple[str, ...]
    writer: str | Writer
    needs: tuple[str, ...] = ()

    def write(self, session, store, out_dir: str | Path) -> list[Path]:
        """Run the writer."""
        writer = self.writer
        if isinstance(writer, str):
            module, _, function = writer.partition(":")
            writer = getattr(importlib.import_module(module), function)
        return list(writer(session, store, Path(out_dir)))

    def missing(self, kinds: set[str]) -> str | None:
        """Why this export cannot be written when the project holds `kinds`; None if it can."""
        def has(kind: str) -> bool:
            return any(k == kind or k.startswith(kind + "/") for k in kinds)

        def earliest(kind: str) -> str:
            for source in MADE_FROM.get(kind, ()):
                if not has(source):
                    return earliest(source)
            return kind

        for need in self.needs:
            if not has(need):
                first = earliest(need)
                return NEEDS.get(first, f"no {first} in the project")
        return None


EXPORTS: list[Export] = []
"""The registry, in the order the files are written."""


def register(export: Export) -> Export:
    """Add `export` to :data:`EXPORTS`; a name or file name already registered is refused."""
    for other in EXPORTS:
        if other.name == export.name or set(other.files) & set(export.files):
            raise ValueError(f"export '{export.name}' clashes with '{other.name}' "
                             f"({', '.join(other.files)})")
    EXPORTS.append(export)
    return export


register(Export("calibration", ("calibration.json",),
                "analysis.capture.reconstruct:export_calibration", needs=("calibration",)))
register(Export("markers2d", ("markers2d.csv",),
                "analysis.capture.session_tracking:export_markers2d", needs=("tracks",)))
register(Export("trajectories", ("trajectories.csv",),
                "analysis.capture.reconstruct:export_trajectories", needs=("trajectories",)))
register(Export("segmentation", ("segmentation.TextGrid",),
                "analysis.speech.align:export_segmentation", needs=("segmentation",)))
register(Export("targets", ("targets.csv",), "analysis.visemes.targets:export_targets",
                needs=("targets",)))
register(Export("visemes", ("visemes.json", "visemes_table.csv"),
                "analysis.visemes.build:export_visemes", needs=("clustering",)))


@dataclass
class ExportReport:
    """What :func:`export_results` did.

    Attributes
    ----------
    written : list of Path
        The files written.
    skipped : list of (Export, str)
        The exports not written, each with the reason.
    """

    written: list[Path] = field(default_factory=list)
    skipped: list[tuple[Export, str]] = field(default_factory=list)

    def skipped_lines(self) -> list[str]:
        """One line per reason: ``"skipped calibration.json, trajectories.csv: <reason>"``."""
        by_reason: dict[str, list[str]] = {}
        for export, reason in self.skipped:
            by_reason.setdefault(reason, []).extend(export.files)
        return [f"skipped {', '.join(files)}: {reason}" for reason, files in by_reason.items()]


def export_results(session, store, out_dir: str | Path, *,
                   exports: list[Export] | None = None) -> ExportReport:
    """Write every registered export whose results exist into `out_dir`.

    Parameters
    ----------
    session : Session
    store : ProjectStore
    out_dir : str or Path
        Created if needed (only when something is written).
    exports : list of Export, optional
        Default :data:`EXPORTS`.

    Returns
    -------
    ExportReport
        The files written and the exports skipped, with why.

    Raises
    ------
    WorkbenchError
        When nothing at all could be written, with the reasons.
    """
    kinds = set(store.summary())
    report = ExportReport()
    for export in EXPORTS if exports is None else exports:
        reason = export.missing(kinds)
        if reason is None:
            written = export.write(session, store, out_dir)
            if not written:
                reason = f"nothing to write ({', '.join(export.needs) or export.name} empty)"
            report.written += written
        if reason is not None:
            report.skipped.append((export, reason))
    if not report.written:
        raise WorkbenchError("nothing to export: " + "; ".join(
            line.removeprefix("skipped ") for line in report.skipped_lines()),
            path=session.project_path)
    return report


def export_session(session, store, out_dir: str | Path) -> list[Path]:
    """The files :func:`export_results` writes (its report's ``written``)."""
    return export_results(session, store, out_dir).written
