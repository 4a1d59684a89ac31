"""visemes step of the pipeline: articulatory targets (Section 3.4), the paper's tables.

Names are loaded on first use (as scikit-image's lazy loader does), so that a light module
such as :mod:`~analysis.visemes.tables` imports without the rest of the step.
"""

import importlib

_EXPORTS = {
    "Target": "targets", "TargetSearch": "targets", "Unresolved": "targets",
    "find_targets": "targets", "targets_session": "targets", "write_targets_csv": "targets",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"analysis.visemes.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'analysis.visemes' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
