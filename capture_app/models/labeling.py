"""Which marker a click on a view places (one panel at a time arms it)."""

from __future__ import annotations

from typing import Collection, Mapping, Sequence

import numpy as np
from PySide6.QtCore import QObject, Signal


def never_seen(tracks, markers: Sequence[str]) -> set[str]:
    """The markers of `markers` a view's tracks never place.

    Parameters
    ----------
    tracks : Tracks or None
        The view's tracks (``uv`` (n_frames, n_markers, 2), ``markers``), or
        None before tracking.
    markers : sequence of str
        The session's markers.

    Returns
    -------
    set of str
        The markers missing from the tracks or missing (NaN) in every frame;
        empty when there are no tracks yet (nothing is known to be unseen).
    """
    if tracks is None:
        return set()
    uv = np.asarray(tracks.uv)
    seen = {name for j, name in enumerate(tracks.markers)
            if j < uv.shape[1] and np.isfinite(uv[:, j]).all(axis=-1).any()}
    return {m for m in markers if m not in seen}


def tracked_summary(view: str, tracks, markers: Sequence[str]) -> str:
    """One view's tracked share counted over the markers its camera sees, the rest named.

    Parameters
    ----------
    view : str
    tracks : Tracks
        The view's tracks (``uv`` (n_frames, n_markers, 2), ``markers``).
    markers : sequence of str
        The session's markers.

    Returns
    -------
    str
        ``"left 98.0 % of the marker-frames of the 17 markers it sees (never seen: P2b, R1)"``.
    """
    unseen = never_seen(tracks, markers)
    uv = np.asarray(tracks.uv)
    cols = [j for j, m in enumerate(tracks.markers) if j < uv.shape[1] and m not in unseen]
    share = float(np.isfinite(uv[:, cols, 0]).mean()) if cols and uv.shape[0] else 0.0
    text = (f"{view} {100 * share:.1f} % of the marker-frames of the {len(cols)} "
            f"marker{'s' if len(cols) != 1 else ''} it sees")
    if unseen:
        text += " (never seen: " + ", ".join(m for m in markers if m in unseen) + ")"
    return text


class LabelTool(QObject):
    """The marker the next click places, and the panel that asked for it.

    Attributes
    ----------
    action : {"label", "correct"}
        A click places a hand label (first frame, calibration points) or a
        correction of the tracks in the shown frame.
    owner : str or None
        Name of the panel that armed the tool (None: clicks label nothing).
    marker : str or None
    order : tuple of str
        Markers to label in turn; after a click the tool moves to the next
        one not yet labelled in that view, skipping those the view never sees.
    view : str or None
        The view last clicked (where `advance` labels when not told a view).
    unseen : dict
        ``{view: markers that view's tracks never place}`` (see `never_seen`),
        kept up to date by the tracking panel; `advance` skips them (a person
        may still choose one: an untracked marker may only lack its label).
    skipped : dict
        ``{view: markers skipped there}`` (see `skip`): `advance` passes them by too,
        until the session is closed.
    """

    changed = Signal()

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.owner: str | None = None
        self.marker: str | None = None
        self.order: tuple[str, ...] = ()
        self.action = "label"
        self.view: str | None = None
        self.unseen: dict[str, frozenset[str]] = {}
        self.skipped: dict[str, set[str]] = {}

    def arm(self, owner: str, marker: str, order: Sequence[str] = (), action: str = "label") -> None:
        """Let clicks place `marker` for panel `owner` (as a label or a correction)."""
        if action not in ("label", "correct"):
            raise ValueError(f"action must be 'label' or 'correct', got {action!r}")
        state = (owner, marker, tuple(order) or self.order, action)
        if state == (self.owner, self.marker, self.order, self.action):
            return
        self.owner, self.marker, self.order, self.action = state
        self.changed.emit()

    def disarm(self, owner: str | None = None) -> None:
        """Clicks place nothing any more (only if `owner` armed the tool, when given)."""
        if self.owner is None or (owner is not None and owner != self.owner):
            return
        self.owner = self.marker = None
        self.changed.emit()

    def reset(self) -> None:
        """Disarm (whoever armed the tool) and forget the view last clicked and the unseen
        markers: what a newly opened, or closed, session starts from."""
        self.view = None
        self.unseen = {}
        self.skipped = {}
        self.disarm()

    def set_unseen(self, unseen: Mapping[str, Collection[str]]) -> None:
        """Tell the tool which markers each view never sees (``{view: markers}``)."""
        self.unseen = {view: frozenset(names) for view, names in unseen.items()}

    def advance(self, labelled: Sequence[str], view: str | None = None) -> None:
        """Move to the next marker of `order` not in `labelled`.

        Markers `view` (default: the view last clicked) never sees, or where they
        were skipped, are passed by. When every other marker is labelled (relabelling), the
        tool stays armed and moves on in `order` all the same: the next click replaces that
        marker's label.
        """
        if self.marker not in self.order or self.action != "label":
            return
        view = view or self.view
        passed = set(self.unseen.get(view, ())) | self.skipped.get(view, set())
        i = self.order.index(self.marker)
        ring = [m for m in self.order[i + 1:] + self.order[:i] if m not in passed]
        rest = [m for m in ring if m not in set(labelled)] or ring
        if rest and rest[0] != self.marker:
            self.marker = rest[0]
            self.changed.emit()

    def skip(self, labelled: Sequence[str], view: str | None = None) -> str | None:
        """Pass by the armed marker in `view` (it is not offered there again) and move on.

        Returns
        -------
        str or None
            The marker skipped (None when the tool places no label).
        """
        marker = self.marker
        if marker is None or self.action != "label":
            return None
        view = view or self.view
        self.skipped.setdefault(view, set()).add(marker)
        self.advance(labelled, view)
        return marker

    def all_labelled(self, labelled: Sequence[str], view: str | None = None) -> bool:
        """Whether every marker of `order` `view` may see is in `labelled`."""
        view = view or self.view
        passed = set(self.unseen.get(view, ())) | self.skipped.get(view, set())
        return all(m in set(labelled) for m in self.order if m not in passed)
