"""visemes step of the pipeline: articulatory targets (Section 3.4)."""

from analysis.visemes.targets import (Target, TargetSearch, Unresolved, find_targets,
                                      targets_session, write_targets_csv)

__all__ = ["Target", "TargetSearch", "Unresolved", "find_targets", "targets_session",
           "write_targets_csv"]
