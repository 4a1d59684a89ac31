"""Animation exports chosen by the output file's suffix (``visemes synthesize -o OUT``).

One registry: each suffix names the function that writes an
:class:`~analysis.animation.synthesis.Animation` to a file, ``f(animation, path) -> Path``,
as ``"module:function"`` (imported only when used). The face module adds ``.glb`` and
``.mp4`` with :func:`register_format`. The session exports (``visemes export``) have their
own registry, :mod:`analysis.exports`: an animation is not a session result. A module
that registers formats is listed in :data:`FORMAT_MODULES` so that it is imported when
its suffix is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from analysis.errors import WorkbenchError

__all__ = ["AnimationFormat", "FORMATS", "register_format", "format_for", "write_animation"]


@dataclass(frozen=True)
class AnimationFormat:
    """One file format: its suffix (``".csv"``), what it holds, and its writer."""

    suffix: str
    description: str
    writer: str | Callable

    def write(self, animation, path: Path) -> Path:
        """Run the writer."""
        writer = self.writer
        if isinstance(writer, str):
            module, _, function = writer.partition(":")
            writer = getattr(importlib.import_module(module), function)
        return Path(writer(animation, Path(path)))


FORMATS: dict[str, AnimationFormat] = {}
"""Suffix (lower case, with the dot) -> format."""

FORMAT_MODULES: tuple[str, ...] = ("analysis.animation.face",)
"""Modules that register more formats when imported (the face module's ``.glb``, ``.mp4``);
imported the first time a suffix is not found among the built-in ones."""


def register_format(fmt: AnimationFormat, *, replace: bool = False) -> AnimationFormat:
    """Add a format; a suffix already registered is refused unless `replace`."""
    suffix = fmt.suffix.lower()
    if not suffix.startswith(".") or (suffix in FORMATS and not replace):
        raise ValueError(f"animation format {fmt.suffix!r} is not a new '.suffix'")
    FORMATS[suffix] = fmt
    return fmt


def format_for(path: str | Path) -> AnimationFormat:
    """The format of an output file by its suffix (WorkbenchError listing the known ones)."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        for module in FORMAT_MODULES:
            importlib.import_module(module)
    fmt = FORMATS.get(suffix)
    if fmt is None:
        known = ", ".join(f"{s} ({f.description})" for s, f in sorted(FORMATS.items()))
        raise WorkbenchError(f"no animation export for the suffix {suffix or '(none)'!r}; "
                             f"use one of {known}", path=path)
    return fmt


def write_animation(animation, path: str | Path) -> Path:
    """Write `animation` to `path` in the format its suffix names."""
    return format_for(path).write(animation, Path(path))


register_format(AnimationFormat(".csv", "P1..P4 trajectories, trajectories.csv columns",
                                "analysis.animation.export_trajectories:write_trajectories_csv"))
register_format(AnimationFormat(".c3d", "P1..P4 trajectories, C3D",
                                "analysis.animation.export_trajectories:write_c3d"))
register_format(AnimationFormat(".tsv", "Rhubarb Lip Sync mouth cues, TSV",
                                "analysis.animation.export_cues:write_cues_tsv"))
register_format(AnimationFormat(".json", "Rhubarb Lip Sync mouth cues, JSON",
                                "analysis.animation.export_cues:write_cues_json"))
